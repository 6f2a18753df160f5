import math

import pytest
import torch
from room_scene import RoomScene, look_pose, room_frame

from ffframework.interfaces import TrackResult
from ffframework.plugins import registry
from ffframework.slam.keyframes import EveryNKeyframePolicy, ImapKeyframePolicy
from ffframework.slam.state import SlamState


def _state(n_kf=0):
    r = registry.build_by_name(
        "renderer", "latent", {"n_coarse": 8, "n_fine": 4}, feature_dim=0, latent_dim=0
    )
    st = SlamState(RoomScene(), r, 0.1, 6.0)
    for i in range(n_kf):
        st.add_keyframe(
            room_frame(i * 10, look_pose(0.01 * i, 0, 0)), look_pose(0.01 * i, 0, 0), None
        )
    return st


def _tr(good=None, diverged=False):
    return TrackResult(torch.eye(4), 0.1, 5, diverged=diverged, good_fraction=good)


def test_imap_rule_uses_the_good_fraction():
    pol = ImapKeyframePolicy(min_good_fraction=0.65, max_interval=0)  # the paper's rule alone
    st = _state(1)
    f = room_frame(12, look_pose(0, 0, 0))
    assert pol.should_add(f, _tr(0.5), st)
    assert not pol.should_add(f, _tr(0.9), st)
    assert not pol.should_add(f, _tr(0.1, diverged=True), st)
    assert pol.should_add(f, _tr(0.9), _state(0))  # the first frame always
    assert not ImapKeyframePolicy(min_interval=5, max_interval=0).should_add(
        room_frame(3, look_pose(0, 0, 0)), _tr(0.1), st
    )


def test_imap_max_interval_adds_a_keyframe_the_map_explains_well():
    st = _state(1)  # newest keyframe at frame 0
    pol = ImapKeyframePolicy(max_interval=8)
    well = _tr(0.95)  # the map explains the frame: the paper's rule alone says no
    paper = ImapKeyframePolicy(max_interval=0)  # the paper's rule alone
    assert not paper.should_add(room_frame(8, look_pose(0, 0, 0)), well, st)
    assert not pol.should_add(room_frame(7, look_pose(0, 0, 0)), well, st)
    assert pol.should_add(room_frame(8, look_pose(0, 0, 0)), well, st)
    assert not pol.should_add(room_frame(9, look_pose(0, 0, 0)), _tr(0.95, diverged=True), st)
    with pytest.raises(ValueError, match="max_interval"):
        ImapKeyframePolicy(max_interval=-1)


def test_imap_rule_measures_the_map_when_the_tracker_did_not():
    st = _state(1)  # the analytic map explains every view exactly
    pol = ImapKeyframePolicy(n_pixels=100)
    assert not pol.should_add(
        room_frame(3, look_pose(0.05, 0, 0)), TrackResult(look_pose(0.05, 0, 0), 0.0, 1), st
    )
    # at a wrong pose the same frame is badly explained
    assert pol.should_add(
        room_frame(3, look_pose(0.05, 0, 0)), TrackResult(look_pose(0.6, 0, 0.8), 0.0, 1), st
    )


def test_every_n():
    pol = EveryNKeyframePolicy(n=3)
    st = _state(1)  # newest keyframe at frame 0
    assert [pol.should_add(room_frame(i, look_pose(0, 0, 0)), _tr(), st) for i in (1, 2, 3, 4)] == [
        False,
        False,
        True,
        True,
    ]


def test_select_always_takes_the_newest_and_prefers_high_loss():
    st = _state(6)
    kfs = st.keyframe_list()
    for kf in kfs:
        kf.loss = 0.01
    kfs[2].loss = 10.0
    pol = ImapKeyframePolicy(selection="loss")
    counts = torch.zeros(6)
    for _ in range(200):
        ids = pol.select(st, 2)
        assert ids[0] == 5 and len(ids) == 2 and len(set(ids)) == 2
        counts[ids[1]] += 1
    assert counts[2] > 150
    everything = pol.select(st, 10)
    assert everything[0] == 5 and sorted(everything) == list(range(6))
    assert ImapKeyframePolicy(selection="recent").select(st, 3) == [5, 3, 4]
    assert pol.select(_state(0), 3) == []


def test_the_uniform_window_draws_every_keyframe_alike():
    st = _state(6)
    for kf, loss in zip(st.keyframe_list(), [0.01, 0.01, 10.0, 0.01, math.inf, 0.01], strict=True):
        kf.loss = loss
    pol = ImapKeyframePolicy(selection="uniform")
    counts = torch.zeros(6)
    for _ in range(500):
        ids = pol.select(st, 3)
        assert ids[0] == 5 and len(set(ids)) == 3
        counts[ids[1:]] += 1
    # 2 of the 5 older keyframes per draw: 200 each expected, whatever their losses
    assert bool((counts[:5] > 150).all()) and bool((counts[:5] < 250).all()), counts


def test_unvisited_keyframes_are_chosen_first():
    st = _state(4)
    for kf in st.keyframe_list()[:3]:
        kf.loss = 0.001
    st.keyframe_list()[1].loss = math.inf
    hits = sum(1 for _ in range(50) if 1 in EveryNKeyframePolicy().select(st, 2))
    assert hits > 25  # uniform choice would give ~17


def test_caps_evict_lowest_loss_but_never_first_newest_or_clicked():
    st = _state(6)
    for kf, loss in zip(st.keyframe_list(), [0.0, 0.1, 5.0, 0.2, 0.05, 1.0], strict=True):
        kf.loss = loss
    st.add_click(10, 2.0, 2.0, "chair")  # keyframe 1 (frame 10) carries a click
    pol = ImapKeyframePolicy(max_keyframes=3)
    assert pol.to_evict(st) == [4, 3, 2]
    one = st.keyframe_list()[0].nbytes
    mem = ImapKeyframePolicy(max_memory_mb=4.5 * one / 2**20)
    assert len(mem.to_evict(st)) == 2 and 0 not in mem.to_evict(st)


@pytest.mark.parametrize(
    ("cls", "kw", "msg"),
    [
        (ImapKeyframePolicy, {"max_keyframes": 1}, "max_keyframes"),
        (ImapKeyframePolicy, {"selection": "best"}, "selection"),
        (ImapKeyframePolicy, {"min_good_fraction": 2.0}, "min_good_fraction"),
        (EveryNKeyframePolicy, {"n": 0}, "n must"),
    ],
)
def test_bad_settings(cls, kw, msg):
    with pytest.raises(ValueError, match=msg):
        cls(**kw)
