import math

import numpy as np
import pytest
import torch
from room_scene import look_pose

from ffframework.slam.metrics import ate, part_means, read_tum, write_tum


def _traj(n=20):
    return torch.stack(
        [look_pose(0.05 * i, 0.01 * math.sin(i), 0.02 * i, yaw_deg=2 * i) for i in range(n)]
    )


def test_ate_is_zero_after_rigid_alignment():
    gt = _traj()
    g = look_pose(1.0, -2.0, 0.5, yaw_deg=40, pitch_deg=10)
    est = g @ gt  # the same trajectory in another world frame
    res = ate(est, gt)
    assert res["aligned"] and res["n"] == 20
    assert res["rmse"] < 1e-5


def test_ate_does_not_correct_scale():
    gt = _traj()
    est = gt.clone()
    est[:, :3, 3] *= 1.5
    assert ate(est, gt)["rmse"] > 0.05


def test_ate_of_known_offsets():
    gt = _traj()
    est = gt.clone()
    offs = torch.zeros(20, 3)
    offs[::2, 0], offs[1::2, 0] = 0.01, -0.01  # zero-mean: alignment cannot remove it
    est[:, :3, 3] += offs
    assert ate(est, gt)["rmse"] == pytest.approx(0.01, rel=0.05)


def test_the_error_curve_rises_with_drift():
    # 40 poses, the estimate drifting 4 mm per frame along x from frame 20 on: the
    # alignment spreads some of it over the early frames, but the last tenth holds the
    # largest error (measured: 4.8 cm against 1.4-1.9 cm in the first six tenths)
    gt = _traj(40)
    est = gt.clone()
    est[20:, 0, 3] += 0.004 * torch.arange(20)
    res = ate(est, gt)
    curve = res["curve"]
    assert len(curve) == 10 and all(c >= 0 for c in curve)
    assert curve[-1] == max(curve) and curve[-1] > 2 * max(curve[:6])
    rms_of_parts = math.sqrt(sum(c * c for c in curve) / 10)
    assert rms_of_parts <= res["rmse"] + 1e-9  # part means of errors: below their RMS
    assert ate(gt, gt)["curve"] == pytest.approx([0.0] * 10, abs=1e-6)


def test_part_means_of_a_run():
    assert part_means([1.0] * 5 + [3.0] * 5, parts=2) == [1.0, 3.0]
    assert part_means([2.0, 4.0], parts=10) == [2.0, 4.0]
    assert part_means([1.0, 2.0, 3.0], parts=2) == pytest.approx([1.5, 3.0])  # 3 into 2 + 1
    assert part_means([]) == []


def test_missing_reference_poses_are_skipped():
    gt = _traj().double()
    gt[3] = float("nan")
    res = ate(_traj(), gt)
    assert res["n"] == 19 and res["rmse"] < 1e-5
    assert ate(_traj(2), torch.full((2, 4, 4), float("nan")))["n"] == 0
    with pytest.raises(ValueError, match="shape"):
        ate(_traj(3), _traj(4))


def test_tum_round_trip(tmp_path):
    poses = _traj(5)
    ts = [0.0, 0.033, 0.066, 0.1, 0.133]
    path = write_tum(tmp_path / "t.txt", ts, poses)
    lines = path.read_text().strip().splitlines()
    assert len(lines) == 5 and len(lines[0].split()) == 8
    t2, p2 = read_tum(path)
    assert np.allclose(t2, ts) and np.allclose(p2, poses.numpy(), atol=1e-6)
    with pytest.raises(ValueError, match="timestamps"):
        write_tum(tmp_path / "u.txt", ts[:2], poses)
