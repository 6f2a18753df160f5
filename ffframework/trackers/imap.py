"""The ``imap`` tracker: camera pose against the frozen map (iMAP Sec. 3.3).

The pose of the current frame is ``T = T_pred @ exp(xi)`` with a camera-frame se(3)
increment ``xi`` optimised by Adam on the geometric loss of a few hundred pixels
with valid depth (``renderers.losses.geometric_loss``, iMAP's variance-normalised
depth error). ``T_pred`` is the constant-velocity prediction from the last two good
poses (scaled by their time stamps, so dropped frames are accounted for;
:func:`ffframework.trackers.base.constant_velocity_prediction`).

The scene network is frozen: the tracker renders through a private snapshot of the
map, refreshed whenever the mapper has changed it (``TrackingState.snapshot_map``), so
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
from ffframework.interfaces import Frame, TrackResult
from ffframework.renderers.pixels import pixel_centres, render_pixels, sample_valid_pixels
from ffframework.trackers.base import FrozenMapTracker, TrackingState

__all__ = ["ImapTracker"]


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
        relocalise_keyframes: int = -1,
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
