"""Which methods an experiment compares, how its rows are named, and running them on one scene.

``eval.methods`` picks among :data:`METHODS`; ``fused``, ``feature_knn_2d`` and
``feature_knn_2d_centred`` (the 2D baseline on features less the clicked frames' mean
feature) run once per front-end (``eval.frontends``, default the config's own), ``fused``
read out by every label head of ``eval.heads``. How each method runs is in
:mod:`ffframework.eval.runner`; this module decides which runs are made and names
them (``fused[efficientnet_lite0]/feature_nn``, ``feature_knn_2d[...]``, ``ilabel``,
``no_features``).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

from ffframework.eval.clicks import SceneClicks
from ffframework.eval.frames import EvalFrames
from ffframework.eval.options import as_list, option, plain
from ffframework.eval.runner import (
    MethodRun,
    frontend_name,
    run_fused,
    run_knn_2d_variants,
    run_voxel_fusion,
)
from ffframework.eval.text_queries import check_queries
from ffframework.plugins import registry

__all__ = [
    "DEFAULT_HEAD",
    "METHODS",
    "method_name",
    "frontend_names",
    "requested_methods",
    "requested_heads",
    "run_methods",
]

#: The label head reported as "the fused system" in tables and margins (the best of the
#: three measured in docs/results.md).
DEFAULT_HEAD = "feature_nn"

#: The methods ``eval.methods`` may name, in the order they are run.
METHODS = (
    "fused",
    "feature_knn_2d",
    "feature_knn_2d_centred",
    "voxel_fusion",
    "ilabel",
    "no_features",
)

#: Config keys merged into the system for ``ilabel`` unless ``eval.ilabel_overrides`` says
#: otherwise: no features, a colour head (geometry + colour, photometric loss).
ILABEL_OVERRIDES = {"features": False, "scene": {"colour": True}}

#: Config keys merged into the system for ``no_features``: the same field without the
#: front-end's features and without colour (geometry and the clicks' semantics alone).
NO_FEATURES_OVERRIDES = {"features": False}


def method_name(kind: str, frontend: str | None = None, head: str | None = None) -> str:
    """Row name: ``fused[efficientnet_lite0]/feature_nn``, ``feature_knn_2d[...]``, ``ilabel``."""
    if kind == "fused":
        return f"fused[{frontend}]/{head}"
    if kind in ("feature_knn_2d", "feature_knn_2d_centred", "voxel_fusion"):
        return f"{kind}[{frontend}]"
    return kind


def frontend_names(cfg: Any) -> list[str]:
    """Front-end option names to run: ``eval.frontends``, else the config's front-end.

    The config's front-end is named by Hydra's choice when running under Hydra, else
    found in the registry by its ``_target_``.

    Raises:
        ValueError: The front-end cannot be named.
    """
    names = plain(option(cfg, "eval.frontends"))
    if names:
        return [str(n) for n in ([names] if isinstance(names, str) else names)]
    try:
        from hydra.core.hydra_config import HydraConfig

        choice = HydraConfig.get().runtime.choices.get("frontend")
        if choice:
            return [str(choice)]
    except (ImportError, ValueError):
        pass
    name = frontend_name(option(cfg, "frontend"))
    if name is not None:
        return [name]
    raise ValueError("eval: cannot tell the front-end; set eval.frontends=[NAME, ...]")


def requested_methods(ev: Any) -> list[str]:
    """``eval.methods`` (default all of :data:`METHODS`).

    Raises:
        ValueError: A name that is not one of :data:`METHODS`.
    """
    methods = [str(m) for m in as_list(option(ev, "methods", list(METHODS)))]
    unknown = set(methods) - set(METHODS)
    if unknown:
        raise ValueError(
            f"eval.methods: unknown {sorted(unknown)}; choose from {', '.join(METHODS)}"
        )
    return methods


def requested_heads(ev: Any) -> list[str]:
    """``eval.heads``: the label heads the fused system is read out with (``feature_nn``)."""
    return [str(h) for h in as_list(option(ev, "heads", [DEFAULT_HEAD]))]


def voxel_fusion_poses(
    cfg: Any, dataset: Sequence, system: Any
) -> tuple[dict[int, Any], dict[int, Any], str]:
    """The poses ``voxel_fusion`` integrates with, those it reads out at, and what they are.

    ``eval.poses=estimated`` (default): the fused run's final estimated trajectory (the
    poses the fused map is read out with); ``gt``, or no fused run of this front-end to
    take them from: the dataset's reference poses.

    Raises:
        ValueError: Reference poses are needed and the dataset has none.
    """
    import numpy as np

    want = str(option(cfg, "eval.poses", "estimated"))
    if want == "estimated" and system is not None:
        # frames the tracker lost carry only the last good pose: not integrated (the scored
        # frames are still read out at the trajectory's pose, as the fused map is)
        def as_dict(traj: Any) -> dict[int, Any]:
            idx, _, poses = traj
            return {
                int(i): np.asarray(p, dtype=np.float64) for i, p in zip(idx, poses, strict=True)
            }

        every = as_dict(system.state.trajectory())
        tracked = getattr(system, "tracked_trajectory", None)
        return (as_dict(tracked()) if tracked is not None else every), every, "estimated"
    gt = dataset.gt_trajectory() if hasattr(dataset, "gt_trajectory") else None
    if gt is None:
        raise ValueError(
            "voxel_fusion: needs poses: run it with `fused` in eval.methods (estimated poses) "
            "or on a dataset with reference poses (eval.poses=gt)"
        )
    source = "gt" if want == "gt" else "gt (no fused run to take estimated poses from)"
    ref = {i: gt[i].numpy() for i in range(len(gt))}
    return ref, ref, source


def run_methods(
    cfg: Any,
    dataset: Sequence,
    clicks: SceneClicks,
    frames: EvalFrames,
    *,
    scene: str,
    log: Callable[[str], Any] = print,
) -> dict[str, MethodRun]:
    """Run every requested method on one scene.

    Per front-end the fused system runs first and its built front-end is reused by
    ``feature_knn_2d``; with a part split the baseline is also run with the coverage
    clicks only (its ``before_part`` snapshot), the counterpart of the fused system's
    map frozen before the part click.

    Args:
        cfg: The composed eval config.
        dataset: The scene's frames.
        clicks: The scene's clicks, schedule and part split.
        frames: The scored frames.
        scene: Scene name, for the log.
        log: Progress lines go here.

    Returns:
        Row name (:func:`method_name`) -> the method's predictions.

    Raises:
        ValueError: ``eval.methods`` names an unknown method.
    """
    ev = option(cfg, "eval", {})
    methods = requested_methods(ev)
    heads = requested_heads(ev)
    queries = check_queries(option(cfg, "queries", "clicks"))
    fused_heads = [] if queries == "text" else heads
    chunk = int(option(ev, "chunk", 4096))
    n_frames = len(dataset)
    runs: dict[str, MethodRun] = {}
    for fe in frontend_names(cfg):
        system = None
        if "fused" in methods:
            log(f"[eval] scene {scene}: fused system with {fe} ({n_frames} frames)")
            fused, system = run_fused(
                cfg,
                dataset,
                clicks.clicks,
                frames,
                fused_heads,
                frontend=fe,
                schedule_at=clicks.schedule_at,
                snapshot_before=clicks.snapshot_before,
                chunk=chunk,
                description=f"eval {scene}: fused {fe}",
                queries=queries,
                text_threshold=float(option(ev, "text_threshold", -1.0)),
            )
            for h, r in fused.items():
                runs[method_name("fused", fe, h)] = r
        frontend = getattr(system, "frontend", None)
        kinds = [k for k in ("feature_knn_2d", "feature_knn_2d_centred") if k in methods]
        if kinds:
            if frontend is None:
                frontend = registry.build("frontend", registry.config_for("frontend", fe))
            for kind, run in _knn_2d_runs(cfg, frontend, dataset, clicks, frames, kinds).items():
                runs[method_name(kind, fe)] = run
        if "voxel_fusion" in methods:
            if frontend is None:
                frontend = registry.build("frontend", registry.config_for("frontend", fe))
            poses, readout_poses, source = voxel_fusion_poses(cfg, dataset, system)
            log(f"[eval] scene {scene}: voxel_fusion with {fe} ({source} poses)")
            runs[method_name("voxel_fusion", fe)] = run_voxel_fusion(
                frontend,
                dataset,
                clicks.clicks,
                frames,
                clicks.classes,
                poses,
                readout_poses=readout_poses,
                pose_source=source,
                voxel=float(option(ev, "voxel_size", 0.02)),
                device=str(option(cfg, "device", "cpu")),
            )
        del system, frontend  # free this front-end's map before the next one is built
    runs.update(_feature_free_runs(cfg, dataset, clicks, frames, methods, scene, log))
    return runs


def _knn_2d_runs(
    cfg: Any,
    frontend: Any,
    dataset: Sequence,
    clicks: SceneClicks,
    frames: EvalFrames,
    kinds: Sequence[str],
) -> dict[str, MethodRun]:
    """``feature_knn_2d`` and/or ``feature_knn_2d_centred`` from one front-end pass.

    With a part split the baseline also runs with the coverage clicks only (its
    ``before_part`` snapshot).
    """
    dev = str(option(cfg, "device", "cpu"))
    centres = [k == "feature_knn_2d_centred" for k in kinds]
    knn = run_knn_2d_variants(
        frontend, dataset, clicks.clicks, frames, clicks.classes, dev, centres
    )
    if clicks.split is not None:
        before = run_knn_2d_variants(
            frontend,
            dataset,
            clicks.coverage_clicks,
            frames,
            clicks.coverage_classes,
            dev,
            centres,
        )
        for c in centres:
            knn[c].snapshots["before_part"] = before[c].preds
    return {kind: knn[c] for kind, c in zip(kinds, centres, strict=True)}


def _feature_free_runs(
    cfg: Any,
    dataset: Sequence,
    clicks: SceneClicks,
    frames: EvalFrames,
    methods: Sequence[str],
    scene: str,
    log: Callable[[str], Any],
) -> dict[str, MethodRun]:
    """The feature-free baselines requested in ``methods`` (``ilabel``, ``no_features``).

    The same system with the front-end off (``ilabel``: colour on), read out by the
    semantic head trained from the clicks alone.
    """
    ev = option(cfg, "eval", {})
    feature_free = {
        "ilabel": (
            "features off, colour on",
            plain(option(ev, "ilabel_overrides")) or ILABEL_OVERRIDES,
        ),
        "no_features": ("features off, colour off", NO_FEATURES_OVERRIDES),
    }
    runs: dict[str, MethodRun] = {}
    for name, (what, overrides) in feature_free.items():
        if name not in methods:
            continue
        log(f"[eval] scene {scene}: {name} ({what})")
        heads, _ = run_fused(
            cfg,
            dataset,
            clicks.clicks,
            frames,
            ["semantic_mlp"],
            frontend=None,
            overrides=overrides,
            schedule_at=clicks.schedule_at,
            snapshot_before=clicks.snapshot_before,
            chunk=int(option(ev, "chunk", 4096)),
            description=f"eval {scene}: {name}",
        )
        runs[name] = heads["semantic_mlp"]
    return runs
