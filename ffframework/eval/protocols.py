"""The paper's experiments (Sec. IV) as one configurable protocol.

An experiment is a list of *scenes* (dataset configs), the *methods* to compare and
how clicks are given and frames scored; ``conf/experiment/*.yaml`` set these:

* ``coverage`` (Sec. IV-B): clicks on frame 0 of ``orbit`` synthetic scenes (the whole
  table in view), every instance of each class scored on an even ~5% of the frames.
* ``specialization`` (Sec. IV-C): the coverage clicks, then, part-way through the
  run, one click on a part (a mug handle) defining a new class; scored with the
  part ground truth (``extras["part"]``) splitting the class, and also just before
  the part click (so that a part click that destroys the other classes shows).
* ``exploration`` (Sec. IV-D): clicks on frame 0 of an ``explore`` scene, scored on
  the later frames, with a separate score on the pixels of instances that were not
  visible at click time.
* any dataset with label images (real data: ``labelfusion-shelf``, or
  ``dataset=threedmatch dataset.path=DIR dataset.labels=LDIR clicks=FILE``).

This module holds the entry points (:func:`run_experiment`, :func:`evaluate_scene`,
:func:`score_run`) and writes the results; the steps of a scene are in
:mod:`~ffframework.eval.clicks` (which clicks define the classes),
:mod:`~ffframework.eval.frames` (which frames are scored),
:mod:`~ffframework.eval.masks` (pixel subsets scored separately),
:mod:`~ffframework.eval.methods` (which methods run: ``fused`` with every requested
front-end and label head, ``feature_knn_2d`` with every requested front-end,
``ilabel``) and :mod:`~ffframework.eval.scoring` (the scores, per scene and over scenes).
"""

from __future__ import annotations

import math
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ffframework.datasets.clicks import Click
from ffframework.eval.clicks import SceneClicks, scene_clicks
from ffframework.eval.frames import EvalFrames, FramePrefix, labelled_frames, select_eval_frames
from ffframework.eval.groundtruth import label_names
from ffframework.eval.masks import subset_masks
from ffframework.eval.methods import DEFAULT_HEAD, frontend_names, requested_heads, run_methods
from ffframework.eval.options import option, plain
from ffframework.eval.report import fmt_pct, overlay_panel, results_table, write_results
from ffframework.eval.runner import MethodRun, build_head, readout_heads, run_knn_2d_variants
from ffframework.eval.scoring import (
    brief,
    margins,
    mean_score,
    scene_table,
    score_method,
    score_predictions,
)
from ffframework.plugins import registry

__all__ = ["run_experiment", "evaluate_scene", "score_run"]


# --------------------------------------------------------------------------- one scene


def evaluate_scene(
    cfg: Any, scene: Mapping[str, Any], out_dir: Path, log: Any = print
) -> dict[str, Any]:
    """Run every method on one scene and score it; writes overlays under ``out_dir``.

    Args:
        cfg: The composed eval config.
        scene: One entry of ``eval.scenes``: ``name``, ``dataset`` (merged into
            ``cfg.dataset``) and optionally ``clicks``.
        out_dir: The experiment's output folder (overlays go to ``out_dir/overlays``).
        log: Progress lines go here.

    Returns:
        The scene's entry of ``results.json``.
    """
    from omegaconf import OmegaConf

    ev = option(cfg, "eval", {})
    name = str(scene.get("name") or "scene")
    ds_cfg = OmegaConf.merge(cfg.dataset, OmegaConf.create(plain(scene.get("dataset")) or {}))
    t0 = time.perf_counter()
    dataset = registry.build("dataset", ds_cfg)
    max_frames = option(cfg, "max_frames")
    if max_frames and int(max_frames) < len(dataset):
        dataset = FramePrefix(dataset, int(max_frames))
    n_frames = len(dataset)

    id_to_name = label_names(
        getattr(dataset, "class_names", None), plain(option(ev, "label_names"))
    )
    clicks = scene_clicks(
        scene.get("clicks") or option(cfg, "clicks"), dataset, ev, id_to_name, name
    )
    eval_frames = select_eval_frames(
        labelled_frames(dataset),
        frames=plain(option(ev, "frames")),
        fraction=float(option(ev, "fraction", 0.05)),
        count=option(ev, "count"),
        min_count=int(option(ev, "min_frames", 3)),
        exclude=(
            {c.frame for c in clicks.clicks}
            if bool(option(ev, "exclude_click_frames", True))
            else ()
        ),
        start_fraction=float(option(ev, "start_fraction", 0.0)),
    )
    frames = EvalFrames.load(dataset, eval_frames, clicks.classes, id_to_name, clicks.split)
    # the classes before the part click, without the part split: scores "before_part"
    coverage_frames = (
        EvalFrames.load(dataset, eval_frames, clicks.coverage_classes, id_to_name)
        if clicks.split is not None
        else None
    )
    masks = subset_masks(ev, dataset, clicks, frames)
    log(
        f"[eval] scene {name}: {n_frames} frames, classes {clicks.classes}, clicks from "
        f"{clicks.source}, scoring frames {eval_frames}"
    )

    runs = run_methods(cfg, dataset, clicks, frames, scene=name, log=log)
    entry: dict[str, Any] = {
        "scene": name,
        "dataset": getattr(dataset, "name", "dataset"),
        "frames_total": n_frames,
        "scored_frames": eval_frames,
        "classes": clicks.classes,
        "clicks": [c.to_dict() for c in clicks.clicks],
        "click_source": clicks.source,
        "click_problems": [p.message for p in clicks.problems],
        "methods": {
            mname: score_method(
                run, frames, masks=masks, split=clicks.split, coverage_frames=coverage_frames
            )
            for mname, run in runs.items()
        },
    }
    entry["wall_s"] = round(time.perf_counter() - t0, 1)
    entry["overlays"] = _scene_overlays(
        out_dir, name, dataset, frames, runs, clicks, int(option(ev, "overlays", 3))
    )
    for mname, res in entry["methods"].items():
        log(
            f"[eval] scene {name}: {mname:<40} mIoU {fmt_pct(res['miou'])}  "
            f"acc {fmt_pct(res['pixel_accuracy'])}"
        )
    return entry


def _scene_overlays(
    out_dir: Path,
    scene: str,
    dataset: Any,
    frames: EvalFrames,
    runs: Mapping[str, MethodRun],
    clicks: SceneClicks,
    count: int,
) -> list[str]:
    """Write ``count`` evenly spread overlay panels and one of the clicks; their paths.

    Returns:
        Paths of the PNGs relative to ``out_dir``, the clicks' panel last.
    """
    classes = clicks.classes
    scored = frames.frames
    pick = scored[:: max(1, math.ceil(len(scored) / count))][:count] if count > 0 else []
    preds = {m: r.preds for m, r in runs.items()}
    paths = []
    for i in pick:
        path = overlay_panel(
            out_dir / "overlays" / f"{_safe(scene)}_frame{i:04d}.png",
            frames.rgb[i],
            _panels(frames, i, preds),
            len(classes),
            classes,
        )
        paths.append(str(path.relative_to(out_dir)))
    # the clicks of the first clicked frame, as dots on its image
    click_frame = clicks.clicks[0].frame
    dots = [(c.u, c.v, classes.index(c.cls)) for c in clicks.clicks if c.frame == click_frame]
    path = overlay_panel(
        out_dir / "overlays" / f"{_safe(scene)}_clicks.png",
        dataset[click_frame].rgb,
        {},
        len(classes),
        classes,
        clicks=dots,
    )
    paths.append(str(path.relative_to(out_dir)))
    return paths


def _panels(
    frames: EvalFrames, i: int, preds: Mapping[str, Mapping[int, np.ndarray]]
) -> dict[str, np.ndarray]:
    """The panels of frame ``i``: its ``(H, W)`` ground truth, then each method's prediction."""
    return {"ground truth": frames.gt[i].numpy(), **{m: p[i] for m, p in preds.items()}}


def _safe(s: str) -> str:
    """``s`` with every character but letters, digits and ``-_.`` replaced (a file name)."""
    return "".join(ch if ch.isalnum() or ch in "-_." else "_" for ch in s)


# --------------------------------------------------------------------------- experiment


def run_experiment(cfg: Any, out_dir: Path, log: Any = print) -> dict[str, Any]:
    """Run every scene of the experiment; write ``results.json``/``results.md`` and overlays.

    Args:
        cfg: The composed eval config.
        out_dir: Output folder (created).
        log: Progress lines go here.

    Returns:
        The ``results.json`` content.
    """
    from omegaconf import OmegaConf

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    scenes = plain(option(cfg, "eval.scenes")) or [{"name": None, "dataset": {}}]
    t0 = time.perf_counter()
    entries = []
    for k, scene in enumerate(scenes):
        scene = dict(scene)
        if not scene.get("name"):
            scene["name"] = _scene_default_name(cfg, k)
        entries.append(evaluate_scene(cfg, scene, out_dir, log))
    methods = list(dict.fromkeys(m for e in entries for m in e["methods"]))
    names = [e["scene"] for e in entries]
    table = scene_table(entries, methods, "miou")
    results: dict[str, Any] = {
        "experiment": str(option(cfg, "eval.name", "custom")),
        "seed": int(option(cfg, "seed", 0)),
        "frontends": frontend_names(cfg),
        "heads": requested_heads(option(cfg, "eval", {})),
        "default_head": DEFAULT_HEAD,
        "poses": str(option(cfg, "eval.poses", "estimated")),
        "methods": methods,
        "scenes": names,
        "miou": table,
        "mean_miou": {m: mean_score(table[m].values()) for m in methods},
        "margins": margins(table, methods),
        "results": entries,
        "wall_s": round(time.perf_counter() - t0, 1),
        "config": OmegaConf.to_container(cfg, resolve=True) if OmegaConf.is_config(cfg) else None,
    }
    write_results(out_dir, results, _results_markdown(results, entries))
    return results


def _scene_default_name(cfg: Any, k: int) -> str:
    """Name of unnamed scene ``k``: the dataset folder, or the generator's trajectory, seed."""
    path = option(cfg, "dataset.path")
    if path:
        return Path(str(path)).name or f"scene{k}"
    gen = option(cfg, "dataset.generator")
    if gen is not None:
        return f"synthetic-{option(gen, 'trajectory', 'orbit')}-s{option(gen, 'seed', 0)}"
    return f"scene{k}"


def _results_markdown(results: Mapping[str, Any], entries: list[dict]) -> str:
    """``results.md``: the mIoU table (the paper's Table I layout), margins and the other tables."""
    methods, names = results["methods"], results["scenes"]
    md = [
        f"# Evaluation: {results['experiment']} "
        f"(seed {results['seed']}, poses: {results['poses']})",
        "",
        "mIoU (%) over the clicked classes, per scene, with the mean over scenes "
        "(layout of the paper's Table I).",
        "",
        results_table(results["miou"], methods, names),
        "",
    ]
    if results["margins"]:
        md += ["Margins of the fused system (mean mIoU, points):", ""]
        md += [f"- {k}: {v:+.1f}" for k, v in results["margins"].items()]
        md.append("")
    md += _extra_tables(entries, methods, names)
    md += ["Overlays: " + ", ".join(f"`{p}`" for e in entries for p in e["overlays"]), ""]
    return "\n".join(md)


def _extra_tables(entries: list[dict], methods: Sequence[str], names: Sequence[str]) -> list[str]:
    """Markdown of the subset, part and per-class tables (those with any value)."""
    md: list[str] = []
    for key, title in (
        ("unseen", "mIoU (%) on instances not visible at click time"),
        ("unclicked", "mIoU (%) on the instances that were not clicked"),
    ):
        tab = scene_table(entries, methods, key, "miou")
        if any(v is not None for row in tab.values() for v in row.values()):
            md += [f"{title}:", "", results_table(tab, methods, names), ""]
            md += _subset_per_class(entries, key, title)
    part = scene_table(entries, methods, "part", "part_iou")
    if any(v is not None for row in part.values() for v in row.values()):
        md += [
            "IoU (%) of the part class (the split of the class into parts):",
            "",
            results_table(part, methods, names),
            "",
            "mIoU (%) of the classes before the part click:",
            "",
            results_table(scene_table(entries, methods, "before_part", "miou"), methods, names),
            "",
        ]
    per_class = []
    for e in entries:
        for m, res in e["methods"].items():
            row = {"scene": e["scene"], "method": m}
            row.update({c: fmt_pct(v) for c, v in res["per_class_iou"].items()})
            row["pixel acc"] = fmt_pct(res["pixel_accuracy"])
            per_class.append(row)
    if per_class:
        from ffframework.io.tables import markdown_table

        cols = [
            "scene",
            "method",
            *dict.fromkeys(c for e in entries for c in e["classes"]),
            "pixel acc",
        ]
        md += ["Per-class IoU (%):", "", markdown_table(per_class, cols), ""]
    return md


def _subset_per_class(entries: list[dict], key: str, title: str) -> list[str]:
    """Per-class IoU on a subset, for the classes with ground truth in it.

    A subset's mIoU averages over every class a method predicts there, so with one class
    in the subset (the unclicked chairs) it is that class's IoU over the number of classes
    predicted; the class's own IoU (its recall: the subset holds no other ground truth) is
    the telling number.
    """
    from ffframework.io.tables import markdown_table

    rows, present = [], {}
    for e in entries:
        for m, res in e["methods"].items():
            sub = res.get(key)
            if not sub or not sub.get("confusion_matrix"):
                continue
            gt = np.asarray(sub["confusion_matrix"]).sum(axis=1)
            names = [c for c, n in zip(sub["classes"], gt, strict=True) if n > 0]
            present.update(dict.fromkeys(names))
            row = {"scene": e["scene"], "method": m}
            row.update({c: fmt_pct(sub["per_class_iou"].get(c)) for c in names})
            rows.append(row)
    if not rows or not present:
        return []
    where = title.split(" on ", 1)[1]
    head = f"Per-class IoU (%) on {where} (the classes with ground truth there):"
    return [head, "", markdown_table(rows, ["scene", "method", *present]), ""]


# --------------------------------------------------------------------------- a finished run


def score_run(
    system: Any,
    dataset: Any,
    *,
    head: str = DEFAULT_HEAD,
    knn: bool = True,
    fraction: float = 0.05,
    min_frames: int = 3,
    label_names_override: Mapping | None = None,
    out_dir: Path | None = None,
    chunk: int = 4096,
    readout: Mapping[str, Any] | None = None,
) -> dict[str, Any]:
    """Score the segmentation of a finished ``ffusion run`` (for its ``metrics.json``).

    The system's clicks define the classes; frames with a label image and an estimated
    pose (other than the clicked frames) are scored, an even ~5% of them. The 2D baseline
    is scored on the same frames with the system's front-end and clicks.

    Args:
        system: The :class:`~ffframework.slam.system.OnlineSystem` after its run.
        dataset: The dataset it ran on.
        head: Label head option used for the fused segmentation.
        knn: Also score ``feature_knn_2d`` (needs the system's front-end).
        fraction: Share of labelled frames scored.
        min_frames: At least this many scored frames.
        label_names_override: ``{label id: name}`` when the labels have no ``classes.json``.
        out_dir: When given, overlay PNGs of the scored frames are written to
            ``out_dir/segmentation/``.
        chunk: Rays per render call.
        readout: :func:`~ffframework.labels.segment.classify_view` readout keywords
            (``segmentation.readout`` and its settings; None: the full readout).

    Returns:
        ``{}`` when nothing can be scored (no clicks or no labels), else ``miou``,
        ``per_class_iou``, ``pixel_accuracy``, ``scored_frames``, ``head`` and, with
        ``knn``, the same under ``feature_knn_2d`` and ``feature_knn_2d_centred``.
    """
    state = system.state
    classes = list(state.class_names)
    clicks = [Click(c.frame, c.u, c.v, c.cls) for c in state.clicks]
    if not classes or not clicks:
        return {}
    # frames the tracker rejected carry only the last good pose: not scored
    tracked_frames = getattr(system, "tracked_trajectory", None)
    idx = tracked_frames()[0] if tracked_frames is not None else state.trajectory()[0]
    tracked = set(idx)
    candidates = [i for i in labelled_frames(dataset) if i in tracked]
    if not candidates:
        return {}
    frames_idx = select_eval_frames(
        candidates, fraction=fraction, min_count=min_frames, exclude={c.frame for c in clicks}
    )
    id_to_name = label_names(getattr(dataset, "class_names", None), label_names_override)
    frames = EvalFrames.load(dataset, frames_idx, classes, id_to_name)
    k = int(system.renderer.feature_dim)
    if head != "semantic_mlp" and k == 0:
        head = "semantic_mlp"  # no features to read: the semantic head is the only readout
    preds = readout_heads(
        system, {head: build_head(head, k)}, frames, dataset.intrinsics, chunk, readout
    )
    out: dict[str, Any] = {"head": head, **brief(score_predictions(frames, preds[head]).to_dict())}
    panels: dict[str, dict[int, np.ndarray]] = {f"fused/{head}": preds[head]}
    if knn and getattr(system, "frontend", None) is not None:
        knn = run_knn_2d_variants(
            system.frontend, dataset, clicks, frames, classes, str(system.device), (False, True)
        )
        out["feature_knn_2d"] = brief(score_predictions(frames, knn[False].preds).to_dict())
        panels["feature_knn_2d"] = knn[False].preds
        out["feature_knn_2d_centred"] = brief(score_predictions(frames, knn[True].preds).to_dict())
    if out_dir is not None:
        seg = Path(out_dir) / "segmentation"
        for i in frames.frames:
            overlay_panel(
                seg / f"frame{i:06d}.png",
                frames.rgb[i],
                _panels(frames, i, panels),
                len(classes),
                classes,
            )
        out["segmentation_dir"] = str(seg)
    return out
