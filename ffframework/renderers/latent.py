"""Latent feature rendering (paper Sec. "Latent Feature Rendering", Eq. 2).

The scene network outputs an ``h``-dim latent ``f_i`` per sample; the renderer
blends it, ``F_r = sum_i w_i f_i`` (Eq. 1), and only then decodes each *ray* with
one linear layer ``G: R^h -> R^k``: ``F = G(F_r)`` (Eq. 2). The per-sample cost is
independent of ``k``; ``G`` costs ``2 h k`` FLOPs per ray instead of per sample.
``G`` is a parameter of the renderer and is optimised together with the scene.
"""

from __future__ import annotations

from typing import Any

import torch
from torch import Tensor, nn

from ffframework.renderers.base import VolumeRenderer

__all__ = ["LatentRenderer"]


class LatentRenderer(VolumeRenderer):
    """Render the ``h``-dim latent, then decode it per ray with ``G`` (Eq. 2: ``Linear(h, k)``).

    Args:
        feature_dim: ``k``, decoded feature size (0 = geometry only, no ``G``).
        latent_dim: ``h``, size of the rendered latent.
        **settings: ``n_coarse``, ``n_fine``, ``sampling``, ``depth_band``, ``seed``: see
            :class:`ffframework.renderers.base.VolumeRenderer` (defaults:
            :class:`ffframework.renderers.specs.RendererConfig`).

    Attributes:
        scene_feature_dim: ``h`` when ``k > 0`` (else 0): the scene's feature size.
        G: The decoder ``nn.Linear(h, k)``; None when ``k == 0``.
    """

    def __init__(self, feature_dim: int, latent_dim: int, **settings: Any) -> None:
        super().__init__(feature_dim, latent_dim, **settings)
        if self.feature_dim > 0 and self.latent_dim < 1:
            raise ValueError(f"LatentRenderer: feature_dim={feature_dim} needs latent_dim >= 1")
        self.scene_feature_dim = self.latent_dim if self.feature_dim > 0 else 0
        self.G: nn.Linear | None = None
        if self.feature_dim > 0:
            with torch.random.fork_rng(devices=[]):
                if self.seed is not None:
                    torch.manual_seed(int(self.seed))
                self.G = nn.Linear(self.latent_dim, self.feature_dim)

    def linear_decoder(self) -> tuple[None, nn.Linear] | None:
        """``(None, G)``: ``G`` is one linear layer (paper Eq. 2); None without ``G``."""
        return None if self.G is None else (None, self.G)

    def decode(self, latent: Tensor) -> Tensor:
        """``G(F_r)``: ``(N, h)`` rendered latent to ``(N, k)`` features (paper Eq. 2)."""
        if self.G is None:
            raise RuntimeError("LatentRenderer: feature_dim=0 has no decoder G")
        if latent.shape[-1] != self.latent_dim:
            raise ValueError(
                f"LatentRenderer: scene latent has size {latent.shape[-1]}, expected latent_dim="
                f"{self.latent_dim}; build the scene with feature_dim=renderer.scene_feature_dim"
            )
        return self.G(latent)
