"""Small ROS bags written with the ``rosbags`` writer (tests, the registry smoke test, docs).

:func:`write_rosbag` packs RGB-D frames as a ROS 1 ``.bag`` or a ROS 2 bag folder
(``sqlite3`` or ``mcap``) the way a ROS camera driver records them: ``rgb8`` colour,
``16UC1`` millimetre depth registered to colour, one ``CameraInfo`` per frame and,
optionally, a ``PoseStamped`` ground-truth topic.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from scipy.spatial.transform import Rotation

#: Topic names of :func:`write_rosbag` (those of the ``realsense2_camera`` driver).
TOPICS = {
    "rgb_topic": "/camera/color/image_raw",
    "depth_topic": "/camera/aligned_depth_to_color/image_raw",
    "info_topic": "/camera/color/camera_info",
    "pose_topic": "/camera/pose",
}


@dataclass
class BagFrame:
    """One frame to write.

    Attributes:
        stamp: Seconds.
        rgb: ``(H, W, 3)`` uint8.
        depth: ``(H, W)`` uint16 (millimetres) or float32 metres (written as ``32FC1``).
        pose: ``(4, 4)`` camera-to-world, or None.
    """

    stamp: float
    rgb: np.ndarray
    depth: np.ndarray
    pose: np.ndarray | None = None


class _Messages:
    """Message builders of one typestore (ROS 1 and ROS 2 spell a few fields differently)."""

    def __init__(self, ros2: bool) -> None:
        from rosbags.typesys import Stores, get_typestore

        self.ros2 = ros2
        self.store = get_typestore(Stores.ROS2_HUMBLE if ros2 else Stores.ROS1_NOETIC)
        self.t = self.store.types

    def header(self, stamp: float, frame: str, seq: int) -> Any:
        sec = int(np.floor(stamp))
        time = self.t["builtin_interfaces/msg/Time"](
            sec=sec, nanosec=int(round((stamp - sec) * 1e9))
        )
        if self.ros2:
            return self.t["std_msgs/msg/Header"](stamp=time, frame_id=frame)
        return self.t["std_msgs/msg/Header"](seq=seq, stamp=time, frame_id=frame)

    def image(self, arr: np.ndarray, encoding: str, header: Any) -> Any:
        arr = np.ascontiguousarray(arr)
        h, w = arr.shape[:2]
        return self.t["sensor_msgs/msg/Image"](
            header=header,
            height=h,
            width=w,
            encoding=encoding,
            is_bigendian=0,
            step=arr.strides[0],
            data=arr.view(np.uint8).reshape(-1),
        )

    def info(self, k: np.ndarray, w: int, h: int, header: Any) -> Any:
        roi = self.t["sensor_msgs/msg/RegionOfInterest"](
            x_offset=0, y_offset=0, height=0, width=0, do_rectify=False
        )
        p = np.zeros(12)
        p[[0, 1, 2, 4, 5, 6, 10]] = [k[0, 0], 0, k[0, 2], 0, k[1, 1], k[1, 2], 1]
        mats = {"d": np.zeros(5), "k": k.reshape(-1), "r": np.eye(3).reshape(-1), "p": p}
        if not self.ros2:
            mats = {key.upper(): v for key, v in mats.items()}
        return self.t["sensor_msgs/msg/CameraInfo"](
            header=header,
            height=h,
            width=w,
            distortion_model="plumb_bob",
            binning_x=0,
            binning_y=0,
            roi=roi,
            **mats,
        )

    def pose(self, pose: np.ndarray, header: Any) -> Any:
        q = Rotation.from_matrix(pose[:3, :3]).as_quat()  # (x, y, z, w)
        pt = self.t["geometry_msgs/msg/Point"](x=pose[0, 3], y=pose[1, 3], z=pose[2, 3])
        quat = self.t["geometry_msgs/msg/Quaternion"](x=q[0], y=q[1], z=q[2], w=q[3])
        return self.t["geometry_msgs/msg/PoseStamped"](
            header=header, pose=self.t["geometry_msgs/msg/Pose"](position=pt, orientation=quat)
        )

    def serialize(self, msg: Any) -> bytes:
        if self.ros2:
            return self.store.serialize_cdr(msg, msg.__msgtype__)
        return self.store.serialize_ros1(msg, msg.__msgtype__)


def write_rosbag(
    out: Path,
    frames: Iterable[BagFrame],
    k: np.ndarray,
    ros2: bool = False,
    storage: str = "sqlite3",
    colour_encoding: str = "rgb8",
    topics: dict[str, str] | None = None,
) -> Path:
    """Write ``frames`` as a bag.

    Args:
        out: A ``.bag`` file (ROS 1) or a folder to create (ROS 2).
        frames: The frames, in time order.
        k: ``(3, 3)`` camera matrix, calibration-file convention (top-left pixel centre at 0).
        ros2: Write a ROS 2 bag (version 9) instead of ROS 1.
        storage: ROS 2 storage plugin: ``sqlite3`` or ``mcap``.
        colour_encoding: ``rgb8`` or ``bgr8``.
        topics: Topic names (defaults: :data:`TOPICS`).

    Returns:
        ``out``.
    """
    names = {**TOPICS, **(topics or {})}
    m = _Messages(ros2)
    if ros2:
        from rosbags.rosbag2 import StoragePlugin, Writer

        plugin = {"sqlite3": StoragePlugin.SQLITE3, "mcap": StoragePlugin.MCAP}[storage]
        writer = Writer(out, version=9, storage_plugin=plugin)
    else:
        from rosbags.rosbag1 import Writer

        writer = Writer(out)
    types = {
        "rgb_topic": "sensor_msgs/msg/Image",
        "depth_topic": "sensor_msgs/msg/Image",
        "info_topic": "sensor_msgs/msg/CameraInfo",
        "pose_topic": "geometry_msgs/msg/PoseStamped",
    }
    with writer:
        conns = {
            key: writer.add_connection(names[key], types[key], typestore=m.store) for key in types
        }
        for seq, f in enumerate(frames):
            t_ns = int(round(f.stamp * 1e9))
            rgb = f.rgb[..., ::-1] if colour_encoding == "bgr8" else f.rgb
            depth_enc = "32FC1" if f.depth.dtype == np.float32 else "16UC1"
            h, w = f.depth.shape
            msgs = {
                "rgb_topic": m.image(rgb, colour_encoding, m.header(f.stamp, "color", seq)),
                "depth_topic": m.image(f.depth, depth_enc, m.header(f.stamp, "color", seq)),
                "info_topic": m.info(np.asarray(k, float), w, h, m.header(f.stamp, "color", seq)),
            }
            if f.pose is not None:
                msgs["pose_topic"] = m.pose(f.pose, m.header(f.stamp, "world", seq))
            for key, msg in msgs.items():
                writer.write(conns[key], t_ns, m.serialize(msg))
    return out


def smoke_rosbag(tmp: Path) -> dict[str, Any]:
    """A 3-frame 64x48 ROS 1 bag of the fixture plane (``dataset=rosbag`` smoke test)."""
    from ffframework.datasets.fixtures import look_down_pose, render_plane

    w, h, fx, cx, cy = 64, 48, 50.0, 31.5, 23.5
    frames = []
    for i in range(3):
        pose = look_down_pose(i)
        rgb, depth = render_plane(pose, fx, fx, cx, cy, w, h)
        frames.append(BagFrame(100.0 + i / 30, rgb, np.round(depth * 1000).astype(np.uint16), pose))
    k = np.array([[fx, 0, cx], [0, fx, cy], [0, 0, 1]])
    path = write_rosbag(Path(tmp) / "smoke.bag", frames, k)
    return {"path": str(path), **{key: TOPICS[key] for key in TOPICS}}
