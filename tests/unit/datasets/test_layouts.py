"""Every reader on its tiny fixture: the frames land on the fixture's ground plane z = 0."""

import numpy as np
import pytest
import torch

from ffframework.datasets import fixtures
from ffframework.datasets.open3d_recon import Open3DReconDataset
from ffframework.datasets.replica import ReplicaDataset
from ffframework.datasets.scannet import ScanNetDataset
from ffframework.datasets.threedmatch import ThreeDMatchDataset
from ffframework.datasets.tum import TUMDataset
from ffframework.geometry import backproject, invert_pose, transform_points
from ffframework.interfaces import RGBDDataset


def world_points(frame, pose=None):
    pts = backproject(frame.depth.double(), frame.intrinsics)[frame.depth > 0]
    return transform_points(frame.pose_gt if pose is None else pose, pts)


def assert_on_plane(ds, tol=0.01):
    for i in range(len(ds)):
        f = ds[i]
        assert f.rgb.dtype == torch.float32 and 0 <= float(f.rgb.min()) and float(f.rgb.max()) <= 1
        z = world_points(f)[:, 2]
        assert (f.depth > 0).float().mean() > 0.95
        assert float(z.abs().max()) < tol, (
            f"{ds.name} frame {i}: points off the plane by {float(z.abs().max())}"
        )


def test_threedmatch(tmp_path):
    root = fixtures.write_threedmatch(tmp_path / "tdm", frames=4)
    ds = ThreeDMatchDataset(path=str(root))
    assert isinstance(ds, RGBDDataset) and len(ds) == 4 and ds.frame_ids == [0, 1, 2, 3]
    assert (ds.intrinsics.cx, ds.intrinsics.cy) == (80.0, 60.0)  # file's 79.5 + 0.5
    assert ds.gt_trajectory().shape == (4, 4, 4)
    assert ds.timestamps() == pytest.approx([0, 1 / 30, 2 / 30, 3 / 30])
    assert_on_plane(ds, tol=0.002)
    # the inverse pose (a world-to-camera file read as camera-to-world) misses the plane
    f = ds[1]
    assert float(world_points(f, invert_pose(f.pose_gt))[:, 2].abs().median()) > 0.3


def test_tum_associates_and_picks_freiburg1(tmp_path):
    root = fixtures.write_tum(tmp_path / "rgbd_dataset_freiburg1_desk", frames=4)
    ds = TUMDataset(path=str(root))
    assert ds.camera == "tum_fr1" and ds.intrinsics.fx == 517.3
    assert len(ds) == 4
    # timestamps are the colour stamps; each depth (6 ms later) is paired with its own colour
    stamps = np.array(ds.timestamps())
    assert np.allclose(np.diff(stamps), 1 / 30, atol=1e-5)
    assert all(r.depth.name.startswith(f"{r.timestamp + 0.006:.6f}") for r in ds.records)
    assert_on_plane(ds)


def test_tum_drops_unposed_frames_unless_asked(tmp_path):
    root = fixtures.write_tum(tmp_path / "fr1", frames=3)
    gt = (root / "groundtruth.txt").read_text().splitlines()
    (root / "groundtruth.txt").write_text("\n".join(gt[:1] + gt[3:]) + "\n")  # no pose near frame 0
    assert len(TUMDataset(path=str(root))) == 2
    ds = TUMDataset(path=str(root), require_pose=False)
    assert len(ds) == 3 and ds[0].pose_gt is None and ds.gt_trajectory() is None


def test_tum_association_is_one_to_one():
    from ffframework.datasets.tum import associate, nearest

    a = np.array([0.0, 0.033, 0.066, 0.5])
    b = np.array([0.005, 0.03, 0.031, 0.07, 1.0])
    pairs = associate(a, b, 0.02)
    assert pairs == [(0, 0), (1, 2), (2, 3)]  # a[1] takes the closer 0.031; a[3] has no partner
    # one-to-one: two colour frames near one depth frame, only the closer one gets it
    assert associate(np.array([0.0, 0.01]), np.array([0.008]), 0.02) == [(1, 0)]
    assert nearest(np.array([0.029, 2.0]), b, 0.02).tolist() == [1, -1]


def test_replica(tmp_path):
    root = fixtures.write_replica(tmp_path / "room0", frames=2)
    ds = ReplicaDataset(path=str(root), resize=[600, 340])
    assert (ds.intrinsics.fx, ds.intrinsics.cx, ds.intrinsics.width) == (300.0, 300.0, 600)
    assert ds[0].rgb.shape == (340, 600, 3)
    assert_on_plane(ds, tol=0.01)
    (root / "traj.txt").write_text((root / "traj.txt").read_text().splitlines()[0] + "\n")
    with pytest.raises(ValueError, match="frame 1 .* no pose.*1 lines"):
        ReplicaDataset(path=str(root))


def test_scannet_resizes_colour_to_depth(tmp_path):
    root = fixtures.write_scannet(tmp_path / "scene0000_00", frames=3)
    ds = ScanNetDataset(path=str(root))
    f = ds[0]
    assert f.rgb.shape == (120, 160, 3) and f.depth.shape == (120, 160)
    assert_on_plane(ds, tol=0.002)


def test_scannet_invalid_pose(tmp_path):
    root = fixtures.write_scannet(tmp_path / "scan", frames=3)
    (root / "pose" / "1.txt").write_text("-inf -inf -inf -inf\n" * 4)
    with pytest.raises(
        ValueError, match=r"frame 1 .*pose[/\\]1.txt.*NaN or infinite.*on_bad_pose=skip"
    ):
        ScanNetDataset(path=str(root))
    ds = ScanNetDataset(path=str(root), on_bad_pose="skip")
    assert ds.frame_ids == [0, 2]


def test_open3d_recon_with_log_and_json(tmp_path):
    root = fixtures.write_open3d_recon(tmp_path / "o3d", frames=3)
    ds = Open3DReconDataset(path=str(root))
    assert ds.log_path.name == "trajectory.log" and len(ds) == 3
    assert_on_plane(ds)
    (root / "camera_intrinsic.json").unlink()
    (root / "trajectory.log").unlink()
    ds = Open3DReconDataset(path=str(root))
    assert ds[0].pose_gt is None and ds.intrinsics.fx == 525.0  # primesense preset


def test_selection_and_resize(tmp_path):
    root = fixtures.write_threedmatch(tmp_path / "sel", frames=8)
    ds = ThreeDMatchDataset(path=str(root), first_frame=1, last_frame=6, stride=2, max_frames=2)
    assert ds.frame_ids == [1, 3]
    assert ds.timestamps() == pytest.approx([1 / 30, 3 / 30])
    assert [ds[i].index for i in range(2)] == [0, 1] and ds[-1].extras["id"] == 3
    small = ThreeDMatchDataset(path=str(root), resize=[80, 60])
    assert small.intrinsics == small.native_intrinsics.scaled(80, 60)
    assert_on_plane(small, tol=0.01)
    with pytest.raises(IndexError):
        ds[2]


def test_depth_trunc_and_min(tmp_path):
    root = fixtures.write_threedmatch(tmp_path / "tr", frames=1)
    full = ThreeDMatchDataset(path=str(root))[0].depth
    cut = ThreeDMatchDataset(path=str(root), depth_trunc=1.6, depth_min=1.3)[0].depth
    assert float(cut.max()) <= 1.6 and float(cut[cut > 0].min()) >= 1.3
    assert int((cut > 0).sum()) < int((full > 0).sum())
