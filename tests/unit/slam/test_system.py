import math

import pytest
import torch
from room_scene import look_pose, room_frame, small_cfg

from ffframework.interfaces import Visualizer
from ffframework.slam.loop import LatestSlot, frame_times, run_lockstep, run_realtime
from ffframework.slam.system import OnlineSystem


class RoomSequence:
    """A list-backed dataset of room frames (what run_lockstep/run_realtime consume)."""

    name = "room"

    def __init__(self, n=6, step=0.02, fps=10.0):
        self.frames = [
            room_frame(i, look_pose(step * i, 0, 0.5 * step * i), fps=fps) for i in range(n)
        ]

    def __len__(self):
        return len(self.frames)

    def __getitem__(self, i):
        return self.frames[i]

    def timestamps(self):
        return [f.timestamp for f in self.frames]


class Recorder(Visualizer):
    def __init__(self):
        self.calls = []

    def log_frame(self, frame_index, items):
        self.calls.append((frame_index, sorted(items)))


def test_components_are_built_in_dependency_order():
    s = OnlineSystem(small_cfg())
    assert s.frontend.feature_dim == 8 and s.renderer.feature_dim == 8
    assert s.scene.latent_dim == s.renderer.scene_feature_dim
    off = OnlineSystem(small_cfg(features=False))
    assert off.frontend is None and off.renderer.feature_dim == 0 and off.scene.latent_dim == 0


def test_lockstep_tracks_maps_and_calls_hooks():
    s = OnlineSystem(small_cfg())
    rec = Recorder()
    s.visualizers.append(rec)
    seen = []
    s.hooks.append(lambda i, items: seen.append((i, items["is_keyframe"], items["pose"].shape)))
    run_lockstep(s, RoomSequence(6), progress=False)
    m = s.metrics()
    assert m["frames"] == 6 and m["frames_dropped"] == 0 and m["mode"] == "lockstep"
    assert m["keyframes"] == 2  # every_n with n=3: frames 0 and 3
    assert m["mapping_rounds"] >= 5 and m["tracking_hz"] > 0 and m["params_bytes"] > 0
    assert "ate_rmse_m" in m and math.isfinite(m["ate_rmse_m"])
    assert [i for i, _, _ in seen] == list(range(6)) and seen[0][1] and seen[3][1]
    assert len(rec.calls) == 6 and {"frame", "pose", "state", "is_keyframe", "metrics"} <= set(
        rec.calls[0][1]
    )
    assert [k.frame_index for k in s.state.keyframe_list()] == [0, 3]
    assert all(k.features is not None for k in s.state.keyframe_list())


def test_features_every_runs_the_front_end_on_keyframes_and_every_nth_current_frame():
    s = OnlineSystem(small_cfg(features_every=2))
    seen = []
    inner = s.features_for

    def counting(rgb):
        seen.append(rgb)
        return inner(rgb)

    s.features_for = counting
    windows = []
    run_mapper = s.mapper.run

    def spy(current, iterations=None):
        if current is not None:
            windows.append((current.frame_index, current.features is not None))
        return run_mapper(current, iterations)

    s.mapper.run = spy
    run_lockstep(s, RoomSequence(6), progress=False)
    # keyframes 0 and 3 always; the current frames 1, 2, 4, 5 only at even indices
    assert windows == [(1, False), (2, True), (4, True), (5, False)]
    assert len(seen) == 2 + 2
    assert all(k.features is not None for k in s.state.keyframe_list())
    with pytest.raises(ValueError, match="features_every"):
        OnlineSystem(small_cfg(features_every=0))


def test_lockstep_is_deterministic():
    runs = []
    for _ in range(2):
        s = OnlineSystem(small_cfg())
        run_lockstep(s, RoomSequence(4), progress=False)
        runs.append(s.state.trajectory()[2])
    assert torch.equal(runs[0], runs[1])


def test_nan_depth_frame_does_not_corrupt_the_map():
    s = OnlineSystem(small_cfg())
    seq = RoomSequence(5)
    bad = seq.frames[2]
    bad.depth = torch.full_like(bad.depth, float("nan"))
    run_lockstep(s, seq, progress=False)
    m = s.metrics()
    assert m["tracking_failures"] == 1 and m["depth_values_invalidated"] == bad.depth.numel()
    assert all(bool(torch.isfinite(p).all()) for p in s.state.iter_params())
    assert bool(torch.isfinite(s.state.trajectory()[2]).all())
    assert not s.state.good[2] and s.state.good[3]
    assert 2 not in [k.frame_index for k in s.state.keyframe_list()]
    kinds = [e["kind"] for e in m["events"]]
    assert "invalid_depth" in kinds and "tracking_failure" in kinds


def test_clicks_on_keyframes_future_frames_and_errors():
    s = OnlineSystem(small_cfg())
    seq = RoomSequence(5)
    assert s.add_click(4, 10.5, 20.5, "wall") is None  # future frame: pending
    s.process_frame(seq[0])
    rec = s.add_click(0, 30.5, 20.5, "sphere")
    assert rec.class_id == 0 and s.state.class_names == ["sphere"]
    with pytest.raises(ValueError, match="outside"):
        s.add_click(0, 500.0, 2.0, "x")
    s.process_frame(seq[1])
    with pytest.raises(ValueError, match="not a keyframe"):
        s.add_click(1, 10.0, 10.0, "x")
    for i in (2, 3, 4):
        s.process_frame(seq[i])
    assert 4 in [k.frame_index for k in s.state.keyframe_list()]  # made a keyframe for its click
    assert s.state.class_names == ["sphere", "wall"] and s.scene.num_classes == 2
    assert len(s.state.active_clicks()) == 2
    kf_id = s.state.keyframe_of_frame(0).id
    assert s.add_keyframe_click(kf_id, 5.5, 5.5, "sphere").frame == 0
    assert s.undo_click().u == 5.5
    with pytest.raises(ValueError, match="unknown keyframe"):
        s.add_keyframe_click(99, 1, 1, "x")


def test_failing_visualiser_does_not_stop_the_loop():
    class Broken(Visualizer):
        def log_frame(self, frame_index, items):
            raise RuntimeError("viewer went away")

    s = OnlineSystem(small_cfg())
    s.visualizers.append(Broken())
    with pytest.warns(RuntimeWarning, match="viewer went away"):
        run_lockstep(s, RoomSequence(3), progress=False)
    assert s.metrics()["frames"] == 3
    assert sum(e["kind"] == "hook_error" for e in s.state.events) == 3


def test_realtime_drops_frames_it_cannot_keep_up_with():
    s = OnlineSystem(small_cfg())
    seq = RoomSequence(12, step=0.005, fps=1000.0)  # 12 frames in 11 ms: far faster than tracking
    run_realtime(s, seq, progress=False)
    m = s.metrics()
    assert m["mode"] == "realtime"
    assert m["frames_dropped"] >= 1
    assert m["frames"] + m["frames_dropped"] == 12
    assert m["mapping_rounds"] >= 1 and s.state.num_keyframes >= 1
    tracked = sorted(s.state.poses)
    assert tracked[0] == 0 and tracked[-1] == 11  # the newest frame is always taken


def test_realtime_accounts_for_every_frame():
    s = OnlineSystem(small_cfg())
    seq = RoomSequence(4)
    run_realtime(s, seq, fps=4.0, progress=False)  # 250 ms per frame
    m = s.metrics()
    assert m["frames"] + m["frames_dropped"] == 4


def test_latest_slot_replaces_and_reports():
    slot = LatestSlot()
    assert slot.put(1) is False and slot.put(2) is True
    assert slot.take() == 2 and slot.take_nowait() is None
    assert slot.take(timeout=0.01) is None
    slot.close()
    assert slot.take() is None and slot.closed


def test_frame_times():
    seq = RoomSequence(3)
    assert frame_times(seq, None) == pytest.approx([0.0, 0.1, 0.2])
    assert frame_times(seq, 2.0) == [0.0, 0.5, 1.0]
    seq.frames[2].timestamp = 0.0
    with pytest.raises(ValueError, match="decrease"):
        frame_times(seq, None)
    with pytest.raises(ValueError, match="fps"):
        frame_times(seq, 0.0)


def test_imap_keyframes_are_added_when_the_camera_sees_new_regions():
    from ffframework.interfaces import TrackResult
    from ffframework.slam.keyframes import ImapKeyframePolicy

    cfg = small_cfg(keyframe={"_target_": "ffframework.slam.keyframes.ImapKeyframePolicy"})
    cfg.mapper.bootstrap_iterations = 150
    cfg.mapper.rays_per_frame = 256
    cfg.scene.hidden_dim = 64
    s = OnlineSystem(cfg)
    s.process_frame(room_frame(0, look_pose(0, 0, 0)))  # learns the view along +z
    pol = s.keyframe_policy
    assert isinstance(pol, ImapKeyframePolicy)

    def decide(pose, index):
        return pol.should_add(room_frame(index, pose), TrackResult(pose, 0.0, 1), s.state)

    assert not decide(look_pose(0.02, 0.0, 0.02), 5)  # the same region
    assert decide(look_pose(0.0, 0.0, 0.5, yaw_deg=150), 6)  # the walls behind were never seen


def test_lockstep_maps_at_its_own_rate_and_keyframes_add_no_rounds():
    # keyframes every 3 frames (every_n), a mapping round every 4th frame: the rounds
    # stay at 4-frame spacing, keyframes in between wait for the next one, and the
    # front-end runs on keyframes and on the current frames of the rounds only
    from room_scene import look_pose, room_frame, small_cfg

    from ffframework.slam.loop import run_lockstep

    s = OnlineSystem(small_cfg(map_every=4))
    rounds, keyframes = [], []

    def after(i, items):
        if items["mapping"]:
            rounds.append(i)
        if items["is_keyframe"]:
            keyframes.append(i)

    frames = [room_frame(i, look_pose(0.01 * i, 0, 0.005 * i)) for i in range(13)]
    seen_before = []  # the hook runs before its frame is processed
    run_lockstep(
        s,
        frames,
        progress=False,
        before_frame=lambda i: seen_before.append((i, s.next_frame)),
        after_frame=after,
    )
    assert seen_before == [(i, i) for i in range(13)]
    assert rounds == [4, 8, 12]
    assert keyframes[:3] == [0, 3, 6] and 3 not in rounds and 6 not in rounds
    m = s.metrics()
    assert m["mapping_rounds"] == 3
    # keyframes (each once) + the current frames of the rounds that are not keyframes
    assert len(s.timings["features"]) == len(keyframes) + len(set(rounds) - set(keyframes))


def test_finish_runs_the_final_pass_once_the_sequence_has_ended():
    cfg = small_cfg()
    cfg.mapper.final_iterations = 7
    s = OnlineSystem(cfg)
    run_lockstep(s, RoomSequence(4), progress=False)
    steps = s.metrics()["mapping_steps"]
    assert s.metrics()["final_steps"] == 0 and s.metrics()["final_s"] is None
    out = s.finish()
    m = s.metrics()
    assert out["steps"] == 7 and m["final_steps"] == 7 and m["final_s"] > 0
    assert m["mapping_steps"] == steps + 7
    s.lost = True  # the newest poses are unknown: nothing to refine on
    assert s.finish() == {} and s.metrics()["final_steps"] == 7
    off_cfg = small_cfg()
    off_cfg.mapper.final_iterations = 0
    off = OnlineSystem(off_cfg)
    run_lockstep(off, RoomSequence(2), progress=False)
    assert off.finish() == {} and off.metrics()["final_steps"] == 0
