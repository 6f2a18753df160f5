"""Scoring the methods' predictions: per scene (mIoU, per-class IoU, subsets) and over scenes.

Every score of one scene is computed from one confusion matrix accumulated over its
scored frames (:mod:`ffframework.eval.metrics`); a method's entry of ``results.json``
adds the scores on pixel subsets (:mod:`ffframework.eval.masks`) and, with a part
split, the part's IoU and the scores before the part click. Over the scenes of an
experiment each method gets the mean of its per-scene mIoUs, and the fused system its
margins over the baselines.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from typing import Any

import numpy as np
from torch import Tensor

from ffframework.eval.frames import EvalFrames
from ffframework.eval.groundtruth import IGNORE, PartSplit
from ffframework.eval.methods import DEFAULT_HEAD, method_name
from ffframework.eval.metrics import SegmentationScore
from ffframework.eval.runner import MethodRun

__all__ = [
    "score_predictions",
    "score_method",
    "kept_fraction",
    "brief",
    "mean_score",
    "scene_table",
    "margins",
]


def score_predictions(
    frames: EvalFrames,
    preds: Mapping[int, Any],
    mask_of: Mapping[int, Tensor] | None = None,
    classes: Sequence[str] | None = None,
    gt: Mapping[int, Tensor] | None = None,
) -> SegmentationScore:
    """Score ``preds`` (frame -> ``(H, W)`` ids) against the frames' ground truth.

    Args:
        frames: The scored frames.
        preds: Predictions per frame (tensor or array).
        mask_of: Optional frame -> ``(H, W)`` bool mask of the pixels to score; pixels
            whose ground truth is ignored are not scored either way.
        classes: Class names (default ``frames.classes``).
        gt: Ground truth to use instead of ``frames.gt`` (e.g. before a part split).

    Raises:
        ValueError: A scored frame has no prediction.
    """
    score = SegmentationScore(list(classes or frames.classes), ignore_index=IGNORE)
    for i in frames.frames:
        if i not in preds:
            raise ValueError(f"eval: no prediction for scored frame {i}")
        p = preds[i]
        p = p.numpy() if isinstance(p, Tensor) else np.asarray(p)
        target = (gt or frames.gt)[i]
        m = None if mask_of is None else mask_of.get(i)
        score.add(p, target.numpy(), frame=i, mask=None if m is None else m.numpy())
    return score


def score_method(
    run: MethodRun,
    frames: EvalFrames,
    *,
    masks: Mapping[str, Mapping[int, Tensor]] | None = None,
    split: PartSplit | None = None,
    coverage_frames: EvalFrames | None = None,
) -> dict[str, Any]:
    """A method's entry of ``results.json`` for one scene.

    Args:
        run: The method's predictions on the scored frames.
        frames: The scored frames (with the part split, if any).
        masks: Subset name (``unseen``, ``unclicked``) -> frame -> bool mask; each is
            scored under its name.
        split: The part split, if the scene has one.
        coverage_frames: The scored frames without the part split (the classes before
            the part click); needed with ``split`` to score ``before_part``.

    Returns:
        The scores (:meth:`SegmentationScore.to_dict`), ``wall_s``, ``info``, one score
        per subset and, with ``split``, ``part`` (the part's and its parent's IoU and
        the share of each earlier class kept) and ``before_part`` (the scores of the
        map frozen before the part click, also on the ``unclicked`` subset).
    """
    masks = masks or {}
    res = {
        **score_predictions(frames, run.preds).to_dict(),
        "wall_s": round(run.wall_s, 2),
        "info": run.info,
    }
    for key, mask in masks.items():
        res[key] = score_predictions(frames, run.preds, mask_of=mask).to_dict()
    if split is None:
        return res
    res["part"] = {
        "class": split.part_class,
        "parent": split.parent,
        "part_iou": res["per_class_iou"].get(split.part_class),
        "parent_iou": res["per_class_iou"].get(split.parent),
    }
    before = run.snapshots.get("before_part")
    if before is not None and coverage_frames is not None:
        res["before_part"] = score_predictions(coverage_frames, before).to_dict()
        if "unclicked" in masks:
            res["before_part"]["unclicked"] = score_predictions(
                coverage_frames, before, mask_of=masks["unclicked"]
            ).to_dict()
        classes = frames.classes
        res["part"]["kept"] = kept_fraction(
            before, run.preds, frames, classes[:-1], len(classes) - 1
        )
    return res


def kept_fraction(
    before: Mapping[int, np.ndarray],
    after: Mapping[int, np.ndarray],
    frames: EvalFrames,
    old: Sequence[str],
    new_id: int,
) -> dict[str, float | None]:
    """Per earlier class, the share of its pixels that keep it or go to the new class.

    Over the scored pixels predicted as the class before the new class was added: 1.0
    means nothing was forgotten, the new class only split pixels off.

    Args:
        before: frame -> ``(H, W)`` predictions before the new class.
        after: frame -> ``(H, W)`` predictions after it.
        frames: The scored frames.
        old: The earlier class names, in class-id order.
        new_id: Class id of the new class.

    Returns:
        Class name -> share (None where the class was never predicted before).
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


def brief(scores: Mapping[str, Any]) -> dict[str, Any]:
    """The headline of a :meth:`SegmentationScore.to_dict`: mIoU, class IoUs, accuracy, frames."""
    return {
        "miou": scores["miou"],
        "per_class_iou": scores["per_class_iou"],
        "pixel_accuracy": scores["pixel_accuracy"],
        "scored_frames": scores["frames"],
    }


def mean_score(values: Iterable[float | None]) -> float | None:
    """Mean of the finite values (None and nan left out); None when there is none."""
    vals = [v for v in values if v is not None and math.isfinite(v)]
    return float(np.mean(vals)) if vals else None


def scene_table(
    entries: Sequence[Mapping[str, Any]], methods: Sequence[str], *path: str
) -> dict[str, dict[str, Any]]:
    """``{method: {scene: value}}`` of one score of every scene entry.

    Args:
        entries: The scenes' entries of ``results.json`` (see :func:`score_method`).
        methods: Row names; a method a scene did not run gets None there.
        *path: Keys of the value in a method's entry, e.g. ``("miou",)`` or
            ``("unseen", "miou")``; a missing or None level gives None.
    """

    def value(res: Any) -> Any:
        for key in path:
            res = (res or {}).get(key)
        return res

    return {m: {e["scene"]: value(e["methods"].get(m)) for e in entries} for m in methods}


def margins(table: Mapping[str, Mapping[str, Any]], methods: Sequence[str]) -> dict[str, float]:
    """Mean-mIoU margins (points) of each fused front-end's default head over the baselines.

    Args:
        table: ``{method: {scene: mIoU}}`` (see :func:`scene_table`).
        methods: The row names, in table order.

    Returns:
        ``{"<fused row> - <baseline row>": points}`` for the ``feature_knn_2d`` and
        ``feature_knn_2d_centred`` rows of the same front-end, ``ilabel`` and
        ``no_features``, where both means are defined.
    """
    out: dict[str, float] = {}
    for m in methods:
        if not (m.startswith("fused[") and m.endswith("/" + DEFAULT_HEAD)):
            continue
        fe = m[len("fused[") : m.index("]")]
        mine = mean_score(table[m].values())
        knn = [method_name(kind, fe) for kind in ("feature_knn_2d", "feature_knn_2d_centred")]
        for base in (*knn, "ilabel", "no_features"):
            if base in table and mine is not None:
                theirs = mean_score(table[base].values())
                if theirs is not None:
                    out[f"{m} - {base}"] = round(100 * (mine - theirs), 2)
    return out
