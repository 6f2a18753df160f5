"""A method's scores on one scene (subsets, part split) and the aggregation over scenes."""

import numpy as np
import pytest
import torch

from ffframework.eval.frames import EvalFrames
from ffframework.eval.groundtruth import IGNORE, PartSplit
from ffframework.eval.runner import MethodRun
from ffframework.eval.scoring import kept_fraction, margins, scene_table, score_method

FUSED = "fused[fe]/feature_nn"
KNN = "feature_knn_2d[fe]"


def _frames(classes, gt):
    f = EvalFrames(list(classes), [0])
    f.gt[0] = torch.as_tensor(gt, dtype=torch.int64)
    return f


def test_score_method_scores_subsets_and_the_part_split():
    # classes: table 0, mug 1, handle 2 (the part class); one ignored pixel
    frames = _frames(["table", "mug", "handle"], [[0, 1, 2, IGNORE]])
    coverage = _frames(["table", "mug"], [[0, 1, 1, IGNORE]])
    before = {0: np.array([[0, 1, 1, 0]])}
    after = {0: np.array([[0, 2, 2, 1]])}  # the handle took a mug pixel: kept for mug
    run = MethodRun(after, 1.234, {"k": 1}, {"before_part": before})
    mask = {0: torch.tensor([[False, True, True, True]])}
    res = score_method(
        run,
        frames,
        masks={"unclicked": mask},
        split=PartSplit("mug", "handle", (2,)),
        coverage_frames=coverage,
    )
    assert res["wall_s"] == 1.23 and res["info"] == {"k": 1}
    assert res["per_class_iou"] == {"table": 1.0, "mug": 0.0, "handle": 0.5}
    assert res["unclicked"]["scored_pixels"] == 2  # the masked-in ignored pixel is not scored
    assert res["part"] == {
        "class": "handle",
        "parent": "mug",
        "part_iou": 0.5,
        "parent_iou": 0.0,
        "kept": {"table": 1.0, "mug": 1.0},
    }
    assert res["before_part"]["miou"] == 1.0
    assert res["before_part"]["unclicked"]["per_class_iou"] == {"table": None, "mug": 1.0}


def test_kept_fraction_counts_pixels_lost_to_other_old_classes():
    frames = _frames(["a", "b", "new"], [[0, 0, 1, IGNORE]])
    before = {0: np.array([[0, 0, 1, 1]])}
    after = {0: np.array([[2, 1, 1, 0]])}  # a: one to the new class, one lost to b
    assert kept_fraction(before, after, frames, ["a", "b"], 2) == {"a": 0.5, "b": 1.0}
    assert kept_fraction(before, after, frames, ["a", "b", "c"], 3)["c"] is None


def test_scene_table_and_margins_over_scenes():
    entries = [
        {"scene": "s1", "methods": {FUSED: {"miou": 0.6, "part": None}, KNN: {"miou": 0.4}}},
        {"scene": "s2", "methods": {FUSED: {"miou": 0.8}, "ilabel": {"miou": float("nan")}}},
    ]
    methods = [FUSED, KNN, "ilabel"]
    table = scene_table(entries, methods, "miou")
    assert table[KNN] == {"s1": 0.4, "s2": None}  # a scene that did not run it
    assert scene_table(entries, methods, "part", "part_iou")[FUSED] == {"s1": None, "s2": None}
    # means over the scenes with a finite value; ilabel has none, so no margin over it
    assert margins(table, methods) == {f"{FUSED} - {KNN}": pytest.approx(30.0)}
