"""Decoding of deserialised ROS messages (``sensor_msgs``, ``geometry_msgs``, ``tf2_msgs``).

Works on the message objects ``rosbags`` deserialises (attribute access only, numpy
arrays for ``data``), for ROS 1 and ROS 2 alike: ROS 1's ``K`` and ``secs`` spellings
are accepted beside ROS 2's ``k`` and ``sec``. Every error names the topic.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from scipy.spatial.transform import Rotation

from ffframework.datasets import cameras
from ffframework.interfaces import Intrinsics

IMAGE = "sensor_msgs/msg/Image"
CAMERA_INFO = "sensor_msgs/msg/CameraInfo"
POSE_STAMPED = "geometry_msgs/msg/PoseStamped"
TRANSFORM_STAMPED = "geometry_msgs/msg/TransformStamped"
TF_MESSAGE = "tf2_msgs/msg/TFMessage"
POSE_TYPES = (POSE_STAMPED, TRANSFORM_STAMPED, TF_MESSAGE)

#: Colour encodings: (channels, channel order as indices of R, G, B).
COLOUR_ENCODINGS: dict[str, tuple[int, tuple[int, int, int]]] = {
    "rgb8": (3, (0, 1, 2)),
    "bgr8": (3, (2, 1, 0)),
    "rgba8": (4, (0, 1, 2)),
    "bgra8": (4, (2, 1, 0)),
    "mono8": (1, (0, 0, 0)),
}
#: Depth encodings: 16-bit units (``depth_scale`` per metre; REP 118: millimetres) or float metres.
DEPTH_ENCODINGS: dict[str, np.dtype] = {
    "16UC1": np.dtype(np.uint16),
    "mono16": np.dtype(np.uint16),
    "32FC1": np.dtype(np.float32),
}


def stamp_seconds(msg: Any) -> float:
    """The ``header.stamp`` of ``msg`` in seconds."""
    st = msg.header.stamp
    sec = getattr(st, "sec", None)
    if sec is None:
        sec = st.secs
    nsec = getattr(st, "nanosec", None)
    if nsec is None:
        nsec = st.nsecs
    return float(sec) + float(nsec) * 1e-9


def _pixels(msg: Any, topic: str, dtype: np.dtype, channels: int) -> np.ndarray:
    h, w, step = int(msg.height), int(msg.width), int(msg.step)
    row = w * channels * dtype.itemsize
    data = np.asarray(msg.data, dtype=np.uint8)
    if h < 1 or w < 1 or step < row or data.size < step * h:
        raise ValueError(
            f"rosbag: topic {topic}: image of {w}x{h} {msg.encoding} has step {step} and "
            f"{data.size} bytes; expected at least {row} bytes per row and {row * h} in all"
        )
    rows = data[: step * h].reshape(h, step)[:, :row]
    big = bool(msg.is_bigendian)
    arr = np.ascontiguousarray(rows).view(dtype.newbyteorder(">" if big else "<"))
    return arr.reshape(h, w, channels).astype(dtype, copy=False)


def decode_colour(msg: Any, topic: str) -> np.ndarray:
    """``(H, W, 3)`` float32 in ``[0, 1]`` from an 8-bit colour or grey image.

    Raises:
        ValueError: Another encoding (a depth topic given as colour, say), naming the topic.
    """
    enc = str(msg.encoding)
    if enc not in COLOUR_ENCODINGS:
        raise ValueError(
            f"rosbag: topic {topic} has encoding {enc!r}, not a colour encoding; colour images "
            f"must be one of {', '.join(COLOUR_ENCODINGS)} (is rgb_topic a depth topic?)"
        )
    channels, order = COLOUR_ENCODINGS[enc]
    arr = _pixels(msg, topic, np.dtype(np.uint8), channels)
    return arr[..., list(order)].astype(np.float32) / np.float32(255.0)


def decode_depth(msg: Any, topic: str) -> np.ndarray:
    """``(H, W)`` uint16 raw units (``16UC1``, ``mono16``) or float32 metres (``32FC1``).

    Raises:
        ValueError: Another encoding (a colour topic given as depth, say), naming the topic.
    """
    enc = str(msg.encoding)
    if enc not in DEPTH_ENCODINGS:
        raise ValueError(
            f"rosbag: topic {topic} has encoding {enc!r}, not a depth encoding; depth images "
            f"must be one of {', '.join(DEPTH_ENCODINGS)} (is depth_topic a colour topic?)"
        )
    return _pixels(msg, topic, DEPTH_ENCODINGS[enc], 1)[..., 0]


def camera_intrinsics(msg: Any, topic: str, width: int, height: int) -> Intrinsics:
    """Intrinsics from a ``CameraInfo`` (its ``K``), checked against the images' size.

    ``CameraInfo`` follows OpenCV (top-left pixel centre at 0), so the principal point
    moves by +0.5 (:func:`~ffframework.datasets.cameras.to_intrinsics`). Lens distortion
    is not removed.

    Raises:
        ValueError: The camera info is for another image size, or its ``K`` is empty.
    """
    k = getattr(msg, "k", None)
    if k is None:
        k = msg.K
    k = np.asarray(k, dtype=np.float64).reshape(-1)
    iw, ih = int(msg.width), int(msg.height)
    if k.size != 9 or k[0] <= 0:
        raise ValueError(f"rosbag: topic {topic}: camera info has no camera matrix K ({k})")
    if (iw, ih) != (width, height):
        raise ValueError(
            f"rosbag: topic {topic}: camera info is for {iw}x{ih} images but the depth images "
            f"are {width}x{height}; name the camera info of the camera the depth is registered to"
        )
    return cameras.to_intrinsics(k[0], k[4], k[2], k[5], width, height, f"rosbag: topic {topic}")


def _matrix(t: Any, q: Any) -> np.ndarray:
    pose = np.eye(4)
    quat = np.array([q.x, q.y, q.z, q.w], dtype=np.float64)
    norm = np.linalg.norm(quat)
    if not np.isfinite(norm) or norm < 1e-6:
        pose[:] = np.nan  # reported as a non-rigid pose
        return pose
    pose[:3, :3] = Rotation.from_quat(quat / norm).as_matrix()  # scipy and ROS: (x, y, z, w)
    pose[:3, 3] = [t.x, t.y, t.z]
    return pose


def poses(
    msg: Any, msgtype: str, child_frame: str | None, parent_frame: str | None
) -> list[tuple[float, np.ndarray]]:
    """``(stamp, (4, 4) pose)`` pairs in one pose message.

    ``PoseStamped`` gives its pose; ``TransformStamped`` and the transforms of a
    ``TFMessage`` count when their ``child_frame_id`` is ``child_frame`` (and their
    ``header.frame_id`` is ``parent_frame`` when that is set); leading ``/`` are ignored.
    """
    if msgtype == POSE_STAMPED:
        return [(stamp_seconds(msg), _matrix(msg.pose.position, msg.pose.orientation))]
    items = [msg] if msgtype == TRANSFORM_STAMPED else list(msg.transforms)
    out = []
    for tr in items:
        if child_frame is not None and tr.child_frame_id.lstrip("/") != child_frame.lstrip("/"):
            continue
        if parent_frame is not None and tr.header.frame_id.lstrip("/") != parent_frame.lstrip("/"):
            continue
        out.append((stamp_seconds(tr), _matrix(tr.transform.translation, tr.transform.rotation)))
    return out
