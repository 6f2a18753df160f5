"""Naive feature rendering: the MLP outputs ``k``-dim features at every sample.

``F = sum_i w_i f_i`` with ``f_i in R^k`` (paper Eq. 1 applied directly to the
target features), the baseline the paper's latent rendering replaces: its
per-sample cost and memory grow with ``k`` (Sec. "Latent Feature Rendering").
"""

from __future__ import annotations

from typing import Any

from torch import Tensor

from ffframework.renderers.base import VolumeRenderer


class NaiveRenderer(VolumeRenderer):
    """Blend ``k``-dim per-sample features; no decoder.

    Args:
        feature_dim: ``k`` (the scene outputs ``k``-dim features; 0 = geometry only).
        latent_dim: Ignored (accepted so both renderers share one build contract).
        **settings: ``n_coarse``, ``n_fine``, ``sampling``, ``depth_band``, ``seed``: see
            :class:`ffframework.renderers.base.VolumeRenderer` (defaults:
            :class:`ffframework.renderers.specs.RendererConfig`).

    Attributes:
        scene_feature_dim: ``k``.
    """

    def __init__(
        self,
        feature_dim: int,
        latent_dim: int = 0,
        **settings: Any,
    ) -> None:
        super().__init__(feature_dim, latent_dim, **settings)
        self.scene_feature_dim = self.feature_dim

    def decode(self, latent: Tensor) -> Tensor:
        """Identity: the blended per-sample features already are the ``k``-dim features."""
        if latent.shape[-1] != self.feature_dim:
            raise ValueError(
                f"NaiveRenderer: scene features have size {latent.shape[-1]}, expected feature_dim="
                f"{self.feature_dim}; build the scene with feature_dim=renderer.scene_feature_dim"
            )
        return latent
