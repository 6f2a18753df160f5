"""Rendering chosen pixels of a frame: which pixels, their centres, the render, its depth error.

The sparse counterpart of :mod:`ffframework.renderers.image` (whole views): the trackers
render a few hundred pixels with valid depth per iteration, the keyframe policy as many
for its statistic, and the run report the depth error on a regular pixel grid.
"""

from __future__ import annotations

from typing import Any

import torch
from torch import Tensor

from ffframework import geometry
from ffframework.interfaces import Intrinsics, RenderOutput

__all__ = [
    "pixel_centres",
    "sample_valid_pixels",
    "render_pixels",
    "depth_error",
]


def pixel_centres(rows: Tensor, cols: Tensor) -> Tensor:
    """``(N, 2)`` float pixel coordinates ``(u, v)`` of integer pixels (centres at +0.5)."""
    return torch.stack([cols.to(torch.float32) + 0.5, rows.to(torch.float32) + 0.5], dim=-1)


def sample_valid_pixels(
    depth: Tensor, n: int, generator: torch.Generator | None = None
) -> tuple[Tensor, Tensor]:
    """``n`` pixels drawn uniformly (with replacement) among those with valid depth.

    Returns:
        ``rows (m,)``, ``cols (m,)``; ``m = 0`` when no pixel has valid depth, else ``n``.
    """
    flat = torch.nonzero(depth.reshape(-1) > 0, as_tuple=False).squeeze(1)
    if flat.numel() == 0:
        empty = torch.zeros(0, dtype=torch.long, device=depth.device)
        return empty, empty
    pick = torch.randint(flat.numel(), (n,), generator=generator, device=depth.device)
    flat = flat[pick]
    w = depth.shape[1]
    return torch.div(flat, w, rounding_mode="floor"), flat % w


def render_pixels(
    scene: Any,
    renderer: Any,
    intrinsics: Intrinsics,
    pose: Tensor,
    uv: Tensor,
    near: float,
    far: float,
    depth_hint: Tensor | None = None,
    *,
    features: bool = False,
    generator: torch.Generator | None = None,
) -> RenderOutput:
    """Render ``(N, 2)`` pixels of a camera at ``pose`` (``(4, 4)`` or ``(N, 4, 4)``)."""
    rays = geometry.generate_rays(uv, intrinsics, pose)
    kwargs: dict[str, Any] = {"features": features}
    if generator is not None and renderer.training:
        kwargs["generator"] = generator
    return renderer(scene, rays, near, far, depth_hint=depth_hint, **kwargs)


def depth_error(
    scene: Any,
    renderer: Any,
    intrinsics: Intrinsics,
    pose: Tensor,
    depth: Tensor,
    near: float,
    far: float,
    step: int = 8,
    chunk: int = 4096,
) -> float:
    """Mean absolute rendered-depth error (metres) on a regular grid of every ``step``-th pixel.

    Evaluates in eval mode (deterministic sample placement), without gradients and
    without a depth hint (the measured depth is only the reference);
    the caller passes a frozen snapshot when the mapper may be running.
    """
    h, w = depth.shape
    rows, cols = torch.meshgrid(
        torch.arange(step // 2, h, step, device=depth.device),
        torch.arange(step // 2, w, step, device=depth.device),
        indexing="ij",
    )
    rows, cols = rows.reshape(-1), cols.reshape(-1)
    d = depth[rows, cols]
    keep = d > 0
    rows, cols, d = rows[keep], cols[keep], d[keep]
    if d.numel() == 0:
        return float("nan")
    was = renderer.training, scene.training
    renderer.eval()
    scene.eval()
    errs = []
    try:
        with torch.no_grad():
            uv = pixel_centres(rows, cols)
            for s in range(0, uv.shape[0], chunk):
                out = render_pixels(scene, renderer, intrinsics, pose, uv[s : s + chunk], near, far)
                errs.append((out.depth - d[s : s + chunk]).abs())
    finally:
        renderer.train(was[0])
        scene.train(was[1])
    return float(torch.cat(errs).mean())
