"""Relocalisation while tracking is lost: track a frame from several prior poses.

While the system is lost it tracks each frame from the last good pose and from the
poses of the keyframes nearest it. Trackers take their initial pose from
``state.recent_good_poses()`` / ``state.last_good_pose`` and a frame-to-keyframe
tracker its reference from ``state.latest_keyframe()``; :class:`PriorView` answers all
three from one given prior (the prior's own keyframe is the reference when the prior
is a keyframe), so this works for every tracker that follows that contract, and the
tracker's own acceptance tests decide which poses are accepted.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import torch
from torch import Tensor

from ffframework import geometry
from ffframework.interfaces import Frame, TrackResult
from ffframework.slam.state import Keyframe, SlamState

__all__ = ["PriorView", "relocalisation_priors", "relocalise"]

#: ``(frame, time, (4, 4) pose)`` a tracker starts from.
Prior = tuple[int, float, Tensor]


class PriorView:
    """The SLAM state as a tracker sees it, with one given pose as its only prior.

    Answers ``last_good_pose`` and ``recent_good_poses`` with ``prior``, and
    ``latest_keyframe`` with the keyframe of the prior's frame (the newest keyframe when
    the prior is not a keyframe, e.g. the last good pose); everything else goes to the
    real state. Without the keyframe, a frame-to-keyframe tracker would compare the
    frame with the newest keyframe from every prior: a prior far from it could then
    never be confirmed.

    Args:
        state: The real SLAM state.
        prior: ``(frame, time, (4, 4) pose)`` to track from.
    """

    def __init__(self, state: SlamState, prior: Prior) -> None:
        self._state = state
        self._prior = prior

    def __getattr__(self, name: str) -> Any:
        return getattr(self._state, name)

    @property
    def last_good_pose(self) -> Tensor:
        """``(4, 4)`` the prior pose."""
        return self._prior[2].clone()

    def recent_good_poses(self, n: int = 2) -> list[Prior]:
        """The prior alone (so a constant-velocity prediction is the prior itself)."""
        del n
        return [(self._prior[0], self._prior[1], self._prior[2].clone())]

    def latest_keyframe(self) -> Keyframe | None:
        """The prior's keyframe, else the newest keyframe (None without any)."""
        own = self._state.keyframe_of_frame(int(self._prior[0]))
        return own if own is not None else self._state.latest_keyframe()


def relocalisation_priors(state: SlamState, n_keyframes: int) -> list[Prior]:
    """Poses to track from while lost: the last good pose, then the nearest keyframes.

    Args:
        state: The SLAM state.
        n_keyframes: How many keyframes (nearest the last good pose) to add; -1: all of them.

    Returns:
        ``(frame, time, (4, 4) pose)`` of the last good pose and of the ``n_keyframes``
        keyframes closest to it (mapper-optimised poses); empty without a good pose.
    """
    recent = state.recent_good_poses(1)
    if not recent:
        return []
    kfs, poses = state.keyframe_poses()
    poses = poses.cpu()
    dist = geometry.pose_distances(recent[-1][2], poses).tolist()
    order = sorted(
        (i for i, kf in enumerate(kfs) if kf.frame_index != recent[-1][0]), key=dist.__getitem__
    )
    picked = order if n_keyframes < 0 else order[:n_keyframes]
    return [*recent, *((kfs[i].frame_index, kfs[i].timestamp, poses[i]) for i in picked)]


def relocalise(
    tracker: Any,
    state: SlamState,
    frame: Frame,
    priors: list[Prior],
    verify: Callable[[TrackResult], str | None] | None = None,
) -> TrackResult:
    """Track ``frame`` from each prior; the accepted pose with the lowest loss.

    Args:
        tracker: The run's tracker (``track(frame, state) -> TrackResult``).
        state: The SLAM state.
        frame: The (prepared) frame.
        priors: Poses to start from (:func:`relocalisation_priors`).
        verify: A second test of each pose the tracker accepts: why it is rejected, or
            None to keep it (the system checks the pose against the map).

    Returns:
        The best accepted result, or a diverged result (the last good pose) naming the
        priors when the tracker accepted none or ``verify`` rejected every one it did.
    """
    best: TrackResult | None = None
    last = ""
    for prior in priors:
        tr = tracker.track(frame, PriorView(state, prior))
        if not tr.diverged and verify is not None:
            reason = verify(tr)
            if reason is not None:
                tr.diverged, tr.message = True, f"from the pose of frame {prior[0]}: {reason}"
        if tr.diverged:
            last = tr.message
        elif best is None or tr.loss < best.loss:
            best = tr
    if best is not None:
        return best
    fallback = state.last_good_pose
    frames = [p[0] for p in priors]
    return TrackResult(
        (fallback if fallback is not None else torch.eye(4)).clone(),
        math.nan,
        0,
        diverged=True,
        message=f"lost: no pose found from the poses of frames {frames} ({last})",
    )
