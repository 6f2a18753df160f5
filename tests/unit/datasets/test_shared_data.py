"""Every folder of ../shared/data loads, and its conventions are right (skipped when absent)."""

import numpy as np
import pytest
from scipy.spatial import cKDTree

from ffframework.datasets.open3d_recon import Open3DReconDataset
from ffframework.datasets.threedmatch import ThreeDMatchDataset
from ffframework.geometry import backproject, invert_pose, transform_points

pytestmark = pytest.mark.shared_data


def _cloud(frame, invert=False):
    pose = invert_pose(frame.pose_gt) if invert else frame.pose_gt
    return transform_points(
        pose, backproject(frame.depth.double(), frame.intrinsics)[frame.depth > 0]
    ).numpy()


def median_nn(fa, fb, invert=False, sub=4):
    """Median distance from frame a's world points to their nearest neighbour among frame b's."""
    a, b = _cloud(fa, invert), _cloud(fb, invert)
    return float(np.median(cKDTree(b).query(a[::sub])[0]))


def _folder(shared_data, name):
    path = shared_data / name
    if not path.is_dir():
        pytest.skip(f"{path} is absent")
    return path


def _load_all(ds):
    for i in range(len(ds)):
        f = ds[i]
        assert f.rgb.shape == (480, 640, 3) and f.depth.shape == (480, 640)
        assert f.pose_gt is not None
    return ds


@pytest.mark.parametrize("name", ["sun3d-office-a", "sun3d-office-b"])
def test_sun3d_offices_load(shared_data, name):
    ds = _load_all(ThreeDMatchDataset(path=str(_folder(shared_data, name))))
    assert len(ds) == 50 and ds.intrinsics.fx == pytest.approx(570.342205)
    d = ds[0].depth
    assert 0.5 < float(d[d > 0].median()) < 6.0  # millimetres decoded to metres


def test_sun3d_office_a_frames_ten_apart_agree(shared_data):
    # Beyond 3 m the sensor's own noise (~2 cm) dominates, so compare the reliable range.
    ds = ThreeDMatchDataset(path=str(_folder(shared_data, "sun3d-office-a")), depth_trunc=3.0)
    f0, f10 = ds[0], ds[10]
    right = median_nn(f0, f10)
    assert right < 0.02, f"median nearest-neighbour distance {right * 100:.2f} cm"
    # the check has teeth: inverted poses (world-to-camera read as camera-to-world) or
    # millimetres read as 1/5000 m fail it
    assert median_nn(f0, f10, invert=True) > 0.03
    wrong_scale = ThreeDMatchDataset(path=str(shared_data / "sun3d-office-a"), depth_scale=5000.0)
    assert median_nn(wrong_scale[0], wrong_scale[10]) > 1.5 * right


def test_labelfusion_shelf(shared_data):
    path = _folder(shared_data, "labelfusion-shelf")
    ds = _load_all(
        ThreeDMatchDataset(
            path=str(path),
            depth_decoder="labelfusion",
            labels=".",
            label_pattern="frame-{id:06d}.segm.png",
        )
    )
    assert len(ds) == 15 and ds.intrinsics.fx == pytest.approx(611.68573)
    f = ds[0]
    assert set(f.labels.unique().tolist()) == {0, 48, 132}
    valid = f.depth > 0
    assert 0.2 < float(valid.float().mean()) < 0.4  # sparse depth, about 29% valid
    assert 0.2 < float(f.depth[valid].median()) < 1.0  # a shelf bin at arm's length
    # large baselines, but consecutive frames still agree to a couple of centimetres
    assert median_nn(ds[0], ds[1]) < 0.02


def test_icl_livingroom_open3d_layout(shared_data):
    path = _folder(shared_data, "icl-livingroom-micro")
    ds = Open3DReconDataset(path=str(path), stride=10)
    assert len(ds) == 22 and ds.log_path.name == "trajectory-open3d-estimate.log"
    _load_all(ds)
    f0, f10 = ds[0], ds[1]
    right = median_nn(f0, f10, sub=8)
    assert right < 0.01  # frames 0 and 10: noise-free depth, estimated poses
    assert median_nn(f0, f10, invert=True, sub=8) > 2 * right
