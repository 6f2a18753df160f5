"""A pose found while lost must fit the map before tracking and mapping resume."""

from __future__ import annotations

import math

import pytest
import torch
from room_scene import RoomScene, look_pose, room_frame, small_cfg

from ffframework.interfaces import Tracker, TrackResult
from ffframework.plugins import registry
from ffframework.slam.system import OnlineSystem


class ScriptedPoses(Tracker):
    """Accepts the scripted pose of each frame (None: a failure); no ``good_fraction``."""

    def __init__(self, poses: dict[int, torch.Tensor | None]) -> None:
        self.poses = poses

    def track(self, frame, state):
        pose = self.poses.get(frame.index)
        if pose is None:
            return TrackResult(state.last_good_pose.clone(), math.nan, 0, True, "scripted")
        return TrackResult(pose.clone(), 0.01, 1)


def _truth(i: int) -> torch.Tensor:
    return look_pose(0.02 * i, 0.0, 0.01 * i)


WRONG = look_pose(0.6, 0.3, 0.8, yaw_deg=25.0)


def _lost_system(min_explained: float, poses: dict[int, torch.Tensor | None]) -> OnlineSystem:
    """Keyframe 0 at its true pose, a perfect map (the analytic room), lost after frames 1-3."""
    s = OnlineSystem(small_cfg(relocalise_min_explained=min_explained))
    s.state.scene = RoomScene()
    s.state.renderer = registry.build_by_name(
        "renderer", "latent", {"n_coarse": 8, "n_fine": 4}, feature_dim=0, latent_dim=0
    )
    f0 = room_frame(0, _truth(0))
    s.state.set_pose(0, _truth(0), f0.timestamp, good=True)
    s.state.add_keyframe(f0, _truth(0), None)
    s.tracker = ScriptedPoses(poses)
    with pytest.warns(RuntimeWarning, match="tracking lost at frame 3"):
        for i in (1, 2, 3):
            s.track(s.prepare(room_frame(i, _truth(i))))
    assert s.lost
    return s


def test_a_relocalised_pose_the_map_does_not_explain_keeps_the_system_lost():
    s = _lost_system(0.5, {4: WRONG, 5: _truth(5)})
    tr, added = s.track(s.prepare(room_frame(4, _truth(4))))
    assert tr.diverged and not added and s.lost
    assert "the map explains" in tr.message and "relocalise_min_explained=0.5" in tr.message
    with pytest.warns(RuntimeWarning, match="tracking found again at frame 5"):
        tr, _ = s.track(s.prepare(room_frame(5, _truth(5))))
    assert not tr.diverged and not s.lost
    assert torch.allclose(tr.pose, _truth(5))
    assert s.metrics()["relocalisations"] == 1
    assert [f for f, _, _ in s.lost_frames()] == [1, 2, 3, 4]


def test_without_the_check_the_tracker_alone_decides():
    s = _lost_system(0.0, {4: WRONG})
    with pytest.warns(RuntimeWarning, match="tracking found again at frame 4"):
        tr, _ = s.track(s.prepare(room_frame(4, _truth(4))))
    assert not tr.diverged and not s.lost and torch.allclose(tr.pose, WRONG)


def test_the_map_check_measures_the_pose():
    # measured (3 pixel draws): 94-95 % explained at the true pose, 87-89 % 5 cm off,
    # 8-9 % at WRONG
    s = _lost_system(0.5, {})
    frame = s.prepare(room_frame(4, _truth(4)))
    assert s.unexplained_by_map(frame, TrackResult(_truth(4), 0.01, 1)) is None
    assert s.unexplained_by_map(frame, TrackResult(WRONG, 0.01, 1)) is not None
    # a tracker's own statistic is used when it has one
    assert s.unexplained_by_map(frame, TrackResult(WRONG, 0.01, 1, good_fraction=0.9)) is None


@pytest.mark.parametrize("bad", [-0.1, 1.5])
def test_the_share_must_lie_in_the_unit_interval(bad):
    with pytest.raises(ValueError, match="relocalise_min_explained"):
        OnlineSystem(small_cfg(relocalise_min_explained=bad))
