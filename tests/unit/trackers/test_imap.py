import math

import pytest
import torch
from room_scene import INTR, RoomScene, look_pose, room_frame
from spread import TEST_SEED

from ffframework import geometry
from ffframework.plugins import registry
from ffframework.slam.state import SlamState
from ffframework.trackers.imap import ImapTracker
from ffframework.trackers.specs import ImapTrackerConfig


def _state(scene=None):
    renderer = registry.build_by_name(
        "renderer",
        "latent",
        {"n_coarse": 16, "n_fine": 8, "sampling": "depth_guided"},
        feature_dim=0,
        latent_dim=0,
    )
    return SlamState(scene or RoomScene(), renderer, near=0.1, far=6.0, seed=TEST_SEED)


def _dist(a, b):
    rel = geometry.invert_pose(a.double()) @ b.double()
    ang = math.degrees(float(torch.acos(((rel[:3, :3].trace() - 1) / 2).clamp(-1, 1))))
    return float(rel[:3, 3].norm()), ang


def test_builds_from_spec_defaults():
    t = registry.build("tracker", ImapTrackerConfig())
    assert isinstance(t, ImapTracker) and t.iterations == 20


@pytest.mark.score
def test_recovers_pose_against_the_frozen_map(score):
    st = _state()
    gt = look_pose(0.05, -0.02, 0.03, yaw_deg=3, pitch_deg=-2)
    # previous pose 4 cm / 3 deg off: the optimisation has to close the gap
    prev = look_pose(0.05, -0.02, 0.0, yaw_deg=0.5, pitch_deg=-1)
    st.set_pose(0, prev, 0.0)
    tracker = ImapTracker(iterations=60, n_pixels=300, lr=0.01)
    frame = room_frame(1, gt)
    err0 = _dist(prev, gt)
    res = tracker.track(frame, st)
    assert not res.diverged, res.message
    err = _dist(res.pose, gt)
    score("translation_error_m", err[0])
    score("rotation_error_deg", err[1])
    score("good_fraction", -1.0 if res.good_fraction is None else res.good_fraction)
    # measured over seeds 0-2 x threads 1, 2: 0.84 .. 0.93 cm, 0.035 .. 0.052 deg,
    # good fraction 0.927 .. 0.953 (start: 4 cm / 3 deg off)
    assert err[0] < 0.015 and err[1] < 1.0, (err0, err)
    assert err[0] < err0[0] / 3
    assert res.good_fraction is not None and res.good_fraction > 0.8
    assert res.iterations == 60


def test_tracking_is_deterministic_for_a_seed():
    poses = []
    for _ in range(2):
        st = _state()
        st.set_pose(0, look_pose(0, 0, 0), 0.0)
        poses.append(
            ImapTracker(iterations=5, n_pixels=64)
            .track(room_frame(1, look_pose(0.02, 0, 0)), st)
            .pose
        )
    assert torch.equal(poses[0], poses[1])


def test_does_not_touch_the_live_map():
    st = _state()
    st.set_pose(0, look_pose(0, 0, 0), 0.0)
    ImapTracker(iterations=3, n_pixels=32).track(room_frame(1, look_pose(0.01, 0, 0)), st)
    assert st.scene.dummy.grad is None


def test_no_valid_depth_falls_back_to_last_good_pose():
    st = _state()
    good = look_pose(0.1, 0, 0)
    st.set_pose(0, good, 0.0)
    frame = room_frame(1, look_pose(0.12, 0, 0))
    frame.depth = torch.zeros_like(frame.depth)
    res = ImapTracker().track(frame, st)
    assert res.diverged and "valid depth" in res.message
    assert torch.equal(res.pose, good)


class _NanScene(RoomScene):
    def forward(self, points, with_latent=True):
        out = super().forward(points)
        out.density = out.density * float("nan")
        return out


def test_non_finite_loss_is_a_failure_not_a_pose():
    st = _state(_NanScene())
    good = look_pose(0, 0, 0)
    st.set_pose(0, good, 0.0)
    res = ImapTracker(iterations=3, n_pixels=32).track(room_frame(1, look_pose(0.01, 0, 0)), st)
    assert res.diverged and "non-finite" in res.message
    assert torch.equal(res.pose, good)


def test_implausible_jump_is_rejected():
    st = _state()
    st.set_pose(0, look_pose(0, 0, 0), 0.0)
    # a huge learning rate throws the pose far away from the prediction
    res = ImapTracker(
        iterations=20, n_pixels=64, lr=0.5, max_translation=0.05, max_loss_growth=1e9
    ).track(room_frame(1, look_pose(0.0, 0, 0)), st)
    assert res.diverged and "implausible jump" in res.message


@pytest.mark.parametrize(
    ("kw", "msg"),
    [({"iterations": -1}, "iterations"), ({"n_pixels": 0}, "n_pixels"), ({"lr": 0}, "lr")],
)
def test_bad_settings(kw, msg):
    with pytest.raises(ValueError, match=msg):
        ImapTracker(**kw)


def test_needs_a_previous_pose():
    with pytest.raises(RuntimeError, match="bootstrap"):
        ImapTracker().track(room_frame(0, look_pose(0, 0, 0)), _state())


def test_intrinsics_of_frame_are_used():
    assert room_frame(0, look_pose(0, 0, 0)).intrinsics == INTR
