"""iMAP-style scene MLP with density, latent-feature, semantic and colour heads.

Paper, Sec. "Scene Network": a NeRF-style MLP ``M_theta`` with hidden width
``h = 256`` maps an (encoded) 3D point to ``(rho, f, s)``: volume density, a
feature vector and semantic logits. Following iMAP (Sucar et al., ICCV 2021,
Sec. 3.1) the trunk has 4 hidden layers of width 256 with one skip connection
that concatenates the positional encoding to the second hidden activation; the
heads are linear layers on the last hidden activation (all heads evaluated in
one fused matmul).

* ``latent``: the per-point feature ``f``. With ``feature_dim == hidden_dim``
  (latent rendering, ``h``-dim) the last hidden activation itself is ``f``: a linear
  head followed by the renderer's linear ``G`` would compose into one linear map anyway
  (``sum_i w_i (A a_i + c) = A sum_i w_i a_i + c sum_i w_i``), so it would add cost and
  no expressiveness; any other ``feature_dim`` (e.g. ``k`` for naive rendering) gets a
  linear head.
* ``density``: ReLU of a linear head (iMAP / NeRF).
* ``semantics``: logits of the classes defined so far. Their rows live in a
  pre-allocated ``(max_classes, h)`` parameter of which the first ``num_classes``
  rows are used, so :meth:`ImapMLP.add_class` never replaces a parameter: an
  optimiser built before the click keeps training the head, and existing logits
  stay bit-identical.
* ``colour``: optional sigmoid RGB head (the iLabel-style colour baseline).
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
import torch.nn.functional as F  # noqa: N812
from torch import Tensor, nn

from ffframework.interfaces import Encoder, FieldOutput, SceneNetwork
from ffframework.scene.field_heads import FieldHeads
from ffframework.scene.specs import ImapMLPConfig

#: The scene settings' defaults, stated once (the option's config dataclass).
_DEFAULTS = ImapMLPConfig()


class ImapMLP(FieldHeads, SceneNetwork):
    """The map MLP ``M_theta: p -> (rho, f, s[, c])``.

    Args:
        encoder: Positional encoding applied to the points (built-time argument).
        feature_dim: ``F``, size of the per-point feature (``renderer.scene_feature_dim``:
            ``h`` for latent rendering, ``k`` for naive rendering, 0 for none).
        hidden_dim: Hidden width (paper: 256).
        num_layers: Hidden layers of the trunk (iMAP: 4).
        skip_layers: Indices (0-based, ``1 .. num_layers-1``) of hidden layers whose input is
            the previous activation concatenated with the encoding (iMAP: ``(2,)``, i.e. the
            encoding joins the second activation).
        num_classes: Semantic classes at construction (usually 0; clicks add them).
        max_classes: Capacity of the semantic head (rows pre-allocated).
        colour: Add the colour head.
        seed: Seed of the weight initialisation (the global RNG is left untouched).

    The defaults are :class:`ffframework.scene.specs.ImapMLPConfig`'s.

    Example:
        >>> from ffframework.encoders.fourier import FourierEncoder
        >>> net = ImapMLP(FourierEncoder(num_freqs=2), feature_dim=8, hidden_dim=32)
        >>> out = net(torch.zeros(4, 5, 3))
        >>> out.density.shape, out.latent.shape, out.semantics
        (torch.Size([4, 5]), torch.Size([4, 5, 8]), None)
    """

    heads_name = "imap_mlp"

    #: Renderers may call ``forward(points, with_latent=False)`` to skip the feature head.
    accepts_with_latent = True

    def __init__(
        self,
        encoder: Encoder,
        feature_dim: int,
        hidden_dim: int = _DEFAULTS.hidden_dim,
        num_layers: int = _DEFAULTS.num_layers,
        skip_layers: Sequence[int] = tuple(_DEFAULTS.skip_layers),
        num_classes: int = _DEFAULTS.num_classes,
        max_classes: int = _DEFAULTS.max_classes,
        colour: bool = _DEFAULTS.colour,
        seed: int | None = _DEFAULTS.seed,
    ) -> None:
        super().__init__()
        if not isinstance(encoder, nn.Module) or not hasattr(encoder, "out_dim"):
            raise TypeError(
                f"imap_mlp: encoder must be an Encoder module with out_dim, got {type(encoder)!r}"
            )
        if feature_dim < 0 or hidden_dim < 1 or num_layers < 1:
            raise ValueError(
                f"imap_mlp: need feature_dim >= 0, hidden_dim >= 1, num_layers >= 1; got "
                f"{feature_dim}, {hidden_dim}, {num_layers}"
            )
        skips = tuple(int(s) for s in skip_layers)
        if any(not 1 <= s < num_layers for s in skips):
            raise ValueError(f"imap_mlp: skip_layers {list(skips)} must lie in 1..{num_layers - 1}")
        if not 0 <= num_classes <= max_classes:
            raise ValueError(
                f"imap_mlp: num_classes={num_classes} must lie in 0..max_classes={max_classes}"
            )
        self.encoder = encoder
        self.hidden_dim = int(hidden_dim)
        self.latent_dim = int(feature_dim)
        self.num_classes = int(num_classes)
        self.max_classes = int(max_classes)
        self.skip_layers = skips
        self.has_colour = bool(colour)
        enc_dim = int(encoder.out_dim)
        fork = torch.random.fork_rng(devices=[]) if seed is not None else _NullContext()
        with fork:
            if seed is not None:
                torch.manual_seed(int(seed))
            self.layers = nn.ModuleList(
                nn.Linear(
                    enc_dim if i == 0 else hidden_dim + (enc_dim if i in skips else 0), hidden_dim
                )
                for i in range(num_layers)
            )
            self._build_heads(self.hidden_dim)

    # ------------------------------------------------------------------ forward

    def trunk(self, points: Tensor) -> Tensor:
        """Last hidden activation ``(..., hidden_dim)`` at ``(..., 3)`` points.

        Equivalent to ``x = relu(L_i([x, enc]))`` at skip layers, but the weight is
        split into its ``x`` and ``enc`` columns so no ``[x, enc]`` concatenation is
        materialised (fewer copies, and no gradient with respect to a constant
        encoding is formed).
        """
        if points.ndim < 1 or points.shape[-1] != 3:
            raise ValueError(
                f"imap_mlp: points must have shape (..., 3), got {tuple(points.shape)}"
            )
        lead = points.shape[:-1]
        enc = self.encoder(points.reshape(-1, 3))  # (M, D)
        h = self.hidden_dim
        x = F.relu(self.layers[0](enc), inplace=True)
        for i, layer in enumerate(self.layers):
            if i == 0:
                continue
            if i in self.skip_layers:
                # L_i([x, enc]) = W_x x + W_e enc + b, without materialising [x, enc]
                skip = F.linear(enc, layer.weight[:, h:], layer.bias)
                x = F.relu(torch.addmm(skip, x, layer.weight[:, :h].T), inplace=True)
            else:
                x = F.relu(layer(x), inplace=True)
        return x.reshape(*lead, h)

    def forward(self, points: Tensor, *, with_latent: bool = True) -> FieldOutput:
        """Evaluate the field at ``(..., 3)`` world points.

        Args:
            points: ``(..., 3)`` points, metres.
            with_latent: Compute the feature head (False skips it, e.g. for tracking).

        Returns:
            :class:`FieldOutput` with ``density (...)``, ``latent (..., F)`` or None,
            ``semantics (..., C)`` or None, ``colour (..., 3)`` or None.
        """
        return self._field_output(self.trunk(points), with_latent)

    # ------------------------------------------------------------------ size

    def matmul_flops_per_point(self, with_latent: bool = True) -> int:
        """Multiply-add FLOPs (``2 * in * out`` per linear layer) of one forward point.

        Counts the trunk and heads (encoder projections excluded); used by the render benchmark.
        """
        flops = sum(2 * layer.in_features * layer.out_features for layer in self.layers)
        n_out = 1 + (self._n_latent_rows if with_latent else 0) + (3 if self.has_colour else 0)
        n_out += self.num_classes
        return flops + 2 * self.hidden_dim * n_out

    def extra_repr(self) -> str:  # noqa: D102 - nn.Module hook
        return (
            f"latent_dim={self.latent_dim}, num_classes={self.num_classes}/{self.max_classes}, "
            f"identity_latent={self.identity_latent}, colour={self.has_colour}"
        )


class _NullContext:
    def __enter__(self) -> None:
        return None

    def __exit__(self, *exc: object) -> None:
        return None
