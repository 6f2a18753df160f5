"""Pixel subsets scored separately (unseen / unclicked instances) and their scoring."""

from types import SimpleNamespace

import numpy as np
import pytest
import torch

from ffframework.datasets.clicks import Click
from ffframework.eval.clicks import SceneClicks
from ffframework.eval.frames import EvalFrames
from ffframework.eval.groundtruth import IGNORE, PartSplit
from ffframework.eval.masks import instance_mask, subset_masks
from ffframework.eval.scoring import score_predictions

NAMES = {1: "mug", 2: "book", 7: "chair"}  # chair: a ground-truth class no click names


def _frame(labels, instance=None, ignore_label=IGNORE):
    labels = torch.as_tensor(labels, dtype=torch.int64)
    h, w = labels.shape
    extras = {} if instance is None else {"instance": np.asarray(instance, dtype=np.int64)}
    return SimpleNamespace(
        labels=labels,
        extras=extras,
        ignore_label=ignore_label,
        rgb=torch.zeros(h, w, 3),
        depth=torch.ones(h, w),
    )


# frame 0: mug instance 1, book instance 2 (both clicked), room 0;
# frame 1: a second mug (instance 3, never clicked or seen at frame 0), an ignored pixel
# (the dataset's ignore label 255) and a chair pixel (no click names it: no ground truth)
DATASET = [
    _frame([[1, 1, 2], [0, 0, 2]], [[1, 1, 2], [0, 0, 2]]),
    _frame([[1, 255, 2], [7, 1, 0]], [[3, 3, 2], [5, 3, 0]]),
]
CLASSES = ["room", "mug", "book"]
ID_TO_NAME = {0: "room", **NAMES}


def _frames(frames=(0, 1), dataset=DATASET):
    return EvalFrames.load(dataset, list(frames), CLASSES, ID_TO_NAME)


def test_instance_mask_leaves_out_the_excluded_instances():
    masks = instance_mask(_frames(), iter([0, 2]))  # any iterable, read once for all frames
    assert set(masks) == {0, 1}
    assert masks[0].dtype == torch.bool and masks[0].shape == (2, 3)
    assert masks[0].tolist() == [[True, True, False], [False, False, False]]
    assert masks[1].tolist() == [[True, True, False], [True, True, False]]
    # nothing excluded: every pixel is in the subset
    assert all(m.all() for m in instance_mask(_frames(), []).values())


def test_instance_mask_needs_instance_ids_on_every_scored_frame():
    dataset = [DATASET[0], _frame([[1, 1, 2], [0, 0, 2]])]  # frame 1 has no instance ids
    with pytest.raises(ValueError, match="scored frame 1 has none"):
        instance_mask(_frames(dataset=dataset), {0})


def test_masked_scores_skip_pixels_without_ground_truth():
    frames = _frames(frames=[1])
    # the ignore label and the unclicked chair both become IGNORE in the ground truth
    assert frames.gt[1].tolist() == [[1, IGNORE, 2], [IGNORE, 1, 0]]
    mask = instance_mask(frames, {2, 0})  # the mugs' instances 3, the chair's 5
    assert mask[1].tolist() == [[True, True, False], [True, True, False]]
    # right on both mug pixels, wrong on the ignored and chair pixels (inside the mask)
    pred = np.array([[1, 2, 0], [2, 1, 2]])
    score = score_predictions(frames, {1: pred}, mask_of=mask)
    assert score.scored_pixels == 2  # only the mug pixels: masked-in ignored ones don't count
    assert score.per_class_iou["mug"] == 1.0 and score.miou == 1.0
    # without the mask every labelled pixel is scored, the ignored ones still not
    assert score_predictions(frames, {1: pred}).scored_pixels == 4


def test_subset_masks_reads_the_requested_subsets():
    clicks = [Click(0, 0.5, 0.5, "mug"), Click(0, 2.5, 0.5, "book")]
    sc = SceneClicks(clicks, "inline", [], ["mug", "book"])
    frames = _frames(frames=[1])
    # nothing requested: no subset, and the background ids are not even read
    assert subset_masks({"background_instances": ["room"]}, DATASET, sc, frames) == {}
    ev = {"unseen": True, "unclicked": True, "background_instances": [0]}
    masks = subset_masks(ev, DATASET, sc, frames)
    assert list(masks) == ["unseen", "unclicked"]
    # seen at click time: 0, 1, 2; clicked: 1, 2; the room (0) is in neither subset
    assert masks["unseen"][1].tolist() == [[True, True, False], [True, True, False]]
    assert masks["unclicked"][1].tolist() == [[True, True, False], [True, True, False]]


def test_a_part_click_does_not_make_its_instance_clicked():
    # the part click lands on the unclicked mug (instance 3, frame 1): it still counts
    # as unclicked, but frame 1 is a clicked frame, so its instances are all "seen"
    coverage = [Click(0, 0.5, 0.5, "mug"), Click(0, 2.5, 0.5, "book")]
    part = Click(1, 0.5, 0.5, "mug_handle")
    sc = SceneClicks(
        [*coverage, part],
        "inline",
        [],
        ["mug", "book", "mug_handle"],
        split=PartSplit("mug", "mug_handle", (2,)),
    )
    frames = _frames(frames=[1])
    masks = subset_masks({"unseen": True, "unclicked": True}, DATASET, sc, frames)
    assert masks["unclicked"][1][0, 0] and masks["unclicked"][1][1, 1]
    assert not masks["unseen"][1].any()
