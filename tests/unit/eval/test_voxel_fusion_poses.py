"""voxel_fusion's poses: the tracked frames of the fused run, or the reference trajectory."""

from types import SimpleNamespace

import pytest
import torch
from omegaconf import OmegaConf

from ffframework.eval.methods import voxel_fusion_poses


def _system():
    poses = torch.eye(4).repeat(3, 1, 1)
    poses[:, 0, 3] = torch.tensor([0.0, 1.0, 2.0])
    state = SimpleNamespace(trajectory=lambda: ([0, 1, 2], [0.0, 0.1, 0.2], poses))
    # frame 1 was lost: it carries frame 0's pose in the trajectory, not in the tracked one
    return SimpleNamespace(
        state=state, tracked_trajectory=lambda: ([0, 2], [0.0, 0.2], poses[[0, 2]])
    )


class _Data:
    def __init__(self, gt):
        self._gt = gt

    def gt_trajectory(self):
        return self._gt


def test_estimated_poses_integrate_tracked_frames_and_read_out_every_frame():
    cfg = OmegaConf.create({"eval": {"poses": "estimated"}})
    integrate, readout, source = voxel_fusion_poses(cfg, _Data(None), _system())
    assert source == "estimated"
    assert sorted(integrate) == [0, 2] and sorted(readout) == [0, 1, 2]
    assert integrate[2][0, 3] == 2.0


def test_reference_poses_with_gt_or_without_a_fused_run():
    gt = torch.eye(4, dtype=torch.float64).repeat(2, 1, 1)
    cfg = OmegaConf.create({"eval": {"poses": "gt"}})
    integrate, readout, source = voxel_fusion_poses(cfg, _Data(gt), _system())
    assert source == "gt" and sorted(integrate) == [0, 1] and readout is integrate
    est = OmegaConf.create({"eval": {"poses": "estimated"}})
    _, _, source = voxel_fusion_poses(est, _Data(gt), None)
    assert source.startswith("gt (no fused run")
    with pytest.raises(ValueError, match="needs poses"):
        voxel_fusion_poses(est, _Data(None), None)
