"""Label-free fidelity of the fused features on held-out frames.

The fused map is trained to reproduce the front-end's features at sparse feature-map
cells of its *keyframes* (paper Sec. 3.3, latent rendering ``F = G(sum_i w_i f_i)``,
Eq. 2). Whether it generalises to views it was not supervised on can be measured
without any label: render the feature-map cell centres of frames that were **not**
keyframes and compare the decoded features with the front-end's own features there.

:func:`feature_fidelity` reports

* ``mean_cosine``: the mean cosine similarity between rendered and 2D features over
  every scored cell of every held-out frame;
* ``label_agreement``: the fraction of cells whose nearest probe (cosine 1-NN, the rule
  of the ``feature_nn`` head) is the same in the 2D and in the rendered features. The
  probes are the run's click features when given (``probe_source="clicks"``; the label is
  the click's class), else ``n_probes`` cells drawn with ``seed`` from the held-out 2D
  features, each its own pseudo-class (``probe_source="held_out_cells"``).

Rays go through the cell centres exactly as the mapper supervises them
(:func:`ffframework.frontends.sampling.feature_cell_centres`, border cells of
``ignore_border`` left out, the measured depth of the pixel under the centre as the
depth-guided hint).

A run keeps only its keyframes' images, so non-keyframes are re-read from the dataset
by index (:func:`held_out_indices` picks them from a finished system's state) and
their features recomputed with the run's front-end (``system.features_for``), e.g. at
the end of a run::

    idx = held_out_indices(system.state, max_frames=10)
    frames = [held_out_frame(dataset[i], system.features_for, system.state) for i in idx]
    feats, classes = click_features(system.state)
    report = feature_fidelity(
        system.state.scene, system.state.renderer, frames, system.state.near,
        system.state.far, click_feats=feats, click_classes=classes,
        ignore_border=system.frontend.ignore_border,
    )
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import torch
import torch.nn.functional as F  # noqa: N812
from torch import Tensor

from ffframework import geometry
from ffframework.frontends.sampling import (
    feature_cell_centres,
    valid_cell_mask,
)
from ffframework.interfaces import Intrinsics, SceneNetwork
from ffframework.labels.heads import nearest_anchor
from ffframework.labels.segment import click_front_end_feature
from ffframework.renderers.readout import eval_mode

__all__ = [
    "HeldOutFrame",
    "feature_fidelity",
    "held_out_indices",
    "held_out_frame",
    "click_features",
    "run_fidelity",
]


@dataclass
class HeldOutFrame:
    """One frame the map was not feature-supervised on.

    Attributes:
        index: Dataset frame index.
        features: ``(k, H', W')`` front-end feature map of the frame.
        pose: ``(4, 4)`` camera-to-world pose (the run's tracked pose).
        intrinsics: Intrinsics of the full-resolution ``H x W`` image.
        depth: ``(H, W)`` measured depth in metres (0 = invalid), or None.
    """

    index: int
    features: Tensor
    pose: Tensor
    intrinsics: Intrinsics
    depth: Tensor | None = None


def _render_cells(
    scene: SceneNetwork,
    renderer: Any,
    frame: HeldOutFrame,
    near: float,
    far: float,
    ignore_border: Sequence[int],
    chunk: int,
) -> tuple[Tensor, Tensor]:
    """``(rendered (N, k), 2D (N, k))`` features at the frame's scored cell centres."""
    k, fh, fw = frame.features.shape
    h, w = frame.intrinsics.height, frame.intrinsics.width
    dev = next(iter(scene.parameters()), torch.zeros(0)).device
    centres = feature_cell_centres((fh, fw), (h, w), dev)
    flat = torch.nonzero(valid_cell_mask((fh, fw), ignore_border, dev).reshape(-1)).squeeze(1)
    if flat.numel() == 0:
        raise ValueError(
            f"fidelity: ignore_border {tuple(ignore_border)} leaves no cell of a {fh}x{fw} map"
        )
    uv = centres[flat]
    target = frame.features.reshape(k, -1)[:, flat.to(frame.features.device)].T.float().to(dev)
    hint = None
    if frame.depth is not None:
        if tuple(frame.depth.shape) != (h, w):
            raise ValueError(
                f"fidelity: frame {frame.index}: depth {tuple(frame.depth.shape)} does not "
                f"match the intrinsics ({h}, {w})"
            )
        # the pixel under each cell centre, as the mapper's feature rays take their hint
        r = geometry.pixel_index(uv[:, 1], h)
        c = geometry.pixel_index(uv[:, 0], w)
        hint = frame.depth.to(dev, torch.float32)[r, c]
    rays = geometry.generate_rays(uv, frame.intrinsics, frame.pose.to(dev, torch.float32))
    parts = []
    with eval_mode(renderer, scene), torch.no_grad():
        for s in range(0, uv.shape[0], chunk):
            sl = slice(s, s + chunk)
            out = renderer(
                scene, rays[sl], near, far, None if hint is None else hint[sl], features=True
            )
            if out.feature is None:
                raise ValueError("fidelity: the renderer decodes no features (feature_dim = 0)")
            parts.append(out.feature.float())
    rendered = torch.cat(parts)
    if rendered.shape[1] != k:
        raise ValueError(
            f"fidelity: the renderer decodes {rendered.shape[1]} channels, the front-end "
            f"features have {k}"
        )
    return rendered, target


def feature_fidelity(
    scene: SceneNetwork,
    renderer: Any,
    frames: Sequence[HeldOutFrame],
    near: float,
    far: float,
    *,
    click_feats: Tensor | None = None,
    click_classes: Tensor | None = None,
    n_probes: int = 8,
    seed: int = 0,
    ignore_border: Sequence[int] = (0, 0),
    chunk: int = 4096,
) -> dict[str, Any]:
    """Cosine similarity and nearest-probe agreement of rendered vs 2D features.

    Args:
        scene: The scene network.
        renderer: A renderer that decodes ``k``-dim features (latent: ``G`` of the
            rendered ``h``-dim latent).
        frames: Held-out frames (not keyframes), each with its front-end features.
        near: Near bound, metres.
        far: Far bound, metres.
        click_feats: Optional ``(M, k)`` 2D features of the run's clicks (the probes).
        click_classes: Optional ``(M,)`` int64 class of each click (None: each click is
            its own class).
        n_probes: Without clicks: probe cells drawn from the held-out 2D features.
        seed: Seed of the probe draw.
        ignore_border: ``(rows, cols)`` border cells left out (the front-end's).
        chunk: Rays per renderer call.

    Returns:
        JSON-serialisable ``{"mean_cosine", "label_agreement", "n_frames", "n_cells",
        "n_probes", "probe_source"}``.
    """
    if not frames:
        raise ValueError("fidelity: no held-out frames")
    rendered_l, target_l = [], []
    for fr in frames:
        rendered, target = _render_cells(scene, renderer, fr, near, far, ignore_border, chunk)
        rendered_l.append(rendered)
        target_l.append(target)
    rendered, target = torch.cat(rendered_l), torch.cat(target_l)
    cosine = F.cosine_similarity(rendered, target, dim=1)
    if click_feats is not None and click_feats.shape[0] > 0:
        probes = click_feats.float().to(target.device)
        if probes.ndim != 2 or probes.shape[1] != target.shape[1]:
            raise ValueError(
                f"fidelity: click features {tuple(click_feats.shape)} do not match "
                f"{target.shape[1]} feature channels"
            )
        classes = (
            torch.arange(probes.shape[0])
            if click_classes is None
            else click_classes.long().reshape(-1)
        ).to(target.device)
        if classes.shape[0] != probes.shape[0]:
            raise ValueError(
                f"fidelity: {probes.shape[0]} click features but {classes.shape[0]} classes"
            )
        source = "clicks"
    else:
        if n_probes < 1:
            raise ValueError(f"fidelity: n_probes must be >= 1, got {n_probes}")
        gen = torch.Generator().manual_seed(int(seed))
        pick = torch.randperm(target.shape[0], generator=gen)[: int(n_probes)].to(target.device)
        probes = target[pick]
        classes = torch.arange(probes.shape[0], device=target.device)
        source = "held_out_cells"
    label_2d = nearest_anchor(target, probes, classes)
    label_r = nearest_anchor(rendered, probes, classes)
    return {
        "mean_cosine": float(cosine.mean()),
        "label_agreement": float((label_2d == label_r).float().mean()),
        "n_frames": len(frames),
        "n_cells": int(target.shape[0]),
        "n_probes": int(probes.shape[0]),
        "probe_source": source,
    }


def held_out_indices(
    state: Any, max_frames: int | None = None, exclude: Sequence[int] = ()
) -> list[int]:
    """Tracked frames of a run that are not (current) keyframes, evenly thinned.

    A keyframe evicted during the run was supervised for a while but is no longer in
    the state: pass its frame index in ``exclude`` if it is known.

    Args:
        state: A :class:`ffframework.slam.state.SlamState` (``trajectory``,
            ``keyframe_list``).
        max_frames: Keep at most this many, evenly spread (None: all).
        exclude: Further frame indices to leave out.

    Returns:
        Sorted dataset frame indices.
    """
    idx, _, _ = state.trajectory()
    kf = {k.frame_index for k in state.keyframe_list()} | {int(i) for i in exclude}
    out = [int(i) for i in idx if int(i) not in kf]
    if max_frames is not None and len(out) > max_frames > 0:
        step = len(out) / max_frames
        out = [out[int(j * step)] for j in range(max_frames)]
    return out


def held_out_frame(
    frame: Any, features_for: Callable[[Tensor], Tensor], state: Any
) -> HeldOutFrame:
    """A :class:`HeldOutFrame` from a dataset frame re-read by index and the run's state.

    Args:
        frame: The :class:`~ffframework.interfaces.Frame` (``dataset[i]``).
        features_for: ``(H, W, 3)`` image -> ``(k, H', W')`` features (``system.features_for``).
        state: The run's state (its tracked pose of the frame is used).
    """
    idx, _, poses = state.trajectory()
    pose_of = dict(zip([int(i) for i in idx], poses, strict=True))
    if int(frame.index) not in pose_of:
        raise ValueError(f"fidelity: frame {frame.index} has no tracked pose")
    return HeldOutFrame(
        index=int(frame.index),
        features=features_for(frame.rgb),
        pose=pose_of[int(frame.index)],
        intrinsics=frame.intrinsics,
        depth=frame.depth,
    )


def click_features(state: Any) -> tuple[Tensor | None, Tensor | None]:
    """2D features of the run's active clicks, sampled in their keyframes' feature maps.

    Returns:
        ``((M, k) features, (M,) int64 classes)``, or ``(None, None)`` without clicks
        or keyframe features.
    """
    feats, classes = [], []
    for click, kf in state.active_clicks():
        feat = click_front_end_feature(click, kf)
        if feat is not None:
            feats.append(feat)
            classes.append(int(click.class_id))
    if not feats:
        return None, None
    return torch.stack(feats), torch.tensor(classes, dtype=torch.long)


def run_fidelity(
    system: Any,
    dataset: Any,
    *,
    max_frames: int = 10,
    n_probes: int = 8,
    seed: int = 0,
) -> dict[str, Any] | None:
    """:func:`feature_fidelity` of a finished run (``metrics.json``'s ``feature_fidelity``).

    Up to ``max_frames`` tracked non-keyframes, evenly spread over the run, are re-read
    from ``dataset`` and their features recomputed with the run's front-end. Such a frame
    was feature-supervised for at most one mapping round as the window's current frame
    (``mapper.iterations`` steps), against the hundreds of steps a keyframe gets, so
    the score measures how well the map reproduces views it hardly saw. The probes are
    the run's clicks when it has any (their features in the keyframes), else ``n_probes``
    held-out cells.

    Args:
        system: The run's :class:`~ffframework.slam.system.OnlineSystem`.
        dataset: The run's dataset (indexable by frame index).
        max_frames: Frames scored at most.
        n_probes: Probe cells without clicks.
        seed: Seed of the probe draw.

    Returns:
        The :func:`feature_fidelity` dict plus ``frames`` (their indices), or None when the
        run fuses no features, reads a live source or has no tracked non-keyframe.
    """
    if getattr(system, "frontend", None) is None or getattr(dataset, "live", False):
        return None  # no features fused, or a live stream whose frames cannot be re-read
    state = system.state
    idx = held_out_indices(state, max_frames=max_frames)
    if not idx:
        return None
    n_timed = len(system.timings["features"])
    try:
        frames = [held_out_frame(dataset[i], system.features_for, state) for i in idx]
    finally:
        del system.timings["features"][n_timed:]  # not part of the run's front-end rate
    feats, classes = click_features(state)
    report = feature_fidelity(
        state.scene,
        state.renderer,
        frames,
        state.near,
        state.far,
        click_feats=feats,
        click_classes=classes,
        n_probes=n_probes,
        seed=seed,
        ignore_border=tuple(getattr(system.frontend, "ignore_border", (0, 0))),
    )
    report["frames"] = idx
    return report
