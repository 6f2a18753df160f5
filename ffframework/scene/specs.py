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


@dataclass
class GridFieldConfig:
    """Config of :class:`ffframework.scene.grid.GridField` (a hash grid and a tiny decoder).

    ``feature_dim`` is passed at build time (``assembly.py``); no encoder is built (the
    grid is the encoding). The grid covers ``|p_i| <= 1 / scale`` metres.

    Attributes:
        latent_dim: ``h``, the latent the renderer blends (the decoder's width by default,
            so the latent is its last hidden activation).
        hidden_dim: Decoder width (at most 64).
        num_layers: Decoder hidden layers (1 or 2).
        scale: Points are multiplied by it (1/4: a +-4 m room fits the grid).
        num_levels: Grid levels.
        features_per_level: Features per vertex and level.
        log2_hashmap_size: ``log2`` of the vertices stored per level.
        base_resolution: Cells across the grid at the coarsest level.
        max_resolution: Cells across the grid at the finest level (512 over 8 m: 1.6 cm).
        init_std: Half-width of the uniform initialisation of the grid features.
        grid_lr_scale: The grid's learning rate over the mapper's ``lr``.
        num_classes: Semantic classes at start (clicks add more).
        max_classes: Capacity of the semantic head.
        colour: Add the colour head.
        seed: Initialisation seed.
    """

    _target_: str = "ffframework.scene.grid.GridField"
    latent_dim: int = 64
    hidden_dim: int = 64
    num_layers: int = 1
    scale: float = 0.25
    num_levels: int = 12
    features_per_level: int = 2
    log2_hashmap_size: int = 15
    base_resolution: int = 16
    max_resolution: int = 512
    init_std: float = 1e-4
    grid_lr_scale: float = 4.0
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
    PluginSpec(
        "scene",
        "grid",
        GridFieldConfig,
        "multi-resolution hash grid (Instant-NGP) with a tiny decoder: a map with local capacity",
        smoke_overrides={
            "latent_dim": 8,
            "hidden_dim": 8,
            "num_levels": 2,
            "log2_hashmap_size": 8,
            "max_resolution": 32,
            "max_classes": 4,
        },
    ),
]
