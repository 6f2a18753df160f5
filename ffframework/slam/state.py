"""The SLAM state the online loop owns: keyframes, poses, clicks, events.

Components are stateless or own only their parameters (``docs/architecture.md``);
everything that changes during a run lives here. The state is shared by the
tracking and mapping threads of ``mode=realtime``: every mutation and every read
of a mutable collection goes through :attr:`SlamState.lock`, and the network
parameters (owned by the scene and renderer modules the state points at) are only
written by the mapper while it holds :attr:`SlamState.map_lock`; readers take a
snapshot under the same lock (see :meth:`SlamState.snapshot_map`).
"""

from __future__ import annotations

import copy
import math
import threading
import time
import zlib
from collections.abc import Iterator
from dataclasses import dataclass, field
from typing import Any

import torch
from torch import Tensor, nn

from ffframework import geometry
from ffframework.interfaces import Frame, Intrinsics, Renderer, SceneNetwork

__all__ = [
    "Keyframe",
    "ClickRecord",
    "SlamState",
    "sanitise_frame",
]


@dataclass
class Keyframe:
    """A frame kept for mapping (or the current frame of a mapping window).

    The pose is ``base_pose @ exp(delta)``: the mapper optimises the camera-frame
    se(3) increment ``delta`` jointly with the network (iMAP), the first keyframe
    stays fixed.

    Attributes:
        id: Keyframe id (0, 1, ...; ``-1`` for a current frame that is not a keyframe).
        frame_index: Index of the frame in the dataset.
        timestamp: Frame time, seconds.
        intrinsics: Camera intrinsics of ``rgb``/``depth``.
        rgb: ``(H, W, 3)`` uint8 colour (kept compact; overlays are rendered from it).
        depth: ``(H, W)`` float32 metres, 0 = invalid (never NaN: see :func:`sanitise_frame`).
        base_pose: ``(4, 4)`` float32 camera-to-world pose the increment applies to.
        delta: ``(6,)`` se(3) increment ``(rho, phi)``; a leaf tensor requiring grad unless fixed.
        features: ``(k, H', W')`` float16 feature map of the front-end, or None.
        fixed: True for the first keyframe (gauge freedom).
        loss: Latest mean mapping loss of this keyframe (drives loss-guided selection);
            ``inf`` until it has been in a window, so new keyframes are visited first.
        region_loss: ``(Gy * Gx,)`` latest mean loss per image region (active sampling), or None.
    """

    id: int
    frame_index: int
    timestamp: float
    intrinsics: Intrinsics
    rgb: Tensor
    depth: Tensor
    base_pose: Tensor
    delta: Tensor
    features: Tensor | None = None
    fixed: bool = False
    loss: float = math.inf
    region_loss: Tensor | None = None
    _sampling_index: Any = field(default=None, repr=False)

    @classmethod
    def from_frame(
        cls,
        kf_id: int,
        frame: Frame,
        pose: Tensor,
        features: Tensor | None,
        device: torch.device | str,
        *,
        fixed: bool = False,
    ) -> Keyframe:
        """Make a keyframe of ``frame`` at ``pose`` (copies, on ``device``)."""
        rgb = (frame.rgb.clamp(0, 1) * 255).round().to(torch.uint8)
        delta = torch.zeros(6, device=device, requires_grad=not fixed)
        return cls(
            id=kf_id,
            frame_index=int(frame.index),
            timestamp=float(frame.timestamp),
            intrinsics=frame.intrinsics,
            rgb=rgb.to(device),
            depth=frame.depth.to(device=device, dtype=torch.float32),
            base_pose=pose.detach().to(device=device, dtype=torch.float32).clone(),
            delta=delta,
            features=None if features is None else features.detach().to(device, torch.float16),
            fixed=fixed,
        )

    def pose(self) -> Tensor:
        """``(4, 4)`` current pose estimate, detached."""
        with torch.no_grad():
            return self.base_pose @ geometry.se3_exp(self.delta.detach())

    def pose_differentiable(self) -> Tensor:
        """``(4, 4)`` pose with gradients flowing to :attr:`delta` (unless fixed)."""
        if self.fixed:
            return self.base_pose
        return self.base_pose @ geometry.se3_exp(self.delta)

    def fold_delta(self) -> None:
        """Move the increment into :attr:`base_pose` (keeps :meth:`pose`, zeroes ``delta``)."""
        with torch.no_grad():
            self.base_pose = self.pose()
            self.delta.zero_()

    @property
    def nbytes(self) -> int:
        """Bytes of the images, feature map and sampling index held by this keyframe."""
        n = self.rgb.numel() * self.rgb.element_size() + self.depth.numel() * 4
        if self.features is not None:
            n += self.features.numel() * self.features.element_size()
        if self._sampling_index is not None:
            n += sum(t.numel() * t.element_size() for t in self._sampling_index)
        return int(n)

    @property
    def hw(self) -> tuple[int, int]:
        """``(H, W)``."""
        return int(self.depth.shape[0]), int(self.depth.shape[1])


@dataclass(frozen=True)
class ClickRecord:
    """A click accepted by the state.

    Attributes:
        frame: Dataset frame index the click was made on.
        u: Pixel column (centres at +0.5).
        v: Pixel row.
        cls: Class name.
        class_id: Index of ``cls`` in :attr:`SlamState.class_names`.
    """

    frame: int
    u: float
    v: float
    cls: str
    class_id: int


def sanitise_frame(
    frame: Frame, near: float | None = None, far: float | None = None
) -> tuple[Frame, int, int]:
    """Make a frame safe to track and map.

    Non-finite or negative depth becomes 0 (invalid); with ``near``/``far`` so does
    depth outside ``[near, far]`` (the renderer places no sample there, so such a
    pixel's loss could only be reduced by moving the camera: a few beyond-range
    pixels otherwise dominate the tracking loss). Non-finite colour is clamped.

    Returns:
        The cleaned frame (the input itself when already clean), the number of
        non-finite/negative depth values and the number out of range.
    """
    depth = frame.depth
    bad = ~torch.isfinite(depth) | (depth < 0)
    n_bad = int(bad.sum())
    out = torch.zeros_like(bad)
    if near is not None or far is not None:
        lo = -math.inf if near is None else float(near)
        hi = math.inf if far is None else float(far)
        out = ~bad & (depth > 0) & ((depth < lo) | (depth > hi))
    n_out = int(out.sum())
    rgb = frame.rgb
    rgb_bad = not bool(torch.isfinite(rgb).all())
    if n_bad == 0 and n_out == 0 and not rgb_bad:
        return frame, 0, 0
    clean = copy.copy(frame)
    if n_bad or n_out:
        clean.depth = torch.where(bad | out, torch.zeros_like(depth), depth)
    if rgb_bad:
        clean.rgb = torch.nan_to_num(rgb, nan=0.0, posinf=1.0, neginf=0.0).clamp(0, 1)
    return clean, n_bad, n_out


class SlamState:
    """Keyframes, estimated poses, clicks and events of one run (thread-safe).

    Args:
        scene: The scene network (the map).
        renderer: The renderer (its parameters, e.g. the latent decoder G, are part of the map).
        near: Near bound of rendering, metres.
        far: Far bound, metres.
        seed: Seed of the per-consumer random generators.
        device: Where keyframes and generators live.
    """

    def __init__(
        self,
        scene: SceneNetwork,
        renderer: Renderer,
        near: float,
        far: float,
        seed: int = 0,
        device: torch.device | str = "cpu",
    ) -> None:
        if not 0 < near < far:
            raise ValueError(f"slam state: need 0 < near < far, got near={near}, far={far}")
        self.scene = scene
        self.renderer = renderer
        self.near = float(near)
        self.far = float(far)
        self.seed = int(seed)
        self.device = torch.device(device)
        #: Guards every mutable collection below.
        self.lock = threading.RLock()
        #: Held by the mapper while it writes network parameters, and by readers copying them.
        self.map_lock = threading.Lock()
        #: Incremented after every change of the network parameters.
        self.map_version = 0
        self.keyframes: dict[int, Keyframe] = {}
        self._next_kf_id = 0
        #: frame index -> (4, 4) tracked (or fallback) pose.
        self.poses: dict[int, Tensor] = {}
        self.timestamps: dict[int, float] = {}
        self.good: dict[int, bool] = {}
        self.last_good_pose: Tensor | None = None
        self.class_names: list[str] = []
        self.clicks: list[ClickRecord] = []
        self.events: list[dict[str, Any]] = []
        self.counters: dict[str, int] = {
            "frames": 0,
            "frames_dropped": 0,
            "tracking_failures": 0,
            "mapping_steps": 0,
            "mapping_rounds": 0,
            "mapping_steps_skipped": 0,
            "keyframes_evicted": 0,
            "depth_values_invalidated": 0,
            "depth_values_out_of_range": 0,
        }
        self._generators: dict[str, torch.Generator] = {}

    # ------------------------------------------------------------------ randomness

    def generator(self, name: str, device: torch.device | str | None = None) -> torch.Generator:
        """A generator private to one consumer (``"tracker"``, ``"mapper"``, ...).

        Seeded from :attr:`seed` and ``name``, so threads never share one and a run is
        reproducible for a seed. ``device`` defaults to the state's device.
        """
        dev = torch.device(device) if device is not None else self.device
        key = f"{name}@{dev}"
        with self.lock:
            gen = self._generators.get(key)
            if gen is None:
                gen = torch.Generator(device=dev)
                gen.manual_seed((self.seed * 1_000_003 + zlib.crc32(name.encode())) % 2**62)
                self._generators[key] = gen
            return gen

    # ------------------------------------------------------------------ events

    def record_event(self, kind: str, frame: int | None = None, **info: Any) -> None:
        """Append an event (tracking failure, skipped mapping step, ...) to :attr:`events`."""
        with self.lock:
            self.events.append({"kind": kind, "frame": frame, "time": time.time(), **info})

    def count(self, name: str, n: int = 1) -> None:
        """Add ``n`` to counter ``name``."""
        with self.lock:
            self.counters[name] = self.counters.get(name, 0) + n

    # ------------------------------------------------------------------ poses

    def set_pose(self, frame_index: int, pose: Tensor, timestamp: float, good: bool = True) -> None:
        """Record the estimated pose of a frame (``good=False`` for a fallback pose)."""
        pose = pose.detach().to(torch.float32).cpu().clone()
        with self.lock:
            self.poses[frame_index] = pose
            self.timestamps[frame_index] = float(timestamp)
            self.good[frame_index] = good
            if good:
                self.last_good_pose = pose

    def recent_good_poses(self, n: int = 2) -> list[tuple[int, float, Tensor]]:
        """The last ``n`` good poses in frame order (oldest first) as ``(frame, time, pose)``.

        Keyframes report their mapper-optimised pose.
        """
        with self.lock:
            kf_by_frame = {kf.frame_index: kf for kf in self.keyframes.values()}
            idx = [i for i in sorted(self.poses) if self.good.get(i, False)][-n:]
            return [
                (
                    i,
                    self.timestamps[i],
                    kf_by_frame[i].pose().cpu() if i in kf_by_frame else self.poses[i].clone(),
                )
                for i in idx
            ]

    def trajectory(self) -> tuple[list[int], list[float], Tensor]:
        """Frame indices, timestamps and ``(N, 4, 4)`` poses of every tracked frame.

        Keyframes report their mapper-optimised pose, other frames their tracked pose.
        """
        with self.lock:
            kf_by_frame = {kf.frame_index: kf for kf in self.keyframes.values()}
            idx = sorted(self.poses)
            poses = [
                kf_by_frame[i].pose().cpu() if i in kf_by_frame else self.poses[i] for i in idx
            ]
            ts = [self.timestamps[i] for i in idx]
        stacked = torch.stack(poses) if poses else torch.zeros(0, 4, 4)
        return idx, ts, stacked

    # ------------------------------------------------------------------ keyframes

    def add_keyframe(self, frame: Frame, pose: Tensor, features: Tensor | None) -> Keyframe:
        """Turn ``frame`` into a keyframe at ``pose``; the first one is fixed."""
        with self.lock:
            kf = Keyframe.from_frame(
                self._next_kf_id, frame, pose, features, self.device, fixed=not self.keyframes
            )
            self.keyframes[kf.id] = kf
            self._next_kf_id += 1
            return kf

    def insert_keyframe(self, kf: Keyframe) -> None:
        """Insert a ready-made keyframe (used when loading a saved map)."""
        with self.lock:
            self.keyframes[kf.id] = kf
            self._next_kf_id = max(self._next_kf_id, kf.id + 1)

    def remove_keyframe(self, kf_id: int) -> Keyframe:
        """Drop a keyframe (its clicks stay recorded but become inactive)."""
        with self.lock:
            kf = self.keyframes.pop(kf_id)
            self.count("keyframes_evicted")
            return kf

    def keyframe_list(self) -> list[Keyframe]:
        """Keyframes in id order (a copy of the list, safe to iterate)."""
        with self.lock:
            return [self.keyframes[k] for k in sorted(self.keyframes)]

    def keyframe_poses(self) -> tuple[list[Keyframe], Tensor]:
        """Keyframes in id order and their current poses, ``(N, 4, 4)`` (one batched call).

        The same poses as ``[kf.pose() for kf in keyframes]`` at a fraction of the cost
        of a call per keyframe (trackers rank every keyframe on every frame).
        """
        with self.lock, torch.no_grad():
            kfs = [self.keyframes[k] for k in sorted(self.keyframes)]
            if not kfs:
                return [], torch.zeros(0, 4, 4)
            base = torch.stack([kf.base_pose for kf in kfs])
            delta = torch.stack([kf.delta.detach() for kf in kfs])
            return kfs, base @ geometry.se3_exp(delta)

    def keyframe_of_frame(self, frame_index: int) -> Keyframe | None:
        """The keyframe made of dataset frame ``frame_index``, or None."""
        with self.lock:
            for kf in self.keyframes.values():
                if kf.frame_index == frame_index:
                    return kf
            return None

    @property
    def num_keyframes(self) -> int:
        """Number of keyframes."""
        with self.lock:
            return len(self.keyframes)

    def keyframe_bytes(self) -> int:
        """Total memory held by keyframes."""
        with self.lock:
            return sum(kf.nbytes for kf in self.keyframes.values())

    def latest_keyframe(self) -> Keyframe | None:
        """The keyframe with the highest id."""
        with self.lock:
            return self.keyframes[max(self.keyframes)] if self.keyframes else None

    # ------------------------------------------------------------------ clicks

    def add_click(self, frame: int, u: float, v: float, cls: str) -> ClickRecord:
        """Record a click; a new class name defines a new class (one click per class suffices).

        The mapper grows the scene's semantic head when it sees more class names than
        classes (see :class:`ffframework.slam.mapper.Mapper`).

        Raises:
            ValueError: Empty class name or non-finite coordinates.
        """
        if not isinstance(cls, str) or not cls.strip():
            raise ValueError(
                f"click on frame {frame}: class name must be a non-empty string, got {cls!r}"
            )
        if not (math.isfinite(float(u)) and math.isfinite(float(v))):
            raise ValueError(f"click on frame {frame}: coordinates must be finite, got ({u}, {v})")
        with self.lock:
            if cls not in self.class_names:
                self.class_names.append(cls)
            rec = ClickRecord(int(frame), float(u), float(v), cls, self.class_names.index(cls))
            self.clicks.append(rec)
            return rec

    def remove_last_click(self) -> ClickRecord:
        """Remove and return the newest click (its class stays defined: the head never shrinks).

        Raises:
            IndexError: There is no click.
        """
        with self.lock:
            if not self.clicks:
                raise IndexError("no click to remove")
            return self.clicks.pop()

    def active_clicks(self) -> list[tuple[ClickRecord, Keyframe]]:
        """Clicks whose frame is a keyframe, each with that keyframe."""
        with self.lock:
            by_frame = {kf.frame_index: kf for kf in self.keyframes.values()}
            return [(c, by_frame[c.frame]) for c in self.clicks if c.frame in by_frame]

    # ------------------------------------------------------------------ the map

    def snapshot_map(
        self, into: tuple[nn.Module, nn.Module] | None = None
    ) -> tuple[nn.Module, nn.Module, int]:
        """A frozen copy of (scene, renderer) at the current :attr:`map_version`.

        Args:
            into: A previous snapshot to update in place (same architecture); when the
                architecture or the number of classes changed a fresh copy is made.

        Returns:
            ``(scene_copy, renderer_copy, version)``; copies have ``requires_grad=False``.
        """
        with self.map_lock:
            version = self.map_version
            same_classes = into is not None and getattr(into[0], "num_classes", None) == getattr(
                self.scene, "num_classes", None
            )
            if into is not None and same_classes:
                try:
                    into[0].load_state_dict(self.scene.state_dict())
                    into[1].load_state_dict(self.renderer.state_dict())
                    return into[0], into[1], version
                except (RuntimeError, KeyError):
                    pass  # shapes changed (class added): copy afresh
            scene = copy.deepcopy(self.scene)
            renderer = copy.deepcopy(self.renderer)
        for module in (scene, renderer):
            for p in module.parameters():
                p.requires_grad_(False)
        return scene, renderer, version

    def iter_params(self) -> Iterator[Tensor]:
        """Parameters of the map (scene network then renderer)."""
        yield from self.scene.parameters()
        yield from self.renderer.parameters()
