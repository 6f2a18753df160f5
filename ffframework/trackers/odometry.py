"""The ``rgbd_odometry`` and ``hybrid`` trackers: dense RGB-D odometry instead of iMAP's descent.

The paper tracks as iMAP does (Sec. III: the SLAM back-end follows iMAP, whose
tracking, iMAP Sec. 3.3, optimises the pose by gradient descent through the
network). On a CPU that costs a forward and backward pass of the MLP per iteration.
These trackers replace (``rgbd_odometry``) or shorten (``hybrid``) it with Open3D's
tensor multi-scale RGB-D odometry
(``open3d.t.pipelines.odometry.rgbd_odometry_multi_scale``, hybrid loss: Huber
point-to-plane depth and intensity residuals, Park, Zhou and Koltun's "Colored
point cloud registration revisited", ICCV 2017), a Gauss-Newton solve on an image
pyramid, by default followed by a depth-only (point-to-plane) solve from its pose
(``method``/``refine``: the intensity term drags poses off on motion-blurred footage,
``docs/benchmarks.md``, "Odometry residuals"):

* ``reference=keyframe`` (the default): the current frame against a keyframe (its
  sensor depth and colour at its mapper-optimised pose), started from the
  constant-velocity prediction: the newest keyframe (``keyframe=newest``, the default),
  or the keyframe whose pose is nearest the prediction (``keyframe=nearest``: a camera
  that returns to a place it saw is tracked against the keyframes made there, with
  their poses of then, rather than against the newest one and the drift since);
* ``reference=model`` (frame-to-model): the current frame against a view of the
  neural map rendered at the constant-velocity prediction (depth through the
  frozen map snapshot; colour from the scene's colour head when it has one, else
  the newest keyframe's colour warped into that view with the rendered depth). Every
  pixel of that view is a ray through the MLP, so on a CPU it costs more than the
  ``imap`` tracker (``docs/benchmarks.md``, "Where a mapping step's time goes").

Both run on images reduced to about ``width`` pixels across (the map is rendered at
that size), and
report failure through :class:`~ffframework.interfaces.TrackResult` as the ``imap``
tracker does (``diverged=True``, the last good pose, a message): too few pixels
with valid depth, Open3D finding no correspondence, a non-finite result, too small a
share of inlier pixels (``min_fitness``), or a pose further than
``max_translation`` / ``max_rotation_deg`` from the prediction. So the loop's
handling of failures (not mapped, not keyframed, counted) applies alike.

``hybrid`` runs the odometry first and then a few iMAP iterations against the map
from its result: :class:`HybridTracker` *is* an
:class:`~ffframework.trackers.imap.ImapTracker` whose prediction is the odometry pose.
"""

from __future__ import annotations

import math
import re
from collections.abc import Sequence
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F  # noqa: N812 - the usual name
from torch import Tensor

from ffframework import geometry
from ffframework.interfaces import Frame, Intrinsics, TrackResult
from ffframework.open3d_bridge import open3d_camera_matrix
from ffframework.trackers.base import FrozenMapTracker, ReferenceKeyframe, TrackingState
from ffframework.trackers.imap import ImapTracker

__all__ = [
    "RgbdOdometryTracker",
    "HybridTracker",
    "downscale_rgbd",
    "warp_colour",
    "nearest_rigid",
]

REFERENCES = ("model", "keyframe")
#: ``tracker.keyframe``: which keyframe ``reference=keyframe`` tracks against.
KEYFRAME_CHOICES = ("newest", "nearest")
#: ``tracker.method`` -> the name of Open3D's ``t.pipelines.odometry.Method`` member.
METHODS = {"hybrid": "Hybrid", "point_to_plane": "PointToPlane", "intensity": "Intensity"}

#: Rendered pixels whose accumulated opacity is below this show no surface (invalid depth).
MIN_OPACITY = 0.5

#: Pyramid levels narrower than this many pixels are skipped.
MIN_LEVEL_WIDTH = 40


def downscale_rgbd(
    rgb: Tensor, depth: Tensor, intrinsics: Intrinsics, factor: int, edge_threshold: float
) -> tuple[Tensor, Tensor, Intrinsics]:
    """Reduce an RGB-D pair by an integer ``factor`` (pixel-centre exact).

    Colour is the mean of each ``factor x factor`` cell; depth is the mean of the
    cell's valid values, invalid (0) when the cell has none or its valid values span
    more than ``edge_threshold`` metres (a depth edge: averaging would invent a surface
    between the two, as Open3D's ``PyrDownDepth`` avoids for factor 2).

    Args:
        rgb: ``(H, W, 3)`` colour, float in [0, 1] or uint8.
        depth: ``(H, W)`` metres, 0 = invalid.
        intrinsics: Intrinsics of the full-size images.
        factor: Reduction factor (1 returns the inputs, colour as float).
        edge_threshold: Largest depth range within one cell, metres (a slanted surface
            spans more in a bigger cell: the trackers pass ``depth_diff * factor``).

    Returns:
        ``rgb (h, w, 3)`` float, ``depth (h, w)`` and the intrinsics of that size,
        ``h = H // factor``, ``w = W // factor`` (a remainder at the right/bottom is cut).
    """
    if factor < 1:
        raise ValueError(f"downscale_rgbd: factor must be >= 1, got {factor}")
    rgb = rgb.float() / 255 if rgb.dtype == torch.uint8 else rgb.float()
    depth = depth.float()
    if factor == 1:
        return rgb, depth, intrinsics
    h, w = depth.shape[0] // factor, depth.shape[1] // factor
    if h < 1 or w < 1:
        raise ValueError(
            f"downscale_rgbd: factor {factor} leaves nothing of a "
            f"{depth.shape[1]}x{depth.shape[0]} image"
        )
    rgb = rgb[: h * factor, : w * factor]
    depth = depth[: h * factor, : w * factor]
    small_rgb = F.avg_pool2d(rgb.permute(2, 0, 1)[None], factor)[0].permute(1, 2, 0)
    d = depth[None, None]
    valid = (d > 0).float()
    n = F.avg_pool2d(valid, factor) * factor * factor
    mean = F.avg_pool2d(d * valid, factor) * factor * factor / n.clamp_min(1)
    hi = F.max_pool2d(torch.where(d > 0, d, torch.full_like(d, -math.inf)), factor)
    lo = -F.max_pool2d(torch.where(d > 0, -d, torch.full_like(d, -math.inf)), factor)
    ok = (n > 0) & (hi - lo <= edge_threshold)
    small_depth = torch.where(ok, mean, torch.zeros_like(mean))[0, 0]
    # intrinsics of the cut image first, then scaled: exact for pixel centres at +0.5
    cut = Intrinsics(
        intrinsics.fx, intrinsics.fy, intrinsics.cx, intrinsics.cy, w * factor, h * factor
    )
    return small_rgb.contiguous(), small_depth.contiguous(), cut.scaled(w, h)


def warp_colour(
    src_rgb: Tensor,
    src_depth: Tensor,
    src_intrinsics: Intrinsics,
    src_pose: Tensor,
    dst_depth: Tensor,
    dst_intrinsics: Intrinsics,
    dst_pose: Tensor,
    tolerance: float = 0.1,
) -> tuple[Tensor, Tensor]:
    """Colour of a source view seen from a destination view whose depth is known.

    Each destination pixel with depth is back-projected, moved into the source
    camera and projected; the source colour is sampled bilinearly there. A pixel is
    valid when it lands inside the source image and the source's own depth there
    agrees with the projected depth ``z`` to ``tolerance * z`` (else the point is
    occluded or unseen in the source). The default 0.1 is iMAP's threshold of a depth
    the map explains (``good_fraction``): a rendered depth is only that good.

    Args:
        src_rgb: ``(Hs, Ws, 3)`` float colour of the source.
        src_depth: ``(Hs, Ws)`` source depth (0 = invalid; such pixels are never valid).
        src_intrinsics: Source intrinsics.
        src_pose: ``(4, 4)`` camera-to-world pose of the source.
        dst_depth: ``(Hd, Wd)`` depth of the destination view (0 = invalid).
        dst_intrinsics: Destination intrinsics.
        dst_pose: ``(4, 4)`` camera-to-world pose of the destination.
        tolerance: Largest relative depth disagreement of a visible point.

    Returns:
        ``(Hd, Wd, 3)`` colour (0 where invalid) and the ``(Hd, Wd)`` bool validity mask.
    """
    hd, wd = dst_depth.shape
    hs, ws = src_depth.shape
    pts = geometry.backproject(dst_depth, dst_intrinsics).reshape(-1, 3)  # (Hd*Wd, 3)
    rel = (geometry.invert_pose(src_pose.to(torch.float64)) @ dst_pose.to(torch.float64)).to(
        pts.dtype
    )
    uv, z = geometry.project(geometry.transform_points(rel, pts), src_intrinsics)
    # grid_sample with align_corners=False: -1 and 1 are the outer image edges, i.e.
    # pixel coordinates 0 and W with centres at +0.5
    grid = torch.stack([uv[:, 0] / ws * 2 - 1, uv[:, 1] / hs * 2 - 1], -1).reshape(1, hd, wd, 2)
    colour = F.grid_sample(
        src_rgb.permute(2, 0, 1)[None].float(), grid, mode="bilinear", align_corners=False
    )[0].permute(1, 2, 0)
    seen = F.grid_sample(
        src_depth[None, None].float(), grid, mode="nearest", align_corners=False
    ).reshape(-1)
    inside = (uv[:, 0] >= 0) & (uv[:, 0] < ws) & (uv[:, 1] >= 0) & (uv[:, 1] < hs)
    agree = (seen > 0) & ((seen - z).abs() < tolerance * z)
    valid = ((dst_depth.reshape(-1) > 0) & inside & (z > 0) & agree).reshape(hd, wd)
    return torch.where(valid[..., None], colour, torch.zeros_like(colour)), valid


def nearest_rigid(pose: Tensor) -> Tensor:
    """The rigid transform nearest ``pose``: its rotation block projected onto SO(3).

    Open3D's odometry composes its Gauss-Newton increments onto the start it is
    given, so whatever non-rigidity the start has survives into the result. A
    frame-to-keyframe tracker makes its start from the keyframe's pose
    (``T_ref^-1 @ T_pred``, the inverse by transposition, exact only for a rotation)
    and returns ``T_ref @ T``: with a keyframe rotation ``R`` that is off SO(3) by ``E``
    each frame is multiplied by ``R R^T = I + 2 sym(E)``, and the next keyframe, taken
    from those frames, carries about 17 times the error of the last (8 frames apart).
    From float32 rounding (1e-7) that reaches a 6 % scaled "rotation" within five
    keyframes, the points of the frame no longer fit the keyframe's and Open3D's
    system turns singular. Projecting every pose in and out keeps the error at the
    rounding level.

    Args:
        pose: ``(4, 4)`` transform whose rotation block is close to a rotation.

    Returns:
        ``(4, 4)`` float64: the polar factor of the rotation block (the rotation nearest
        it in the Frobenius norm, via SVD), the same translation, ``[0, 0, 0, 1]`` last row.
    """
    pose = pose.to(torch.float64)
    u, _, vh = torch.linalg.svd(pose[:3, :3])
    # a reflection (det -1) is no rotation: flip the axis of the smallest singular value
    d = torch.ones(3, dtype=pose.dtype, device=pose.device)
    d[2] = torch.sign(torch.linalg.det(u @ vh))
    out = torch.eye(4, dtype=pose.dtype, device=pose.device)
    out[:3, :3] = u @ torch.diag(d) @ vh
    out[:3, 3] = pose[:3, 3]
    return out


def _open3d_message(exc: BaseException) -> str:
    """The reason of an Open3D error without its colour codes and source location."""
    text = re.sub(r"\x1b\[[0-9;]*m", "", str(exc)).strip()
    return text.rsplit(": ", 1)[-1] if "Open3D Error" in text else text


def _open3d_rgbd(rgb: Tensor, depth: Tensor) -> Any:
    """An ``open3d.t.geometry.RGBDImage`` of float colour ``(H, W, 3)`` and depth ``(H, W)``."""
    import open3d as o3d

    c = np.ascontiguousarray(rgb.detach().cpu().numpy().astype(np.float32))
    d = np.ascontiguousarray(depth.detach().cpu().numpy().astype(np.float32))
    return o3d.t.geometry.RGBDImage(o3d.t.geometry.Image(c), o3d.t.geometry.Image(d))


class RgbdOdometryTracker(FrozenMapTracker):
    """Tracking by Open3D's multi-scale RGB-D odometry (see module doc).

    Args:
        reference: ``model`` (a rendered view of the map at the prediction) or
            ``keyframe`` (a keyframe's images, chosen by ``keyframe``).
        keyframe: ``newest`` or ``nearest`` (the keyframe whose mapper-optimised pose is
            nearest the prediction, :func:`ffframework.geometry.pose_distances`; the newest
            among equally near ones). With ``reference=model`` it chooses the keyframe
            whose colour is warped into the rendered view.
        pyramid_iterations: Gauss-Newton iterations per pyramid level, coarsest level
            first (Open3D's order); the number of entries is the number of levels. Levels
            narrower than :data:`MIN_LEVEL_WIDTH` pixels are left out (coarsest first):
            Open3D's 6x6 system turns singular on a handful of pixels.
        width: The odometry runs on images reduced by the integer factor nearest
            ``frame width / width`` (the map is rendered at that size); 0 = full size.
        depth_max: Depth beyond this (metres) is ignored; None uses the state's ``far``.
        depth_diff: Largest depth difference of a correspondence, metres (Open3D's
            ``depth_outlier_trunc``); times the reduction factor, also the depth-edge
            test of the image reduction.
        depth_huber_delta: Huber threshold of the depth residual, metres.
        intensity_huber_delta: Huber threshold of the intensity residual (intensity in [0, 1]).
        constant_velocity: Start from the constant-velocity prediction (else from the
            previous pose).
        min_valid_pixels: Fewer pixels with valid depth in the frame is a failure.
        min_fitness: A smaller share of inlier pixels (at the finest level) is a failure.
        max_translation: Largest plausible distance from the prediction, metres.
        max_rotation_deg: Largest plausible rotation from the prediction, degrees.
        n_coarse: Coarse samples per ray of the tracking copy of the renderer (None: unchanged).
        n_fine: Fine samples per ray of that copy (None: unchanged).
        chunk: Rays per renderer call when rendering the model view.
        lost_after: Consecutive failures after which the online system is lost (read by
            the system, the same for every tracker; stored here only).
        relocalise_keyframes: Keyframes the system tries per frame while lost (idem).
        restart: When tracking from the constant-velocity prediction fails, track again
            from the previous pose (a sudden stop or turn) before giving up.
        multi_start: Track from both the prediction and the previous pose, every frame,
            and keep the result with the larger share of inlier pixels (a start far off
            converges silently to a wrong pose with fewer inliers; twice the cost).
        coarse_depth_diff: When > 0, a first solve on half-size images admits
            correspondences up to this many metres apart (a wide gate for steps of
            10+ cm), and the main solve starts from its result; 0 = off.
        method: Open3D's residual (:data:`METHODS`): ``hybrid`` (point-to-plane depth and
            intensity), ``point_to_plane`` or ``intensity``.
        refine: A second solve with this residual from the first one's pose, or None; a
            refinement that fails keeps the first solve's pose (its message says so).
    """

    label = "rgbd_odometry tracker"

    def __init__(
        self,
        reference: str = "keyframe",
        keyframe: str = "newest",
        pyramid_iterations: Sequence[int] = (10, 5, 3),
        width: int = 160,
        depth_max: float | None = None,
        depth_diff: float = 0.07,
        depth_huber_delta: float = 0.05,
        intensity_huber_delta: float = 0.1,
        constant_velocity: bool = True,
        min_valid_pixels: int = 30,
        min_fitness: float = 0.05,
        max_translation: float = 0.3,
        max_rotation_deg: float = 30.0,
        n_coarse: int | None = None,
        n_fine: int | None = None,
        chunk: int = 8192,
        lost_after: int = 3,
        relocalise_keyframes: int = -1,
        restart: bool = False,
        coarse_depth_diff: float = 0.0,
        multi_start: bool = False,
        method: str = "hybrid",
        refine: str | None = "point_to_plane",
    ) -> None:
        name = "rgbd_odometry tracker"
        if reference not in REFERENCES:
            raise ValueError(f"{name}: reference must be one of {REFERENCES}, got {reference!r}")
        if keyframe not in KEYFRAME_CHOICES:
            raise ValueError(
                f"{name}: keyframe must be one of {KEYFRAME_CHOICES}, got {keyframe!r}"
            )
        for key, val in (("method", method), ("refine", refine)):
            if val not in METHODS and not (key == "refine" and val is None):
                raise ValueError(f"{name}: {key} must be one of {tuple(METHODS)}, got {val!r}")
        iters = [int(i) for i in pyramid_iterations]
        if not iters or min(iters) < 0 or sum(iters) == 0:
            raise ValueError(
                f"{name}: pyramid_iterations must be a non-empty list of counts >= 0 with at "
                f"least one > 0, got {list(pyramid_iterations)}"
            )
        if int(width) < 0:
            raise ValueError(f"{name}: width must be >= 0 (0 = full size), got {width}")
        if depth_max is not None and not depth_max > 0:
            raise ValueError(f"{name}: depth_max must be positive or null, got {depth_max}")
        for key, val in (
            ("depth_diff", depth_diff),
            ("depth_huber_delta", depth_huber_delta),
            ("intensity_huber_delta", intensity_huber_delta),
        ):
            if not val > 0:
                raise ValueError(f"{name}: {key} must be positive, got {val}")
        if not 0 <= min_fitness < 1:
            raise ValueError(f"{name}: min_fitness must lie in [0, 1), got {min_fitness}")
        if chunk < 1:
            raise ValueError(f"{name}: chunk must be >= 1, got {chunk}")
        if not coarse_depth_diff >= 0:
            raise ValueError(
                f"{name}: coarse_depth_diff must be >= 0 (0 = off), got {coarse_depth_diff}"
            )
        self.reference = reference
        self.keyframe = keyframe
        self.pyramid_iterations = iters
        self.width = int(width)
        self.depth_max = None if depth_max is None else float(depth_max)
        self.depth_diff = float(depth_diff)
        self.depth_huber_delta = float(depth_huber_delta)
        self.intensity_huber_delta = float(intensity_huber_delta)
        self.constant_velocity = bool(constant_velocity)
        self.min_valid_pixels = int(min_valid_pixels)
        self.min_fitness = float(min_fitness)
        self.max_translation = float(max_translation)
        self.max_rotation_deg = float(max_rotation_deg)
        self.n_coarse = n_coarse
        self.n_fine = n_fine
        self.chunk = int(chunk)
        self.lost_after = int(lost_after)
        self.relocalise_keyframes = int(relocalise_keyframes)
        self.restart = bool(restart)
        self.multi_start = bool(multi_start)
        self.coarse_depth_diff = float(coarse_depth_diff)
        self.method = method
        self.refine = refine
        #: The residuals solved in turn, each from the previous one's pose.
        self.methods = [method] + ([refine] if refine is not None else [])
        self._snapshot: tuple[Any, Any] | None = None
        self._version = -1
        #: What the last call rendered or used as its reference (for inspection and tests).
        self.last_reference: dict[str, Any] = {}

    # ------------------------------------------------------------------ the reference view

    def factor(self, image_width: int) -> int:
        """The integer reduction factor of images ``image_width`` pixels wide."""
        return 1 if self.width == 0 else max(1, round(image_width / self.width))

    def levels(self, width: int) -> list[int]:
        """Iterations per pyramid level (coarsest first) for images ``width`` pixels wide."""
        its = list(self.pyramid_iterations)
        while len(its) > 1 and width / 2 ** (len(its) - 1) < MIN_LEVEL_WIDTH:
            its.pop(0)
        return its

    def _reduce(
        self, rgb: Tensor, depth: Tensor, intr: Intrinsics, factor: int
    ) -> tuple[Tensor, Tensor, Intrinsics]:
        # a slanted surface spans more depth in a bigger cell: the edge test scales with it
        return downscale_rgbd(rgb, depth, intr, factor, self.depth_diff * factor)

    def reference_keyframe(self, state: TrackingState, pose: Tensor) -> ReferenceKeyframe | None:
        """The keyframe to compare a frame predicted at ``(4, 4)`` ``pose`` with (None: none).

        ``keyframe=newest``: ``state.latest_keyframe()``. ``keyframe=nearest``: the
        keyframe of least :func:`~ffframework.geometry.pose_distances` to ``pose``, the
        newest of equally near ones (while the system relocalises from a keyframe's
        pose, the prediction is that pose, so that keyframe is the reference).
        """
        if self.keyframe == "newest":
            return state.latest_keyframe()
        kfs, poses = state.keyframe_poses()
        if not kfs:
            return None
        dist = geometry.pose_distances(pose.detach().to(poses.device), poses)
        # argmin takes the first of equal minima: searched newest first
        return kfs[len(kfs) - 1 - int(torch.argmin(dist.flip(0)))]

    def _model_view(
        self, state: TrackingState, pose: Tensor, intr: Intrinsics, hint: Tensor
    ) -> tuple[Tensor, Tensor] | str:
        """``(rgb (h, w, 3), depth (h, w))`` of the map at ``pose``, or why there is none.

        ``hint`` (the current frame's reduced depth) places the fine samples, as the
        ``imap`` tracker's depth hint does; pixels whose opacity stays under
        :data:`MIN_OPACITY`, or that the newest keyframe did not see when the colour is
        warped from it, get no depth (Open3D ignores them).
        """
        from ffframework.renderers.image import render_image

        scene, renderer = self._frozen_map(state)
        out = render_image(
            scene,
            intr,
            pose,
            state.near,
            state.far,
            self.chunk,
            renderer=renderer,
            depth=hint,
            features=False,
        )
        depth = torch.where(out["acc"] >= MIN_OPACITY, out["depth"], torch.zeros_like(out["depth"]))
        depth = torch.where(torch.isfinite(depth), depth, torch.zeros_like(depth))
        if "colour" in out:
            rgb = out["colour"].clamp(0, 1)
        else:
            kf = self.reference_keyframe(state, pose)
            if kf is None:
                return "no keyframe to take the colour of the rendered view from"
            kf_rgb, kf_depth, kf_intr = self._reduce(
                kf.rgb, kf.depth, kf.intrinsics, self.factor(kf.hw[1])
            )
            rgb, seen = warp_colour(kf_rgb, kf_depth, kf_intr, kf.pose(), depth, intr, pose)
            depth = torch.where(seen, depth, torch.zeros_like(depth))
        self.last_reference = {"kind": "model", "rgb": rgb, "depth": depth, "pose": pose}
        return rgb, depth

    # ------------------------------------------------------------------ tracking

    def track(self, frame: Frame, state: TrackingState) -> TrackResult:
        """Estimate the pose of ``frame`` by RGB-D odometry (see module doc)."""
        dev = state.device
        init = self.predict(frame, state).to(dev, torch.float32)
        fallback = state.last_good_pose
        fallback = (fallback if fallback is not None else init).to(dev)

        def fail(msg: str, loss: float = math.nan, it: int = 0) -> TrackResult:
            return TrackResult(
                fallback.clone(), loss, it, diverged=True, message=msg, good_fraction=None
            )

        n_valid = int((frame.depth > 0).sum())
        if n_valid < self.min_valid_pixels:
            return fail(f"only {n_valid} pixels with valid depth (need {self.min_valid_pixels})")
        factor = self.factor(frame.width)
        rgb, depth, intr = self._reduce(
            frame.rgb.to(dev), frame.depth.to(dev), frame.intrinsics, factor
        )
        if self.reference == "model":
            ref_pose = init
            view = self._model_view(state, init, intr, depth)
            if isinstance(view, str):
                return fail(view)
            ref_rgb, ref_depth = view
        else:
            kf = self.reference_keyframe(state, init)
            if kf is None:
                return fail("no keyframe to track against")
            ref_pose = kf.pose().to(dev, torch.float32)
            ref_rgb, ref_depth, _ = self._reduce(kf.rgb, kf.depth, kf.intrinsics, factor)
            if tuple(ref_depth.shape) != tuple(depth.shape):
                return fail(
                    f"keyframe images are {kf.hw[1]}x{kf.hw[0]}, the frame's "
                    f"{frame.width}x{frame.height}: reference=keyframe needs equal sizes"
                )
            self.last_reference = {"kind": "keyframe", "rgb": ref_rgb, "depth": ref_depth}
        n_ref = int((ref_depth > 0).sum())
        if n_ref < self.min_valid_pixels:
            return fail(
                f"the {self.reference} view has only {n_ref} pixels with depth "
                f"(need {self.min_valid_pixels})"
            )
        depth_max = self.depth_max if self.depth_max is not None else float(state.far)
        images = (rgb, depth, ref_rgb, ref_depth, intr, depth_max)
        # Open3D's start (and result) maps current-camera points into the reference
        # camera: T_ref^-1 @ T_cur; both ends are made rigid first (nearest_rigid)
        ref_pose = nearest_rigid(ref_pose)
        starts = [init]
        if (self.restart or self.multi_start) and self.constant_velocity:
            previous = state.recent_good_poses(1)
            if previous:  # a sudden stop or turn: constant velocity overshoots
                starts.append(previous[-1][2].to(dev, torch.float32))
        failures: list[str] = []
        best: tuple[TrackResult, float] | None = None
        for k, guess in enumerate(starts):
            if k > 0 and best is not None and not self.multi_start:
                break  # restart only after a failure
            res, fitness = self._track_methods(guess, ref_pose, images, fallback)
            if res.diverged:
                failures.append(res.message)
                continue
            if k > 0:
                res.message = "from the previous pose" + (
                    f" ({failures[0]} from the prediction)" if failures else ""
                )
            if best is None or fitness > best[1]:
                best = (res, fitness)
        if best is not None:
            return best[0]
        out = fail(failures[0], it=sum(self.levels(int(depth.shape[1]))))
        if len(failures) > 1:
            out.message = f"{failures[0]}; from the previous pose: {failures[1]}"
        return out

    def _track_methods(
        self, init: Tensor, ref_pose: Tensor, images: tuple[Any, ...], fallback: Tensor
    ) -> tuple[TrackResult, float]:
        """:meth:`_track_from` with each residual of ``methods`` in turn, each from the last pose.

        A later stage that fails keeps the earlier stage's result (it is reported, not lost).
        """
        done: tuple[TrackResult, float] | None = None
        for method in self.methods:
            start = init if done is None else done[0].pose
            # the coarse wide-gate start is for the first solve's large steps only
            res, fitness = self._track_from(
                start, ref_pose, images, fallback, method, coarse=done is None
            )
            if res.diverged:
                if done is None:
                    return res, fitness
                done[0].message = f"{method} stage: {res.message}"
                return done
            done = (res, fitness)
        assert done is not None  # methods is never empty
        return done

    def _solve(
        self,
        images: tuple[Any, ...],
        start: Tensor,
        levels: list[int],
        depth_diff: float,
        method: str,
    ) -> tuple[Tensor, float, float] | str:
        """Open3D's multi-scale odometry: ``(rel (4, 4) float64, rmse, fitness)`` or why not.

        Open3D: source = current frame, target = reference, ``rel`` maps source-camera
        points into the target camera (``T_ref^-1 @ T_cur``); ``start`` likewise.
        """
        import open3d as o3d

        odo = o3d.t.pipelines.odometry
        rgb, depth, ref_rgb, ref_depth, intr, depth_max = images
        try:
            result = odo.rgbd_odometry_multi_scale(
                _open3d_rgbd(rgb, depth),
                _open3d_rgbd(ref_rgb, ref_depth),
                open3d_camera_matrix(intr),
                o3d.core.Tensor(start.cpu().numpy()),
                depth_scale=1.0,
                depth_max=depth_max,
                criteria_list=[odo.OdometryConvergenceCriteria(i) for i in levels],
                method=getattr(odo.Method, METHODS[method]),
                params=odo.OdometryLossParams(
                    depth_diff, self.depth_huber_delta, self.intensity_huber_delta
                ),
            )
        except RuntimeError as exc:  # Open3D raises when too few pixels correspond
            return f"odometry failed: {_open3d_message(exc)}"
        rel = torch.from_numpy(result.transformation.numpy()).to(start.device, torch.float64)
        rmse, fitness = float(result.inlier_rmse), float(result.fitness)
        if not bool(torch.isfinite(rel).all()) or not math.isfinite(rmse):
            return "non-finite odometry result"
        return rel, rmse, fitness

    def _coarse_start(self, images: tuple[Any, ...], start: Tensor, method: str) -> Tensor:
        """``start`` refined on half-size images with a wide correspondence gate.

        A step of 10+ cm leaves most points further than ``depth_diff`` from their
        correspondences at the start, and Open3D drops them as outliers; this stage
        admits ``coarse_depth_diff`` first, then the main solve tightens the gate. A
        failed coarse stage keeps ``start``.
        """
        rgb, depth, ref_rgb, ref_depth, intr, depth_max = images
        gate = self.coarse_depth_diff
        small = downscale_rgbd(rgb, depth, intr, 2, gate)
        ref_small = downscale_rgbd(ref_rgb, ref_depth, intr, 2, gate)
        coarse = (small[0], small[1], ref_small[0], ref_small[1], small[2], depth_max)
        levels = self.levels(int(small[1].shape[1]))
        solved = self._solve(coarse, start, levels, gate, method)
        if isinstance(solved, str) or solved[2] < self.min_fitness:
            return start
        return solved[0]

    def _track_from(
        self,
        init: Tensor,
        ref_pose: Tensor,
        images: tuple[Any, ...],
        fallback: Tensor,
        method: str,
        coarse: bool = True,
    ) -> tuple[TrackResult, float]:
        """Odometry from ``init`` with the acceptance tests of the module doc, and its fitness.

        ``coarse``: run the ``coarse_depth_diff`` stage first (when it is on).
        """
        levels = self.levels(int(images[1].shape[1]))
        n_iter = sum(levels)

        def fail(msg: str, loss: float = math.nan) -> tuple[TrackResult, float]:
            res = TrackResult(
                fallback.clone(), loss, n_iter, diverged=True, message=msg, good_fraction=None
            )
            return res, 0.0

        start = geometry.invert_pose(ref_pose) @ nearest_rigid(init)
        if coarse and self.coarse_depth_diff > 0:
            start = self._coarse_start(images, start, method)
        solved = self._solve(images, start, levels, self.depth_diff, method)
        if isinstance(solved, str):
            return fail(solved)
        rel, rmse, fitness = solved
        # a rigid pose out, so the next frames and keyframes start from one
        pose = nearest_rigid(ref_pose @ rel).to(torch.float32)
        if fitness < self.min_fitness:
            return fail(
                f"odometry lost: {fitness:.3f} of the pixels are inliers "
                f"(min_fitness {self.min_fitness})",
                rmse,
            )
        jump = self.implausible_jump(init, pose)
        if jump is not None:
            return fail(jump, rmse)
        return TrackResult(pose, rmse, n_iter, good_fraction=None), fitness


class HybridTracker(ImapTracker):
    """RGB-D odometry, then a few iMAP iterations against the map from its result.

    An :class:`~ffframework.trackers.imap.ImapTracker` (every iMAP setting and
    divergence check applies, measured from the odometry pose) whose prediction is the
    pose an :class:`RgbdOdometryTracker` found from the constant-velocity prediction.
    When the odometry fails the frame fails with its message.

    Args:
        odometry: The odometry stage (built by Hydra from the nested ``odometry``
            config), or a mapping of :class:`RgbdOdometryTracker` arguments, or None
            for its defaults.
        iterations: iMAP iterations of the refinement (a few).
        lr: Adam learning rate of the refinement (it starts close: smaller than iMAP's;
            measured on sun3d-office-a, 0.003 jittered the pose by centimetres).
        **imap: Further :class:`~ffframework.trackers.imap.ImapTracker` arguments
            (``n_pixels``, ``lr_decay``, the divergence checks, ...).
    """

    label = "hybrid tracker"

    def __init__(
        self,
        odometry: RgbdOdometryTracker | dict[str, Any] | None = None,
        iterations: int = 5,
        lr: float = 0.001,
        **imap: Any,
    ) -> None:
        super().__init__(iterations=iterations, lr=lr, **imap)
        if odometry is None:
            odometry = RgbdOdometryTracker()
        elif not isinstance(odometry, RgbdOdometryTracker):
            odometry = RgbdOdometryTracker(**dict(odometry))
        self.odometry = odometry
        self._start: Tensor | None = None
        #: The odometry stage's result of the last call.
        self.last_odometry: TrackResult | None = None

    def predict(self, frame: Frame, state: TrackingState) -> Tensor:
        """The odometry pose while :meth:`track` runs, else the constant-velocity prediction."""
        if self._start is not None:
            return self._start.clone()
        return super().predict(frame, state)

    def track(self, frame: Frame, state: TrackingState) -> TrackResult:
        """Odometry, then iMAP refinement from its pose (see class doc)."""
        odo = self.odometry.track(frame, state)
        self.last_odometry = odo
        if odo.diverged:
            return odo
        self._start = odo.pose
        try:
            res = super().track(frame, state)
        finally:
            self._start = None
        if res.diverged:
            res.message = f"refinement after odometry: {res.message}"
        res.iterations += odo.iterations
        return res
