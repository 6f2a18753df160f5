"""Bad input fails when the dataset is built, with a message naming the file and the problem."""

import json

import numpy as np
import pytest

from ffframework.datasets import fixtures
from ffframework.datasets import io as dio
from ffframework.datasets.threedmatch import ThreeDMatchDataset
from ffframework.datasets.tum import TUMDataset


@pytest.fixture
def tdm(tmp_path):
    return fixtures.write_threedmatch(tmp_path / "scene", frames=3, size=(64, 48))


def test_missing_folder_and_path(tmp_path):
    with pytest.raises(FileNotFoundError, match="does not exist"):
        ThreeDMatchDataset(path=str(tmp_path / "nowhere"))
    with pytest.raises(ValueError, match="dataset.path is not set"):
        ThreeDMatchDataset(path=None)
    (tmp_path / "empty").mkdir()
    with pytest.raises(FileNotFoundError, match="no frames found.*frame-XXXXXX"):
        ThreeDMatchDataset(path=str(tmp_path / "empty"))
    with pytest.raises(FileNotFoundError, match=r"rgb\.txt"):
        TUMDataset(path=str(tmp_path / "empty"))


def test_missing_depth_file(tdm):
    (tdm / "frame-000001.depth.png").unlink()
    with pytest.raises(FileNotFoundError, match="frame-000001.depth.png"):
        ThreeDMatchDataset(path=str(tdm))


def test_partial_poses(tdm):
    (tdm / "frame-000002.pose.txt").unlink()
    with pytest.raises(FileNotFoundError, match="poses for 2 of 3.*frame-000002.pose.txt"):
        ThreeDMatchDataset(path=str(tdm))


def test_colour_depth_size_mismatch(tdm):
    dio.write_image(tdm / "frame-000002.color.png", np.zeros((24, 32, 3), np.uint8))
    with pytest.raises(ValueError, match=r"frame-000002.color.png is 32x24 but depth .* is 64x48"):
        ThreeDMatchDataset(path=str(tdm))


def test_eight_bit_depth(tdm):
    dio.write_image(tdm / "frame-000001.depth.png", np.full((48, 64), 100, np.uint8))
    with pytest.raises(
        ValueError, match=r"frame-000001.depth.png is 8-bit grey; depth must be .*16-bit"
    ):
        ThreeDMatchDataset(path=str(tdm))


def test_frame_without_valid_depth(tdm):
    from ffframework.datasets.base import BadFrameError

    dio.write_image(tdm / "frame-000000.depth.png", np.zeros((48, 64), np.uint16))
    with pytest.raises(BadFrameError, match="frame-000000.depth.png has no valid depth"):
        ThreeDMatchDataset(path=str(tdm), on_bad_frame="error")
    # skip (the default): the dataset builds, the frame itself is refused when loaded
    ds = ThreeDMatchDataset(path=str(tdm))
    with pytest.raises(BadFrameError, match="frame-000000.depth.png has no valid depth") as info:
        ds[0]
    assert info.value.index == 0 and info.value.path.endswith("frame-000000.depth.png")
    assert ds[1].depth.gt(0).any()
    # a wrong scale that puts everything beyond the truncation fails the same way, saying why
    with pytest.raises(ValueError, match="depth_scale=1.*not one bad frame"):
        ThreeDMatchDataset(path=str(tdm), first_frame=1, depth_scale=1.0, depth_trunc=10.0)


def test_non_rigid_pose(tdm):
    (tdm / "frame-000001.pose.txt").write_text(dio.format_matrix(np.diag([2.0, 1.0, 1.0, 1.0])))
    with pytest.raises(ValueError, match=r"frame-000001.pose.txt.*not orthonormal.*not a rigid"):
        ThreeDMatchDataset(path=str(tdm))
    (tdm / "frame-000001.pose.txt").write_text(dio.format_matrix(np.diag([-1.0, 1.0, 1.0, 1.0])))
    with pytest.raises(ValueError, match="reflection"):
        ThreeDMatchDataset(path=str(tdm))
    assert ThreeDMatchDataset(path=str(tdm), on_bad_pose="skip").frame_ids == [0, 2]


def test_intrinsics_do_not_fit(tdm):
    (tdm / "camera-intrinsics.txt").write_text(
        dio.format_matrix([[525, 0, 319.5], [0, 525, 239.5], [0, 0, 1]])
    )
    with pytest.raises(ValueError, match=r"camera-intrinsics.txt.*do not fit the 64x48"):
        ThreeDMatchDataset(path=str(tdm))
    (tdm / "camera-intrinsics.txt").unlink()
    with pytest.raises(ValueError, match="ships no intrinsics.*dataset.camera"):
        ThreeDMatchDataset(path=str(tdm))
    ds = ThreeDMatchDataset(path=str(tdm), intrinsics=[60, 60, 31.5, 23.5])
    assert (ds.intrinsics.cx, ds.intrinsics.cy) == (32.0, 24.0)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"stride": 0}, "stride"),
        ({"depth_decoder": "kinect"}, "unknown dataset.depth_decoder 'kinect'.*labelfusion"),
        ({"resize": [10]}, "resize"),
        ({"first_frame": 5}, "first_frame=5 but .* 3 usable"),
        ({"last_frame": 0, "first_frame": 1}, "before first_frame"),
        ({"on_bad_pose": "ignore"}, "on_bad_pose"),
        ({"depth_scale": 0}, "depth_scale"),
    ],
)
def test_bad_options(tdm, kwargs, match):
    with pytest.raises(ValueError, match=match):
        ThreeDMatchDataset(path=str(tdm), **kwargs)


def test_several_sequences_need_a_choice(tmp_path):
    fixtures.write_threedmatch(tmp_path / "scene" / "seq-01", frames=1, size=(64, 48))
    fixtures.write_threedmatch(tmp_path / "scene" / "seq-02", frames=2, size=(64, 48))
    with pytest.raises(ValueError, match="seq-01, seq-02.*dataset.sequence"):
        ThreeDMatchDataset(path=str(tmp_path / "scene"))
    assert len(ThreeDMatchDataset(path=str(tmp_path / "scene"), sequence="seq-02")) == 2


def test_labels(tdm, tmp_path):
    labels = tmp_path / "labels"
    labels.mkdir()
    lab = np.full((48, 64), 255, np.uint8)
    lab[10:20, 10:30] = 3
    dio.write_image(labels / "frame-000000.label.png", lab)
    (labels / "classes.json").write_text(json.dumps({"3": "chair", "0": "floor"}))
    ds = ThreeDMatchDataset(path=str(tdm), labels=str(labels), resize=[32, 24])
    f0, f1 = ds[0], ds[1]
    assert ds.class_names == {0: "floor", 3: "chair"}
    assert f0.labels.shape == (24, 32) and set(f0.labels.unique().tolist()) == {3, 255}
    assert f0.labels[7, 10] == 3 and f0.ignore_label == 255
    assert f1.labels is None  # sparse annotation: unlabelled frames carry no labels
    with pytest.raises(FileNotFoundError, match="no label image.*frame-000000.segm.png"):
        ThreeDMatchDataset(
            path=str(tdm), labels=str(labels), label_pattern="frame-{id:06d}.segm.png"
        )
    with pytest.raises(FileNotFoundError, match="labels folder 'nolabels' not found"):
        ThreeDMatchDataset(path=str(tdm), labels="nolabels")
    dio.write_image(labels / "frame-000001.label.png", np.zeros((10, 10), np.uint8))
    with pytest.raises(ValueError, match="frame-000001.label.png is 10x10 but the frame is 64x48"):
        ds[1]
