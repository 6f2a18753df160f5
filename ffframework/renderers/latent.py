"""Latent feature rendering (paper Sec. "Latent Feature Rendering", Eq. 2).

The scene network outputs an ``h``-dim latent ``f_i`` per sample; the renderer
blends it, ``F_r = sum_i w_i f_i`` (Eq. 1), and only then decodes each *ray* with
one linear layer ``G: R^h -> R^k``: ``F = G(F_r)`` (Eq. 2). The per-sample cost is
independent of ``k``; ``G`` costs ``2 h k`` FLOPs per ray instead of per sample.
``G`` is a parameter of the renderer and is optimised together with the scene.

``decoder_hidden > 0`` replaces the paper's single linear layer by a small MLP (an
ablation: a linear ``G`` confines the decoded features to an ``h``-dim affine subspace of
the ``k``-dim feature space): ``Linear(h, m) -> ReLU -> Linear(m, k)``, or with
``decoder_skip`` the paper's linear map plus a learnt correction,
``G(x) = W x + b + V relu(U x + c)`` with ``V = 0`` at the start (so the map starts as
the paper's). Either is still applied per ray, after blending, so the per-sample cost
stays independent of ``k``.
"""

from __future__ import annotations

from typing import Any

import torch
from torch import Tensor, nn

from ffframework.renderers.base import VolumeRenderer

__all__ = ["LatentRenderer", "SkipDecoder", "split_decoder"]


class SkipDecoder(nn.Module):
    """``G(x) = out([x, relu(hidden(x))])``: a linear map plus a zero-initialised MLP branch.

    Args:
        linear: The linear part ``W x + b`` (``nn.Linear(h, k)``), copied into ``out``.
        hidden_dim: ``m``, width of the branch.

    Attributes:
        hidden: ``nn.Linear(h, m)``.
        out: ``nn.Linear(h + m, k)``: its first ``h`` columns are ``W``, the rest start at 0.
    """

    def __init__(self, linear: nn.Linear, hidden_dim: int) -> None:
        super().__init__()
        h, k = linear.in_features, linear.out_features
        self.hidden = nn.Linear(h, hidden_dim)
        self.out = nn.Linear(h + hidden_dim, k)
        with torch.no_grad():
            self.out.weight.zero_()
            self.out.weight[:, :h].copy_(linear.weight)
            self.out.bias.copy_(linear.bias)

    def features(self, x: Tensor) -> Tensor:
        """``(N, h)`` -> ``(N, h + m)``: what ``out`` is applied to."""
        return torch.cat([x, torch.relu(self.hidden(x))], dim=-1)

    def forward(self, x: Tensor) -> Tensor:  # noqa: D102 - see class doc
        return self.out(self.features(x))


def split_decoder(g: nn.Module | None) -> tuple[Any, nn.Linear] | None:
    """``G`` as ``(prefix, last)`` with ``G(x) = last(prefix(x))`` and ``last`` linear.

    ``prefix`` is None for a linear ``G``. Readouts fold a cosine head through ``last``
    (:func:`ffframework.labels.segment.latent_classifier`). None for any other decoder.
    """
    if isinstance(g, nn.Linear):
        return None, g
    if isinstance(g, SkipDecoder):
        return g.features, g.out
    if isinstance(g, nn.Sequential) and len(g) > 1 and isinstance(g[-1], nn.Linear):
        return g[:-1], g[-1]
    return None


class LatentRenderer(VolumeRenderer):
    """Render the ``h``-dim latent, then decode it per ray with ``G`` (Eq. 2: ``Linear(h, k)``).

    Args:
        feature_dim: ``k``, decoded feature size (0 = geometry only, no ``G``).
        latent_dim: ``h``, size of the rendered latent.
        decoder_hidden: ``m``, width of a hidden layer of ``G`` (0 = one linear layer, the
            paper's Eq. 2).
        decoder_skip: With ``decoder_hidden > 0``: ``G`` is a :class:`SkipDecoder` (linear
            map plus MLP branch) instead of a plain two-layer MLP.
        **settings: ``n_coarse``, ``n_fine``, ``sampling``, ``last_delta``, ``depth_band``,
            ``seed``: see :class:`ffframework.renderers.base.VolumeRenderer` (defaults:
            :class:`ffframework.renderers.specs.RendererConfig`).

    Attributes:
        scene_feature_dim: ``h`` when ``k > 0`` (else 0): the scene's feature size.
        G: The decoder: ``nn.Linear(h, k)``; with ``decoder_hidden > 0`` an
            ``nn.Sequential`` of two linear layers or a :class:`SkipDecoder`; None when
            ``k == 0``.
    """

    def __init__(
        self,
        feature_dim: int,
        latent_dim: int,
        decoder_hidden: int = 0,
        decoder_skip: bool = False,
        **settings: Any,
    ) -> None:
        super().__init__(feature_dim, latent_dim, **settings)
        if self.feature_dim > 0 and self.latent_dim < 1:
            raise ValueError(f"LatentRenderer: feature_dim={feature_dim} needs latent_dim >= 1")
        if int(decoder_hidden) < 0:
            raise ValueError(f"LatentRenderer: decoder_hidden must be >= 0, got {decoder_hidden}")
        self.decoder_hidden = int(decoder_hidden)
        self.decoder_skip = bool(decoder_skip) and self.decoder_hidden > 0
        self.scene_feature_dim = self.latent_dim if self.feature_dim > 0 else 0
        self.G: nn.Module | None = None
        if self.feature_dim > 0:
            with torch.random.fork_rng(devices=[]):
                if self.seed is not None:
                    torch.manual_seed(int(self.seed))
                if self.decoder_skip:
                    # the linear part is drawn first: at the start G is the paper's Eq. 2
                    linear = nn.Linear(self.latent_dim, self.feature_dim)
                    self.G = SkipDecoder(linear, self.decoder_hidden)
                elif self.decoder_hidden:
                    self.G = nn.Sequential(
                        nn.Linear(self.latent_dim, self.decoder_hidden),
                        nn.ReLU(),
                        nn.Linear(self.decoder_hidden, self.feature_dim),
                    )
                else:
                    self.G = nn.Linear(self.latent_dim, self.feature_dim)

    def linear_decoder(self) -> tuple[Any, nn.Linear] | None:
        """``G`` split at its last linear layer (:func:`split_decoder`); None without ``G``."""
        return split_decoder(self.G)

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
