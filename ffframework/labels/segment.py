"""Predicted segmentation of any view from the fused map and a label head.

Two steps, both without gradients and with the renderer in eval mode
(deterministic samples):

1. :func:`refit_head`: render each active click as a ray of its keyframe, at that
   keyframe's *current* optimised pose (the map keeps changing, so anchors and the
   cosine classifier are refreshed from the current map), and call ``head.fit``.
2. :func:`classify_view` / :func:`segment_view`: render every pixel of a view, chunk by
   chunk, and let the head(s) classify each ray: ``(H, W)`` class ids at full resolution.
   ``readout="full"`` renders every pixel with the renderer's own samples;
   ``readout="fast"`` (:func:`ffframework.renderers.readout.readout_view`) reads pixels with
   measured depth from a few samples in a band around it and interpolates the others
   from a coarser grid, and the cosine heads (``feature_nn``, ``feature_cosine``) classify
   in the ``h``-dim latent space: their scores ``<G(x), a> = <x, W^T a> + <b, a>`` are
   linear in the latent ``x`` (paper Eq. 2: ``G`` is one linear layer), so the ``(N, k)``
   features are never decoded.

The state is duck-typed to :class:`ffframework.slam.state.SlamState`: ``scene``,
``renderer``, ``near``, ``far``, ``class_names`` and ``active_clicks()`` giving
``(click record with u, v, class_id; keyframe with pose(), intrinsics, depth)`` pairs.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Mapping
from typing import Any

import torch
import torch.nn.functional as F  # noqa: N812
from torch import Tensor

from ffframework import geometry
from ffframework.frontends.sampling import sample_features
from ffframework.interfaces import Intrinsics, LabelHead, Renderer, RenderOutput, SceneNetwork
from ffframework.labels.segment_config import SEGMENT_DEFAULTS, AnchorSource
from ffframework.renderers.readout import READOUT_MODES, readout_view
from ffframework.renderers.readout_config import READOUT_DEFAULTS, ReadoutMode

__all__ = [
    "ANCHOR_SOURCES",
    "click_front_end_feature",
    "render_clicks",
    "refit_head",
    "classify_view",
    "segment_view",
    "as_render_output",
    "latent_classifier",
]


#: Where a click's feature anchor comes from (:func:`render_clicks`; :class:`AnchorSource`).
ANCHOR_SOURCES = tuple(a.value for a in AnchorSource)


@torch.no_grad()
def render_clicks(
    state: Any, features: bool = True, anchors: str = SEGMENT_DEFAULTS.anchors
) -> tuple[RenderOutput | None, Tensor]:
    """Render the active clicks' rays from the current map.

    Args:
        state: The map's state (module docstring).
        features: Also decode the rays' features.
        anchors: The clicks' feature vectors: ``rendered`` (the map's decoded features
            along the click ray), ``features`` (the front-end's own features of the
            clicked keyframe at the click, bilinear in its feature map) or ``auto``
            (rendered where the click has measured depth, the front-end's where it has
            none: without depth the ray has no known surface and its rendered feature is
            the map's guess of empty space).

    Returns:
        ``(render of the M click rays or None when there is none, (M,) int64 class ids)``.
    """
    if anchors not in ANCHOR_SOURCES:
        raise ValueError(f"click anchors must be one of {ANCHOR_SOURCES}, got {anchors!r}")
    clicks = state.active_clicks()
    dev = next(iter(state.scene.parameters()), torch.zeros(0)).device
    labels = torch.tensor([c.class_id for c, _ in clicks], dtype=torch.long, device=dev)
    if not clicks:
        return None, labels
    uv = torch.tensor([[c.u, c.v] for c, _ in clicks], dtype=torch.float32, device=dev)
    poses = torch.stack([kf.pose().to(dev, torch.float32) for _, kf in clicks])
    intr = torch.stack([kf.intrinsics.to_tensor(dev) for _, kf in clicks])
    hint = torch.stack(
        [
            kf.depth[geometry.pixel_index(c.v, kf.hw[0]), geometry.pixel_index(c.u, kf.hw[1])].to(
                dev, torch.float32
            )
            for c, kf in clicks
        ]
    )
    rays = geometry.generate_rays(uv, intr, poses)
    renderer, scene = state.renderer, state.scene
    modes = (renderer.training, scene.training)
    renderer.eval()
    scene.eval()
    try:
        out = renderer(scene, rays, state.near, state.far, depth_hint=hint, features=features)
    finally:
        renderer.train(modes[0])
        scene.train(modes[1])
    if features and anchors != AnchorSource.rendered and out.feature is not None:
        only_without_depth = anchors == AnchorSource.auto
        out = _front_end_anchors(out, clicks, hint, only_without_depth=only_without_depth)
    return out, labels


def click_front_end_feature(click: Any, keyframe: Any) -> Tensor | None:
    """``(k,)`` front-end feature of ``keyframe`` at the click (bilinear), None without features."""
    if keyframe.features is None:
        return None
    uv = torch.tensor([[float(click.u), float(click.v)]], device=keyframe.features.device)
    return sample_features(keyframe.features.float(), uv, keyframe.hw)[0]


def _front_end_anchors(
    out: RenderOutput, clicks: list[Any], hint: Tensor, only_without_depth: bool
) -> RenderOutput:
    """``out`` with the clicks' features taken from their keyframes' feature maps."""
    feats = out.feature.clone()
    for j, (click, kf) in enumerate(clicks):
        if only_without_depth and float(hint[j]) > 0:
            continue
        feat = click_front_end_feature(click, kf)
        if feat is not None:
            feats[j] = feat.to(feats)
    return dataclasses.replace(out, feature=feats)


def refit_head(head: Any, state: Any, anchors: str = SEGMENT_DEFAULTS.anchors) -> None:
    """Align ``head``'s classes with the state's and refit it on the clicks' current renders.

    ``anchors``: where the clicks' feature vectors come from (:func:`render_clicks`).
    """
    if hasattr(head, "sync_classes"):
        head.sync_classes(list(state.class_names))
    if not hasattr(head, "fit"):
        return
    uses_features = head.uses == "feature"
    render, labels = render_clicks(state, features=uses_features, anchors=anchors)
    if render is not None:
        head.fit(render, labels)


def as_render_output(image: dict[str, Tensor]) -> RenderOutput:
    """Flatten a :func:`render_image` dict of ``(H, W, ...)`` maps into a per-ray RenderOutput."""
    depth = image["depth"].reshape(-1)
    n = depth.shape[0]
    empty = depth.new_zeros(n, 0)

    def flat(key: str) -> Tensor | None:
        v = image.get(key)
        return None if v is None else v.reshape(n, *v.shape[2:])

    return RenderOutput(
        depth=depth,
        depth_var=flat("depth_var") if "depth_var" in image else torch.zeros_like(depth),
        weights=empty,
        z_vals=empty,
        latent=flat("latent"),
        feature=flat("feature"),
        semantics=flat("semantics"),
        colour=flat("colour"),
        acc=flat("acc"),
    )


def latent_classifier(head: LabelHead, renderer: Renderer) -> Callable[[Tensor], Tensor] | None:
    """``head.predict`` folded through the renderer's linear decoder, or None.

    For a 1-NN cosine head (anchors ``a_m``) and a cosine classifier (weights ``w_c``) the
    class is ``argmax <G(x), v / |v|>`` (``|G(x)|`` is shared by all ``v``), and with
    ``G(x) = W x + b`` that is ``argmax <x, W^T v> + <b, v>``: the same class from the
    ``h``-dim latent, up to float rounding (near ties may flip). A decoder whose last
    layer is linear is folded the same way through that layer, ``x`` then being what the
    layers before it output.

    Args:
        head: A label head (:meth:`~ffframework.interfaces.LabelHead.cosine_vectors`
            declares whether it is a cosine argmax).
        renderer: The renderer (:meth:`~ffframework.interfaces.Renderer.linear_decoder`
            declares its decoder).

    Returns:
        A function ``(N, h)`` latent -> ``(N,)`` int64 class ids, or None when the head is
        no cosine argmax or the renderer has no linear decoder.
    """
    parts = renderer.linear_decoder()
    cosine = head.cosine_vectors()
    if parts is None or cosine is None:
        return None
    prefix, g = parts
    vecs, classes = cosine
    if vecs.shape[0] and vecs.shape[1] != g.out_features:
        return None
    dev = g.weight.device
    v = F.normalize(vecs.float().to(dev), dim=1)  # (M, k)
    proj = v @ g.weight.float()  # (M, h): W^T v
    bias = g.bias.float() if g.bias is not None else v.new_zeros(v.shape[1])
    offset = v @ bias  # (M,)
    classes = classes.to(dev)

    def predict(latent: Tensor) -> Tensor:
        if proj.shape[0] == 0:
            return torch.full((latent.shape[0],), -1, dtype=torch.long, device=latent.device)
        x = latent.float() if prefix is None else prefix(latent.float())
        return classes[torch.addmm(offset, x, proj.T).argmax(dim=1)]

    return predict


@torch.no_grad()
def classify_view(
    heads: Mapping[str, Any],
    scene: SceneNetwork,
    renderer: Any,
    intrinsics: Intrinsics,
    pose: Tensor,
    near: float,
    far: float,
    *,
    depth: Tensor | None = None,
    chunk: int = 4096,
    readout: str = READOUT_DEFAULTS.mode,
    band_samples: int = READOUT_DEFAULTS.band_samples,
    band: float | None = READOUT_DEFAULTS.band,
    hole_stride: int = READOUT_DEFAULTS.hole_stride,
    skip_holes: bool = False,
) -> dict[str, Tensor]:
    """``(H, W)`` int64 class ids of a view for each of several heads, rendered once.

    Rays are rendered chunk by chunk (eval mode, no gradients) and every head classifies
    each chunk, so the ``(H, W, k)`` decoded features are never held at once (``k`` can
    be 1280 or more). The readout's defaults are
    :data:`~ffframework.renderers.readout_config.READOUT_DEFAULTS` (the run's).

    Args:
        heads: Name -> label head (already refitted, see :func:`refit_head`).
        scene: The scene network.
        renderer: The renderer.
        intrinsics: Intrinsics of the full-resolution view.
        pose: ``(4, 4)`` camera-to-world pose.
        near: Near bound, metres.
        far: Far bound, metres.
        depth: Optional ``(H, W)`` measured depth (0 = unknown) for depth-guided sampling.
        chunk: Rays per renderer call.
        readout: ``"full"`` (every pixel with the renderer's ``n_coarse + n_fine``
            samples) or ``"fast"`` (band around the measured depth, coarse grid for
            pixels without depth, cosine heads in latent space; see the module doc).
        band_samples: Fast readout: samples per ray in the band around the depth.
        band: Fast readout: half-width of the band, metres (None: the renderer's
            ``depth_band``, 0.1 m by default: the band of training's fine samples).
        hole_stride: Fast readout: pixels without depth are interpolated from a grid
            this many times coarser.
        skip_holes: Fast readout: leave the pixels without depth
            (:func:`~ffframework.renderers.readout.measured_mask`) unrendered, labelled
            -1, for a caller that labels them otherwise.

    Returns:
        Name -> ``(H, W)`` class ids on the CPU.
    """
    if readout not in READOUT_MODES:
        raise ValueError(f"classify_view: unknown readout {readout!r}; choose from {READOUT_MODES}")
    if chunk < 1:
        raise ValueError(f"classify_view: chunk must be >= 1, got {chunk}")
    h, w = intrinsics.height, intrinsics.width
    if depth is not None and tuple(depth.shape) != (h, w):
        raise ValueError(
            f"classify_view: depth must have shape ({h}, {w}), got {tuple(depth.shape)}"
        )
    if readout == ReadoutMode.full:
        return _classify_full(heads, scene, renderer, intrinsics, pose, near, far, depth, chunk)
    feature_heads = [hd for hd in heads.values() if hd.uses == "feature"]
    features = bool(feature_heads) and renderer.feature_dim > 0
    folded = {name: latent_classifier(hd, renderer) for name, hd in heads.items()}
    # decode G only for a feature head that cannot classify in latent space
    decode = any(folded[n] is None for n, hd in heads.items() if hd in feature_heads)
    out = {name: torch.full((h * w,), -1, dtype=torch.long) for name in heads}

    def sink(idx: Tensor, render: RenderOutput) -> None:
        cpu = idx.cpu()
        for name, head in heads.items():
            fold = folded[name]
            if fold is not None and render.latent is not None:
                out[name][cpu] = fold(render.latent).cpu()
            else:
                out[name][cpu] = head.predict(render).cpu()

    readout_view(
        renderer,
        scene,
        intrinsics,
        pose,
        near,
        far,
        sink,
        depth=depth,
        chunk=chunk,
        features=features,
        decode=decode,
        mode=ReadoutMode.fast,
        band_samples=band_samples,
        band=band,
        hole_stride=hole_stride,
        skip_holes=skip_holes,
    )
    return {name: ids.reshape(h, w) for name, ids in out.items()}


def _classify_full(
    heads: Mapping[str, Any],
    scene: SceneNetwork,
    renderer: Any,
    intrinsics: Intrinsics,
    pose: Tensor,
    near: float,
    far: float,
    depth: Tensor | None,
    chunk: int,
) -> dict[str, Tensor]:
    """The full readout: every pixel with the renderer's own samples, features decoded."""
    dev = next(iter(scene.parameters()), torch.zeros(0)).device
    h, w = intrinsics.height, intrinsics.width
    pose = pose.to(dev, torch.float32)
    rays = geometry.generate_rays(geometry.pixel_grid(h, w, dev).float(), intrinsics, pose)
    hint = None if depth is None else depth.reshape(-1).to(dev, torch.float32)
    features = any(hd.uses == "feature" for hd in heads.values())
    features = features and renderer.feature_dim > 0
    out = {name: torch.empty(h * w, dtype=torch.long) for name in heads}
    modes = (renderer.training, scene.training)
    renderer.eval()
    scene.eval()
    try:
        for start in range(0, h * w, chunk):
            sl = slice(start, min(start + chunk, h * w))
            render = renderer(
                scene, rays[sl], near, far, None if hint is None else hint[sl], features=features
            )
            for name, head in heads.items():
                out[name][sl] = head.predict(render).cpu()
    finally:
        renderer.train(modes[0])
        scene.train(modes[1])
    return {name: ids.reshape(h, w) for name, ids in out.items()}


def segment_view(
    head: Any,
    scene: SceneNetwork,
    renderer: Any,
    intrinsics: Intrinsics,
    pose: Tensor,
    near: float,
    far: float,
    *,
    depth: Tensor | None = None,
    chunk: int = 4096,
    **readout: Any,
) -> Tensor:
    """``(H, W)`` int64 class ids of a view from one (refitted) head; see :func:`classify_view`.

    ``readout`` takes :func:`classify_view`'s ``readout``, ``band_samples``, ``band``,
    ``hole_stride`` and ``skip_holes``.
    """
    return classify_view(
        {"head": head},
        scene,
        renderer,
        intrinsics,
        pose,
        near,
        far,
        depth=depth,
        chunk=chunk,
        **readout,
    )["head"]
