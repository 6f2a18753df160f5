"""Running the methods of an experiment on one scene: fused system, ``feature_knn_2d``, ``ilabel``.

* **fused** (paper Sec. III): the online system (``ffframework.slam.system.OnlineSystem``)
  in lockstep mode with the given front-end; clicks are given on schedule (as if a
  user clicked during the run) and trained into the semantic head by the mapper.
  Every requested label head reads the *same* final map (one run, several readouts),
  each scored frame rendered once at its estimated pose.
* **feature_knn_2d** (Sec. IV-G): :class:`ffframework.labels.baselines.FeatureKNN2D`
  with the same front-end and clicks, on the same frames.
* **voxel_fusion**: the explicit 3D fusion baseline (ConceptFusion / OpenFusion): a
  TSDF voxel grid holding the running mean of the front-end features, read out by ray
  casting (:mod:`ffframework.labels.voxel_fusion`), integrated at the fused run's
  estimated poses (or the reference poses with ``eval.poses=gt``).
* **ilabel** (Sec. IV-G): the same system with features off and a colour head
  (geometry + colour, photometric loss), read out by ``semantic_mlp``.

Predictions are ``(H, W)`` int16 arrays (``-1`` = no class).
"""

from __future__ import annotations

import copy
import time
import warnings
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import torch

from ffframework.datasets.clicks import Click
from ffframework.eval.frames import EvalFrames
from ffframework.labels.baselines import FeatureKNN2D
from ffframework.labels.clicks import ClickSchedule, ClickWarning
from ffframework.labels.segment import classify_view, refit_head
from ffframework.labels.segment_config import SEGMENT_DEFAULTS as SEG
from ffframework.labels.segment_config import HoleReadout
from ffframework.plugins import registry
from ffframework.renderers.readout import measured_mask
from ffframework.renderers.readout_config import READOUT_DEFAULTS as RD
from ffframework.renderers.readout_config import ReadoutMode

__all__ = [
    "MethodRun",
    "run_fused",
    "run_knn_2d_variants",
    "run_voxel_fusion",
    "system_config",
    "build_head",
    "readout_heads",
    "readout_settings",
    "frontend_name",
]


@dataclass
class MethodRun:
    """Predictions of one method on the scored frames.

    Attributes:
        preds: frame -> ``(H, W)`` int16 class ids.
        wall_s: Seconds the method took (system run + readout, or baseline).
        info: Extra facts (keyframes, clicks accepted, system metrics...).
        snapshots: label -> frame -> predictions taken mid-run (e.g. before a part click).
    """

    preds: dict[int, np.ndarray]
    wall_s: float
    info: dict[str, Any] = field(default_factory=dict)
    snapshots: dict[str, dict[int, np.ndarray]] = field(default_factory=dict)


def system_config(
    cfg: Any, frontend: str | None, overrides: Mapping[str, Any] | None = None
) -> Any:
    """The run config of one system: ``cfg`` with the front-end replaced and ``overrides`` merged.

    Args:
        cfg: The composed eval config (it contains the whole ``run`` config).
        frontend: Front-end option name (its default config), or None to keep ``cfg.frontend``.
        overrides: Extra keys merged on top
            (e.g. ``{"features": False, "scene": {"colour": True}}``).
    """
    from omegaconf import OmegaConf, open_dict

    sys_cfg = copy.deepcopy(cfg)
    with open_dict(sys_cfg):
        if frontend is not None and (
            sys_cfg.get("frontend") is None or frontend_name(sys_cfg.frontend) != frontend
        ):
            sys_cfg.frontend = registry.config_for("frontend", frontend)
        sys_cfg.mode = "lockstep"
        poses = str((sys_cfg.get("eval") or {}).get("poses", "estimated"))
        if poses == "gt":  # oracle poses: labelling scored independently of tracking
            from ffframework.eval.oracle import ORACLE_TRACKER

            sys_cfg.tracker = OmegaConf.create(dict(ORACLE_TRACKER))
            sys_cfg.init_pose = "gt"
        elif poses != "estimated":
            raise ValueError(f"eval.poses must be 'estimated' or 'gt', got {poses!r}")
        if overrides:
            sys_cfg.merge_with(OmegaConf.create(dict(overrides)))
    return sys_cfg


def frontend_name(node: Any) -> str | None:
    """The front-end option name whose config has ``node``'s ``_target_`` (None: no such option)."""
    target = node.get("_target_") if hasattr(node, "get") else None
    for name, plugin in registry.discover()["frontend"].items():
        if plugin.spec.target == target:
            return name
    return None


def build_head(name: str, feature_dim: int, overrides: Mapping[str, Any] | None = None) -> Any:
    """A label head ``name`` built through the registry with ``feature_dim``."""
    return registry.build_by_name("label_head", name, overrides, feature_dim=int(feature_dim))


@dataclass
class _MapSnapshot:
    """A frozen copy of the map and heads fitted on it (read out later, at the final poses)."""

    scene: Any
    renderer: Any
    heads: dict[str, Any]
    class_names: list[str]


def _snapshot(
    system: Any, heads: Mapping[str, Any], readout: Mapping[str, Any] | None = None
) -> _MapSnapshot:
    """Freeze the current map and fit ``heads`` on the current clicks.

    ``readout["anchors"]`` (:func:`readout_settings`) is the clicks' feature source
    (:func:`ffframework.labels.segment.render_clicks`); it defaults to
    :data:`~ffframework.labels.segment_config.SEGMENT_DEFAULTS`.
    """
    anchors = str((readout or {}).get("anchors", SEG.anchors))
    for head in heads.values():
        refit_head(head, system.state, anchors)
    scene, renderer, _ = system.state.snapshot_map()
    return _MapSnapshot(scene, renderer, dict(heads), list(system.state.class_names))


def _hole_filler(system: Any) -> FeatureKNN2D | None:
    """The front-end's own nearest-click labels, for pixels without measured depth.

    The anchors are the clicks' front-end features in their keyframes (class ids in the
    system's order); None when the run has no front-end or no click with features.
    """
    from ffframework.eval.fidelity import click_features

    if getattr(system, "frontend", None) is None:
        return None
    feats, classes = click_features(system.state)
    if feats is None:
        return None
    fill = FeatureKNN2D(system.frontend, system.device)
    fill.anchors, fill.anchor_classes = feats.float(), classes.to(feats.device)
    return fill


def readout_settings(cfg: Any) -> dict[str, Any]:
    """The ``segmentation.readout`` settings of ``cfg`` as :func:`classify_view` keywords.

    Empty when the config has no ``segmentation`` block (:func:`classify_view` then
    reads out with its own defaults, which are the schema's); a key the block leaves out
    takes its default from the components' own
    (:data:`~ffframework.labels.segment_config.SEGMENT_DEFAULTS`,
    :data:`~ffframework.renderers.readout_config.READOUT_DEFAULTS`), as the run schema does.
    """
    from ffframework.eval.options import option

    mode = option(cfg, "segmentation.readout")
    if mode is None:
        return {}
    return {
        "anchors": str(option(cfg, "segmentation.anchors", SEG.anchors)),
        "holes": str(option(cfg, "segmentation.holes", SEG.holes)),
        "readout": str(mode),
        "band_samples": int(option(cfg, "segmentation.band_samples", RD.band_samples)),
        "band": option(cfg, "segmentation.band", RD.band),
        "hole_stride": int(option(cfg, "segmentation.hole_stride", RD.hole_stride)),
    }


def _readout(
    system: Any,
    snap: _MapSnapshot,
    frames: EvalFrames,
    intrinsics: Any,
    chunk: int,
    readout: Mapping[str, Any] | None = None,
) -> dict[str, dict[int, np.ndarray]]:
    """Render every scored frame with ``snap``'s map at its final pose; classify with its heads.

    Class ids are translated from the system's class order to ``frames.classes`` (by name).
    """
    state = system.state
    view = dict(readout or {})
    view.pop("anchors", None)  # used when the heads were fitted (_snapshot)
    holes = str(view.pop("holes", SEG.holes))
    fill = _hole_filler(system) if holes == HoleReadout.front_end else None
    lut = torch.tensor(
        [frames.classes.index(c) if c in frames.classes else -1 for c in snap.class_names] + [-1],
        dtype=torch.long,
    )
    idx, _, poses = state.trajectory()
    pose_of = dict(zip(idx, poses, strict=True))
    out: dict[str, dict[int, np.ndarray]] = {n: {} for n in snap.heads}
    for i in frames.frames:
        if i not in pose_of:
            raise ValueError(
                f"eval: scored frame {i} has no estimated pose (was it processed? the run has "
                f"poses for {len(pose_of)} frames)"
            )
        f_rgb = frames.rgb[i]
        h, w = int(f_rgb.shape[0]), int(f_rgb.shape[1])
        intr = (
            intrinsics
            if (intrinsics.height, intrinsics.width) == (h, w)
            else intrinsics.scaled(w, h)
        )
        depth = frames.depth[i]
        fill_here = fill is not None and depth is not None
        preds = classify_view(
            snap.heads,
            snap.scene,
            snap.renderer,
            intr,
            pose_of[i],
            state.near,
            state.far,
            depth=depth,
            chunk=chunk,
            # the front-end labels the holes below: the fast readout need not render them
            skip_holes=fill_here and view.get("readout", RD.mode) == ReadoutMode.fast,
            **view,
        )
        if fill_here:
            # no measured surface within the bounds: the map's rays would only see a guess
            hole = ~measured_mask(depth, state.near, state.far)
            if bool(hole.any()):
                own = fill.predict(f_rgb)
                preds = {
                    name: torch.where(hole.to(ids.device), own.to(ids), ids)
                    for name, ids in preds.items()
                }
        for name, ids in preds.items():
            ids = lut[torch.where(ids < 0, torch.full_like(ids, len(lut) - 1), ids)]
            out[name][i] = ids.numpy().astype(np.int16)
    return out


def readout_heads(
    system: Any,
    heads: Mapping[str, Any],
    frames: EvalFrames,
    intrinsics: Any,
    chunk: int = 4096,
    readout: Mapping[str, Any] | None = None,
) -> dict[str, dict[int, np.ndarray]]:
    """Fit ``heads`` on the system's clicks and read every scored frame out with each.

    Args:
        system: The online system after its run.
        heads: Head name -> built label head (see :func:`build_head`).
        frames: The scored frames.
        intrinsics: The dataset's camera intrinsics (scaled to the frames' size if needed).
        chunk: Rays per render call.
        readout: :func:`classify_view` readout keywords (:func:`readout_settings`).

    Returns:
        head name -> frame -> ``(H, W)`` int16 class ids of ``frames.classes`` (-1: none).
    """
    snap = _snapshot(system, heads, readout)
    return _readout(system, snap, frames, intrinsics, chunk, readout)


def run_fused(
    cfg: Any,
    dataset: Sequence,
    clicks: Sequence[Click],
    frames: EvalFrames,
    heads: Sequence[str],
    *,
    frontend: str | None,
    overrides: Mapping[str, Any] | None = None,
    schedule_at: Mapping[Click, int] | None = None,
    snapshot_before: Mapping[str, int] | None = None,
    chunk: int = 4096,
    description: str = "ffusion eval",
    queries: str = "clicks",
    text_threshold: float = -1.0,
) -> tuple[dict[str, MethodRun], Any]:
    """Run the online system on ``dataset`` in lockstep with ``clicks``; read out every head.

    Args:
        cfg: The composed eval config.
        dataset: The scene's frames.
        clicks: Clicks (validated); given when their frame arrives unless ``schedule_at``
            says later.
        frames: The scored frames.
        heads: Label head option names to read out.
        frontend: Front-end option name (None: ``cfg.frontend``; ignored with features off).
        overrides: Config keys merged into the system config (``ilabel``).
        schedule_at: Click -> frame at which it is given (e.g. the part click later in the run).
        snapshot_before: Label -> frame: freeze the map (and fit the heads on it) just
            before that frame is processed, e.g. before the part click; it is read out at
            the end, at the same final poses as the final map.
        chunk: Rays per render call.
        description: What the progress bar (shown when ``cfg.progress``) says is running.
        queries: ``clicks`` (the heads), ``text`` (no clicks given; the map read out by the
            class names, :mod:`ffframework.eval.text_queries`) or ``both``; the text
            readout's row is ``"text"``.
        text_threshold: Cosine below which the text readout leaves a pixel unlabelled.

    Returns:
        ``({head name: MethodRun}, the system)`` (the caller may reuse its front-end).
    """
    from ffframework.eval.options import option
    from ffframework.slam.loop import run_lockstep
    from ffframework.slam.system import OnlineSystem

    sys_cfg = system_config(cfg, frontend, overrides)
    torch.manual_seed(int(sys_cfg.get("seed", 0)))
    t0 = time.perf_counter()
    system = OnlineSystem(sys_cfg)
    given = clicks if queries != "text" else []  # text queries: the map sees no click
    entries = [((schedule_at or {}).get(c, c.frame), c) for c in given]
    schedule = ClickSchedule(entries)
    k = int(system.renderer.feature_dim)
    head_objs = {n: build_head(n, k) for n in heads}
    snaps = {label: int(at) for label, at in (snapshot_before or {}).items()}
    readout = readout_settings(cfg)
    snapshots: dict[str, _MapSnapshot] = {}
    rejected: list[str] = []

    def before_frame(i: int) -> None:
        for label, at in snaps.items():
            if at == i and label not in snapshots:
                snapshots[label] = _snapshot(system, {m: build_head(m, k) for m in heads}, readout)
        for c in schedule.due(i):
            try:
                system.add_click(c.frame, c.u, c.v, c.cls)
            except ValueError as exc:
                rejected.append(str(exc))
                warnings.warn(f"eval: {exc}; click ignored", ClickWarning, stacklevel=2)

    # a bad frame is skipped by the loop (or raises, by the dataset's policy)
    run_lockstep(
        system,
        dataset,
        progress=bool(option(cfg, "progress", False)),
        description=description,
        before_frame=before_frame,
    )
    system.finish()
    run_s = time.perf_counter() - t0
    t1 = time.perf_counter()
    preds = _final_predictions(
        system, head_objs, frames, dataset.intrinsics, chunk, readout, queries, text_threshold
    )
    snap_preds = {
        label: _readout(system, sn, frames, dataset.intrinsics, chunk, readout)
        for label, sn in snapshots.items()
    }
    read_s = time.perf_counter() - t1
    info = _run_info(system, rejected, run_s, read_s)
    out = {}
    for name in preds:
        out[name] = MethodRun(
            preds[name],
            run_s + read_s / max(len(preds), 1),
            dict(info),
            {label: snap[name] for label, snap in snap_preds.items() if name in snap},
        )
    return out, system


def _final_predictions(
    system: Any,
    heads: Mapping[str, Any],
    frames: EvalFrames,
    intrinsics: Any,
    chunk: int,
    readout: Mapping[str, Any],
    queries: str,
    text_threshold: float,
) -> dict[str, dict[int, np.ndarray]]:
    """Head name (and ``text`` unless ``queries`` is ``clicks``) -> the scored frames' labels."""
    preds = readout_heads(system, heads, frames, intrinsics, chunk, readout) if heads else {}
    if queries != "clicks":
        from ffframework.eval.text_queries import text_readout

        preds["text"] = text_readout(system, frames, intrinsics, text_threshold, chunk)
    return preds


def _run_info(system: Any, rejected: list[str], run_s: float, read_s: float) -> dict[str, Any]:
    """What a fused run reports beside its predictions: the system's counts, the clicks, times."""
    metrics = system.metrics()
    return {
        "system": {
            k: metrics[k]
            for k in ("frames", "keyframes", "ate_rmse_m", "mapping_steps", "feature_dim")
            if k in metrics
        },
        "classes": list(system.state.class_names),
        "clicks_accepted": len(system.state.clicks),
        "clicks_rejected": rejected,
        "run_s": round(run_s, 2),
        "readout_s": round(read_s, 2),
    }


def run_knn_2d_variants(
    frontend: Any,
    dataset: Sequence,
    clicks: Sequence[Click],
    frames: EvalFrames,
    classes: Sequence[str],
    device: str | torch.device = "cpu",
    centres: Sequence[bool] = (False, True),
) -> dict[bool, MethodRun]:
    """The raw and/or centred 2D baselines from one front-end pass over the scored frames.

    Args:
        frontend: A built FrontEnd.
        dataset: The scene's frames (the clicked frames are read from it).
        clicks: The clicks.
        frames: The scored frames.
        classes: Class order.
        device: Where the front-end runs.
        centres: Which variants: False = ``feature_knn_2d``, True = ``feature_knn_2d_centred``.

    Returns:
        ``centre -> MethodRun``; each run's ``wall_s`` counts the shared front-end passes
        and its own classification, i.e. what it would cost alone.
    """
    t0 = time.perf_counter()
    raw = FeatureKNN2D(frontend, device)
    raw.set_clicks(list(clicks), lambda i: dataset[i].rgb, class_names=list(classes))
    # without a click there is nothing to centre on: both variants label nothing
    bases = {
        c: (raw.centred_copy() if c and raw.clicked_mean is not None else raw)
        for c in dict.fromkeys(centres)
    }
    shared = time.perf_counter() - t0
    own = dict.fromkeys(bases, 0.0)
    preds: dict[bool, dict[int, np.ndarray]] = {c: {} for c in bases}
    for i in frames.frames:
        rgb = frames.rgb[i]
        t1 = time.perf_counter()
        fmap = raw.feature_map(rgb)
        shared += time.perf_counter() - t1
        for c, base in bases.items():
            t1 = time.perf_counter()
            ids = base.classify_map(fmap, (int(rgb.shape[0]), int(rgb.shape[1])))
            preds[c][i] = ids.numpy().astype(np.int16)
            own[c] += time.perf_counter() - t1
    return {
        c: MethodRun(preds[c], shared + own[c], {"anchors": int(base.anchors.shape[0])})
        for c, base in bases.items()
    }


def run_voxel_fusion(
    frontend: Any,
    dataset: Sequence,
    clicks: Sequence[Click],
    frames: EvalFrames,
    classes: Sequence[str],
    poses: Mapping[int, np.ndarray],
    *,
    pose_source: str,
    readout_poses: Mapping[int, np.ndarray] | None = None,
    voxel: float = 0.02,
    device: str | torch.device = "cpu",
) -> MethodRun:
    """The explicit-fusion baseline (:mod:`ffframework.labels.voxel_fusion`) on one scene.

    Every frame in ``poses`` is integrated at its pose; each scored frame is read out
    at its pose in ``readout_poses``.

    Args:
        frontend: A built FrontEnd (shared with the other methods).
        dataset: The scene's frames.
        clicks: The clicks.
        frames: The scored frames.
        classes: Class order.
        poses: frame -> ``(4, 4)`` camera-to-world pose of the frames to integrate
            (estimated or reference).
        readout_poses: frame -> pose the scored frames are read out at (default ``poses``).
        pose_source: What the poses are (recorded in the run's info).
        voxel: Voxel edge (m).
        device: Where the front-end runs.
    """
    from ffframework.labels.voxel_fusion import VoxelFeatureFusion

    t0 = time.perf_counter()
    intr = dataset.intrinsics
    vf = VoxelFeatureFusion(frontend, intr, voxel=voxel, device=device)
    skipped = 0
    for i in range(len(dataset)):
        if i not in poses:
            skipped += 1
            continue
        try:
            f = dataset[i]
        except ValueError as exc:  # a bad frame: skipped as the online loop skips it
            warnings.warn(f"voxel_fusion: frame {i} skipped: {exc}", RuntimeWarning, stacklevel=2)
            skipped += 1
            continue
        vf.integrate(f.rgb, f.depth, poses[i])
    at = dict(readout_poses if readout_poses is not None else poses)
    vf.set_clicks(clicks, at, lambda i: dataset[i].rgb, list(classes))
    preds = {}
    for i in frames.frames:
        if i not in at:
            raise ValueError(f"voxel_fusion: scored frame {i} has no pose")
        preds[i] = vf.predict(frames.rgb[i], at[i]).numpy().astype(np.int16)
    mem = vf.memory_bytes()
    info = {
        "poses": pose_source,
        "voxel_m": voxel,
        "frames_integrated": vf.frames,
        "frames_skipped": skipped,
        "feature_voxels": vf.feature_voxels,
        "memory_mb": {k: round(v / 2**20, 1) for k, v in mem.items()},
    }
    return MethodRun(preds, time.perf_counter() - t0, info)
