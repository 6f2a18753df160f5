import pytest
import torch
from room_scene import look_pose, room_frame
from spread import TEST_SEED

from ffframework.plugins import registry
from ffframework.renderers.pixels import depth_error
from ffframework.slam.keyframes import EveryNKeyframePolicy
from ffframework.slam.mapper import Mapper, MapperConfig
from ffframework.slam.state import SlamState

K = 8


def _setup(k=K, **cfg):
    enc = registry.build_by_name("encoder", "fourier", {"num_freqs": 4})
    renderer = registry.build_by_name(
        "renderer",
        "latent",
        {"n_coarse": 12, "n_fine": 6, "sampling": "depth_guided"},
        feature_dim=k,
        latent_dim=32,
    )
    scene = registry.build_by_name(
        "scene",
        "imap_mlp",
        {"hidden_dim": 32, "num_layers": 2, "skip_layers": [1], "max_classes": 4},
        encoder=enc,
        feature_dim=renderer.scene_feature_dim,
    )
    st = SlamState(scene, renderer, 0.1, 6.0, seed=TEST_SEED)
    settings = {
        "rays_per_frame": 128,
        "feature_rays_per_frame": 32,
        "window": 3,
        "lr": 0.005,
        "iterations": 5,
        # the score thresholds here were measured with this weight (the run's is 10.0)
        "feature_weight": 1.0,
    }
    settings.update(cfg)
    return st, Mapper(st, EveryNKeyframePolicy(n=2), MapperConfig(**settings))


def _features(seed=0):
    return torch.randn(K, 6, 8, generator=torch.Generator().manual_seed(seed))


def _err(st, kf):
    return depth_error(
        st.scene, st.renderer, kf.intrinsics, kf.pose(), kf.depth, st.near, st.far, step=4
    )


@pytest.mark.score
def test_depth_error_falls_and_features_are_fitted(score):
    st, mapper = _setup()
    kf = st.add_keyframe(room_frame(0, look_pose(0, 0, 0)), look_pose(0, 0, 0), _features())
    before = _err(st, kf)
    first = mapper.bootstrap(5)
    last = mapper.bootstrap(80)
    after = _err(st, kf)
    # measured over seeds 0-2 x threads 1, 2: 0.126 .. 0.135
    assert score("depth_error_ratio", after / before) < 0.5, (before, after)
    assert last["feature"] < first["feature"]
    assert {"depth", "feature", "loss", "steps"} <= set(last)
    assert st.counters["mapping_steps"] == 85 and st.map_version == 85
    assert kf.region_loss is not None and kf.region_loss.shape == (64,) and kf.loss < float("inf")


def test_window_has_current_frame_and_keyframes():
    st, mapper = _setup()
    for i in range(4):
        st.add_keyframe(room_frame(i, look_pose(0.05 * i, 0, 0)), look_pose(0.05 * i, 0, 0), None)
    from ffframework.slam.state import Keyframe

    cur = Keyframe.from_frame(
        -1, room_frame(9, look_pose(0.3, 0, 0)), look_pose(0.3, 0, 0), None, "cpu", fixed=True
    )
    win = mapper.window(cur)
    assert len(win) == 3 and win[-1] is cur and win[0].id == 3
    out = mapper.run(cur, 2)
    assert out["steps"] == 2 and st.counters["mapping_rounds"] == 1


def test_first_keyframe_fixed_others_optimised():
    st, mapper = _setup(pose_lr=0.01)
    kf0 = st.add_keyframe(room_frame(0, look_pose(0, 0, 0)), look_pose(0, 0, 0), None)
    # second keyframe starts 3 cm off its true pose
    kf1 = st.add_keyframe(room_frame(1, look_pose(0.1, 0, 0)), look_pose(0.13, 0, 0), None)
    mapper.run(None, 10)
    assert float(kf0.delta.detach().abs().sum()) == 0.0
    assert float(kf1.delta.detach().abs().sum()) > 0.0
    st2, frozen = _setup(pose_lr=0.0)
    st2.add_keyframe(room_frame(0, look_pose(0, 0, 0)), look_pose(0, 0, 0), None)
    k = st2.add_keyframe(room_frame(1, look_pose(0.1, 0, 0)), look_pose(0.13, 0, 0), None)
    frozen.run(None, 3)
    assert float(k.delta.detach().abs().sum()) == 0.0


def _params(st):
    return [p.detach().clone() for p in st.iter_params()]


def test_non_finite_loss_skips_the_step_and_keeps_the_map():
    st, mapper = _setup()
    kf = st.add_keyframe(room_frame(0, look_pose(0, 0, 0)), look_pose(0, 0, 0), _features())
    mapper.bootstrap(3)
    before = _params(st)
    kf.features = kf.features.clone()
    kf.features[0, 2, 3] = float("nan")  # a corrupted feature map (e.g. a bad front-end output)
    kf.features[:, :, :] = float("nan")
    out = mapper.step([kf])
    assert out["skipped"] == 1.0
    assert all(torch.equal(a, b) for a, b in zip(before, _params(st), strict=True))
    assert st.counters["mapping_steps_skipped"] == 1
    assert st.events[-1]["kind"] == "mapping_step_skipped"


def test_parameters_that_turn_non_finite_are_restored(monkeypatch):
    st, mapper = _setup(backup_every=1)
    kf = st.add_keyframe(room_frame(0, look_pose(0, 0, 0)), look_pose(0, 0, 0), None)
    mapper.bootstrap(2)
    before = _params(st)
    real_step = mapper.optimizer.step

    def poisoned_step(*a, **k):
        real_step(*a, **k)
        with torch.no_grad():
            next(iter(st.scene.parameters())).fill_(float("inf"))

    monkeypatch.setattr(mapper.optimizer, "step", poisoned_step)
    out = mapper.step([kf])
    assert out["skipped"] == 1.0
    after = _params(st)
    assert all(bool(torch.isfinite(p).all()) for p in after)
    assert all(
        torch.equal(a, b) for a, b in zip(before, after, strict=True)
    )  # backup_every=1: the copy before the step
    assert mapper.optimizer.state == {} or len(mapper.optimizer.state) == 0


def test_clicks_grow_the_head_and_are_learnt():
    st, mapper = _setup(k=0)
    kf = st.add_keyframe(room_frame(0, look_pose(0, 0, 0)), look_pose(0, 0, 0), None)
    st.add_click(0, 20.5, 30.5, "wall")
    st.add_click(0, 60.5, 30.5, "sphere")  # hits the sphere at (0.5, 0.3, 1.8)
    out = mapper.bootstrap(40)
    assert st.scene.num_classes == 2
    assert "semantic" in out
    from ffframework.labels import segment  # noqa: F401  (duck-typed consumer of the same state)

    scene, renderer, _ = st.snapshot_map()
    renderer.eval()
    from ffframework import geometry

    rays = geometry.generate_rays(
        torch.tensor([[20.5, 30.5], [60.5, 30.5]]), kf.intrinsics, kf.pose()
    )
    with torch.no_grad():
        logits = renderer(scene, rays, st.near, st.far, features=False).semantics
    assert logits.argmax(-1).tolist() == [0, 1]


def test_feature_channels_must_match():
    st, mapper = _setup()
    kf = st.add_keyframe(
        room_frame(0, look_pose(0, 0, 0)), look_pose(0, 0, 0), torch.zeros(K + 1, 6, 8)
    )
    with pytest.raises(ValueError, match="channels"):
        mapper.step([kf])


@pytest.mark.parametrize(
    ("kw", "msg"), [({"window": 0}, "window"), ({"lr": 0}, "lr"), ({"grid": [8]}, "grid")]
)
def test_bad_config(kw, msg):
    with pytest.raises(ValueError, match=msg):
        MapperConfig(**kw)


def test_feature_targets_are_cell_centres_with_their_own_features():
    # a feature map linear in the pixel coordinates: every target must equal the linear
    # function at its pixel
    st, _ = _setup(feature_rays_per_frame=20)
    mapper = Mapper(
        st,
        EveryNKeyframePolicy(n=2),
        MapperConfig(feature_rays_per_frame=20),
        ignore_border=(1, 1),
    )
    fh, fw = 6, 8
    frame = room_frame(0, look_pose(0, 0, 0))
    h, w = frame.depth.shape
    v = (torch.arange(fh, dtype=torch.float32) + 0.5) * (h / fh)
    u = (torch.arange(fw, dtype=torch.float32) + 0.5) * (w / fw)
    vv, uu = torch.meshgrid(v, u, indexing="ij")
    coef = torch.randn(K, 3, generator=torch.Generator().manual_seed(TEST_SEED))
    fmap = coef[:, :1, None] * uu + coef[:, 1:2, None] * vv + coef[:, 2:, None]  # (K, fh, fw)
    kf = st.add_keyframe(frame, look_pose(0, 0, 0), fmap)
    uv, target = mapper._feature_targets(kf, torch.Generator().manual_seed(TEST_SEED))
    assert uv.shape == (20, 2) and target.shape == (20, K)
    # inside the rectangle of the centres of the cells that are not in the ignored border
    lo, hi = torch.stack([u[1], v[1]]) - 1e-4, torch.stack([u[-2], v[-2]]) + 1e-4
    assert bool((uv >= lo).all()) and bool((uv <= hi).all())
    expected = uv[:, :1] * coef[:, 0] + uv[:, 1:] * coef[:, 1] + coef[:, 2]
    # keyframes may store features in half precision: compare at its resolution
    torch.testing.assert_close(target, expected, rtol=2e-3, atol=1e-2)
    on_centres = torch.isclose(uv[:, :1], u).any(1) & torch.isclose(uv[:, 1:], v).any(1)
    # the targets sit on cell centres
    assert bool(on_centres.all())


def test_final_pass_weighs_every_keyframe_the_same(monkeypatch):
    st, mapper = _setup(final_iterations=300)
    for i in range(6):
        st.add_keyframe(room_frame(i, look_pose(0.05 * i, 0, 0)), look_pose(0.05 * i, 0, 0), None)
    newest = st.keyframe_list()[-1].id
    assert all(newest in {k.id for k in mapper.window(None)} for _ in range(20))
    seen: list[list[int]] = []

    def record(window):
        seen.append([k.id for k in window])
        return {"loss": 1.0, "steps": 1.0}

    monkeypatch.setattr(mapper, "step", record)
    out = mapper.final_pass()
    assert out["steps"] == 300 and len(seen) == 300
    assert all(len(w) == 3 and len(set(w)) == 3 for w in seen)
    counts = [sum(kf.id in w for w in seen) for kf in st.keyframe_list()]
    # each keyframe is in a window with p = 1/2: 150 of 300 expected, sd 8.7
    assert all(100 < c < 200 for c in counts), counts
    assert sum(newest in w for w in seen) < 250  # not in every window, unlike the online ones
    assert st.counters["final_steps"] == 300 and st.counters["mapping_rounds"] == 0


def test_final_pass_fits_the_keyframes_it_draws():
    st, mapper = _setup()
    kfs = [
        st.add_keyframe(
            room_frame(i, look_pose(0.1 * i, 0, 0)), look_pose(0.1 * i, 0, 0), _features(i)
        )
        for i in range(3)
    ]
    before = [_err(st, kf) for kf in kfs]
    out = mapper.final_pass(40)
    after = [_err(st, kf) for kf in kfs]
    assert out["steps"] == 40 and {"depth", "feature", "loss"} <= set(out)
    assert all(a < b for a, b in zip(after, before, strict=True)), (before, after)
    _, empty = _setup(final_iterations=5)
    assert empty.final_pass() == {"steps": 0.0, "skipped": 0.0}


def test_final_share_scales_the_pass_with_the_online_steps():
    st, mapper = _setup(iterations=4, final_iterations=2, final_share=0.25)
    for i in range(3):
        st.add_keyframe(room_frame(i, look_pose(0.05 * i, 0, 0)), look_pose(0.05 * i, 0, 0), None)
    assert mapper.final_steps() == 2  # no round yet
    for _ in range(5):
        mapper.run(None, 1)  # a round counts as `iterations` steps, whatever it ran
    assert mapper.final_steps() == 2 + 5  # 0.25 x 5 rounds x 4
    assert mapper.final_pass()["steps"] == 7
    with pytest.raises(ValueError, match="final_share"):
        MapperConfig(final_share=-0.1)
