"""ROS 1 ``.bag`` and ROS 2 (``.db3`` / ``.mcap``) recordings, read with ``rosbags``.

``rosbags`` is pure Python: no ROS install, and reading a bag parses its messages
without running any code from it. Topics (named in the config, or found when the
bag has one obvious candidate):

* ``rgb_topic``: ``sensor_msgs/Image``, ``rgb8`` / ``bgr8`` (``rgba8``, ``bgra8``, ``mono8``);
* ``depth_topic``: ``sensor_msgs/Image``, ``16UC1`` / ``mono16`` (``depth_scale`` units per
  metre, millimetres by REP 118) or ``32FC1`` (metres), registered to the colour images;
* ``info_topic``: ``sensor_msgs/CameraInfo`` of that camera (its ``K``);
* ``pose_topic`` (optional ground truth): ``geometry_msgs/PoseStamped``,
  ``geometry_msgs/TransformStamped`` or ``tf2_msgs/TFMessage`` (``/tf``; the transform
  ``world_frame -> pose_frame``), camera-to-world of the optical frame (OpenCV axes).

Colour and depth are paired one-to-one by ``header.stamp`` within ``max_dt`` (the
rule of the ``tum`` reader); each pair takes the nearest pose within ``pose_max_dt``.
A ROS 2 bag is its folder (with ``metadata.yaml``) or a ``.db3`` / ``.mcap`` file in it.
"""

from __future__ import annotations

import threading
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from ffframework.datasets import decoded
from ffframework.datasets import ros_msgs as rm
from ffframework.datasets.base import BAD_FRAME_POLICIES, BadFrameError, check_common_options
from ffframework.datasets.tum import associate, nearest
from ffframework.interfaces import Frame, RGBDDataset


@dataclass
class _Message:
    """Where one image message is: its topic's connection, log time (ns) and header stamp."""

    connection: Any
    log_time: int
    stamp: float


def bag_paths(path: str | Path | None) -> tuple[list[Path], bool]:
    """The paths ``rosbags`` opens for ``path`` and whether it is a ROS 2 bag.

    Raises:
        FileNotFoundError: No such file or folder.
        ValueError: Not a ``.bag`` file, a ROS 2 bag folder or a file inside one.
    """
    if path is None or str(path) == "":
        raise ValueError("rosbag: dataset.path is not set; give dataset.path=BAG")
    p = Path(path).expanduser()
    if not p.exists():
        raise FileNotFoundError(f"rosbag: bag {p} does not exist")
    if p.is_file() and p.suffix == ".bag":
        return [p], False
    folder = p if p.is_dir() else p.parent
    if p.is_dir() or p.suffix in (".db3", ".mcap"):
        if not (folder / "metadata.yaml").is_file():
            raise ValueError(
                f"rosbag: {p} is not a ROS 2 bag: {folder} has no metadata.yaml (a ROS 2 bag is "
                "the folder `ros2 bag record` writes: metadata.yaml and .db3/.mcap files)"
            )
        return [folder], True
    raise ValueError(
        f"rosbag: {p} is neither a ROS 1 .bag file nor a ROS 2 bag (.db3/.mcap in a folder "
        "with metadata.yaml)"
    )


class RosbagDataset(RGBDDataset):
    """RGB-D frames from a ROS bag (see module doc).

    Args:
        path: ``.bag`` file, ROS 2 bag folder, or a ``.db3`` / ``.mcap`` file in one.
        rgb_topic: Colour ``sensor_msgs/Image`` topic; None finds the only non-depth one.
        depth_topic: Depth ``sensor_msgs/Image`` topic; None finds the only one named ``depth``.
        info_topic: ``sensor_msgs/CameraInfo`` topic; None takes the one beside
            ``rgb_topic`` (same namespace) or the only one.
        pose_topic: Optional ground-truth pose topic.
        pose_frame: ``child_frame_id`` of the camera for TF pose topics.
        world_frame: ``header.frame_id`` the TF poses are given in (None: any).
        max_dt: Colour-depth pairing tolerance (s).
        pose_max_dt: Frame-pose pairing tolerance (s).
        require_pose: With a pose topic, keep only frames that have a pose.
        max_frames: Keep at most this many frames.
        stride: Keep every ``stride``-th frame.
        first_frame: First position used (0-based).
        last_frame: Last position used (inclusive).
        depth_scale: 16-bit depth units per metre.
        invalid_depth: 16-bit values meaning "no measurement" besides 0.
        depth_trunc: Metres beyond which depth is dropped.
        depth_min: Metres below which depth is dropped.
        resize: ``[W, H]`` output size.
        intrinsics: ``[fx, fy, cx, cy]`` override (calibration-file convention).
        **unused: Common dataset keys with no meaning for a bag (``labels`` must be null).
    """

    name = "rosbag"

    def __init__(
        self,
        path: str | None = None,
        rgb_topic: str | None = None,
        depth_topic: str | None = None,
        info_topic: str | None = None,
        pose_topic: str | None = None,
        pose_frame: str | None = None,
        world_frame: str | None = None,
        max_dt: float = 0.02,
        pose_max_dt: float = 0.02,
        require_pose: bool = True,
        max_frames: int | None = None,
        stride: int = 1,
        first_frame: int = 0,
        last_frame: int | None = None,
        depth_scale: float = 1000.0,
        invalid_depth: Sequence[int] = (),
        depth_trunc: float | None = None,
        depth_min: float = 0.0,
        resize: Sequence[int] | None = None,
        intrinsics: Sequence[float] | None = None,
        **unused: Any,
    ) -> None:
        from rosbags.highlevel import AnyReader
        from rosbags.typesys import Stores, get_typestore

        check_common_options(
            self.name, stride, first_frame, last_frame, max_frames, depth_scale, resize
        )
        if unused.get("labels") is not None:
            raise ValueError("rosbag: dataset.labels is not supported for bags; leave it null")
        self.on_bad_frame = str(unused.get("on_bad_frame", "skip"))
        if self.on_bad_frame not in BAD_FRAME_POLICIES:
            raise ValueError(
                f"rosbag: dataset.on_bad_frame must be one of {', '.join(BAD_FRAME_POLICIES)}, "
                f"got {self.on_bad_frame!r}"
            )
        self.paths, self.is_ros2 = bag_paths(path)
        self.depth_scale, self.invalid_depth = float(depth_scale), tuple(invalid_depth)
        self.depth_trunc = None if depth_trunc is None else float(depth_trunc)
        self.depth_min = float(depth_min)
        self._lock = threading.Lock()
        self._reader = AnyReader(self.paths, default_typestore=get_typestore(Stores.ROS2_HUMBLE))
        self._reader.open()
        try:
            self._build(
                rgb_topic, depth_topic, info_topic, pose_topic, pose_frame, world_frame,
                float(max_dt), float(pose_max_dt), bool(require_pose),
            )  # fmt: skip
            keep = decoded.select(len(self._pairs), first_frame, last_frame, stride, max_frames)
            if not keep:
                raise ValueError(
                    f"rosbag: dataset.first_frame={first_frame} but {self.paths[0]} has only "
                    f"{len(self._pairs)} colour-depth pairs"
                )
            self._pairs = [self._pairs[i] for i in keep]
            self._poses = [self._poses[i] for i in keep]
            self.native_intrinsics, self.intrinsics = decoded.output_intrinsics(
                self.native_intrinsics, intrinsics, resize
            )
            self.load_frame(0)  # a wrong topic, encoding or scale fails now
        except BaseException:
            self.close()
            raise

    # ------------------------------------------------------------------ construction

    def _topics_text(self) -> str:
        topics = self._reader.topics
        return ", ".join(f"{t} ({info.msgtype})" for t, info in sorted(topics.items())) or "none"

    def _connections(self, topic: str, types: Sequence[str], key: str) -> list[Any]:
        conns = [c for c in self._reader.connections if c.topic == topic]
        if not conns:
            raise ValueError(
                f"rosbag: {self.paths[0]} has no topic {topic!r} (dataset.{key}); its topics "
                f"are: {self._topics_text()}"
            )
        bad = {c.msgtype for c in conns} - set(types)
        if bad:
            raise ValueError(
                f"rosbag: topic {topic} (dataset.{key}) has type {', '.join(sorted(bad))}; "
                f"expected {' or '.join(types)}"
            )
        return conns

    def _find(self, given: str | None, msgtype: str, key: str, pick) -> str:
        if given:
            return given
        cands = sorted(t for t, info in self._reader.topics.items() if info.msgtype == msgtype)
        found = pick(cands)
        if len(found) != 1:
            raise ValueError(
                f"rosbag: dataset.{key} is not set and {self.paths[0]} has "
                f"{'no' if not found else 'several'} candidate {msgtype} topics"
                f"{' (' + ', '.join(found) + ')' if found else ''}; name one with "
                f"dataset.{key}=TOPIC. Its topics are: {self._topics_text()}"
            )
        return found[0]

    def _scan(self, topic: str, key: str) -> list[_Message]:
        conns = self._connections(topic, [rm.IMAGE], key)
        out = []
        for conn, t, raw in self._reader.messages(connections=conns):
            msg = self._reader.deserialize(raw, conn.msgtype)
            out.append(_Message(conn, int(t), rm.stamp_seconds(msg)))
        if not out:
            raise ValueError(f"rosbag: topic {topic} (dataset.{key}) has no messages")
        return out

    def _build(
        self, rgb_topic, depth_topic, info_topic, pose_topic, pose_frame, world_frame,
        max_dt, pose_max_dt, require_pose,
    ) -> None:  # fmt: skip
        self.depth_topic = self._find(
            depth_topic, rm.IMAGE, "depth_topic", lambda ts: [t for t in ts if "depth" in t]
        )
        self.rgb_topic = self._find(
            rgb_topic,
            rm.IMAGE,
            "rgb_topic",
            lambda ts: [t for t in ts if "depth" not in t and t != self.depth_topic],
        )
        prefix = self.rgb_topic.rsplit("/", 1)[0] + "/"
        self.info_topic = self._find(
            info_topic,
            rm.CAMERA_INFO,
            "info_topic",
            lambda ts: [t for t in ts if t.startswith(prefix)] if len(ts) > 1 else ts,
        )
        colour, depth = (
            self._scan(self.rgb_topic, "rgb_topic"),
            self._scan(self.depth_topic, "depth_topic"),
        )
        pairs = associate(
            np.array([m.stamp for m in colour]), np.array([m.stamp for m in depth]), max_dt
        )
        if not pairs:
            raise ValueError(
                f"rosbag: no colour message on {self.rgb_topic} has a depth message on "
                f"{self.depth_topic} within max_dt={max_dt:g} s (colour stamps "
                f"{colour[0].stamp:.3f}..{colour[-1].stamp:.3f}, depth "
                f"{depth[0].stamp:.3f}..{depth[-1].stamp:.3f}); raise dataset.max_dt"
            )
        self._pairs = [(colour[i], depth[j]) for i, j in pairs]
        self._poses: list[np.ndarray | None] = [None] * len(self._pairs)
        if pose_topic:
            self._attach_poses(pose_topic, pose_frame, world_frame, pose_max_dt, require_pose)
        self.pose_topic = pose_topic
        first = self._read(self._pairs[0][1])
        h, w = int(first.height), int(first.width)
        info_conns = self._connections(self.info_topic, [rm.CAMERA_INFO], "info_topic")
        info = next(self._reader.messages(connections=info_conns), None)
        if info is None:
            raise ValueError(
                f"rosbag: topic {self.info_topic} (dataset.info_topic) has no camera info message"
            )
        msg = self._reader.deserialize(info[2], info[0].msgtype)
        self.native_intrinsics = rm.camera_intrinsics(msg, self.info_topic, w, h)

    def _attach_poses(self, topic, child, parent, max_dt, require_pose) -> None:
        conns = self._connections(topic, rm.POSE_TYPES, "pose_topic")
        if child is None and any(c.msgtype != rm.POSE_STAMPED for c in conns):
            raise ValueError(
                f"rosbag: pose topic {topic} holds transforms; name the camera's frame with "
                "dataset.pose_frame=FRAME (its child_frame_id, e.g. camera_color_optical_frame)"
            )
        found: list[tuple[float, np.ndarray]] = []
        for conn, _, raw in self._reader.messages(connections=conns):
            found += rm.poses(
                self._reader.deserialize(raw, conn.msgtype), conn.msgtype, child, parent
            )
        if not found:
            raise ValueError(
                f"rosbag: pose topic {topic} has no pose"
                + (f" of frame {child!r}" if child else "")
                + (f" in frame {parent!r}" if parent else "")
            )
        stamps = np.array([s for s, _ in found])
        idx = nearest(np.array([c.stamp for c, _ in self._pairs]), stamps, max_dt)
        for k, i in enumerate(idx):
            if i >= 0:
                what = f"rosbag: the pose on {topic} at {stamps[i]:.6f} s"
                self._poses[k] = decoded.checked_pose(found[i][1], what)
        if require_pose:
            kept = [k for k in range(len(self._pairs)) if self._poses[k] is not None]
            if not kept:
                raise ValueError(
                    f"rosbag: no frame has a pose on {topic} within pose_max_dt={max_dt:g} s "
                    f"(pose stamps {stamps.min():.3f}..{stamps.max():.3f}); raise "
                    "dataset.pose_max_dt or set dataset.require_pose=false"
                )
            self._pairs = [self._pairs[k] for k in kept]
            self._poses = [self._poses[k] for k in kept]

    def _read(self, m: _Message) -> Any:
        with self._lock:
            for conn, _, raw in self._reader.messages(
                connections=[m.connection], start=m.log_time, stop=m.log_time + 1
            ):
                msg = self._reader.deserialize(raw, conn.msgtype)
                if rm.stamp_seconds(msg) == m.stamp:
                    return msg
        raise ValueError(f"rosbag: message at {m.stamp:.6f} s on {m.connection.topic} vanished")

    # ------------------------------------------------------------------ RGBDDataset

    def __len__(self) -> int:
        return len(self._pairs)

    def timestamps(self) -> list[float]:
        """Colour ``header.stamp`` of every frame (seconds)."""
        return [c.stamp for c, _ in self._pairs]

    def gt_trajectory(self) -> torch.Tensor | None:
        """``(N, 4, 4)`` float64 poses from ``pose_topic``, or None unless every frame has one."""
        if any(p is None for p in self._poses):
            return None
        return torch.from_numpy(np.stack(self._poses))

    def load_frame(self, index: int) -> Frame:
        """Decode frame ``index``'s colour and depth messages."""
        cm, dm = self._pairs[index]
        rgb = rm.decode_colour(self._read(cm), self.rgb_topic)
        raw = rm.decode_depth(self._read(dm), self.depth_topic)
        nat = self.native_intrinsics
        for what, topic, arr in (("colour", self.rgb_topic, rgb), ("depth", self.depth_topic, raw)):
            if arr.shape[:2] != (nat.height, nat.width):
                raise ValueError(
                    f"rosbag: topic {topic}: {what} image at {cm.stamp:.6f} s is "
                    f"{arr.shape[1]}x{arr.shape[0]} but the camera info ({self.info_topic}) is "
                    f"for {nat.width}x{nat.height}; colour and depth must be registered images "
                    "of one size (record the depth aligned to colour)"
                )
        depth = decoded.depth_metres(
            raw, self.depth_scale, self.invalid_depth, self.depth_trunc, self.depth_min
        )
        if not (depth > 0).any():
            # one bad frame in a long recording is skipped (or stops the run), by policy
            raise BadFrameError(
                f"rosbag: topic {self.depth_topic}: the depth image at {dm.stamp:.6f} s has no "
                f"valid depth (depth_scale={self.depth_scale:g}); check dataset.depth_scale",
                index=index,
                path=f"{self.paths[0]}:{self.depth_topic}@{dm.stamp:.6f}",
                reason="no valid depth",
            )
        extras = {"id": index, "stamp": cm.stamp, "depth_stamp": dm.stamp}
        return decoded.make_frame(
            index, cm.stamp, rgb, depth, self.intrinsics, self._poses[index], extras
        )

    def close(self) -> None:
        """Close the bag (the dataset cannot load frames afterwards)."""
        reader, self._reader = getattr(self, "_reader", None), None
        if reader is not None and reader.stack is not None:
            reader.close()

    def __repr__(self) -> str:
        i = self.intrinsics
        return f"RosbagDataset({self.paths[0]}, {len(self)} frames, {i.width}x{i.height})"
