"""The ``imap`` tracker: camera pose against the frozen map (iMAP Sec. 3.3).

The pose of the current frame is ``T = T_pred @ exp(xi)`` with a camera-frame se(3)
increment ``xi`` optimised by Adam on the geometric loss of a few hundred pixels
with valid depth (``renderers.losses.geometric_loss``, iMAP's variance-normalised
depth error). ``T_pred`` is the constant-velocity prediction from the last two good
poses (scaled by their time stamps, so dropped frames are accounted for).

The scene network is frozen: the tracker renders through a private snapshot of the
map, refreshed whenever the mapper has changed it (``SlamState.snapshot_map``), so
tracking and mapping can run in two threads without touching each other's tensors.

Divergence (any of: non-finite loss, gradient or pose; too few valid pixels; a final
loss ``max_loss_growth`` times the loss at the prediction; a pose further than
``max_translation`` / ``max_rotation_deg`` from the prediction; fewer than
``min_good_fraction`` of the pixels explained by the map at the final pose, i.e. a
frame that does not fit the map) returns the last good pose with ``diverged=True``
and a message; the online loop records the event and neither maps nor keyframes
that frame. Repeated failures make the *system* lost (``ffframework.slam.system``);
the tracker itself keeps no such state: it starts from whatever prior the state
gives it (:meth:`ImapTracker.predict`), which is how the system relocalises.
"""

from __future__ import annotations

import math
from typing import Any

import torch
from torch import Tensor

from ffframework import geometry
from ffframework.interfaces import Frame, Tracker, TrackResult
from ffframework.slam.measure import pixel_centres, render_pixels, sample_valid_pixels
from ffframework.slam.state import TrackingState, with_sample_counts

__all__ = ["ImapTracker", "constant_velocity_prediction"]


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
    :func:`~ffframework.slam.state.with_sample_counts`, an error for a renderer that does
    not declare them) and name themselves in :attr:`label` for error messages. They read
    the state through :class:`~ffframework.slam.state.TrackingState` only.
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


class ImapTracker(FrozenMapTracker):
    """iMAP pose tracking (see module doc).

    Args:
        iterations: Adam iterations per frame.
        n_pixels: Valid-depth pixels sampled per frame.
        lr: Adam learning rate of the increment.
        constant_velocity: Initialise from the constant-velocity prediction.
        min_valid_pixels: Minimum number of valid-depth pixels in the frame.
        max_translation: Largest plausible distance from the prediction, metres.
        max_rotation_deg: Largest plausible rotation from the prediction, degrees.
        max_loss_growth: Largest plausible ratio of final to initial loss.
        good_threshold: Normalised depth error threshold of ``good_fraction``.
        n_coarse: Coarse samples per ray of the tracking renderer copy (None: unchanged).
        n_fine: Fine samples per ray of the tracking renderer copy (None: unchanged).
        lr_decay: The learning rate decays geometrically to ``lr * lr_decay`` at the last iteration.
        min_good_fraction: Fewer well-explained pixels (``good_fraction``) at the final
            pose is a failure (0: off).
        lost_after: Consecutive failures after which the online system is lost (read by
            the system, the same for every tracker; stored here only).
        relocalise_keyframes: Keyframes the system tries per frame while lost (idem).
    """

    label = "imap tracker"

    def __init__(
        self,
        iterations: int = 20,
        n_pixels: int = 200,
        lr: float = 0.01,
        constant_velocity: bool = True,
        min_valid_pixels: int = 30,
        max_translation: float = 0.3,
        max_rotation_deg: float = 30.0,
        max_loss_growth: float = 4.0,
        good_threshold: float = 0.1,
        n_coarse: int | None = None,
        n_fine: int | None = None,
        lr_decay: float = 0.1,
        min_good_fraction: float = 0.0,
        lost_after: int = 3,
        relocalise_keyframes: int = 3,
    ) -> None:
        if iterations < 0:
            raise ValueError(f"imap tracker: iterations must be >= 0, got {iterations}")
        if n_pixels < 1:
            raise ValueError(f"imap tracker: n_pixels must be >= 1, got {n_pixels}")
        if not lr > 0:
            raise ValueError(f"imap tracker: lr must be positive, got {lr}")
        if not 0 < lr_decay <= 1:
            raise ValueError(f"imap tracker: lr_decay must lie in (0, 1], got {lr_decay}")
        if not 0 <= min_good_fraction <= 1:
            raise ValueError(
                f"imap tracker: min_good_fraction must lie in [0, 1], got {min_good_fraction}"
            )
        self.iterations = int(iterations)
        self.n_pixels = int(n_pixels)
        self.lr = float(lr)
        self.constant_velocity = bool(constant_velocity)
        self.min_valid_pixels = int(min_valid_pixels)
        self.max_translation = float(max_translation)
        self.max_rotation_deg = float(max_rotation_deg)
        self.max_loss_growth = float(max_loss_growth)
        self.good_threshold = float(good_threshold)
        self.n_coarse = n_coarse
        self.n_fine = n_fine
        self.lr_decay = float(lr_decay)
        self.min_good_fraction = float(min_good_fraction)
        self.lost_after = int(lost_after)
        self.relocalise_keyframes = int(relocalise_keyframes)
        self._snapshot: tuple[Any, Any] | None = None
        self._version = -1

    # ------------------------------------------------------------------ tracking

    def track(self, frame: Frame, state: TrackingState) -> TrackResult:
        """Estimate the pose of ``frame`` against the frozen map (see module doc)."""
        dev = state.device
        init = self.predict(frame, state).to(dev)
        fallback = state.last_good_pose
        fallback = (fallback if fallback is not None else init).to(dev)

        def fail(msg: str, loss: float = math.nan, it: int = 0) -> TrackResult:
            return TrackResult(
                fallback.clone(), loss, it, diverged=True, message=msg, good_fraction=None
            )

        depth = frame.depth.to(dev)
        n_valid = int((depth > 0).sum())
        if n_valid < self.min_valid_pixels:
            return fail(f"only {n_valid} pixels with valid depth (need {self.min_valid_pixels})")
        scene, renderer = self._frozen_map(state)
        gen = state.generator("tracker")
        rows, cols = sample_valid_pixels(depth, self.n_pixels, gen)
        uv = pixel_centres(rows, cols)
        d = depth[rows, cols]
        from ffframework.renderers.losses import geometric_loss, normalised_depth_error

        near, far, intr = state.near, state.far, frame.intrinsics

        def evaluate(pose: Tensor) -> tuple[float, float]:
            scene.eval()
            renderer.eval()
            with torch.no_grad():
                out = render_pixels(scene, renderer, intr, pose, uv, near, far, d)
                loss = float(geometric_loss(out, d))
                # the keyframe statistic measures the map alone: no depth hint
                free = render_pixels(scene, renderer, intr, pose, uv, near, far)
                good = float((normalised_depth_error(free, d) < self.good_threshold).float().mean())
            return loss, good

        loss0, _ = evaluate(init)
        if not math.isfinite(loss0):
            return fail("non-finite loss at the predicted pose", loss0)
        xi = torch.zeros(6, device=dev, requires_grad=True)
        opt = torch.optim.Adam([xi], lr=self.lr)
        # Adam's steps stay ~lr long near the optimum: decay the rate geometrically to
        # lr * lr_decay over the iterations so the pose settles instead of jittering
        gamma = self.lr_decay ** (1.0 / max(self.iterations - 1, 1))
        sched = torch.optim.lr_scheduler.ExponentialLR(opt, gamma)
        scene.train()
        renderer.train()
        it = 0
        for it in range(1, self.iterations + 1):
            pose = init @ geometry.se3_exp(xi)
            out = render_pixels(scene, renderer, intr, pose, uv, near, far, d, generator=gen)
            loss = geometric_loss(out, d)
            if not bool(torch.isfinite(loss)):
                return fail(f"non-finite loss at iteration {it}", float(loss), it)
            opt.zero_grad(set_to_none=True)
            loss.backward()
            if xi.grad is None or not bool(torch.isfinite(xi.grad).all()):
                return fail(f"non-finite pose gradient at iteration {it}", float(loss), it)
            opt.step()
            sched.step()
        with torch.no_grad():
            pose = init @ geometry.se3_exp(xi.detach())
        if not bool(torch.isfinite(pose).all()):
            return fail("non-finite pose", it=it)
        loss1, good = evaluate(pose)
        if not math.isfinite(loss1):
            return fail("non-finite loss at the optimised pose", loss1, it)
        if loss1 > self.max_loss_growth * max(loss0, 1e-6):
            return fail(f"loss blew up from {loss0:.4g} to {loss1:.4g}", loss1, it)
        jump = self.implausible_jump(init, pose)
        if jump is not None:
            return fail(jump, loss1, it)
        if good < self.min_good_fraction:
            return fail(
                f"the frame does not fit the map: {100 * good:.0f}% of the pixels agree with it "
                f"at the final pose (min_good_fraction {100 * self.min_good_fraction:.0f}%)",
                loss1,
                it,
            )
        return TrackResult(pose.detach().clone(), loss1, it, good_fraction=good)
