import threading

import pytest
import torch
from room_scene import INTR, RoomScene, look_pose, room_frame

from ffframework.interfaces import Frame
from ffframework.plugins import registry
from ffframework.slam.state import SlamState, sanitise_frame


def _state():
    r = registry.build_by_name(
        "renderer", "latent", {"n_coarse": 8, "n_fine": 4}, feature_dim=0, latent_dim=0
    )
    return SlamState(RoomScene(), r, 0.1, 6.0, seed=3)


def test_keyframe_pose_is_base_times_increment_and_first_is_fixed():
    st = _state()
    kf0 = st.add_keyframe(room_frame(0, look_pose(0, 0, 0)), look_pose(0, 0, 0), None)
    kf1 = st.add_keyframe(room_frame(1, look_pose(0.1, 0, 0)), look_pose(0.1, 0, 0), None)
    assert kf0.fixed and not kf1.fixed
    assert not kf0.delta.requires_grad and kf1.delta.requires_grad
    with torch.no_grad():
        kf1.delta[0] = 0.05
    assert torch.allclose(kf1.pose()[:3, 3], torch.tensor([0.15, 0, 0]), atol=1e-6)
    kf1.fold_delta()
    assert torch.allclose(kf1.base_pose[:3, 3], torch.tensor([0.15, 0, 0]), atol=1e-6)
    assert float(kf1.delta.detach().abs().sum()) == 0
    assert kf1.rgb.dtype == torch.uint8 and kf1.nbytes > 0
    assert [k.id for k in st.keyframe_list()] == [0, 1]
    assert st.keyframe_of_frame(1) is kf1 and st.latest_keyframe() is kf1
    with torch.no_grad():
        kf1.delta[3:] = torch.tensor([0.1, -0.2, 0.05])  # a rotation increment, not folded
    kfs, poses = st.keyframe_poses()  # one batched call: the same poses as pose() each
    assert kfs == [kf0, kf1] and poses.shape == (2, 4, 4)
    for kf, pose in zip(kfs, poses, strict=True):
        assert torch.allclose(pose, kf.pose(), atol=1e-6)
    assert _state().keyframe_poses()[1].shape == (0, 4, 4)


def test_trajectory_reports_optimised_keyframe_poses():
    st = _state()
    st.set_pose(0, look_pose(0, 0, 0), 0.0)
    st.set_pose(1, look_pose(0.1, 0, 0), 0.1)
    kf = st.add_keyframe(room_frame(1, look_pose(0.1, 0, 0)), look_pose(0.1, 0, 0), None)
    kf.fixed = False
    with torch.no_grad():
        kf.delta[1] = 0.2
    idx, ts, poses = st.trajectory()
    assert idx == [0, 1] and ts == [0.0, 0.1]
    assert poses[1, 1, 3].item() == pytest.approx(0.2, abs=1e-6)
    assert st.recent_good_poses(1)[0][2][1, 3].item() == pytest.approx(0.2, abs=1e-6)


def test_fallback_poses_are_not_good():
    st = _state()
    st.set_pose(0, look_pose(0, 0, 0), 0.0)
    st.set_pose(1, look_pose(5, 0, 0), 0.1, good=False)
    assert [i for i, _, _ in st.recent_good_poses(2)] == [0]
    assert torch.equal(st.last_good_pose, look_pose(0, 0, 0))


def test_clicks_define_classes_in_order_and_are_thread_safe():
    st = _state()

    def click(i):
        st.add_click(0, 1.5, 2.5, f"c{i % 3}")

    threads = [threading.Thread(target=click, args=(i,)) for i in range(30)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert len(st.clicks) == 30 and sorted(st.class_names) == ["c0", "c1", "c2"]
    assert all(st.class_names[c.class_id] == c.cls for c in st.clicks)
    assert st.active_clicks() == []  # frame 0 is not a keyframe yet
    st.add_keyframe(room_frame(0, look_pose(0, 0, 0)), look_pose(0, 0, 0), None)
    assert len(st.active_clicks()) == 30
    assert st.remove_last_click().cls in st.class_names and len(st.clicks) == 29
    with pytest.raises(ValueError, match="class name"):
        st.add_click(0, 1, 1, " ")


def test_generators_are_private_and_reproducible():
    a, b = _state(), _state()
    assert torch.equal(
        torch.rand(3, generator=a.generator("tracker")),
        torch.rand(3, generator=b.generator("tracker")),
    )
    assert a.generator("tracker") is a.generator("tracker")
    assert not torch.equal(
        torch.rand(3, generator=_state().generator("tracker")),
        torch.rand(3, generator=_state().generator("mapper")),
    )


def test_snapshot_is_a_frozen_copy_and_updates_in_place():
    st = _state()
    scene, renderer, v = st.snapshot_map()
    assert scene is not st.scene and not any(p.requires_grad for p in scene.parameters())
    with torch.no_grad():
        st.scene.dummy.fill_(2.0)
    st.map_version += 1
    s2, _, v2 = st.snapshot_map(into=(scene, renderer))
    assert s2 is scene and float(scene.dummy) == 2.0 and v2 == v + 1


def test_sanitise_frame():
    f = room_frame(0, look_pose(0, 0, 0))
    clean, n, n_out = sanitise_frame(f)
    assert clean is f and n == 0 and n_out == 0
    depth = f.depth.clone()
    depth[0, :5] = float("nan")
    depth[1, 0] = float("inf")
    depth[2, 0] = -1.0
    bad = Frame(0, 0.0, f.rgb, depth, INTR)
    clean, n, n_out = sanitise_frame(bad)
    assert (
        n == 7
        and n_out == 0
        and bool(torch.isfinite(clean.depth).all())
        and float(clean.depth[0, 0]) == 0.0
    )
    assert torch.isnan(bad.depth).any()  # the input is not modified
    clean, n, n_out = sanitise_frame(f, near=0.1, far=2.5)  # the back wall is at 3 m
    assert n == 0 and n_out > 0 and float(clean.depth.max()) <= 2.5
    assert n_out == int((f.depth > 2.5).sum())


def test_bad_bounds():
    r = registry.build_by_name("renderer", "latent", feature_dim=0, latent_dim=0)
    with pytest.raises(ValueError, match="near"):
        SlamState(RoomScene(), r, 2.0, 1.0)


def test_snapshot_follows_new_classes():
    st = _state()
    snap = st.snapshot_map()
    st.scene.add_class()
    st.map_version += 1
    scene, _, _ = st.snapshot_map(into=snap[:2])
    assert scene is not snap[0] and scene.num_classes == 1


def test_the_relocalisation_view_is_a_tracking_state():
    # trackers read the state through TrackingState: the real state and the view agree
    from ffframework.slam.relocalise import PriorView
    from ffframework.trackers.base import TrackingState

    members = [m for m in vars(TrackingState) if not m.startswith("_")]
    members += list(TrackingState.__annotations__)
    st = _state()
    st.set_pose(0, torch.eye(4), 0.0)
    view = PriorView(st, (0, 0.0, torch.eye(4)))
    for name in set(members):
        assert hasattr(st, name) and hasattr(view, name), name


def test_a_keyframe_is_what_a_frame_to_keyframe_tracker_reads():
    from ffframework.trackers.base import ReferenceKeyframe

    members = [m for m in vars(ReferenceKeyframe) if not m.startswith("_")]
    members += list(ReferenceKeyframe.__annotations__)
    kf = _state().add_keyframe(room_frame(0, look_pose(0, 0, 0)), look_pose(0, 0, 0), None)
    for name in set(members):
        assert hasattr(kf, name), name
    assert kf.hw == tuple(kf.depth.shape) and kf.pose().shape == (4, 4)


def test_relocalisation_priors_nearest_keyframes_first_or_all_of_them():
    from ffframework.slam.relocalise import relocalisation_priors

    st = _state()
    for i, x in enumerate([0.0, 0.5, 0.1, 0.3]):
        f = room_frame(i, look_pose(x, 0, 0))
        st.add_keyframe(f, f.pose_gt, None)
        st.set_pose(i, f.pose_gt, f.timestamp)
    last = room_frame(4, look_pose(0.12, 0, 0))
    st.set_pose(4, last.pose_gt, last.timestamp)
    assert [p[0] for p in relocalisation_priors(st, 2)] == [4, 2, 0]
    assert [p[0] for p in relocalisation_priors(st, -1)] == [4, 2, 0, 3, 1]
    assert relocalisation_priors(st, 0)[0][0] == 4 and len(relocalisation_priors(st, 0)) == 1
