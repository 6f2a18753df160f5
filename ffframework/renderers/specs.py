"""Plugin specs of the built-in renderer options (no torch import)."""

from dataclasses import dataclass

from ffframework.plugins.spec import PluginSpec


@dataclass
class RendererConfig:
    """Settings every built-in renderer takes (:class:`ffframework.renderers.base.Renderer`).

    The defaults live here once; each option below only names its ``_target_``. Field
    order is kept by the subclasses (a redefined field stays in its place), so
    ``_target_`` leads the composed config.

    Attributes:
        n_coarse: Stratified samples per ray (iMAP: 32).
        n_fine: Extra samples per ray (iMAP: 12).
        sampling: ``hierarchical`` | ``stratified`` | ``depth_guided``.
        last_delta: ``inf`` (open last interval) | ``far``.
        depth_band: Half-width in metres of the depth-guided band.
        seed: Seed of the renderer's own parameters (if it has any).
        feature_gradient: What the feature loss may train: ``shared`` (everything, the
            paper's one network), ``no_weights`` (the rendering weights are detached in
            the feature blend, so the feature loss cannot move the density, i.e. the
            geometry) or ``decoder_only`` (the per-sample latents are detached too: the
            features are a trained readout ``G`` of what geometry alone has learnt).
    """

    _target_: str = "???"  # OmegaConf's MISSING (not imported: `ffusion list` stays light)
    n_coarse: int = 32
    n_fine: int = 12
    sampling: str = "hierarchical"
    last_delta: str = "inf"
    depth_band: float = 0.1
    seed: int = 0
    feature_gradient: str = "shared"


@dataclass
class LatentRendererConfig(RendererConfig):
    """Config of :class:`ffframework.renderers.latent.LatentRenderer` (the paper's method).

    ``feature_dim`` (k) and ``latent_dim`` (h) are passed at build time (``assembly.py``);
    ``seed`` seeds the initialisation of ``G``. The fields: :class:`RendererConfig`, and

    Attributes:
        decoder_hidden: Width of a hidden layer of ``G`` (0: one linear layer, the paper's
            Eq. 2; > 0: ``Linear -> ReLU -> Linear``, an ablation, docs/results.md).
        decoder_skip: With ``decoder_hidden > 0``: the paper's linear ``G`` plus a
            zero-initialised ``Linear -> ReLU -> Linear`` branch instead of a plain MLP.
    """

    _target_: str = "ffframework.renderers.latent.LatentRenderer"
    decoder_hidden: int = 0
    decoder_skip: bool = False


@dataclass
class NaiveRendererConfig(RendererConfig):
    """Config of :class:`ffframework.renderers.naive.NaiveRenderer` (per-sample k-dim baseline).

    ``seed`` is unused (no parameters). The fields: :class:`RendererConfig`.
    """

    _target_: str = "ffframework.renderers.naive.NaiveRenderer"


SPECS: list[PluginSpec] = [
    PluginSpec(
        "renderer",
        "latent",
        LatentRendererConfig,
        "latent feature rendering: blend h-dim latents, then G: h -> k per ray (paper Eq. 2)",
        smoke_overrides={"n_coarse": 4, "n_fine": 2},
    ),
    PluginSpec(
        "renderer",
        "naive",
        NaiveRendererConfig,
        "naive feature rendering: the MLP outputs k-dim features per sample, blended",
        smoke_overrides={"n_coarse": 4, "n_fine": 2},
    ),
]
