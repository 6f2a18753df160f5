"""The output heads every built-in scene network shares (paper Sec. III-A: ``(rho, f, s)``).

One fused linear layer on the network's last hidden activation ``x`` gives
``[density (1) | linear latent (F or 0) | colour (3 or 0)]``, and the semantic logits
come from pre-allocated rows (``max_classes``) of which the first ``num_classes`` are
active, so a new class never replaces a parameter. All of them are one matmul per
point. With ``feature_dim == hidden_dim`` the latent is ``x`` itself (a linear head in
front of the renderer's linear ``G`` would add nothing).

A mixin, not a submodule, so the parameters keep their names in saved maps
(``head.weight``, ``sem_weight``, ``sem_bias``).
"""

from __future__ import annotations

import torch
import torch.nn.functional as F  # noqa: N812
from torch import Tensor, nn

from ffframework.interfaces import FieldOutput


class FieldHeads:
    """Density, latent, colour and semantic heads of a :class:`SceneNetwork` (a mixin).

    The network sets ``num_classes``, ``max_classes``, ``latent_dim`` and
    ``has_colour`` and calls :meth:`_build_heads` (inside its seeded initialisation);
    its ``forward`` ends with :meth:`_field_output`.
    """

    #: Name in error messages (the option's name).
    heads_name: str = "scene"

    num_classes: int
    max_classes: int
    latent_dim: int
    has_colour: bool
    head: nn.Linear
    sem_weight: nn.Parameter
    sem_bias: nn.Parameter

    def _build_heads(self, width: int) -> None:
        """Create the fused head and the semantic rows on a ``width``-wide activation."""
        self.identity_latent = self.latent_dim > 0 and self.latent_dim == width
        self._n_latent_rows = 0 if self.identity_latent else self.latent_dim
        self.head = nn.Linear(width, 1 + self._n_latent_rows + (3 if self.has_colour else 0))
        sem = nn.Linear(width, self.max_classes) if self.max_classes else None
        self.sem_weight = nn.Parameter(
            sem.weight.detach().clone() if sem else torch.zeros(0, width)
        )
        self.sem_bias = nn.Parameter(sem.bias.detach().clone() if sem else torch.zeros(0))

    def _field_output(self, x: Tensor, with_latent: bool) -> FieldOutput:
        """The field at the points whose last hidden activation is ``x (..., width)``."""
        c = self.num_classes
        n_lat = self._n_latent_rows if with_latent else 0
        w, b = self.head.weight, self.head.bias
        if n_lat == 0 and self._n_latent_rows:  # drop the linear latent rows
            w = torch.cat([w[:1], w[1 + self._n_latent_rows :]], dim=0)
            b = torch.cat([b[:1], b[1 + self._n_latent_rows :]], dim=0)
        if c:
            w = torch.cat([w, self.sem_weight[:c]], dim=0)
            b = torch.cat([b, self.sem_bias[:c]], dim=0)
        out = F.linear(x, w, b)  # every head in one matmul
        density = F.relu(out[..., 0])
        col = 1 + n_lat
        latent = None
        if with_latent and self.latent_dim:
            latent = x if self.identity_latent else out[..., 1:col]
        colour = None
        if self.has_colour:
            colour = torch.sigmoid(out[..., col : col + 3])
            col += 3
        semantics = out[..., col : col + c] if c else None
        return FieldOutput(density=density, latent=latent, semantics=semantics, colour=colour)

    def add_class(self) -> int:
        """Activate one more semantic logit; existing logits are unchanged.

        Returns:
            The new class index.

        Raises:
            RuntimeError: The head is full (``max_classes`` reached).
        """
        if self.num_classes >= self.max_classes:
            raise RuntimeError(
                f"{self.heads_name}: semantic head is full ({self.max_classes} classes); "
                "build the scene with a larger max_classes"
            )
        self.num_classes += 1
        return self.num_classes - 1

    def semantic_parameters(self) -> list[nn.Parameter]:
        """``sem_weight`` and ``sem_bias``: the semantic head ``ffusion label`` trains."""
        return [self.sem_weight, self.sem_bias]

    def param_count(self) -> int:
        """Number of parameters (reserved semantic rows included)."""
        return sum(p.numel() for p in self.parameters())  # type: ignore[attr-defined]

    def param_bytes(self) -> int:
        """Bytes of all parameters."""
        return sum(
            p.numel() * p.element_size()
            for p in self.parameters()  # type: ignore[attr-defined]
        )
