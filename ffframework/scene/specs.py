"""Plugin specs of the built-in scene options (no torch import)."""

from dataclasses import dataclass, field

from ffframework.plugins.spec import PluginSpec


@dataclass
class ImapMLPConfig:
    """Config of :class:`ffframework.scene.imap_mlp.ImapMLP`.

    ``encoder`` and ``feature_dim`` are passed at build time (``assembly.py``).

    Attributes:
        hidden_dim: Hidden width ``h`` (paper: 256).
        num_layers: Hidden layers (iMAP: 4).
        skip_layers: Hidden layers whose input also gets the encoding (iMAP: [2]).
        num_classes: Semantic classes at start (clicks add more).
        max_classes: Capacity of the semantic head.
        colour: Add the colour head (iLabel-style baseline).
        seed: Weight-initialisation seed.
    """

    _target_: str = "ffframework.scene.imap_mlp.ImapMLP"
    hidden_dim: int = 256
    num_layers: int = 4
    skip_layers: list[int] = field(default_factory=lambda: [2])
    num_classes: int = 0
    max_classes: int = 64
    colour: bool = False
    seed: int = 0


SPECS: list[PluginSpec] = [
    PluginSpec(
        "scene",
        "imap_mlp",
        ImapMLPConfig,
        "iMAP MLP (h=256, 4 layers, skip) with density, latent, growing semantic and colour heads",
        smoke_overrides={"hidden_dim": 16, "num_layers": 2, "skip_layers": [1], "max_classes": 4},
    ),
]
