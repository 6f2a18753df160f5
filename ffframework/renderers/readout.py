"""Full-frame readout of a view: the full chunked render and a cheap one for segmentation.

Two paths render every pixel of a view without gradients, in eval mode:

* ``"full"`` (:func:`render_frame`, and :func:`readout_view` with ``mode="full"``):
  every pixel's ray through the renderer's own pipeline (``n_coarse + n_fine``
  samples), as in training.
* ``"fast"`` (:func:`readout_view`, the segmentation default): the readout only needs
  each pixel's surface, and where the view has measured depth that surface is known.
  Such a pixel is rendered with ``band_samples`` samples in ``[d - band, d + band]``
  (:meth:`~ffframework.renderers.base.VolumeRenderer.render_band`), no coarse search.
  Pixels without depth (holes, beyond the bounds, or the whole view when ``depth`` is
  None) go through the full pipeline, but only on a grid ``hole_stride`` times coarser,
  and are bilinearly interpolated from it (only the grid cells next to a hole are
  rendered). The renderer's per-sample cost is the scene network's (the decoder ``G``
  runs per ray), so the cost of a view falls with the number of samples.

``decode=False`` leaves ``feature`` None: a caller that classifies in the ``h``-dim latent
space (e.g. a cosine head folded through the linear ``G``,
:mod:`ffframework.labels.segment`) skips the ``(N, k)`` decode, which costs ``2 h k``
FLOPs per ray (k = 1280 for EfficientNet-Lite0).

This module imports no renderer class: :mod:`ffframework.renderers.base` uses
:func:`render_frame` for ``VolumeRenderer.render_image``, and
:mod:`ffframework.renderers.image` adds the default renderer on top.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import Any

import torch
from torch import Tensor, nn

from ffframework.geometry import generate_rays, pixel_grid
from ffframework.interfaces import Intrinsics, Rays, RenderOutput, SceneNetwork
from ffframework.renderers.readout_config import READOUT_DEFAULTS, ReadoutMode

__all__ = [
    "READOUT_MODES",
    "RENDER_KEYS",
    "eval_mode",
    "render_frame",
    "readout_view",
    "readout_image",
    "measured_mask",
]

#: Readout paths of :func:`readout_view` (the values of :class:`ReadoutMode`).
READOUT_MODES = tuple(m.value for m in ReadoutMode)
#: The per-ray :class:`RenderOutput` fields a full-frame render returns (when present).
RENDER_KEYS = ("depth", "depth_var", "acc", "latent", "feature", "semantics", "colour")

#: One chunk of a readout: flat pixel indices ``(n,)`` (row-major) and their render.
Sink = Callable[[Tensor, RenderOutput], None]


@contextmanager
def eval_mode(*modules: nn.Module) -> Iterator[None]:
    """Put ``modules`` in eval mode (deterministic samples) and restore their modes after."""
    modes = [m.training for m in modules]
    for m in modules:
        m.eval()
    try:
        yield
    finally:
        for m, mode in zip(modules, modes, strict=True):
            m.train(mode)


def _view_rays(intrinsics: Intrinsics, pose: Tensor) -> Rays:
    """Rays through every pixel centre, row-major, on the pose's device and dtype."""
    pixels = pixel_grid(intrinsics.height, intrinsics.width, pose.device).to(pose.dtype)
    return generate_rays(pixels, intrinsics, pose)


def _check_view(what: str, intrinsics: Any, pose: Any, chunk: int) -> None:
    if not isinstance(intrinsics, Intrinsics):
        raise TypeError(
            f"{what}: intrinsics must be an Intrinsics, got {type(intrinsics).__name__}"
        )
    if not isinstance(pose, Tensor) or tuple(pose.shape) != (4, 4):
        raise ValueError(
            f"{what}: pose must be a (4, 4) tensor, got {getattr(pose, 'shape', pose)!r}"
        )
    if chunk < 1:
        raise ValueError(f"{what}: chunk must be >= 1, got {chunk}")


def _check_depth(what: str, depth: Tensor | None, h: int, w: int) -> None:
    if depth is not None and tuple(depth.shape) != (h, w):
        raise ValueError(f"{what}: depth must have shape ({h}, {w}), got {tuple(depth.shape)}")


def render_frame(
    renderer: nn.Module,
    scene: SceneNetwork,
    intrinsics: Intrinsics,
    pose: Tensor,
    near: float | Tensor,
    far: float,
    chunk: int = 4096,
    *,
    size: tuple[int, int] | None = None,
    depth: Tensor | None = None,
    features: bool = True,
) -> dict[str, Tensor]:
    """Render every pixel of a view with the full pipeline (eval mode, no gradients).

    The implementation behind :func:`ffframework.renderers.image.render_image` and
    ``VolumeRenderer.render_image``; here the renderer is required.

    Args:
        renderer: The renderer.
        scene: The scene network.
        intrinsics: Camera intrinsics of the full-resolution image.
        pose: ``(4, 4)`` camera-to-world pose.
        near: Near bound, metres.
        far: Far bound, metres.
        chunk: Rays per renderer call.
        size: Optional ``(W, H)`` output resolution; the intrinsics are rescaled
            pixel-centre exactly.
        depth: Optional ``(H, W)`` measured depth at the output resolution (0 = unknown),
            for depth-guided sampling.
        features: Render the latent / decoded features.

    Returns:
        ``depth (H, W)``, ``depth_var (H, W)``, ``acc (H, W)`` and, when present,
        ``latent (H, W, F)``, ``feature (H, W, k)``, ``semantics (H, W, C)``,
        ``colour (H, W, 3)``; all on the pose's device.
    """
    _check_view("render_image", intrinsics, pose, chunk)
    if size is not None:
        intrinsics = intrinsics.scaled(int(size[0]), int(size[1]))
    h, w = intrinsics.height, intrinsics.width
    _check_depth("render_image", depth, h, w)
    pose = pose.to(torch.float32) if not pose.is_floating_point() else pose
    rays = _view_rays(intrinsics, pose)
    hint = None if depth is None else depth.reshape(-1).to(pose.device)
    pieces: dict[str, list[Tensor]] = {}
    with eval_mode(renderer, scene), torch.no_grad():
        for start in range(0, h * w, chunk):
            sl = slice(start, min(start + chunk, h * w))
            out = renderer(
                scene, rays[sl], near, far, None if hint is None else hint[sl], features=features
            )
            for key in RENDER_KEYS:
                val = getattr(out, key)
                if val is not None:
                    pieces.setdefault(key, []).append(val)
    return {k: torch.cat(v, 0).reshape(h, w, *v[0].shape[1:]) for k, v in pieces.items()}


def _bound(value: float | Tensor, n: int, like: Tensor) -> Tensor:
    """A float or ``(N,)`` / scalar tensor bound as an ``(N,)`` tensor."""
    b = torch.as_tensor(value, device=like.device, dtype=like.dtype)
    return b.expand(n) if b.ndim == 0 else b.reshape(n)


def _fields(out: RenderOutput) -> dict[str, Tensor]:
    """The per-ray fields of a render that can be interpolated between rays."""
    return {k: getattr(out, k) for k in RENDER_KEYS if getattr(out, k) is not None}


def _bilinear_taps(
    rows: Tensor, cols: Tensor, hw: tuple[int, int], coarse_hw: tuple[int, int]
) -> tuple[Tensor, Tensor]:
    """Coarse-grid neighbours of full-resolution pixels for bilinear upsampling.

    Pixel ``(r, c)``'s centre ``(c + 0.5, r + 0.5)`` lies at continuous coarse coordinates
    ``x = (c + 0.5) W'/W - 0.5`` (the pixel-centre convention of
    :meth:`Intrinsics.scaled`), clamped to the outermost coarse centres (border replication,
    as ``F.interpolate(mode="bilinear", align_corners=False)``).

    Returns:
        ``(idx (N, 4) int64 flat coarse indices, weights (N, 4))``, weights summing to 1.
    """
    (h, w), (ch, cw) = hw, coarse_hw
    x = ((cols.double() + 0.5) * (cw / w) - 0.5).clamp(0, cw - 1)
    y = ((rows.double() + 0.5) * (ch / h) - 0.5).clamp(0, ch - 1)
    x0, y0 = x.floor().long(), y.floor().long()
    x1, y1 = (x0 + 1).clamp(max=cw - 1), (y0 + 1).clamp(max=ch - 1)
    fx, fy = (x - x0).float(), (y - y0).float()
    idx = torch.stack([y0 * cw + x0, y0 * cw + x1, y1 * cw + x0, y1 * cw + x1], dim=1)
    wts = torch.stack([(1 - fx) * (1 - fy), fx * (1 - fy), (1 - fx) * fy, fx * fy], dim=1)
    return idx, wts


def measured_mask(depth: Tensor, near: float | Tensor, far: float | Tensor) -> Tensor:
    """Pixels whose measured depth lies strictly inside ``(near, far)``: the band-read ones.

    Args:
        depth: ``(...)`` measured depth (0, negative, NaN or inf = unknown).
        near: Near bound, float or a tensor broadcastable to ``depth``.
        far: Far bound, float or a tensor broadcastable to ``depth``.

    Returns:
        ``(...)`` bool; False marks a hole (no depth, or a depth outside the bounds, whose
        band would lie outside them).
    """
    return torch.isfinite(depth) & (depth > near) & (depth < far)


def readout_view(
    renderer: nn.Module,
    scene: SceneNetwork,
    intrinsics: Intrinsics,
    pose: Tensor,
    near: float,
    far: float,
    sink: Sink,
    *,
    depth: Tensor | None = None,
    chunk: int = 4096,
    features: bool = True,
    decode: bool = True,
    mode: str = READOUT_DEFAULTS.mode,
    band_samples: int = READOUT_DEFAULTS.band_samples,
    band: float | None = READOUT_DEFAULTS.band,
    hole_stride: int = READOUT_DEFAULTS.hole_stride,
    skip_holes: bool = False,
) -> None:
    """Render every pixel of a view, chunk by chunk, and hand each chunk to ``sink``.

    The chunks cover every pixel exactly once (in the ``"fast"`` mode with ``skip_holes``,
    every pixel of :func:`measured_mask`); their order is not row-major in the
    ``"fast"`` mode (pixels with depth first, then holes), so ``sink`` receives the flat
    pixel indices of each chunk. ``weights`` / ``z_vals`` of a chunk are
    ``(n, band_samples)`` for band-rendered pixels, ``(n, 0)`` for interpolated ones.
    Runs without gradients with ``renderer`` and ``scene`` in eval mode (restored after).
    The defaults are :data:`~ffframework.renderers.readout_config.READOUT_DEFAULTS`.

    Args:
        renderer: The renderer (``"fast"`` needs its ``render_band``; a renderer without
            one is read out with the ``"full"`` path).
        scene: The scene network.
        intrinsics: Camera intrinsics of the view (its size is the output size).
        pose: ``(4, 4)`` camera-to-world pose.
        near: Near bound, metres.
        far: Far bound, metres.
        sink: Called with ``(flat pixel indices (n,) int64, RenderOutput of n rays)``.
        depth: Optional ``(H, W)`` measured depth (0 = unknown).
        chunk: Rays per renderer call.
        features: Render the latent (and decoded features, see ``decode``).
        decode: Decode features with the renderer's ``G`` (False: ``feature`` is None).
        mode: ``"fast"`` (band + coarse holes, see module doc) or ``"full"`` (every pixel
            with the renderer's own samples, depth-guided where ``depth`` is given).
        band_samples: Fast mode: samples per ray in the band around the measured depth.
        band: Fast mode: half-width of that band, metres (None: the renderer's
            ``depth_band``).
        hole_stride: Fast mode: pixels without depth are interpolated from a grid this
            many times coarser (1: rendered at full resolution).
        skip_holes: Fast mode: do not render the pixels without depth at all (a caller
            that labels them some other way, e.g. from the front-end's own features).
    """
    _check_view("readout_view", intrinsics, pose, chunk)
    _check_readout(mode, band_samples, band, hole_stride)
    h, w = intrinsics.height, intrinsics.width
    _check_depth("readout_view", depth, h, w)
    dev = next(iter(scene.parameters()), torch.zeros(0)).device
    pose = pose.to(dev, torch.float32)
    rays = _view_rays(intrinsics, pose)
    hint = None if depth is None else depth.reshape(-1).to(dev, torch.float32)
    with eval_mode(renderer, scene), torch.no_grad():
        if mode == ReadoutMode.full or not hasattr(renderer, "render_band"):
            _read_full(renderer, scene, rays, near, far, hint, sink, chunk, features, decode)
            return
        holes = _read_band(
            renderer, scene, rays, (near, far), hint, sink,
            chunk=chunk, features=features, decode=decode, samples=band_samples, band=band,
        )  # fmt: skip
        if holes.numel() and not skip_holes:
            _read_holes(
                renderer, scene, intrinsics, pose, near, far, holes, sink,
                chunk=chunk, features=features, decode=decode, stride=hole_stride, rays=rays,
            )  # fmt: skip


def _check_readout(mode: str, band_samples: int, band: float | None, hole_stride: int) -> None:
    """Reject a readout setting :func:`readout_view` cannot follow, naming it."""
    if mode not in READOUT_MODES:
        raise ValueError(f"readout_view: unknown mode {mode!r}; choose from {READOUT_MODES}")
    if band_samples < 1:
        raise ValueError(f"readout_view: band_samples must be >= 1, got {band_samples}")
    if band is not None and not band > 0:
        raise ValueError(f"readout_view: band must be positive, got {band}")
    if hole_stride < 1:
        raise ValueError(f"readout_view: hole_stride must be >= 1, got {hole_stride}")


def _read_full(
    renderer: nn.Module,
    scene: SceneNetwork,
    rays: Rays,
    near: float,
    far: float,
    hint: Tensor | None,
    sink: Sink,
    chunk: int,
    features: bool,
    decode: bool,
) -> None:
    """Every pixel in row-major chunks through the renderer's own pipeline."""
    n = len(rays)
    for start in range(0, n, chunk):
        idx = torch.arange(start, min(start + chunk, n), device=rays.origins.device)
        out = renderer(
            scene, rays[idx], near, far, None if hint is None else hint[idx], features=features
        )
        if not decode and out.feature is not None:
            out.feature = None
        sink(idx, out)


def _read_band(
    renderer: nn.Module,
    scene: SceneNetwork,
    rays: Rays,
    bounds: tuple[float, float],
    hint: Tensor | None,
    sink: Sink,
    *,
    chunk: int,
    features: bool,
    decode: bool,
    samples: int,
    band: float | None,
) -> Tensor:
    """Pixels with a measured depth inside the bounds, ``samples`` each in its band.

    Returns:
        ``(m,)`` flat indices of the other pixels (the holes), not yet rendered.
    """
    n = len(rays)
    dev = rays.origins.device
    near_t = _bound(bounds[0], n, rays.origins)
    far_t = _bound(bounds[1], n, rays.origins)
    if hint is None:
        has = torch.zeros(n, dtype=torch.bool, device=dev)
    else:
        # a depth outside the bounds has no band inside them: treat it as a hole
        has = measured_mask(hint, near_t, far_t)
    on_band = torch.nonzero(has).squeeze(1)
    for start in range(0, on_band.numel(), chunk):
        idx = on_band[start : start + chunk]
        out = renderer.render_band(
            scene, rays[idx], near_t[idx], far_t[idx], hint[idx], samples, band,
            features=features, decode=decode,
        )  # fmt: skip
        sink(idx, out)
    return torch.nonzero(~has).squeeze(1)


def _read_holes(
    renderer: nn.Module,
    scene: SceneNetwork,
    intrinsics: Intrinsics,
    pose: Tensor,
    near: float,
    far: float,
    holes: Tensor,
    sink: Sink,
    *,
    chunk: int,
    features: bool,
    decode: bool,
    stride: int,
    rays: Rays,
) -> None:
    """Pixels without depth: full pipeline on a ``stride``-times coarser grid, interpolated."""
    h, w = intrinsics.height, intrinsics.width
    if stride == 1:
        for start in range(0, holes.numel(), chunk):
            idx = holes[start : start + chunk]
            out = renderer(scene, rays[idx], near, far, None, features=features, decode=decode)
            sink(idx, out)
        return
    ch, cw = max(1, math.ceil(h / stride)), max(1, math.ceil(w / stride))
    coarse = intrinsics.scaled(cw, ch)
    taps, wts = _bilinear_taps(holes // w, holes % w, (h, w), (ch, cw))
    need = torch.unique(taps)  # only the grid cells some hole interpolates from
    crays = _view_rays(coarse, pose)[need]
    table: dict[str, Tensor] = {}
    for start in range(0, need.numel(), chunk):
        sl = slice(start, min(start + chunk, need.numel()))
        out = renderer(scene, crays[sl], near, far, None, features=features, decode=False)
        for key, val in _fields(out).items():
            if key not in table:
                table[key] = val.new_zeros(ch * cw, *val.shape[1:])
            table[key][need[sl]] = val
    can_decode = decode and features and int(getattr(renderer, "feature_dim", 0)) > 0
    for start in range(0, holes.numel(), chunk):
        sl = slice(start, min(start + chunk, holes.numel()))
        t, wt = taps[sl], wts[sl].to(pose.dtype)
        vals = {}
        for key, tab in table.items():
            g = tab[t]  # (n, 4, ...)
            ww = wt.reshape(*wt.shape, *([1] * (g.ndim - 2))).to(g.dtype)
            vals[key] = (g * ww).sum(1)
        latent = vals.get("latent")
        empty = vals["depth"].new_zeros(t.shape[0], 0)
        out = RenderOutput(
            depth=vals["depth"],
            depth_var=vals["depth_var"],
            weights=empty,
            z_vals=empty,
            latent=latent,
            # G is linear, so decoding the interpolated latent = interpolating the features
            feature=renderer.decode(latent) if (can_decode and latent is not None) else None,
            semantics=vals.get("semantics"),
            colour=vals.get("colour"),
            acc=vals.get("acc"),
        )
        sink(holes[sl], out)


def readout_image(
    renderer: nn.Module,
    scene: SceneNetwork,
    intrinsics: Intrinsics,
    pose: Tensor,
    near: float,
    far: float,
    **kwargs: Any,
) -> dict[str, Tensor]:
    """:func:`readout_view` assembled into ``(H, W, ...)`` maps (like :func:`render_frame`).

    Args:
        renderer: The renderer.
        scene: The scene network.
        intrinsics: Camera intrinsics of the view.
        pose: ``(4, 4)`` camera-to-world pose.
        near: Near bound, metres.
        far: Far bound, metres.
        **kwargs: The keyword arguments of :func:`readout_view` (``depth``, ``mode``, ...).

    Returns:
        ``depth``, ``depth_var``, ``acc`` ``(H, W)`` and, when rendered, ``latent``,
        ``feature``, ``semantics``, ``colour`` ``(H, W, ...)``.
    """
    h, w = intrinsics.height, intrinsics.width
    maps: dict[str, Tensor] = {}

    def sink(idx: Tensor, out: RenderOutput) -> None:
        for key, val in _fields(out).items():
            if key not in maps:
                maps[key] = val.new_zeros(h * w, *val.shape[1:])
            maps[key][idx] = val

    readout_view(renderer, scene, intrinsics, pose, near, far, sink, **kwargs)
    return {k: v.reshape(h, w, *v.shape[1:]) for k, v in maps.items()}
