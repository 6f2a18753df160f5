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

Methods (see :mod:`ffframework.eval.runner`): ``fused`` with every requested front-end
and label head, ``feature_knn_2d`` with every requested front-end, ``ilabel``.
"""

from __future__ import annotations

import math
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch

from ffframework.datasets.clicks import Click, load_clicks
from ffframework.eval.frames import select_eval_frames
from ffframework.eval.groundtruth import IGNORE, label_names
from ffframework.eval.report import fmt_pct, overlay_panel, results_table, write_results
from ffframework.eval.runner import MethodRun, run_fused, run_knn_2d
from ffframework.eval.scoring import EvalFrames, PartSplit, score_predictions
from ffframework.labels.clicks import validate_against_dataset
from ffframework.plugins import registry

__all__ = [
    "run_experiment",
    "evaluate_scene",
    "score_run",
    "resolve_clicks",
    "labelled_frames",
    "part_click",
    "method_name",
    "DEFAULT_HEAD",
]

#: The label head reported as "the fused system" in tables and margins (the best of the
#: three measured in docs/results.md).
DEFAULT_HEAD = "feature_nn"


def method_name(kind: str, frontend: str | None = None, head: str | None = None) -> str:
    """Row name: ``fused[efficientnet_lite0]/feature_nn``, ``feature_knn_2d[...]``, ``ilabel``."""
    if kind == "fused":
        return f"fused[{frontend}]/{head}"
    if kind == "feature_knn_2d":
        return f"feature_knn_2d[{frontend}]"
    return kind


def _get(cfg: Any, key: str, default: Any = None) -> Any:
    from ffframework.slam.system import config_value

    return config_value(cfg, key, default)


def _plain(x: Any) -> Any:
    from omegaconf import DictConfig, ListConfig, OmegaConf

    return OmegaConf.to_container(x, resolve=True) if isinstance(x, DictConfig | ListConfig) else x


def _abs(path: str) -> Path:
    try:
        from hydra.utils import to_absolute_path

        return Path(to_absolute_path(str(path)))
    except (ImportError, ValueError):
        return Path(path).expanduser().resolve()


# --------------------------------------------------------------------------- clicks


def _click_from_mapping(entry: Mapping, where: str) -> Click:
    missing = [k for k in ("frame", "u", "v", "class") if k not in entry]
    if missing:
        raise ValueError(f"{where}: click {dict(entry)!r} lacks {', '.join(missing)}")
    return Click(int(entry["frame"]), float(entry["u"]), float(entry["v"]), str(entry["class"]))


def resolve_clicks(spec: Any, dataset: Any) -> tuple[list[Click], str]:
    """The clicks of a scene: a file, an inline list, or the dataset's own ``clicks.json``.

    Args:
        spec: A click-file path, a list of ``{frame, u, v, class}``, or None.
        dataset: The scene's dataset (its ``root/clicks.json`` is used when ``spec`` is None).

    Returns:
        ``(clicks, where they came from)``.

    Raises:
        FileNotFoundError: No clicks given and the dataset has no ``clicks.json``.
    """
    spec = _plain(spec)
    if isinstance(spec, list | tuple):
        return [
            _click_from_mapping(e, f"inline clicks entry {i}") for i, e in enumerate(spec)
        ], "inline"
    if spec:
        path = _abs(str(spec))
        return load_clicks(path), str(path)
    own = getattr(dataset, "clicks", None)
    if callable(own):  # the synthetic scene's clicks.json, mapped to the selected/resized frames
        return list(own()), f"{getattr(dataset, 'root', 'dataset')}/clicks.json"
    root = getattr(dataset, "root", None)
    if root is not None and (Path(root) / "clicks.json").is_file():
        path = Path(root) / "clicks.json"
        return load_clicks(path), str(path)
    raise FileNotFoundError(
        f"eval: no clicks given for dataset {getattr(dataset, 'name', dataset)!r} and it has no "
        "clicks.json; pass clicks=FILE (a JSON/YAML list of {frame, u, v, class})"
    )


def part_click(
    dataset: Any, frame: int, parent_id: int, part_values: Sequence[int], cls: str
) -> Click:
    """A click on the most interior pixel (with valid depth) of a part in ``frame``.

    The part's largest connected region of ``parent_id`` pixels with a part id in
    ``part_values`` is taken and the pixel farthest from its border is clicked, as a
    user would click the middle of a mug handle.

    Raises:
        ValueError: The part is not visible in ``frame``.
    """
    from scipy import ndimage

    f = dataset[frame]
    parts = f.extras.get("part")
    if f.labels is None or parts is None:
        raise ValueError(f"eval: frame {frame} has no labels/part ids to place the part click")
    parts = np.asarray(parts)
    mask = (
        (f.labels.numpy() == parent_id) & np.isin(parts, list(part_values)) & (f.depth.numpy() > 0)
    )
    lab, n = ndimage.label(mask)
    if n == 0:
        raise ValueError(
            f"eval: no pixel of part {list(part_values)} of class id {parent_id} with valid depth "
            "in "
            f"frame {frame}; set eval.part.click to place the part click by hand"
        )
    sizes = ndimage.sum(mask, lab, index=range(1, n + 1))
    region = lab == (int(np.argmax(sizes)) + 1)
    dist = ndimage.distance_transform_edt(region)
    v, u = np.unravel_index(int(np.argmax(dist)), dist.shape)
    return Click(int(frame), float(u) + 0.5, float(v) + 0.5, cls)


def _part_values(dataset: Any, part_cfg: Mapping[str, Any]) -> tuple[int, ...]:
    """Part ids of the split: ``part_values``, or the ids named ``part_name`` in ``parts.json``."""
    if part_cfg.get("part_values") is not None:
        return tuple(int(v) for v in _listify(part_cfg["part_values"]))
    name = str(part_cfg.get("part_name", part_cfg.get("class", "")))
    names = getattr(dataset, "part_names", None) or {}
    values = tuple(int(i) for i, n in names.items() if n == name)
    if not values:
        raise ValueError(
            f"eval.part: the dataset has no part named {name!r} (parts: {dict(names)}); "
            "set eval.part.part_values"
        )
    return values


def _auto_part_click(
    dataset: Any, part_cfg: Mapping[str, Any], parent_id: int, values: Sequence[int], cls: str
) -> Click:
    """The part click.

    On frame ``part.frame`` (default 0, always a keyframe) if the part shows there, else the
    scene's own part click (``clicks_parts.json``), whose frame then becomes a keyframe when
    it arrives.
    """
    frame = int(part_cfg.get("frame", 0))
    try:
        return part_click(dataset, frame, parent_id, values, cls)
    except ValueError:
        own = getattr(dataset, "clicks", None)
        if callable(own):
            found = [c for c in own(parts=True)]
            if found:
                return Click(found[0].frame, found[0].u, found[0].v, cls)
        raise


# --------------------------------------------------------------------------- frames


def labelled_frames(dataset: Any, limit: int | None = None) -> list[int]:
    """Indices of frames with a label image (without reading images when the layout allows)."""
    n = len(dataset) if limit is None else min(len(dataset), int(limit))
    labels_dir = getattr(dataset, "labels_dir", None)
    records = getattr(dataset, "records", None)
    pattern = getattr(dataset, "label_pattern", None)
    if labels_dir is not None and records is not None and pattern is not None:
        return [
            i for i in range(n) if (Path(labels_dir) / pattern.format(id=records[i].id)).is_file()
        ]
    return [i for i in range(n) if dataset[i].labels is not None]


def _visible_instances(dataset: Any, frames: Sequence[int]) -> set[int]:
    seen: set[int] = set()
    for i in frames:
        inst = dataset[i].extras.get("instance")
        if inst is None:
            raise ValueError(
                f"eval.unseen needs instance ids (frame.extras['instance']); frame {i} has none"
            )
        seen |= set(torch.unique(torch.as_tensor(inst)).tolist())
    return seen


def _clicked_instances(dataset: Any, clicks: Sequence[Click]) -> set[int]:
    """Instance ids under the clicks (what the user actually pointed at)."""
    out: set[int] = set()
    for c in clicks:
        inst = dataset[c.frame].extras.get("instance")
        if inst is None:
            raise ValueError(
                "eval.unclicked needs instance ids (frame.extras['instance']); "
                f"frame {c.frame} has none"
            )
        r, col = int(c.v), int(c.u)
        out.add(int(torch.as_tensor(inst)[r, col]))
    return out


# --------------------------------------------------------------------------- one scene


def _frontend_names(cfg: Any) -> list[str]:
    names = _plain(_get(cfg, "eval.frontends"))
    if names:
        return [str(n) for n in ([names] if isinstance(names, str) else names)]
    try:
        from hydra.core.hydra_config import HydraConfig

        choice = HydraConfig.get().runtime.choices.get("frontend")
        if choice:
            return [str(choice)]
    except (ImportError, ValueError):
        pass
    target = _get(cfg, "frontend._target_")
    for name, plugin in registry.discover()["frontend"].items():
        if plugin.spec.target == target:
            return [name]
    raise ValueError("eval: cannot tell the front-end; set eval.frontends=[NAME, ...]")


def evaluate_scene(
    cfg: Any, scene: Mapping[str, Any], out_dir: Path, log: Any = print
) -> dict[str, Any]:
    """Run every method on one scene and score it; writes overlays under ``out_dir``.

    Returns:
        The scene's entry of ``results.json``.
    """
    from omegaconf import OmegaConf

    ev = _get(cfg, "eval", {})
    name = str(scene.get("name") or "scene")
    ds_cfg = OmegaConf.merge(cfg.dataset, OmegaConf.create(_plain(scene.get("dataset")) or {}))
    t0 = time.perf_counter()
    dataset = registry.build("dataset", ds_cfg)
    n_frames = len(dataset)
    max_frames = _get(cfg, "max_frames")
    if max_frames:
        n_frames = min(n_frames, int(max_frames))
    if n_frames < len(dataset):
        dataset = _Prefix(dataset, n_frames)

    raw_clicks, click_source = resolve_clicks(scene.get("clicks") or _get(cfg, "clicks"), dataset)
    clicks, problems = validate_against_dataset(raw_clicks, dataset)
    if not clicks:
        raise ValueError(f"eval: scene {name}: no usable click ({[p.message for p in problems]})")
    at = _get(ev, "clicks_at")
    schedule_at = {c: max(int(at), c.frame) for c in clicks} if at is not None else {}
    classes = list(dict.fromkeys(c.cls for c in clicks))

    id_to_name = label_names(getattr(dataset, "class_names", None), _plain(_get(ev, "label_names")))
    part_cfg = _plain(_get(ev, "part"))
    split: PartSplit | None = None
    snapshot: dict[str, int] = {}
    if part_cfg:
        parent = str(part_cfg["parent"])
        if parent not in classes:
            raise ValueError(f"eval.part.parent {parent!r} is not a clicked class ({classes})")
        pclass = str(part_cfg.get("class", f"{parent}_part"))
        values = _part_values(dataset, part_cfg)
        split = PartSplit(parent, pclass, values)
        parent_ids = [i for i, n in id_to_name.items() if n == parent]
        if not parent_ids:
            raise ValueError(
                f"eval.part.parent {parent!r} is not a ground-truth class ({id_to_name})"
            )
        if part_cfg.get("click"):
            pc = part_cfg["click"]
            pclick = Click(int(pc["frame"]), float(pc["u"]), float(pc["v"]), pclass)
        else:
            pclick = _auto_part_click(dataset, part_cfg, parent_ids[0], values, pclass)
        pat = part_cfg.get("at")
        if pat is None:
            pat = int(round(float(part_cfg.get("at_fraction", 0.5)) * (n_frames - 1)))
        pat = max(int(pat), pclick.frame)
        clicks = [*clicks, pclick]
        schedule_at[pclick] = pat
        classes.append(pclass)
        snapshot = {"before_part": pat}

    candidates = labelled_frames(dataset)
    eval_frames = select_eval_frames(
        candidates,
        frames=_plain(_get(ev, "frames")),
        fraction=float(_get(ev, "fraction", 0.05)),
        count=_get(ev, "count"),
        min_count=int(_get(ev, "min_frames", 3)),
        exclude={c.frame for c in clicks} if bool(_get(ev, "exclude_click_frames", True)) else (),
        start_fraction=float(_get(ev, "start_fraction", 0.0)),
    )
    frames = EvalFrames.load(dataset, eval_frames, classes, id_to_name, split)
    coverage_frames = (
        EvalFrames.load(dataset, eval_frames, classes[:-1], id_to_name)
        if split is not None
        else None
    )
    unseen_mask: dict[int, torch.Tensor] | None = None
    if bool(_get(ev, "unseen", False)):
        click_frames = sorted({c.frame for c in clicks})
        seen = _visible_instances(dataset, click_frames)
        background = set(int(b) for b in _listify(_get(ev, "background_instances", [0])))
        unseen_mask = {}
        for i in eval_frames:
            inst = frames.instance[i]
            m = torch.ones_like(inst, dtype=torch.bool)
            for s in seen | background:
                m &= inst != s
            unseen_mask[i] = m
    unclicked_mask: dict[int, torch.Tensor] | None = None
    if bool(_get(ev, "unclicked", False)):
        # instances under the one-click-per-class clicks (a part click defines a part,
        # not a new instance: the instance it lands on still counts as unclicked)
        clicked = _clicked_instances(dataset, clicks[:-1] if split is not None else clicks)
        background = set(int(b) for b in _listify(_get(ev, "background_instances", [0])))
        unclicked_mask = {}
        for i in eval_frames:
            inst = frames.instance[i]
            m = torch.ones_like(inst, dtype=torch.bool)
            for s in clicked | background:
                m &= inst != s
            unclicked_mask[i] = m
    log(
        f"[eval] scene {name}: {n_frames} frames, classes {classes}, clicks from {click_source}, "
        f"scoring frames {eval_frames}"
    )

    methods = [str(m) for m in _listify(_get(ev, "methods", ["fused", "feature_knn_2d", "ilabel"]))]
    heads = [str(h) for h in _listify(_get(ev, "heads", [DEFAULT_HEAD]))]
    runs: dict[str, MethodRun] = {}
    for fe in _frontend_names(cfg):
        system = None
        if "fused" in methods:
            log(f"[eval] scene {name}: fused system with {fe} ({n_frames} frames)")
            fused, system = run_fused(
                cfg,
                dataset,
                clicks,
                frames,
                heads,
                frontend=fe,
                schedule_at=schedule_at,
                snapshot_before=snapshot,
                chunk=int(_get(ev, "chunk", 4096)),
            )
            for h, r in fused.items():
                runs[method_name("fused", fe, h)] = r
        if "feature_knn_2d" in methods:
            frontend = (
                system.frontend if system is not None and system.frontend is not None else None
            )
            if frontend is None:
                frontend = registry.build("frontend", registry.config_for("frontend", fe))
            dev = str(_get(cfg, "device", "cpu"))
            knn = run_knn_2d(frontend, dataset, clicks, frames, classes, device=dev)
            if (
                split is not None
            ):  # the baseline with the coverage clicks only ("before the part click")
                before = run_knn_2d(
                    frontend, dataset, clicks[:-1], frames, classes[:-1], device=dev
                )
                knn.snapshots["before_part"] = before.preds
            runs[method_name("feature_knn_2d", fe)] = knn
        del system
    if "ilabel" in methods:
        log(f"[eval] scene {name}: ilabel (features off, colour on)")
        overrides = _plain(_get(ev, "ilabel_overrides")) or {
            "features": False,
            "scene": {"colour": True},
        }
        il, _ = run_fused(
            cfg,
            dataset,
            clicks,
            frames,
            ["semantic_mlp"],
            frontend=None,
            overrides=overrides,
            schedule_at=schedule_at,
            snapshot_before=snapshot,
            chunk=int(_get(ev, "chunk", 4096)),
        )
        runs["ilabel"] = il["semantic_mlp"]
    unknown = set(methods) - {"fused", "feature_knn_2d", "ilabel"}
    if unknown:
        raise ValueError(
            f"eval.methods: unknown {sorted(unknown)}; choose from fused, feature_knn_2d, ilabel"
        )

    entry: dict[str, Any] = {
        "scene": name,
        "dataset": getattr(dataset, "name", "dataset"),
        "frames_total": n_frames,
        "scored_frames": eval_frames,
        "classes": classes,
        "clicks": [c.to_dict() for c in clicks],
        "click_source": click_source,
        "click_problems": [p.message for p in problems],
        "methods": {},
    }
    for mname, run in runs.items():
        score = score_predictions(frames, run.preds)
        res = {**score.to_dict(), "wall_s": round(run.wall_s, 2), "info": run.info}
        if unseen_mask is not None:
            res["unseen"] = score_predictions(frames, run.preds, mask_of=unseen_mask).to_dict()
        if unclicked_mask is not None:
            res["unclicked"] = score_predictions(
                frames, run.preds, mask_of=unclicked_mask
            ).to_dict()
        if split is not None:
            res["part"] = {
                "class": split.part_class,
                "parent": split.parent,
                "part_iou": res["per_class_iou"].get(split.part_class),
                "parent_iou": res["per_class_iou"].get(split.parent),
            }
            before = run.snapshots.get("before_part")
            if before is not None and coverage_frames is not None:
                res["before_part"] = score_predictions(coverage_frames, before).to_dict()
                if unclicked_mask is not None:
                    res["before_part"]["unclicked"] = score_predictions(
                        coverage_frames, before, mask_of=unclicked_mask
                    ).to_dict()
                res["part"]["kept"] = _kept_fraction(
                    before, run.preds, frames, classes[:-1], len(classes) - 1
                )
        entry["methods"][mname] = res
    entry["wall_s"] = round(time.perf_counter() - t0, 1)

    n_over = int(_get(ev, "overlays", 3))
    pick = (
        eval_frames[:: max(1, math.ceil(len(eval_frames) / n_over))][:n_over] if n_over > 0 else []
    )
    entry["overlays"] = []
    for i in pick:
        panels = {"ground truth": frames.gt[i].numpy()}
        panels.update({m: r.preds[i] for m, r in runs.items()})
        path = overlay_panel(
            out_dir / "overlays" / f"{_safe(name)}_frame{i:04d}.png",
            frames.rgb[i],
            panels,
            len(classes),
            classes,
        )
        entry["overlays"].append(str(path.relative_to(out_dir)))
    click_frame = clicks[0].frame
    dots = [(c.u, c.v, classes.index(c.cls)) for c in clicks if c.frame == click_frame]
    f0 = dataset[click_frame]
    path = overlay_panel(
        out_dir / "overlays" / f"{_safe(name)}_clicks.png",
        f0.rgb,
        {},
        len(classes),
        classes,
        clicks=dots,
    )
    entry["overlays"].append(str(path.relative_to(out_dir)))
    for mname, res in entry["methods"].items():
        log(
            f"[eval] scene {name}: {mname:<40} mIoU {fmt_pct(res['miou'])}  "
            f"acc {fmt_pct(res['pixel_accuracy'])}"
        )
    return entry


def _kept_fraction(
    before: Mapping[int, np.ndarray],
    after: Mapping[int, np.ndarray],
    frames: EvalFrames,
    old: Sequence[str],
    new_id: int,
) -> dict[str, float | None]:
    """Per earlier class, the share of its pixels that keep it or go to the new class.

    Over the scored pixels predicted as the class before the new class was added: 1.0
    means nothing was forgotten, the new class only split pixels off.
    """
    out: dict[str, float | None] = {}
    for c, name in enumerate(old):
        had = kept = 0
        for i in frames.frames:
            scored = frames.gt[i].numpy() != IGNORE
            was = (np.asarray(before[i]) == c) & scored
            now = np.asarray(after[i])
            had += int(was.sum())
            kept += int((was & ((now == c) | (now == new_id))).sum())
        out[name] = round(kept / had, 6) if had else None
    return out


class _Prefix:
    """The first ``n`` frames of a dataset (``max_frames``)."""

    def __init__(self, dataset: Any, n: int) -> None:
        self._ds, self._n = dataset, int(n)

    def __len__(self) -> int:
        return self._n

    def __getitem__(self, i: int) -> Any:
        if not 0 <= i < self._n:
            raise IndexError(f"frame {i} out of range (max_frames={self._n})")
        return self._ds[i]

    def __getattr__(self, name: str) -> Any:
        return getattr(self._ds, name)


def _listify(x: Any) -> list:
    x = _plain(x)
    if x is None:
        return []
    return list(x) if isinstance(x, list | tuple) else [x]


def _safe(s: str) -> str:
    return "".join(ch if ch.isalnum() or ch in "-_." else "_" for ch in s)


# --------------------------------------------------------------------------- experiment


def run_experiment(cfg: Any, out_dir: Path, log: Any = print) -> dict[str, Any]:
    """Run every scene of the experiment; write ``results.json``/``results.md`` and overlays.

    Returns:
        The ``results.json`` content.
    """
    from omegaconf import OmegaConf

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    scenes = _plain(_get(cfg, "eval.scenes")) or [{"name": None, "dataset": {}}]
    t0 = time.perf_counter()
    entries = []
    for k, scene in enumerate(scenes):
        scene = dict(scene)
        if not scene.get("name"):
            scene["name"] = _scene_default_name(cfg, k)
        entries.append(evaluate_scene(cfg, scene, out_dir, log))
    methods = list(dict.fromkeys(m for e in entries for m in e["methods"]))
    names = [e["scene"] for e in entries]
    table = {m: {e["scene"]: e["methods"].get(m, {}).get("miou") for e in entries} for m in methods}
    means = {m: _mean(table[m].values()) for m in methods}
    results: dict[str, Any] = {
        "experiment": str(_get(cfg, "eval.name", "custom")),
        "seed": int(_get(cfg, "seed", 0)),
        "frontends": _frontend_names(cfg),
        "heads": [str(h) for h in _listify(_get(cfg, "eval.heads", [DEFAULT_HEAD]))],
        "default_head": DEFAULT_HEAD,
        "poses": str(_get(cfg, "eval.poses", "estimated")),
        "methods": methods,
        "scenes": names,
        "miou": table,
        "mean_miou": means,
        "margins": _margins(table, names, methods),
        "results": entries,
        "wall_s": round(time.perf_counter() - t0, 1),
        "config": OmegaConf.to_container(cfg, resolve=True) if OmegaConf.is_config(cfg) else None,
    }
    extra_tables = _extra_tables(entries, methods, names)
    md = [
        f"# Evaluation: {results['experiment']} "
        f"(seed {results['seed']}, poses: {results['poses']})",
        "",
        "mIoU (%) over the clicked classes, per scene, with the mean over scenes "
        "(layout of the paper's Table I).",
        "",
        results_table(table, methods, names),
        "",
    ]
    if results["margins"]:
        md += ["Margins of the fused system (mean mIoU, points):", ""]
        md += [f"- {k}: {v:+.1f}" for k, v in results["margins"].items()]
        md.append("")
    md += extra_tables
    md += ["Overlays: " + ", ".join(f"`{p}`" for e in entries for p in e["overlays"]), ""]
    write_results(out_dir, results, "\n".join(md))
    return results


def _scene_default_name(cfg: Any, k: int) -> str:
    path = _get(cfg, "dataset.path")
    if path:
        return Path(str(path)).name or f"scene{k}"
    gen = _get(cfg, "dataset.generator")
    if gen is not None:
        return f"synthetic-{_get(gen, 'trajectory', 'orbit')}-s{_get(gen, 'seed', 0)}"
    return f"scene{k}"


def _mean(values: Any) -> float | None:
    vals = [v for v in values if v is not None and math.isfinite(v)]
    return float(np.mean(vals)) if vals else None


def _margins(
    table: Mapping[str, Mapping[str, Any]], scenes: Sequence[str], methods: Sequence[str]
) -> dict[str, float]:
    """Mean-mIoU margins (points) of each fused front-end's default head over the baselines."""
    out: dict[str, float] = {}
    for m in methods:
        if not (m.startswith("fused[") and m.endswith("/" + DEFAULT_HEAD)):
            continue
        fe = m[len("fused[") : m.index("]")]
        mine = _mean(table[m].values())
        for base in (method_name("feature_knn_2d", fe), "ilabel"):
            if base in table and mine is not None:
                theirs = _mean(table[base].values())
                if theirs is not None:
                    out[f"{m} - {base}"] = round(100 * (mine - theirs), 2)
    return out


def _extra_tables(entries: list[dict], methods: Sequence[str], names: Sequence[str]) -> list[str]:
    md: list[str] = []
    for key, title in (
        ("unseen", "mIoU (%) on instances not visible at click time"),
        ("unclicked", "mIoU (%) on the instances that were not clicked"),
    ):
        tab = {
            m: {e["scene"]: e["methods"].get(m, {}).get(key, {}).get("miou") for e in entries}
            for m in methods
        }
        if any(v is not None for row in tab.values() for v in row.values()):
            md += [f"{title}:", "", results_table(tab, methods, names), ""]
    part = {
        m: {
            e["scene"]: (e["methods"].get(m, {}).get("part") or {}).get("part_iou") for e in entries
        }
        for m in methods
    }
    if any(v is not None for row in part.values() for v in row.values()):
        md += [
            "IoU (%) of the part class (the split of the class into parts):",
            "",
            results_table(part, methods, names),
            "",
        ]
        before = {
            m: {
                e["scene"]: (e["methods"].get(m, {}).get("before_part") or {}).get("miou")
                for e in entries
            }
            for m in methods
        }
        md += [
            "mIoU (%) of the classes before the part click:",
            "",
            results_table(before, methods, names),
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
        from ffframework.bench_report import markdown_table

        cols = [
            "scene",
            "method",
            *dict.fromkeys(c for e in entries for c in e["classes"]),
            "pixel acc",
        ]
        md += ["Per-class IoU (%):", "", markdown_table(per_class, cols), ""]
    return md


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

    Returns:
        ``{}`` when nothing can be scored (no clicks or no labels), else ``miou``,
        ``per_class_iou``, ``pixel_accuracy``, ``scored_frames``, ``head`` and, with
        ``knn``, the same under ``feature_knn_2d``.
    """
    from ffframework.eval.runner import _readout, _snapshot, build_head, run_knn_2d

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
    snap = _snapshot(system, {head: build_head(head, k)})
    preds = _readout(system, snap, frames, dataset.intrinsics, chunk)[head]
    out: dict[str, Any] = {"head": head, **_brief(score_predictions(frames, preds).to_dict())}
    panels: dict[str, dict[int, np.ndarray]] = {f"fused/{head}": preds}
    if knn and getattr(system, "frontend", None) is not None:
        base = run_knn_2d(
            system.frontend, dataset, clicks, frames, classes, device=str(system.device)
        )
        out["feature_knn_2d"] = _brief(score_predictions(frames, base.preds).to_dict())
        panels["feature_knn_2d"] = base.preds
    if out_dir is not None:
        seg = Path(out_dir) / "segmentation"
        for i in frames.frames:
            overlay_panel(
                seg / f"frame{i:06d}.png",
                frames.rgb[i],
                {"ground truth": frames.gt[i].numpy(), **{m: p[i] for m, p in panels.items()}},
                len(classes),
                classes,
            )
        out["segmentation_dir"] = str(seg)
    return out


def _brief(d: dict[str, Any]) -> dict[str, Any]:
    return {
        "miou": d["miou"],
        "per_class_iou": d["per_class_iou"],
        "pixel_accuracy": d["pixel_accuracy"],
        "scored_frames": d["frames"],
    }
