"""voxel_fusion: a TSDF grid of fused front-end features recovers the two-box scene's layout."""

import numpy as np
import pytest
import torch
import torch.nn.functional as F
from scene_fixture import make_frames, object_click

from ffframework.interfaces import FrontEnd
from ffframework.labels.voxel_fusion import VoxelFeatureFusion


class PooledColour(FrontEnd):
    """Test double: 2x2 average-pooled colour (+ a constant) as a 4-channel feature map."""

    feature_dim = 4
    stride = 2

    def forward(self, rgb):
        pooled = F.avg_pool2d(rgb, 2)
        return torch.cat([pooled, torch.full_like(pooled[:, :1], 0.1)], dim=1)


NAMES = ["floor", "red_box", "blue_box"]


@pytest.fixture(scope="module")
def fused():
    frames = make_frames(n=6, width=64, height=48)
    vf = VoxelFeatureFusion(PooledColour(), frames[0].intrinsics, voxel=0.02)
    for f in frames:
        vf.integrate(f.rgb, f.depth, f.pose_gt)
    clicks = [object_click(frames[0], k, NAMES[k]) for k in range(3)]
    poses = {f.index: f.pose_gt.numpy() for f in frames}
    vf.set_clicks(clicks, poses, lambda i: frames[i].rgb, NAMES)
    return vf, frames


def test_fused_grid_recovers_the_class_layout_of_an_unclicked_view(fused):
    vf, frames = fused
    f = frames[4]
    pred = vf.predict(f.rgb, f.pose_gt).numpy()
    gt = f.labels.numpy()
    scored = gt != 255
    acc = float((pred[scored] == gt[scored]).mean())
    # measured 0.97-0.98; the misses are the boxes' silhouettes (2 cm voxels, 64x48 view)
    assert acc > 0.9, acc
    for k in range(3):  # every class is found where it is
        assert float((pred[gt == k] == k).mean()) > 0.8


def test_features_live_on_the_surface_only(fused):
    vf, frames = fused
    f = frames[2]
    feats = vf.render_features(f.pose_gt)
    hit = torch.isfinite(feats).all(-1).numpy()
    # the boxes and the floor are hit; the sky beyond the floor's edge is not (but for the
    # rim the TSDF grows by about a voxel there)
    assert hit[f.labels.numpy() != 255].mean() > 0.9
    assert hit[f.labels.numpy() == 255].mean() < 0.05
    # the red box's fused feature is red
    red = feats[torch.from_numpy(f.labels.numpy() == 1) & torch.from_numpy(hit)]
    assert float(red[:, 0].mean()) > 0.6 and float(red[:, 2].mean()) < 0.2
    assert vf.feature_voxels > 0 and vf.memory_bytes()["feature_table"] > 0


def test_bad_input_is_refused(fused):
    vf, frames = fused
    f = frames[0]
    with pytest.raises(ValueError, match="depth"):
        vf.integrate(f.rgb, f.depth[:-1], f.pose_gt)
    with pytest.raises(ValueError, match="pose"):
        vf.integrate(f.rgb, f.depth, torch.full((4, 4), float("nan")))
    bad = f.depth.clone()
    bad[0, 0] = float("nan")
    with pytest.raises(ValueError, match="NaN"):
        vf.integrate(f.rgb, bad, f.pose_gt)
    with pytest.raises(ValueError, match="positive"):
        VoxelFeatureFusion(PooledColour(), f.intrinsics, voxel=0.0)
    with pytest.raises(ValueError, match="not in"):
        vf.set_clicks([object_click(f, 1, "red_box")], {0: np.eye(4)}, lambda i: f.rgb, ["floor"])


def test_without_clicks_nothing_is_labelled():
    frames = make_frames(n=2, width=32, height=24)
    vf = VoxelFeatureFusion(PooledColour(), frames[0].intrinsics)
    vf.integrate(frames[0].rgb, frames[0].depth, frames[0].pose_gt)
    assert (vf.predict(frames[1].rgb, frames[1].pose_gt) == -1).all()
