"""Sweep summary over seeds, results tables, eval-frame selection, ground-truth remapping."""

import json

import numpy as np
import pytest
import torch

from ffframework.cli.eval import summarize_main as main
from ffframework.eval.frames import select_eval_frames
from ffframework.eval.groundtruth import IGNORE, label_names, remap_labels, split_part
from ffframework.eval.report import overlay_panel, results_table
from ffframework.eval.summarize import summarize


def _job(root, name, seed, miou, overrides=("seed=0",), margins=None):
    d = root / name
    (d / ".hydra").mkdir(parents=True)
    (d / ".hydra" / "overrides.yaml").write_text("\n".join(f"- {o}" for o in overrides) + "\n")
    res = {"experiment": "coverage", "seed": seed, "scenes": ["a", "b"], "miou": miou}
    if margins is not None:
        res["margins"] = margins
    (d / "results.json").write_text(json.dumps(res))


def test_summary_pools_seeds_and_keeps_variants_apart(tmp_path):
    _job(tmp_path, "0", 0, {"fused": {"a": 0.5, "b": 0.7}, "knn": {"a": 0.3, "b": 0.5}}, ["seed=0"])
    _job(tmp_path, "1", 1, {"fused": {"a": 0.7, "b": 0.9}, "knn": {"a": 0.3, "b": 0.3}}, ["seed=1"])
    _job(tmp_path, "2", 0, {"fused": {"a": 0.1, "b": 0.1}}, ["seed=0", "mapper.iterations=1"])
    s = summarize(tmp_path)
    assert s["jobs"] == 3 and s["scenes"] == ["a", "b"]
    fused = s["rows"]["fused"]
    assert fused["a"]["mean"] == pytest.approx(0.6) and fused["a"]["n"] == 2
    assert fused["a"]["std"] == pytest.approx(np.std([0.5, 0.7], ddof=1))
    # Mean column: per-seed means over scenes (0.6 and 0.8), then their mean and spread
    assert fused["Mean"]["mean"] == pytest.approx(0.7) and fused["Mean"]["values"] == [0.6, 0.8]
    assert s["rows"]["fused [mapper.iterations=1]"]["Mean"]["mean"] == pytest.approx(0.1)
    assert s["rows"]["knn"]["b"]["mean"] == pytest.approx(0.4)


def test_summary_gives_the_margins_spread_over_seeds(tmp_path):
    _job(tmp_path, "0", 0, {"fused": {"a": 0.5, "b": 0.7}}, ["seed=0"], {"fused - knn": 4.0})
    _job(tmp_path, "1", 1, {"fused": {"a": 0.7, "b": 0.9}}, ["seed=1"], {"fused - knn": 8.0})
    _job(tmp_path, "2", 0, {"fused": {"a": 0.1, "b": 0.1}}, ["seed=0", "x=1"], {"fused - knn": -2})
    s = summarize(tmp_path)
    m = s["margins"]["fused - knn"]
    assert m["mean"] == pytest.approx(6.0) and m["std"] == pytest.approx(np.std([4, 8], ddof=1))
    assert s["margins"]["fused - knn [x=1]"]["values"] == [-2.0]
    main([str(tmp_path)])
    md = (tmp_path / "summary.md").read_text()
    assert "| fused - knn | +6.0 ± 2.8 (2) | +4.0, +8.0 |" in md


def test_summarize_cli_writes_files(tmp_path, capsys):
    _job(tmp_path, "0", 0, {"fused": {"a": 0.5, "b": 0.7}})
    assert main([str(tmp_path)]) == 0
    md = (tmp_path / "summary.md").read_text()
    assert "| fused | 50.0 ± 0.0 (1) | 70.0 ± 0.0 (1) | 60.0 ± 0.0 (1) |" in md
    assert json.loads((tmp_path / "summary.json").read_text())["jobs"] == 1
    assert main([str(tmp_path / "nowhere")]) == 2
    empty = tmp_path / "empty"
    empty.mkdir()
    assert main([str(empty)]) == 1


def test_results_table_has_mean_column_and_bold_best():
    md = results_table(
        {"ours": {"s1": 0.6, "s2": 0.5}, "base": {"s1": 0.4, "s2": 0.6}},
        ["ours", "base"],
        ["s1", "s2"],
    )
    lines = md.splitlines()
    assert lines[0] == "| Method | s1 | s2 | Mean |"
    assert lines[2] == "| ours | **60.0** | 50.0 | **55.0** |"
    assert lines[3] == "| base | 40.0 | **60.0** | 50.0 |"
    # a scene missing for a method leaves its mean undefined
    md = results_table({"a": {"s1": 0.5}}, ["a"], ["s1", "s2"])
    assert md.splitlines()[2] == "| a | 50.0 | - | - |"


def test_select_eval_frames_is_even_fixed_and_excludes_clicks():
    assert select_eval_frames(range(100), fraction=0.05, exclude={0}) == [1, 25, 50, 75, 99]
    assert select_eval_frames(range(10), fraction=0.05, min_count=3) == [0, 4, 9]
    assert select_eval_frames(range(10), count=2, start_fraction=0.5, exclude={0}) == [5, 9]
    assert select_eval_frames([3, 8], frames=[8]) == [8]
    with pytest.raises(ValueError, match="no ground-truth labels"):
        select_eval_frames([3, 8], frames=[4])
    with pytest.raises(ValueError, match="no frame has ground-truth"):
        select_eval_frames([])


def test_remap_labels_by_click_names_ignores_unnamed_classes():
    labels = torch.tensor([[0, 48, 132], [255, 7, 48]])
    names = label_names(None, {"48": "straws", 132: "box", 0: "background"})
    gt = remap_labels(labels, names, ["box", "straws"], ignore_label=255)
    assert gt.tolist() == [[IGNORE, 1, 0], [IGNORE, IGNORE, 1]]
    # without names, a label id is named by its number
    assert remap_labels(labels, {}, ["7"], 255).tolist() == [[IGNORE] * 3, [IGNORE, 0, IGNORE]]
    with pytest.raises(ValueError, match="integer label ids"):
        label_names(None, {"x": "a"})


def test_split_part_gives_the_part_class_inside_the_parent_only():
    gt = torch.tensor([[0, 0, 1], [1, 2, IGNORE]])
    parts = torch.tensor([[2, 0, 2], [0, 2, 2]])
    assert split_part(gt, parts, parent=0, part_value=2, part_class=3).tolist() == [
        [3, 0, 1],
        [1, 2, IGNORE],
    ]


def test_overlay_panel_writes_a_png(tmp_path):
    from PIL import Image

    rgb = torch.rand(12, 16, 3)
    ids = np.zeros((12, 16), dtype=np.int16)
    ids[:, 8:] = 1
    ids[0, 0] = -1
    p = overlay_panel(
        tmp_path / "o.png", rgb, {"gt": ids, "pred": ids}, 2, ["a", "b"], clicks=[(3.5, 4.5, 0)]
    )
    im = Image.open(p)
    assert im.size[0] == 16 * 3 and im.size[1] > 12


def test_eval_colours_are_the_viewers_class_colours():
    from ffframework.eval.report import colourise
    from ffframework.viz.palette import class_colour

    ids = np.array([[0, 1, 25], [-1, 2, 3]])
    out = colourise(ids, valid_below=3)
    assert tuple(out[0, 0]) == class_colour(0) and tuple(out[0, 1]) == class_colour(1)
    assert tuple(out[1, 1]) == class_colour(2)
    # ignored (< 0) and out-of-range (>= valid_below) ids are black
    assert tuple(out[1, 0]) == (0, 0, 0) and tuple(out[1, 2]) == (0, 0, 0)
    assert tuple(out[0, 2]) == (0, 0, 0)
    assert tuple(colourise(ids)[0, 2]) == class_colour(25)


def test_results_markdown_has_the_per_class_iou_of_a_subset():
    from ffframework.eval.metrics import SegmentationScore
    from ffframework.eval.protocols import _extra_tables

    classes = ["floor", "chair", "sofa"]
    whole = SegmentationScore(classes)
    whole.add(np.array([[0, 1, 2, 1]]), np.array([[0, 1, 2, 1]]))
    # the unclicked chairs: 4 chair pixels, 3 labelled chair, 1 sofa
    sub = SegmentationScore(classes)
    sub.add(np.array([[1, 1, 1, 2]]), np.array([[1, 1, 1, 1]]))
    entry = {
        "scene": "office-a",
        "classes": classes,
        "methods": {"fused": {**whole.to_dict(), "unclicked": sub.to_dict()}},
    }
    md = "\n".join(_extra_tables([entry], ["fused"], ["office-a"]))
    assert "mIoU (%) on the instances that were not clicked" in md
    head = "Per-class IoU (%) on the instances that were not clicked"
    assert head in md
    table = md.split(head, 1)[1]
    # only the class with ground truth in the subset, at its recall (no false positives there)
    assert "| scene | method | chair |" in table and "| office-a | fused | 75.0 |" in table
    assert "unseen" not in md and "not visible" not in md
