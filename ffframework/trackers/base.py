"""What every tracker shares: the state it reads, the prediction, the frozen map copy.

A tracker estimates the pose of each frame (``Tracker.track(frame, state) ->
TrackResult``, :mod:`ffframework.interfaces`). It reads the SLAM state through
:class:`TrackingState` only, the part of ``ffframework.slam.state.SlamState`` a tracker
may use, so trackers sit below the SLAM package (``docs/architecture.md``) and the
system can hand a tracker a view of the state while it relocalises.

:class:`FrozenMapTracker` is the base of the built-in trackers: the constant-velocity
prediction (iMAP Sec. 3.3) the tracking starts from, the implausible-jump test, and a
private frozen copy of the map (refreshed when the mapper changed it) that the tracker
renders through with its own sample counts (:func:`with_sample_counts`).
"""

from __future__ import annotations

import math
from typing import Any, Protocol

import torch
from torch import Tensor, nn

from ffframework import geometry
from ffframework.interfaces import Frame, Intrinsics, Tracker

__all__ = [
    "FrozenMapTracker",
    "ReferenceKeyframe",
    "TrackingState",
    "constant_velocity_prediction",
    "with_sample_counts",
]


class ReferenceKeyframe(Protocol):
    """What a frame-to-keyframe tracker reads of a keyframe (``slam.state.Keyframe``).

    Attributes:
        intrinsics: Camera intrinsics of ``rgb`` and ``depth``.
        rgb: ``(H, W, 3)`` colour (uint8, or float in [0, 1]).
        depth: ``(H, W)`` float32 metres, 0 = invalid.
    """

    intrinsics: Intrinsics
    rgb: Tensor
    depth: Tensor

    @property
    def hw(self) -> tuple[int, int]:
        """``(H, W)``."""
        ...

    def pose(self) -> Tensor:
        """``(4, 4)`` camera-to-world pose (the mapper's current estimate), detached."""
        ...


class TrackingState(Protocol):
    """What a tracker may read of the SLAM state: ``ffframework.slam.state.SlamState``, or a view.

    Trackers receive this (not the whole state) so that the system can answer from a
    different prior while it relocalises (``ffframework.slam.relocalise.PriorView``), and
    so that this package never imports the SLAM package that drives it.

    Attributes:
        device: Where the tracker's tensors live.
        near: Near rendering bound, metres.
        far: Far rendering bound, metres.
        map_version: Incremented after every change of the map's parameters.
        last_good_pose: ``(4, 4)`` pose of the newest well-tracked frame, or None.
    """

    device: torch.device
    near: float
    far: float
    map_version: int
    last_good_pose: Tensor | None

    def recent_good_poses(self, n: int = 2) -> list[tuple[int, float, Tensor]]:
        """The last ``n`` good poses, oldest first, as ``(frame, time, (4, 4) pose)``."""
        ...

    def latest_keyframe(self) -> ReferenceKeyframe | None:
        """The keyframe a frame-to-keyframe tracker compares with by default (the newest)."""
        ...

    def keyframe_poses(self) -> tuple[list[ReferenceKeyframe], Tensor]:
        """Every keyframe, oldest first, and their ``(N, 4, 4)`` poses (to pick a reference)."""
        ...

    def generator(self, name: str, device: torch.device | str | None = None) -> torch.Generator:
        """A generator private to one consumer."""
        ...

    def snapshot_map(
        self, into: tuple[nn.Module, nn.Module] | None = None
    ) -> tuple[nn.Module, nn.Module, int]:
        """A frozen ``(scene, renderer, version)`` copy of the map."""
        ...


def with_sample_counts(renderer: nn.Module, n_coarse: int | None, n_fine: int | None) -> nn.Module:
    """Set the samples per ray of a renderer *copy* (a tracker's), leaving None counts as they are.

    The contract: a renderer that samples along rays declares ``n_coarse`` and ``n_fine``
    (``ffframework.renderers.base.VolumeRenderer``); any renderer may be rendered through
    with its own counts, but asking for counts that a renderer does not declare is an error,
    not a setting silently ignored.

    Raises:
        ValueError: A count was asked for and the renderer has no such attribute, or a
            count is out of range.
    """
    for name, value in (("n_coarse", n_coarse), ("n_fine", n_fine)):
        if value is None:
            continue
        if not hasattr(renderer, name):
            raise ValueError(
                f"tracker.{name}={value}: the renderer {type(renderer).__name__} has no "
                f"{name} (it does not sample along rays); leave tracker.{name} null"
            )
        least = 1 if name == "n_coarse" else 0
        if int(value) < least:
            raise ValueError(f"tracker.{name} must be >= {least}, got {value}")
        setattr(renderer, name, int(value))
    return renderer


def constant_velocity_prediction(
    recent: list[tuple[int, float, Tensor]], timestamp: float
) -> Tensor:
    """Predict the pose at ``timestamp`` from ``[(frame, time, pose), ...]`` (oldest first).

    With two poses the relative motion ``T_a^-1 T_b`` is extrapolated in se(3),
    scaled by ``(timestamp - t_b) / (t_b - t_a)``; with one pose it is returned.
    """
    if not recent:
        raise ValueError("constant-velocity prediction needs at least one previous pose")
    if len(recent) == 1:
        return recent[-1][2].clone()
    (_, ta, pa), (_, tb, pb) = recent[-2], recent[-1]
    pa64, pb64 = pa.to(torch.float64), pb.to(torch.float64)
    rel = geometry.invert_pose(pa64) @ pb64
    dt_old = tb - ta
    scale = (timestamp - tb) / dt_old if dt_old > 0 else 1.0
    scale = float(min(max(scale, 0.0), 5.0))  # never extrapolate wildly after a long gap
    pred = pb64 @ geometry.se3_exp(geometry.se3_log(rel) * scale)
    return pred.to(pb.dtype)


class FrozenMapTracker(Tracker):
    """Shared by the trackers that read a frozen copy of the map and start from a prediction.

    Subclasses set ``constant_velocity``, ``n_coarse`` and ``n_fine`` (None keeps the
    renderer's sample counts; others are set on the tracker's own renderer copy through
    :func:`with_sample_counts`, an error for a renderer that does not declare them) and
    name themselves in :attr:`label` for error messages. They read the state through
    :class:`TrackingState` only.
    """

    label = "tracker"
    constant_velocity: bool = True
    n_coarse: int | None = None
    n_fine: int | None = None
    max_translation: float = 0.3
    max_rotation_deg: float = 30.0
    _snapshot: tuple[Any, Any] | None = None
    _version: int = -1

    def _frozen_map(self, state: TrackingState) -> tuple[Any, Any]:
        """Scene and renderer copied from ``state``, refreshed when the map changed."""
        if self._snapshot is None or self._version != state.map_version:
            scene, renderer, version = state.snapshot_map(into=self._snapshot)
            with_sample_counts(renderer, self.n_coarse, self.n_fine)
            self._snapshot, self._version = (scene, renderer), version
        return self._snapshot

    def predict(self, frame: Frame, state: TrackingState) -> Tensor:
        """The initial pose of ``frame`` (constant velocity, or the previous pose)."""
        recent = state.recent_good_poses(2 if self.constant_velocity else 1)
        if not recent:
            raise RuntimeError(
                f"{self.label}: no previous good pose; the loop must bootstrap the first frame"
            )
        return constant_velocity_prediction(recent, float(frame.timestamp))

    def implausible_jump(self, prediction: Tensor, pose: Tensor) -> str | None:
        """Why ``pose`` lies too far from ``prediction`` to be believed, or None.

        Args:
            prediction: ``(4, 4)`` pose the tracking started from.
            pose: ``(4, 4)`` pose it ended at.
        """
        dist, angle = geometry.pose_difference(prediction, pose)
        angle = math.degrees(angle)
        if dist <= self.max_translation and angle <= self.max_rotation_deg:
            return None
        return (
            f"implausible jump from the prediction: {dist:.3f} m, {angle:.1f} deg "
            f"(limits {self.max_translation} m, {self.max_rotation_deg} deg)"
        )
