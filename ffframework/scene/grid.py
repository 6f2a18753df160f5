"""A map with local capacity: a multi-resolution hash grid and a tiny decoder.

The iMAP MLP (:mod:`ffframework.scene.imap_mlp`) stores the whole scene in the weights of
one global network: every update moves every point. Here, as in Instant-NGP (Mueller et
al., SIGGRAPH 2022, Sec. 3), Co-SLAM (Wang et al., CVPR 2023, Sec. 3.1) and ESLAM (Johari
et al., CVPR 2023, Sec. 3.1), the field lives in a multi-resolution feature grid: a point
reads the trilinear interpolation of its surrounding vertices' features at ``L`` levels
(:class:`ffframework.encoders.hash_grid.HashGridEncoder`), so a ray's gradient only
touches the vertices around its samples, and a small decoder turns those features into

* ``density``: ReLU of a linear head (as the MLP's);
* ``latent``: the per-point feature the renderer blends (``h``-dim for latent
  rendering, then decoded per ray by the renderer's ``G``: paper Eq. 2 unchanged);
  with ``feature_dim == hidden_dim`` the decoder's last hidden activation itself (a
  linear head before the linear ``G`` would add nothing, see the MLP's module doc);
* ``semantics``: logits of the classes defined so far, from pre-allocated rows, so a
  new class never replaces a parameter;
* ``colour``: optional sigmoid RGB.

The decoder is ``num_layers`` (1 or 2) hidden layers of width ``hidden_dim`` (<= 64):
the capacity is in the grid. The grid has its own learning rate
(:meth:`GridField.param_groups`: ``grid_lr_scale`` times the mapper's), as grids are
trained faster than the decoder in the references.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F  # noqa: N812
from torch import Tensor, nn

from ffframework.encoders.hash_grid import HashGridEncoder
from ffframework.interfaces import FieldOutput, SceneNetwork
from ffframework.scene.field_heads import FieldHeads
from ffframework.scene.specs import GridFieldConfig

#: The grid scene's defaults, stated once (the option's config dataclass).
_DEFAULTS = GridFieldConfig()

#: Widest decoder layer the grid scene takes (the capacity belongs in the grid).
MAX_DECODER_WIDTH = 64


class GridField(FieldHeads, SceneNetwork):
    """Hash-grid field ``p -> (rho, f, s[, c])`` with a tiny decoder (see module doc).

    Args:
        feature_dim: ``F``, size of the per-point feature (``renderer.scene_feature_dim``:
            ``h`` for latent rendering, ``k`` for naive rendering, 0 for none).
        latent_dim: ``h`` of latent rendering (read by :func:`ffframework.assembly.latent_dim_of`
            to size the renderer; the network itself outputs ``feature_dim``).
        hidden_dim: Width of the decoder's hidden layers (at most 64).
        num_layers: Hidden layers of the decoder (1 or 2).
        scale: Points are multiplied by it; the grid covers ``|p_i| <= 1 / scale`` metres.
        num_levels: Grid levels ``L``.
        features_per_level: Features per vertex and level.
        log2_hashmap_size: ``log2`` of the vertices stored per level (finer levels hash).
        base_resolution: Cells across the grid at the coarsest level.
        max_resolution: Cells across the grid at the finest level.
        init_std: Grid features start uniform in ``[-init_std, init_std]``.
        grid_lr_scale: The grid's learning rate over the decoder's.
        num_classes: Semantic classes at construction (clicks add them).
        max_classes: Capacity of the semantic head.
        colour: Add the colour head.
        seed: Seed of the initialisation (the global RNG is left untouched).

    Example:
        >>> net = GridField(feature_dim=16, hidden_dim=16, num_levels=2, log2_hashmap_size=8)
        >>> out = net(torch.zeros(4, 5, 3))
        >>> out.density.shape, out.latent.shape
        (torch.Size([4, 5]), torch.Size([4, 5, 16]))
    """

    heads_name = "grid"

    #: The grid is the encoding: :func:`ffframework.assembly.build_map` builds no encoder.
    takes_encoder = False
    #: Renderers may call ``forward(points, with_latent=False)`` to skip the feature head.
    accepts_with_latent = True

    def __init__(
        self,
        feature_dim: int,
        latent_dim: int = _DEFAULTS.latent_dim,
        hidden_dim: int = _DEFAULTS.hidden_dim,
        num_layers: int = _DEFAULTS.num_layers,
        scale: float = _DEFAULTS.scale,
        num_levels: int = _DEFAULTS.num_levels,
        features_per_level: int = _DEFAULTS.features_per_level,
        log2_hashmap_size: int = _DEFAULTS.log2_hashmap_size,
        base_resolution: int = _DEFAULTS.base_resolution,
        max_resolution: int = _DEFAULTS.max_resolution,
        init_std: float = _DEFAULTS.init_std,
        grid_lr_scale: float = _DEFAULTS.grid_lr_scale,
        num_classes: int = _DEFAULTS.num_classes,
        max_classes: int = _DEFAULTS.max_classes,
        colour: bool = _DEFAULTS.colour,
        seed: int | None = _DEFAULTS.seed,
    ) -> None:
        super().__init__()
        _check(feature_dim, latent_dim, hidden_dim, num_layers, grid_lr_scale)
        if not 0 <= num_classes <= max_classes:
            raise ValueError(
                f"grid: num_classes={num_classes} must lie in 0..max_classes={max_classes}"
            )
        self.latent_dim = int(feature_dim)
        self.rendered_latent_dim = int(latent_dim)
        self.hidden_dim = int(hidden_dim)
        self.num_classes = int(num_classes)
        self.max_classes = int(max_classes)
        self.has_colour = bool(colour)
        self.grid_lr_scale = float(grid_lr_scale)
        seed_value = 0 if seed is None else int(seed)
        self.grid = HashGridEncoder(
            scale=scale,
            num_levels=num_levels,
            features_per_level=features_per_level,
            log2_hashmap_size=log2_hashmap_size,
            base_resolution=base_resolution,
            max_resolution=max_resolution,
            init_std=init_std,
            seed=seed_value,
        )
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(seed_value)
            dims = [int(self.grid.out_dim)] + [self.hidden_dim] * int(num_layers)
            self.layers = nn.ModuleList(
                nn.Linear(a, b) for a, b in zip(dims[:-1], dims[1:], strict=True)
            )
            self._build_heads(self.hidden_dim)
            # At the start the grid's features are near zero, so every point reads the same
            # decoder output: a density bias of 1 makes that a thin fog (1 per metre) rather
            # than, with one unlucky draw, zero everywhere (a dead ReLU, no gradient at all).
            with torch.no_grad():
                self.head.bias[0] = 1.0

    # ------------------------------------------------------------------ forward

    def decoder_input(self, points: Tensor) -> Tensor:
        """Grid features ``(M, L * F_l)`` of ``(..., 3)`` points, flattened."""
        if points.ndim < 1 or points.shape[-1] != 3:
            raise ValueError(f"grid: points must have shape (..., 3), got {tuple(points.shape)}")
        return self.grid(points.reshape(-1, 3))

    def forward(self, points: Tensor, *, with_latent: bool = True) -> FieldOutput:
        """Evaluate the field at ``(..., 3)`` world points.

        Args:
            points: ``(..., 3)`` points, metres.
            with_latent: Compute the feature head (False skips it, e.g. for tracking).

        Returns:
            :class:`FieldOutput` with ``density (...)``, ``latent (..., F)`` or None,
            ``semantics (..., C)`` or None, ``colour (..., 3)`` or None.
        """
        lead = points.shape[:-1]
        x = self.decoder_input(points)
        for layer in self.layers:
            x = F.relu(layer(x))
        return self._field_output(x.reshape(*lead, -1), with_latent)

    # ------------------------------------------------------------------ training

    def param_groups(self, lr: float) -> list[dict]:
        """The grid at ``grid_lr_scale * lr``, the decoder and heads at ``lr``."""
        grid = [p for p in self.grid.parameters() if p.requires_grad]
        ids = {id(p) for p in grid}
        rest = [p for p in self.parameters() if p.requires_grad and id(p) not in ids]
        return [
            {"params": grid, "lr": float(lr) * self.grid_lr_scale, "name": "grid"},
            {"params": rest, "lr": float(lr), "name": "decoder"},
        ]

    def extra_repr(self) -> str:  # noqa: D102 - nn.Module hook
        return (
            f"latent_dim={self.latent_dim}, num_classes={self.num_classes}/{self.max_classes}, "
            f"grid_values={self.grid.table.numel()}, grid_lr_scale={self.grid_lr_scale}"
        )


def _check(
    feature_dim: int, latent_dim: int, hidden_dim: int, num_layers: int, grid_lr_scale: float
) -> None:
    """Clear errors for the decoder's sizes."""
    if feature_dim < 0 or latent_dim < 1:
        raise ValueError(
            f"grid: need feature_dim >= 0 and latent_dim >= 1, got {feature_dim}, {latent_dim}"
        )
    if not 1 <= hidden_dim <= MAX_DECODER_WIDTH:
        raise ValueError(
            f"grid: hidden_dim must lie in 1..{MAX_DECODER_WIDTH} (a tiny decoder: the "
            f"capacity is in the grid), got {hidden_dim}; `ffusion run` sizes the MLP at 128, "
            "so run the grid with preset=grid (or scene.hidden_dim=64)"
        )
    if num_layers not in (1, 2):
        raise ValueError(f"grid: num_layers must be 1 or 2, got {num_layers}")
    if not grid_lr_scale > 0:
        raise ValueError(f"grid: grid_lr_scale must be positive, got {grid_lr_scale}")
