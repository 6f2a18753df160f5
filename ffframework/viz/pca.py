"""Deterministic PCA of feature images, for showing k-dimensional features as RGB.

The basis is fitted once (on a deterministic subsample) and reused, so the same
feature gets the same colour in every frame; signs are fixed so that refitting
on the same data never flips colours.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
from torch import Tensor

from ffframework.interfaces import check_shape


@dataclass(frozen=True)
class PCABasis:
    """A fitted 3-component projection with a robust per-channel range.

    Attributes:
        mean: ``(k,)`` feature mean.
        components: ``(k, 3)`` principal directions (columns), zero-padded when ``k < 3``.
        lo: ``(3,)`` low percentile of the projections (maps to 0).
        hi: ``(3,)`` high percentile of the projections (maps to 1).
    """

    mean: Tensor
    components: Tensor
    lo: Tensor
    hi: Tensor

    @property
    def feature_dim(self) -> int:
        """``k``, the feature size the basis applies to."""
        return int(self.mean.shape[0])


def _as_2d(features: Tensor | np.ndarray) -> Tensor:
    x = torch.as_tensor(features).detach().to("cpu", torch.float64)
    if x.ndim < 1:
        raise ValueError("pca: features must have a trailing feature dimension")
    return x.reshape(-1, x.shape[-1])


def fit_pca(
    features: Tensor | np.ndarray,
    *,
    max_samples: int = 8192,
    percentile: float = 1.0,
    seed: int = 0,
) -> PCABasis:
    """Fit a 3-component PCA to feature vectors.

    Args:
        features: ``(..., k)`` features (rows with NaN/inf are dropped).
        max_samples: Fit on at most this many rows, drawn with ``seed``.
        percentile: Projections are scaled so the ``percentile`` .. ``100 - percentile``
            range spans ``[0, 1]``.
        seed: Seed of the subsample.

    Returns:
        The basis. Each component's largest-magnitude entry is positive (sign fix).

    Raises:
        ValueError: No finite feature rows.
    """
    x = _as_2d(features)
    x = x[torch.isfinite(x).all(dim=1)]
    if x.shape[0] == 0:
        raise ValueError("pca: no finite feature vectors to fit")
    k = x.shape[1]
    if x.shape[0] > max_samples:
        gen = torch.Generator().manual_seed(seed)
        x = x[torch.randperm(x.shape[0], generator=gen)[:max_samples]]
    mean = x.mean(dim=0)
    xc = x - mean
    cov = xc.T @ xc / max(x.shape[0] - 1, 1)
    evals, evecs = torch.linalg.eigh(cov)  # ascending
    order = torch.argsort(evals, descending=True, stable=True)[: min(3, k)]
    comps = evecs[:, order]
    idx = comps.abs().argmax(dim=0)
    signs = torch.sign(comps[idx, torch.arange(comps.shape[1])])
    comps = comps * torch.where(signs == 0, torch.ones_like(signs), signs)
    if comps.shape[1] < 3:
        comps = torch.cat([comps, comps.new_zeros(k, 3 - comps.shape[1])], dim=1)
    proj = xc @ comps
    q = torch.tensor([percentile / 100.0, 1.0 - percentile / 100.0], dtype=proj.dtype)
    lo_hi = torch.quantile(proj, q, dim=0)
    return PCABasis(mean.float(), comps.float(), lo_hi[0].float(), lo_hi[1].float())


def apply_pca(features: Tensor | np.ndarray, basis: PCABasis) -> Tensor:
    """Project features onto ``basis`` and scale to ``[0, 1]``.

    Args:
        features: ``(..., k)`` with ``k == basis.feature_dim``.
        basis: A fitted basis.

    Returns:
        ``(..., 3)`` float32 in ``[0, 1]`` (non-finite inputs give 0).
    """
    x = torch.as_tensor(features).detach().to("cpu", torch.float32)
    if x.shape[-1] != basis.feature_dim:
        raise ValueError(
            f"pca: features have {x.shape[-1]} channels but the basis was fitted on "
            f"{basis.feature_dim}"
        )
    proj = (x - basis.mean) @ basis.components
    span = torch.clamp(basis.hi - basis.lo, min=1e-8)
    out = ((proj - basis.lo) / span).clamp(0.0, 1.0)
    return torch.nan_to_num(out, nan=0.0, posinf=0.0, neginf=0.0)


def pca_image(
    feature: Tensor | np.ndarray,
    basis: PCABasis | None = None,
    mask: Tensor | np.ndarray | None = None,
    seed: int = 0,
) -> tuple[np.ndarray, PCABasis]:
    """An RGB picture of a ``(H, W, k)`` feature image.

    Args:
        feature: ``(H, W, k)`` features.
        basis: Basis to reuse (fitted on this image when None or when ``k`` changed).
        mask: Optional ``(H, W)`` bool, pixels to show (others black, not used to fit).
        seed: Seed of the fitting subsample.

    Returns:
        ``(H, W, 3)`` uint8 image and the basis used.
    """
    f = torch.as_tensor(feature).detach().to("cpu", torch.float32)
    check_shape(f, ("H", "W", "k"), "pca_image: feature")
    m = None if mask is None else torch.as_tensor(mask, dtype=torch.bool).cpu()
    if m is not None:
        check_shape(m, tuple(f.shape[:2]), "pca_image: mask")
    if basis is None or basis.feature_dim != f.shape[-1]:
        basis = fit_pca(f[m] if m is not None and bool(m.any()) else f, seed=seed)
    rgb = apply_pca(f, basis)
    if m is not None:
        rgb = rgb * m[..., None]
    return (rgb.numpy() * 255.0 + 0.5).astype(np.uint8), basis
