"""The typed schema of ``conf/run.yaml``: every top-level key, its type and its default.

:class:`RunConfig` is stored in Hydra's ConfigStore (:func:`register`) and is the first
entry of ``run.yaml``'s defaults list, so

* each default of the run lives here, once (``run.yaml`` keeps the component choices,
  the component overrides sized for a CPU and the ``hydra`` block),
* Hydra rejects a misspelt key (``mapper.iteratons=5``) and a value of the wrong type or
  outside an enum (``mode=lockstpe``) with a message naming the key.

The component groups (``dataset``, ``frontend``, ..., ``viz``) are typed ``Any``: their
option is chosen by the defaults list and typed by that option's own config class
(``ffframework/*/specs.py``). ``seed`` and ``device`` come from ``conf/common.yaml``,
which every primary config shares.

Enum values are :class:`enum.StrEnum` members: they print, compare and serialise as their
plain string (``cfg.mode == "lockstep"``, ``str(cfg.mode) == "lockstep"``).

Nothing here imports torch: composing a config stays fast.
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields
from enum import StrEnum
from typing import Any

from omegaconf import MISSING

from ffframework.labels.segment_config import SEGMENT_DEFAULTS as SEG
from ffframework.labels.segment_config import AnchorSource, HoleReadout
from ffframework.renderers.readout_config import READOUT_DEFAULTS as READOUT
from ffframework.renderers.readout_config import ReadoutMode
from ffframework.slam.mapper_config import MapperConfig
from ffframework.slam.system_config import SYSTEM_DEFAULTS

__all__ = [
    "AnchorSource",
    "CheckpointConfig",
    "HoleReadout",
    "ReadoutMode",
    "EvalRunConfig",
    "InitPose",
    "MapperConfig",
    "RealtimeConfig",
    "RunConfig",
    "RunMode",
    "SegmentationConfig",
    "UiChoice",
    "WebConfig",
    "LABEL_WEB_KEYS",
    "label_web_node",
    "register",
]


class RunMode(StrEnum):
    """How frames are processed (``mode``)."""

    #: Every frame, a fixed number of iterations: deterministic.
    lockstep = "lockstep"
    #: Tracking and mapping threads at the dataset's pace; busy-time frames are dropped.
    realtime = "realtime"


class InitPose(StrEnum):
    """Pose of the first frame (``init_pose``)."""

    #: The identity: the map's frame is the first camera's.
    identity = "identity"
    #: The dataset's ground-truth pose (trajectories comparable without alignment).
    gt = "gt"


class UiChoice(StrEnum):
    """Live click UI (``ui``)."""

    #: No UI.
    none = "none"
    #: The click-to-label web page (settings in ``web``, docs/ui.md).
    web = "web"


@dataclass
class CheckpointConfig:
    """``map.pt`` and ``trajectory.txt`` while the run goes on (``resume=`` continues).

    Attributes:
        every_s: At least this often, seconds (0: no time trigger).
        every_keyframes: And after every n-th new keyframe (0: no keyframe trigger).
    """

    every_s: float = 60.0
    every_keyframes: int = 10


@dataclass
class RealtimeConfig:
    """``mode=realtime`` settings.

    Attributes:
        fps: Replay rate, frames per second (null: the dataset's time stamps).
        speed: Replay speed-up.
        tracking_threads: Torch threads of the tracking thread.
        mapping_threads: Torch threads of the mapping thread.
    """

    fps: float | None = None
    speed: float = 1.0
    tracking_threads: int = 1
    mapping_threads: int = 1


@dataclass
class SegmentationConfig:
    """After the run, with clicks: segment ~5% of the labelled frames and score them.

    The scores go into ``metrics.json`` (``miou``, ``per_class_iou``, ``feature_knn_2d``).
    The readout's defaults are the components' own
    (:data:`ffframework.renderers.readout_config.READOUT_DEFAULTS`,
    :data:`ffframework.labels.segment_config.SEGMENT_DEFAULTS`), read here.

    Attributes:
        enabled: Segment and score at all.
        head: Label head (docs/results.md: best of the three on the benchmarks).
        knn: Also score the ``feature_knn_2d`` baseline on the same frames and clicks.
        fraction: Share of labelled frames scored (the paper annotated ~5%).
        min_frames: Score at least this many frames.
        readout: How a view is read out of the map: ``full`` (every pixel with the
            renderer's samples, the paper's) or ``fast`` (a few samples in a band around
            the measured depth, pixels without depth from a coarser grid; the cosine heads
            classify in latent space): :func:`ffframework.labels.segment.classify_view`.
            ``fast`` with one sample is the measured default (docs/results.md, "The
            readout": the same mIoU within noise, 20-70x cheaper).
        band_samples: ``fast``: samples per ray in the band around the depth (1: the
            field at the measured surface).
        band: ``fast``: half-width of the band, metres (null: the renderer's ``depth_band``).
        hole_stride: ``fast``: pixels without depth come from a grid this much coarser.
        anchors: Where the clicks' feature vectors come from: ``rendered`` (the map's
            decoded features along the click ray), ``features`` (the front-end's features
            of the clicked keyframe) or ``auto`` (the front-end's where the click has no
            measured depth): :func:`ffframework.labels.segment.render_clicks`.
        holes: Pixels of a scored view without measured depth: ``map`` (read out of the
            map like every other pixel) or ``front_end`` (the front-end's own features of
            the view, nearest click by cosine, as the 2D baseline labels them: where the
            sensor saw no surface, the map holds no observed geometry to render).
    """

    enabled: bool = True
    head: str = "feature_nn"
    knn: bool = True
    fraction: float = 0.05
    min_frames: int = 3
    readout: ReadoutMode = READOUT.mode
    band_samples: int = READOUT.band_samples
    band: float | None = READOUT.band
    hole_stride: int = READOUT.hole_stride
    anchors: AnchorSource = SEG.anchors
    holes: HoleReadout = SEG.holes


@dataclass
class FidelityConfig:
    """Label-free feature fidelity at the end of a run (``metrics.json``: ``feature_fidelity``).

    Tracked frames that were not keyframes are re-read, their front-end features compared
    with the map's decoded features at the same cells (mean cosine, and the agreement of
    nearest-click labels): :func:`ffframework.eval.fidelity.run_fidelity`.

    Attributes:
        enabled: Measure it (only when features are fused and the source can be re-read).
        max_frames: Frames scored at most, evenly spread over the run.
        n_probes: Probe cells when the run has no clicks.
    """

    enabled: bool = True
    max_frames: int = 10
    n_probes: int = 8


@dataclass
class WebConfig:
    """The web UI of ``ui=web`` (docs/ui.md).

    ``ffusion label ui=web`` shares the server settings (:data:`LABEL_WEB_KEYS`).

    Attributes:
        host: Bind address (``0.0.0.0``: every interface).
        port: TCP port (0 picks a free port).
        allowed_hosts: Further names the page is opened by (``Host`` check), e.g.
            ``[robot.local]``.
        token_file: File holding the access token; else ``$FFUSION_WEB_TOKEN``, else
            one is generated (a token is never part of the config).
        head: Label head of the overlays.
        overlay_width: Overlays are rendered at this width, pixels.
        frame_delay_s: Lockstep: pause after each frame so a person can click.
        keep_open_s: Serve the final map this long after the run (-1: until Ctrl-C).
    """

    host: str = "127.0.0.1"
    port: int = 8765
    allowed_hosts: list[str] = field(default_factory=list)
    token_file: str | None = None
    head: str = "${segmentation.head}"
    overlay_width: int = 160
    frame_delay_s: float = 0.0
    keep_open_s: float = 0.0


#: The ``web`` settings ``ffusion label ui=web`` takes from :class:`WebConfig` (its
#: overlays always show the semantic head, it has no frames to pace, and it serves
#: until Ctrl-C by default: ``keep_open_s`` is set in ``conf/label.yaml``).
LABEL_WEB_KEYS: tuple[str, ...] = ("host", "port", "allowed_hosts", "token_file", "overlay_width")


@dataclass
class RunConfig:
    """The composed ``conf/run.yaml`` (``ffusion run``; ``ffusion eval`` builds on it).

    Attributes:
        seed: Seed of every random number generator (``conf/common.yaml``).
        device: ``cpu`` | ``cuda`` | ``cuda:N`` (``conf/common.yaml``).
        dataset: The ``dataset`` option's config (defaults list).
        frontend: The ``frontend`` option's config (defaults list).
        encoder: The ``encoder`` option's config (defaults list).
        scene: The ``scene`` option's config (defaults list).
        renderer: The ``renderer`` option's config (defaults list).
        tracker: The ``tracker`` option's config (defaults list).
        keyframe: The ``keyframe`` option's config (defaults list).
        viz: The ``viz`` option's config (defaults list).
        mode: ``lockstep`` (every frame, fixed iterations, deterministic) | ``realtime``.
        features: False: geometry only (no front-end, k = 0).
        latent_dim: h of latent rendering; null = ``scene.hidden_dim``.
        clicks: ``dataset``: the dataset's own clicks (synthetic scenes: one per class
            on frame 0) | a JSON/YAML click file ``{frame, u, v, class}`` | an inline
            list of such clicks | null.
        ui: Live click UI (``none`` | ``web``); settings in ``web``.
        resume: ``map.pt`` of an earlier run to continue.
        save_map: Write ``map.pt``.
        checkpoint: ``map.pt`` and ``trajectory.txt`` while the run goes on.
        max_frames: Stop after this frame index (null: the whole dataset).
        threads: Torch threads in lockstep mode (null: torch's default).
        progress: Rich progress bar.
        init_pose: Pose of the first frame: ``identity`` | ``gt``.
        map_every: Lockstep: a mapping round every n frames since the last one, keyframes
            included (a new keyframe joins the next round), so the cost per frame is constant.
        features_every: The front-end runs on a mapping round's current frame (one that
            is not a keyframe) only when its index is a multiple of n; other rounds
            supervise that frame's depth alone. Keyframes always get features (the
            paper runs the front-end at about 2 Hz, mapping every frame needs it less).
        near: Near rendering bound, metres.
        far: Far rendering bound, metres.
        relocalise_min_explained: While lost, a pose the tracker accepts must also fit
            the map: at least this share of the frame's pixels (400 drawn) rendered
            within the keyframe rule's normalised depth error (0.1) at it; 0 = no check.
        mapper: Mapping settings.
        realtime: ``mode=realtime`` settings.
        segmentation: Scoring the run's segmentation after it, with clicks.
        fidelity: Label-free feature fidelity on the non-keyframes after the run.
        web: The web UI of ``ui=web``.
    """

    seed: int = MISSING
    device: str = MISSING
    dataset: Any = MISSING
    frontend: Any = MISSING
    encoder: Any = MISSING
    scene: Any = MISSING
    renderer: Any = MISSING
    tracker: Any = MISSING
    keyframe: Any = MISSING
    viz: Any = MISSING
    mode: RunMode = RunMode(SYSTEM_DEFAULTS.mode)
    features: bool = SYSTEM_DEFAULTS.features
    latent_dim: int | None = None
    clicks: Any = "dataset"
    ui: UiChoice | None = UiChoice.none
    resume: str | None = None
    save_map: bool = True
    checkpoint: CheckpointConfig = field(default_factory=CheckpointConfig)
    max_frames: int | None = None
    threads: int | None = None
    progress: bool = True
    init_pose: InitPose = InitPose(SYSTEM_DEFAULTS.init_pose)
    map_every: int = SYSTEM_DEFAULTS.map_every
    features_every: int = SYSTEM_DEFAULTS.features_every
    near: float = SYSTEM_DEFAULTS.near
    far: float = SYSTEM_DEFAULTS.far
    relocalise_min_explained: float = SYSTEM_DEFAULTS.relocalise_min_explained
    mapper: MapperConfig = field(default_factory=MapperConfig)
    realtime: RealtimeConfig = field(default_factory=RealtimeConfig)
    segmentation: SegmentationConfig = field(default_factory=SegmentationConfig)
    fidelity: FidelityConfig = field(default_factory=FidelityConfig)
    web: WebConfig = field(default_factory=WebConfig)


@dataclass
class EvalRunConfig(RunConfig):
    """The composed ``conf/eval.yaml``: the run's keys and the experiment's ``eval`` block.

    Attributes:
        eval: Scenes and protocol of the experiment (``conf/eval.yaml``, ``conf/experiment/``).
        queries: How the fused map is queried: ``clicks`` (the label heads), ``text`` (each
            class by its name, ``frontend=clip``; no click reaches the map) or ``both``.
    """

    eval: dict[str, Any] = MISSING
    queries: str = "clicks"


def label_web_node() -> dict[str, Any]:
    """The :data:`LABEL_WEB_KEYS` of :class:`WebConfig` with their defaults (for ``label.yaml``)."""
    defaults = WebConfig()
    return {key: getattr(defaults, key) for key in LABEL_WEB_KEYS}


def eval_schema_node() -> Any:
    """:class:`EvalRunConfig` with every key of the run left MISSING (only ``eval`` is new).

    ``eval.yaml`` merges it after the composed ``run`` config; a MISSING value does not
    replace the one it is merged onto, so what ``run`` composed (``run.yaml`` and its
    ``preset``, e.g. ``preset=cpu_eval``) is kept, and the node still types ``eval``.
    """
    from omegaconf import OmegaConf

    node = OmegaConf.structured(EvalRunConfig)
    for f in fields(RunConfig):
        node[f.name] = MISSING
    return node


def register() -> None:
    """Store the schemas in Hydra's ConfigStore.

    ``run_schema`` and ``eval_schema`` head the defaults lists of ``run.yaml`` and
    ``eval.yaml``; ``shared/web`` (at package ``web``) gives ``label.yaml`` the web
    server settings of the run.
    """
    from hydra.core.config_store import ConfigStore

    cs = ConfigStore.instance()
    cs.store(name="run_schema", node=RunConfig)
    cs.store(name="eval_schema", node=eval_schema_node())
    cs.store(group="shared", name="web", node=label_web_node(), package="web")
