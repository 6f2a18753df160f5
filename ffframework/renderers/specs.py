"""Plugin specs of the built-in renderer options (no torch import)."""

from dataclasses import dataclass
from enum import StrEnum

from ffframework.plugins.spec import PluginSpec


class SamplingMode(StrEnum):
    """Where a renderer places a ray's samples beyond the first stratified pass.

    ``hierarchical``: ``n_fine`` importance samples from the coarse weights (iMAP);
    ``stratified``: all ``n_coarse + n_fine`` samples stratified; ``depth_guided``: the
    fine samples in a band around the measured depth where there is one (hierarchical
    elsewhere).
    """

    hierarchical = "hierarchical"
    stratified = "stratified"
    depth_guided = "depth_guided"


@dataclass
class RendererConfig:
    """Settings every built-in renderer takes (:class:`ffframework.renderers.base.Renderer`).

    The defaults live here once; each option below only names its ``_target_``. Field
    order is kept by the subclasses (a redefined field stays in its place), so
    ``_target_`` leads the composed config.

    Attributes:
        n_coarse: Stratified samples per ray (iMAP: 32).
        n_fine: Extra samples per ray (iMAP: 12).
        sampling: A :class:`SamplingMode`.
        depth_band: Half-width in metres of the depth-guided band.
        seed: Seed of the renderer's own parameters (if it has any).
    """

    _target_: str = "???"  # OmegaConf's MISSING (not imported: `ffusion list` stays light)
    n_coarse: int = 32
    n_fine: int = 12
    sampling: SamplingMode = SamplingMode.hierarchical
    depth_band: float = 0.1
    seed: int = 0


@dataclass
class LatentRendererConfig(RendererConfig):
    """Config of :class:`ffframework.renderers.latent.LatentRenderer` (the paper's method).

    ``feature_dim`` (k) and ``latent_dim`` (h) are passed at build time (``assembly.py``);
    ``seed`` seeds the initialisation of ``G``. The fields: :class:`RendererConfig`.
    """

    _target_: str = "ffframework.renderers.latent.LatentRenderer"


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
