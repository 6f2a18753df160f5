"""Mapping/tracking losses.

* :func:`geometric_loss`: iMAP's depth loss (Sucar et al., ICCV 2021, Eq. 5/6):
  ``L_g = 1/M sum |D - D^| / sqrt(D^_var)`` over pixels with valid depth; the
  variance ``D^_var = sum_i w_i (D^ - d_i)^2`` down-weights uncertain rays.
* :func:`feature_loss`: L2 between rendered and front-end features at sparse pixels
  (paper Sec. "Feature Extractors": "supervised with an L2 distance loss").
* :func:`semantic_loss`: cross-entropy on clicked / labelled pixels (SemanticNeRF-style).
* :func:`photometric_loss`: optional L1 colour loss (iMAP / iLabel colour baseline).
* :func:`normalised_depth_error`: ``|D - D^| / D``, iMAP's keyframe statistic.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F  # noqa: N812
from torch import Tensor

from ffframework.interfaces import RenderOutput


def _zero_like_graph(x: Tensor) -> Tensor:
    """A zero that is still connected to ``x``'s graph (so ``backward`` works on empty batches)."""
    return x.sum() * 0.0


def geometric_loss(
    render: RenderOutput,
    depth: Tensor,
    *,
    detach_var: bool = True,
    var_eps: float = 1e-4,
) -> Tensor:
    """IMAP geometric loss: mean over valid pixels of ``|D - D^| / sqrt(D^_var + eps)``.

    Args:
        render: Rendered rays (``depth``, ``depth_var``: ``(N,)``).
        depth: ``(N,)`` measured depth, metres (``<= 0`` or non-finite = invalid).
        detach_var: Treat the variance as a fixed per-ray weight (as NICE-SLAM's iMAP
            re-implementation does); otherwise the loss can shrink by inflating the variance.
        var_eps: Added to the variance (m^2; 1e-4 floors the std at 1 cm) so a sharp
            surface does not divide by zero.

    Returns:
        Scalar loss (0, still differentiable, when no pixel is valid).
    """
    if tuple(depth.shape) != tuple(render.depth.shape):
        raise ValueError(
            f"geometric_loss: depth {tuple(depth.shape)} does not match render "
            f"{tuple(render.depth.shape)}"
        )
    depth = depth.to(render.depth)
    valid = torch.isfinite(depth) & (depth > 0)
    if not bool(valid.any()):
        return _zero_like_graph(render.depth)
    var = render.depth_var.detach() if detach_var else render.depth_var
    err = (render.depth[valid] - depth[valid]).abs() / torch.sqrt(var[valid] + var_eps)
    return err.mean()


def feature_loss(pred: Tensor, target: Tensor, mask: Tensor | None = None) -> Tensor:
    """L2 feature loss between rendered and front-end features (paper Sec. 3.3).

    The mean over valid rows and channels of ``(pred - target)^2``; dividing by ``k``
    (mean over channels) keeps the scale independent of the front-end's feature size, so
    one loss weight works for k = 64 or 1536.

    Args:
        pred: ``(N, k)`` rendered features.
        target: ``(N, k)`` front-end features at the same pixels.
        mask: Optional ``(N,)`` bool, rows to use (e.g. outside the ignored border).

    Returns:
        Scalar loss (0, still differentiable, when no row is valid).
    """
    if pred.shape != target.shape or pred.ndim != 2:
        raise ValueError(
            f"feature_loss: pred {tuple(pred.shape)} and target {tuple(target.shape)} "
            "must both be (N, k)"
        )
    target = target.to(pred)
    if mask is not None:
        if tuple(mask.shape) != (pred.shape[0],):
            raise ValueError(
                f"feature_loss: mask must have shape ({pred.shape[0]},), got {tuple(mask.shape)}"
            )
        mask = mask.to(device=pred.device, dtype=torch.bool)
        if not bool(mask.any()):
            return _zero_like_graph(pred)
        pred, target = pred[mask], target[mask]
    return F.mse_loss(pred, target)


def semantic_loss(logits: Tensor, labels: Tensor, ignore_index: int = -1) -> Tensor:
    """Cross-entropy of rendered logits ``(N, C)`` against labels ``(N,)``, skipping ignored ones.

    Returns:
        Scalar loss (0, still differentiable, when every label is ignored).
    """
    if logits.ndim != 2 or tuple(labels.shape) != (logits.shape[0],):
        raise ValueError(
            f"semantic_loss: logits {tuple(logits.shape)} must be (N, C) and labels "
            f"{tuple(labels.shape)} (N,)"
        )
    labels = labels.to(device=logits.device, dtype=torch.long)
    valid = labels != ignore_index
    if not bool(valid.any()):
        return _zero_like_graph(logits)
    if int(labels[valid].max()) >= logits.shape[1] or int(labels[valid].min()) < 0:
        raise ValueError(
            f"semantic_loss: labels must lie in 0..{logits.shape[1] - 1} (or be {ignore_index}), "
            "got "
            f"{int(labels[valid].min())}..{int(labels[valid].max())}"
        )
    return F.cross_entropy(logits[valid], labels[valid])


def photometric_loss(pred: Tensor, target: Tensor) -> Tensor:
    """L1 colour loss, mean over rays and channels of ``|pred - target|`` for ``(N, 3)`` colours."""
    if pred.shape != target.shape or pred.shape[-1:] != (3,):
        raise ValueError(
            f"photometric_loss: pred {tuple(pred.shape)} and target {tuple(target.shape)} "
            "must be (N, 3)"
        )
    return (pred - target.to(pred)).abs().mean()


def normalised_depth_error(render: RenderOutput, depth: Tensor) -> Tensor:
    """IMAP's keyframe statistic ``|D - D^| / D`` per ray.

    Args:
        render: Rendered rays.
        depth: ``(N,)`` measured depth (``<= 0`` invalid).

    Returns:
        ``(N,)`` errors; NaN where the measured depth is invalid (filter with
        ``torch.isfinite`` or ``depth > 0`` before thresholding).
    """
    if tuple(depth.shape) != tuple(render.depth.shape):
        raise ValueError(
            f"normalised_depth_error: depth {tuple(depth.shape)} does not match render "
            f"{tuple(render.depth.shape)}"
        )
    depth = depth.to(render.depth)
    valid = torch.isfinite(depth) & (depth > 0)
    safe = torch.where(valid, depth, torch.ones_like(depth))
    err = (render.depth.detach() - depth).abs() / safe
    return torch.where(valid, err, torch.full_like(err, float("nan")))
