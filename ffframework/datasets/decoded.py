"""Frame post-processing shared by readers that decode frames themselves (bags, cameras).

:class:`~ffframework.datasets.base.FrameListDataset` reads image files; recordings
(ROS bags, RealSense ``.bag``) hold already-encoded pixels instead. Their readers
decode a frame to numpy arrays and hand them to :func:`make_frame`, which applies the
same options the folder readers apply (invalid values, ``depth_trunc``, ``depth_min``,
``resize`` with scaled intrinsics) and builds the :class:`~ffframework.interfaces.Frame`.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
import torch

from ffframework.datasets import cameras
from ffframework.datasets import io as dio
from ffframework.datasets.base import orthonormalise, pose_problem, resize_image
from ffframework.interfaces import Frame, Intrinsics


def select(
    n: int, first_frame: int, last_frame: int | None, stride: int, max_frames: int | None
) -> list[int]:
    """Positions ``first..last`` (inclusive), every ``stride``-th, at most ``max_frames``."""
    last = n - 1 if last_frame is None else min(int(last_frame), n - 1)
    chosen = list(range(int(first_frame), last + 1, int(stride)))
    return chosen if max_frames is None else chosen[: int(max_frames)]


def checked_pose(pose: np.ndarray, what: str) -> np.ndarray:
    """``pose`` re-orthonormalised, or a ValueError naming ``what`` when it is not rigid."""
    problem = pose_problem(pose)
    if problem is not None:
        raise ValueError(f"{what} {problem}; it is not a rigid camera-to-world transform")
    return orthonormalise(pose)


def output_intrinsics(
    native: Intrinsics,
    override: Sequence[float] | None,
    resize: Sequence[int] | None,
) -> tuple[Intrinsics, Intrinsics]:
    """``(native, output)`` intrinsics: the ``intrinsics`` override, then ``resize``."""
    if override is not None:
        native = cameras.from_list(override, native.width, native.height)
    out = native if resize is None else native.scaled(int(resize[0]), int(resize[1]))
    return native, out


def depth_metres(
    raw: np.ndarray,
    depth_scale: float,
    invalid: Sequence[int] = (),
    trunc: float | None = None,
    minimum: float = 0.0,
) -> np.ndarray:
    """``(H, W)`` float32 metres from 16-bit raw units or float metres; 0 = invalid.

    Args:
        raw: ``(H, W)`` uint16 (``depth_scale`` units per metre) or float32 metres
            (NaN / inf / non-positive are invalid).
        depth_scale: Raw units per metre of 16-bit depth.
        invalid: Raw 16-bit values meaning "no measurement" besides 0.
        trunc: Metres beyond which depth is dropped, or None.
        minimum: Metres below which depth is dropped.
    """
    if raw.dtype == np.uint16:
        return dio.decode_depth(raw, "scale", depth_scale, tuple(invalid), trunc, minimum)
    depth = np.array(raw, dtype=np.float32)
    bad = ~np.isfinite(depth) | (depth <= 0)
    if trunc is not None:
        bad |= depth > trunc
    if minimum > 0:
        bad |= depth < minimum
    depth[bad] = 0.0
    return depth


def make_frame(
    index: int,
    timestamp: float,
    rgb: np.ndarray,
    depth: np.ndarray,
    intrinsics: Intrinsics,
    pose: np.ndarray | None,
    extras: dict[str, Any],
) -> Frame:
    """A :class:`Frame` from decoded arrays, resized to ``intrinsics``' size.

    Args:
        index: Position in the dataset.
        timestamp: Seconds.
        rgb: ``(h, w, 3)`` float32 in ``[0, 1]`` at the native size.
        depth: ``(h, w)`` float32 metres at the native size.
        intrinsics: Output intrinsics (their size is the output size).
        pose: ``(4, 4)`` camera-to-world, or None.
        extras: Per-frame extra data.
    """
    w, h = intrinsics.width, intrinsics.height
    rgb_t = resize_image(torch.from_numpy(np.ascontiguousarray(rgb)), w, h, "bilinear").clamp_(0, 1)
    depth_t = resize_image(torch.from_numpy(np.ascontiguousarray(depth)), w, h, "nearest")
    return Frame(
        index=index,
        timestamp=float(timestamp),
        rgb=rgb_t,
        depth=depth_t,
        intrinsics=intrinsics,
        pose_gt=None if pose is None else torch.from_numpy(np.array(pose, dtype=np.float64)),
        extras=extras,
    )
