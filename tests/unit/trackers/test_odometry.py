"""The ``rgbd_odometry`` and ``hybrid`` trackers on real frames of sun3d-office-a.

The map is a perfect 2.5D map of the first frame (:class:`DepthMapScene`: density
rises behind the surface that frame's sensor depth shows), so the tests measure the
trackers, not how well a network was trained in a few seconds. Errors are measured
against the dataset's reference poses (a reconstruction) as the mean displacement of
the frame's own 3D points, which weighs rotation by the scene's depth (3-4 m here).
"""

from __future__ import annotations

import math

import pytest
import torch
import torch.nn.functional as F  # noqa: N812
from room_scene import RoomScene, look_pose, room_frame
from torch import nn

from ffframework import geometry
from ffframework.interfaces import FieldOutput, Frame, SceneNetwork
from ffframework.plugins import registry
from ffframework.slam.state import SlamState
from ffframework.trackers.odometry import (
    HybridTracker,
    RgbdOdometryTracker,
    downscale_rgbd,
    nearest_rigid,
    warp_colour,
)
from ffframework.trackers.specs import HybridTrackerConfig, RgbdOdometryTrackerConfig

SIZE = (320, 240)  # the frames are read at this size: quick, and the demo's resolution
FRAMES = 10


class DepthMapScene(SceneNetwork):
    """Density ``beta * sigmoid((z - D(u, v)) / s)`` in the view of one RGB-D frame.

    ``D`` is that frame's depth, sampled bilinearly at a point's projection, so the
    density is differentiable in the point (iMAP tracking needs that); points outside
    the view or over invalid depth are empty.
    """

    def __init__(self, frame: Frame, pose: torch.Tensor, beta: float = 60.0, s: float = 0.02):
        super().__init__()
        self.beta, self.s = beta, s
        self.latent_dim = 0
        self.num_classes = 0
        self.intrinsics = frame.intrinsics
        self.register_buffer("depth", frame.depth.clone())
        self.register_buffer("world_to_cam", geometry.invert_pose(pose.to(torch.float32)))
        self.dummy = nn.Parameter(torch.zeros(1))  # snapshot code expects parameters

    def forward(self, points: torch.Tensor, with_latent: bool = True) -> FieldOutput:
        cam = geometry.transform_points(self.world_to_cam, points)
        uv, z = geometry.project(cam, self.intrinsics)
        h, w = self.depth.shape
        grid = torch.stack([uv[..., 0] / w * 2 - 1, uv[..., 1] / h * 2 - 1], -1)
        d = F.grid_sample(
            self.depth[None, None], grid.reshape(1, -1, 1, 2), align_corners=False
        ).reshape(z.shape)
        inside = (grid.abs() <= 1).all(-1) & (z > 0) & (d > 0)
        rho = self.beta * torch.sigmoid((z - d) / self.s)
        return FieldOutput(density=torch.where(inside, rho, torch.zeros_like(rho)) + 0 * self.dummy)

    def add_class(self) -> int:
        self.num_classes += 1
        return self.num_classes - 1


@pytest.fixture(scope="module")
def office(shared_data):
    from ffframework.datasets.threedmatch import ThreeDMatchDataset

    path = shared_data / "sun3d-office-a"
    if not path.is_dir():
        pytest.skip(f"{path} is absent")
    ds = ThreeDMatchDataset(path=str(path), resize=list(SIZE), max_frames=FRAMES)
    return [ds[i] for i in range(FRAMES)]


def _state(office, frame0=0):
    """A state whose map is frame ``frame0``'s depth, with that frame as keyframe 0."""
    f0 = office[frame0]
    pose0 = f0.pose_gt.to(torch.float32)
    renderer = registry.build_by_name(
        "renderer",
        "latent",
        {"n_coarse": 8, "n_fine": 8, "sampling": "depth_guided"},
        feature_dim=0,
        latent_dim=0,
    )
    st = SlamState(DepthMapScene(f0, pose0), renderer, near=0.1, far=6.0, seed=0)
    st.set_pose(f0.index, pose0, f0.timestamp)
    st.add_keyframe(f0, pose0, None)
    return st


def _point_error(frame: Frame, est: torch.Tensor) -> float:
    """Mean distance (m) between the frame's points placed at ``est`` and at the reference."""
    pts = geometry.backproject(frame.depth, frame.intrinsics)[frame.depth > 0][::7]
    err = geometry.invert_pose(frame.pose_gt.double()) @ est.double()
    return float((geometry.transform_points(err, pts.double()) - pts.double()).norm(dim=-1).mean())


def _odometry(**kw):
    return RgbdOdometryTracker(**kw)  # width 160: the 320x240 frames are halved


# The model-view cases solve the hybrid residual alone: on this office (walls and a desk
# 3-4 m away) the default depth-only refinement moves frame 2's model-view solve from 2.1
# to 5.1 cm of point error and the hybrid tracker's from 1.7-1.9 to 4.4 cm (measured): the
# sequence docs/benchmarks.md names as the one where it loses. The keyframe case runs the
# defaults.
TRACKERS = {
    "rgbd_odometry(model)": lambda: _odometry(reference="model", refine=None),
    "rgbd_odometry(keyframe)": lambda: _odometry(reference="keyframe"),
    "hybrid": lambda: HybridTracker(odometry=_odometry(reference="model", refine=None)),
}


@pytest.mark.parametrize("name", list(TRACKERS))
def test_recovers_a_real_relative_pose(office, name):
    # frame 2 against the map of frame 0: the start (frame 0's pose, the only prior)
    # is 0.5 cm and 1.3 deg away, i.e. 8.0 cm of mean point displacement
    st = _state(office)
    frame = office[2]
    tracker = TRACKERS[name]()
    res = tracker.track(frame, st)
    assert not res.diverged, res.message
    start = _point_error(frame, office[0].pose_gt)
    err = _point_error(frame, res.pose)
    # measured (5 runs; Open3D's reductions are not bit-reproducible): start 8.0 cm;
    # model 2.1, keyframe 2.3-2.4, hybrid 1.7-1.9 cm
    assert err < start / 2, (start, err)


@pytest.mark.parametrize(
    ("method", "refine"),
    [("hybrid", None), ("point_to_plane", None), ("intensity", None), ("hybrid", "point_to_plane")],
)
def test_every_residual_moves_towards_a_real_relative_pose(office, method, refine):
    st = _state(office)
    frame = office[2]
    tracker = _odometry(reference="keyframe", method=method, refine=refine)
    assert tracker.methods == [method] + ([refine] if refine else [])
    res = tracker.track(frame, st)
    assert not res.diverged, res.message
    # start 8.0 cm of mean point displacement (see above); measured (3 runs): hybrid 2.4,
    # point_to_plane 4.3 (this office's walls and desk leave its depth alone ill-posed),
    # intensity 2.0, hybrid then point_to_plane 3.2 cm
    assert _point_error(frame, res.pose) < 0.7 * _point_error(frame, office[0].pose_gt)


def test_a_failed_refinement_keeps_the_first_solve(office, monkeypatch):
    st = _state(office)
    frame = office[2]
    tracker = _odometry(reference="keyframe", refine="point_to_plane")
    solve = tracker._solve

    def refine_fails(images, start, levels, depth_diff, method):
        if method == "point_to_plane":
            return "odometry failed: no correspondences"
        return solve(images, start, levels, depth_diff, method)

    monkeypatch.setattr(tracker, "_solve", refine_fails)
    res = tracker.track(frame, st)
    assert not res.diverged
    assert res.message.startswith("point_to_plane stage: odometry failed")
    alone = _odometry(reference="keyframe", refine=None).track(frame, st)
    assert torch.allclose(res.pose, alone.pose, atol=1e-3)


def test_the_wide_gate_start_runs_before_the_first_solve_only(office, monkeypatch):
    st = _state(office)
    tracker = _odometry(reference="keyframe", coarse_depth_diff=0.2, refine="point_to_plane")
    coarse = tracker._coarse_start
    calls: list[str] = []

    def counted(images, start, method):
        calls.append(method)
        return coarse(images, start, method)

    monkeypatch.setattr(tracker, "_coarse_start", counted)
    res = tracker.track(office[2], st)
    assert not res.diverged, res.message
    assert calls == ["hybrid"]  # not again before the refinement


def _track_run(office, tracker):
    st = _state(office)
    poses = [office[0].pose_gt]
    for f in office[1:]:
        res = tracker.track(f, st)
        assert not res.diverged, f"frame {f.index}: {res.message}"
        st.set_pose(f.index, res.pose, f.timestamp)
        poses.append(res.pose.double())
    return torch.stack(poses)


@pytest.mark.parametrize("name", ["rgbd_odometry(model)", "hybrid"])
def test_short_tracking_run_beats_a_camera_that_never_moves(office, name):
    from ffframework.slam.metrics import ate

    ref = torch.stack([f.pose_gt for f in office])
    est = _track_run(office, TRACKERS[name]())
    still = ate(ref[:1].expand_as(ref).clone(), ref)["rmse"]
    got = ate(est, ref)["rmse"]
    # measured (10 runs): never-moving 3.2 cm; model 1.1-1.6 cm, hybrid 0.8-1.8 cm
    # (frame-to-keyframe odometry alone: 2.8-3.0 cm, it drifts where the reference
    # poses speed up from 0.25 to 1.4 cm per frame at frame 5)
    assert got < 0.75 * still, (got, still)


def test_keyframe_reference_needs_no_map(office):
    # frame-to-keyframe odometry reads only the keyframe: a map that explains nothing
    st = _state(office)
    st.scene = RoomScene()
    res = _odometry(reference="keyframe").track(office[2], st)
    assert not res.diverged, res.message
    assert _point_error(office[2], res.pose) < _point_error(office[2], office[0].pose_gt)


def test_model_view_takes_colour_from_the_keyframe(office):
    st = _state(office)
    tracker = _odometry(reference="model")
    tracker.track(office[1], st)
    ref = tracker.last_reference
    assert ref["kind"] == "model" and ref["rgb"].shape == (*ref["depth"].shape, 3)
    seen = ref["depth"] > 0
    assert float(seen.float().mean()) > 0.6
    # the rendered view at the prediction (frame 0's pose) is frame 0 itself
    small_rgb, small_depth, _ = downscale_rgbd(
        office[0].rgb, office[0].depth, office[0].intrinsics, 2, 0.14
    )
    both = seen & (small_depth > 0)
    assert float((ref["depth"] - small_depth)[both].abs().median()) < 0.03
    assert float((ref["rgb"] - small_rgb)[both].abs().mean()) < 0.03


def test_warp_colour_is_the_identity_at_the_same_pose(office):
    f = office[0]
    pose = f.pose_gt.to(torch.float32)
    rgb, valid = warp_colour(f.rgb, f.depth, f.intrinsics, pose, f.depth, f.intrinsics, pose, 0.05)
    assert float(valid.float().mean()) > 0.8
    assert torch.allclose(rgb[valid], f.rgb[valid], atol=1e-4)


def test_downscale_keeps_pixel_centres_and_drops_depth_edges():
    from ffframework.interfaces import Intrinsics

    intr = Intrinsics(50.0, 50.0, 40.0, 30.0, 80, 60)
    depth = torch.full((60, 80), 2.0)
    depth[:, 41:] = 3.0  # an edge inside the cells of columns 40-43
    rgb = torch.rand(60, 80, 3)
    small_rgb, small_depth, small = downscale_rgbd(rgb, depth, intr, 4, 0.1)
    assert small_depth.shape == (15, 20) and small == intr.scaled(20, 15)
    assert float(small_depth[0, 10]) == 0.0  # the cell straddling the edge
    assert torch.allclose(small_depth[:, :10], torch.full((15, 10), 2.0))
    assert torch.allclose(small_rgb[0, 0], rgb[:4, :4].reshape(-1, 3).mean(0), atol=1e-6)


def test_too_few_valid_pixels_is_a_failure_with_the_last_good_pose():
    st = SlamState(
        RoomScene(),
        registry.build_by_name("renderer", "latent", {}, feature_dim=0, latent_dim=0),
        near=0.1,
        far=6.0,
    )
    good = look_pose(0.1, 0, 0)
    st.set_pose(0, good, 0.0)
    frame = room_frame(1, look_pose(0.12, 0, 0))
    frame.depth = torch.zeros_like(frame.depth)
    for tracker in (RgbdOdometryTracker(), HybridTracker()):
        res = tracker.track(frame, st)
        assert res.diverged and "valid depth" in res.message
        assert torch.equal(res.pose, good)  # the stored pose handed back: no arithmetic


def test_an_implausible_jump_is_a_failure(office):
    st = _state(office)
    res = _odometry(reference="keyframe", max_translation=1e-4).track(office[4], st)
    assert res.diverged and "implausible jump" in res.message
    # a failure hands back the last good pose as stored (no arithmetic): exact
    assert torch.equal(res.pose, office[0].pose_gt.to(torch.float32))


def test_a_view_without_overlap_is_a_failure(office):
    st = _state(office)
    frame = office[3]
    # a prior turned 180 degrees: the rendered view shows nothing of the map
    turned = office[0].pose_gt.to(torch.float32) @ geometry.se3_exp(
        torch.tensor([0.0, 0.0, 0.0, 0.0, math.pi, 0.0])
    )
    st.set_pose(1, turned, office[1].timestamp)  # frame 0 is a keyframe: its pose is the map's
    res = _odometry(reference="model", constant_velocity=False).track(frame, st)
    assert res.diverged and "pixels with depth" in res.message


def _rigidity_error(pose: torch.Tensor) -> float:
    """Largest entry of ``R^T R - I`` of a pose's rotation block (0 for a rotation)."""
    rot = pose.to(torch.float64)[:3, :3]
    return float((rot.T @ rot - torch.eye(3, dtype=rot.dtype)).abs().max())


def test_frame_to_keyframe_tracking_keeps_the_poses_rigid():
    # each tracked pose becomes the next keyframe, as in a run whose keyframes are the
    # tracked frames: a reference rotation off SO(3) used to be inverted by
    # transposition and the result composed onto it, so the float32 rounding of each
    # pose grew about threefold per frame (8.6e-3 after 12 frames, measured), until on
    # the demo scene the frames stopped fitting their keyframes and Open3D's system
    # turned singular
    st = SlamState(
        RoomScene(),
        registry.build_by_name("renderer", "latent", {}, feature_dim=0, latent_dim=0),
        near=0.1,
        far=6.0,
    )
    tracker = RgbdOdometryTracker(constant_velocity=False)
    f0 = room_frame(0, look_pose(0.0, 0.0, 0.0))
    st.set_pose(0, f0.pose_gt.float(), f0.timestamp)
    st.add_keyframe(f0, f0.pose_gt.float(), None)
    for i in range(1, 13):
        frame = room_frame(i, look_pose(0.02 * i, 0.0, 0.01 * i, yaw_deg=1.0 * i))
        res = tracker.track(frame, st)
        assert not res.diverged, f"frame {i}: {res.message}"
        # float32 rounding: a few 1e-8 (measured)
        assert _rigidity_error(res.pose) < 1e-6, (i, _rigidity_error(res.pose))
        st.set_pose(i, res.pose, frame.timestamp)
        st.add_keyframe(frame, res.pose, None)


def test_a_non_rigid_keyframe_pose_gives_a_rigid_result():
    st = SlamState(
        RoomScene(),
        registry.build_by_name("renderer", "latent", {}, feature_dim=0, latent_dim=0),
        near=0.1,
        far=6.0,
    )
    f0 = room_frame(0, look_pose(0.0, 0.0, 0.0))
    bent = f0.pose_gt.float().clone()
    bent[:3, :3] *= 1.001  # a rotation block 0.1 % too long, as drift leaves it
    st.set_pose(0, bent, f0.timestamp)
    st.add_keyframe(f0, bent, None)
    frame = room_frame(1, look_pose(0.02, 0.0, 0.0))
    res = RgbdOdometryTracker().track(frame, st)
    assert not res.diverged, res.message
    assert _rigidity_error(res.pose) < 1e-6, _rigidity_error(res.pose)


def test_nearest_rigid_projects_onto_rotations():
    pose = geometry.se3_exp(torch.tensor([0.3, -0.2, 1.0, 0.4, -0.7, 0.2], dtype=torch.float64))
    assert torch.allclose(nearest_rigid(pose), pose, atol=1e-12)
    bent = pose.clone()
    bent[:3, :3] = bent[:3, :3] @ torch.diag(torch.tensor([1.01, 0.99, 1.0], dtype=bent.dtype))
    fixed = nearest_rigid(bent)
    assert _rigidity_error(fixed) < 1e-12 and torch.linalg.det(fixed[:3, :3]) > 0
    assert torch.allclose(fixed, pose, atol=1e-3)  # the nearest rotation is the original
    assert torch.equal(fixed[:3, 3], pose[:3, 3])
    mirrored = pose.clone()
    mirrored[:3, 0] *= -1  # a reflection is made a rotation, never kept
    assert torch.linalg.det(nearest_rigid(mirrored)[:3, :3]) > 0


@pytest.mark.parametrize(
    ("kw", "msg"),
    [
        ({"reference": "map"}, "reference"),
        ({"pyramid_iterations": []}, "pyramid_iterations"),
        ({"width": -1}, "width"),
        ({"depth_diff": 0}, "depth_diff"),
        ({"min_fitness": 1.5}, "min_fitness"),
        ({"coarse_depth_diff": -0.1}, "coarse_depth_diff"),
        ({"method": "icp"}, "method"),
        ({"refine": "icp"}, "refine"),
        ({"keyframe": "oldest"}, "keyframe"),
    ],
)
def test_bad_settings(kw, msg):
    with pytest.raises(ValueError, match=msg):
        RgbdOdometryTracker(**kw)


def test_specs_build_the_trackers():
    odo = registry.build("tracker", RgbdOdometryTrackerConfig(reference="keyframe"))
    assert isinstance(odo, RgbdOdometryTracker) and odo.reference == "keyframe"
    hyb = registry.build("tracker", HybridTrackerConfig())
    assert isinstance(hyb, HybridTracker) and isinstance(hyb.odometry, RgbdOdometryTracker)
    assert hyb.iterations == 5 and hyb.lost_after == 3


def test_pyramid_levels_narrower_than_the_minimum_are_dropped():
    from ffframework.trackers.odometry import MIN_LEVEL_WIDTH

    tracker = RgbdOdometryTracker(pyramid_iterations=[10, 5, 3])
    assert tracker.levels(4 * MIN_LEVEL_WIDTH) == [10, 5, 3]
    assert tracker.levels(2 * MIN_LEVEL_WIDTH) == [5, 3]  # the coarsest level goes first
    assert tracker.levels(8) == [3]
    assert tracker.factor(640) == 4 and tracker.factor(320) == 2
    assert RgbdOdometryTracker(width=0).factor(640) == 1


def test_hybrid_reports_the_odometry_failure(office):
    st = _state(office)
    hyb = HybridTracker(odometry={"reference": "keyframe", "max_translation": 1e-4})
    res = hyb.track(office[4], st)
    assert res.diverged and "implausible jump" in res.message
    assert hyb.last_odometry is res and res.iterations == sum(hyb.odometry.pyramid_iterations)


@pytest.mark.parametrize("tracker", ["imap", "rgbd_odometry", "hybrid"])
def test_the_bench_fast_preset_composes_with_every_tracker(tracker):
    from ffframework.bench.slam import CPU_OVERRIDES, _compose, fast_overrides

    cfg = _compose([*CPU_OVERRIDES, f"tracker={tracker}", *fast_overrides(tracker)])
    assert cfg.scene.hidden_dim == 64
    assert registry.build("tracker", cfg.tracker) is not None


def test_relocalising_from_a_keyframe_tracks_against_that_keyframe(office):
    # keyframes of frames 0 and 9; the frame (1) lies next to keyframe 0, and
    # relocalisation from keyframe 0's pose must compare it with keyframe 0's images,
    # not with the newest keyframe's (9) as a plain frame-to-keyframe step does
    from ffframework.slam.relocalise import PriorView, relocalise

    st = _state(office)
    f9 = office[9]
    st.add_keyframe(f9, f9.pose_gt.to(torch.float32), None)
    kf0 = st.keyframe_of_frame(0)
    tracker = _odometry(reference="keyframe")
    prior0 = (0, office[0].timestamp, kf0.pose())
    tracker.track(office[1], PriorView(st, prior0))
    want = tracker._reduce(kf0.rgb, kf0.depth, kf0.intrinsics, tracker.factor(kf0.hw[1]))[1]
    assert torch.equal(tracker.last_reference["depth"], want)
    # a prior that is not a keyframe (the last good pose) keeps the newest keyframe
    tracker.track(office[1], PriorView(st, (5, office[5].timestamp, office[5].pose_gt.float())))
    kf9 = st.keyframe_of_frame(9)
    want9 = tracker._reduce(kf9.rgb, kf9.depth, kf9.intrinsics, tracker.factor(kf9.hw[1]))[1]
    assert torch.equal(tracker.last_reference["depth"], want9)
    res = relocalise(tracker, st, office[1], [prior0])
    assert not res.diverged, res.message
    assert _point_error(office[1], res.pose) < _point_error(office[1], office[0].pose_gt)


def test_nearest_keyframe_is_the_one_made_where_the_camera_is(office):
    # keyframes of frames 0 and 9, the last good pose frame 0's: the newest keyframe
    # (9) is the reference by default, keyframe 0 (at the prediction) with keyframe=nearest
    st = _state(office)
    f9 = office[9]
    st.add_keyframe(f9, f9.pose_gt.to(torch.float32), None)
    kf0, kf9 = st.keyframe_of_frame(0), st.keyframe_of_frame(9)
    near, newest = _odometry(keyframe="nearest"), _odometry()
    assert near.reference_keyframe(st, kf0.pose()) is kf0
    assert near.reference_keyframe(st, kf9.pose()) is kf9
    assert newest.reference_keyframe(st, kf0.pose()) is kf9
    # equally near: the newest of them
    st.add_keyframe(office[5], kf0.pose(), None)
    assert near.reference_keyframe(st, kf0.pose()) is st.keyframe_of_frame(5)
    st.remove_keyframe(st.keyframe_of_frame(5).id)

    # which keyframe the odometry used: its reduced depth, made by the tracker's own
    # _reduce from that keyframe's tensors on both sides (one code path: exact)
    res = near.track(office[1], st)
    assert not res.diverged, res.message
    want = near._reduce(kf0.rgb, kf0.depth, kf0.intrinsics, near.factor(kf0.hw[1]))[1]
    assert torch.equal(near.last_reference["depth"], want)
    assert _point_error(office[1], res.pose) < _point_error(office[1], office[0].pose_gt)
    newest.track(office[1], st)
    want9 = newest._reduce(kf9.rgb, kf9.depth, kf9.intrinsics, newest.factor(kf9.hw[1]))[1]
    assert torch.equal(newest.last_reference["depth"], want9)


def _state_predicting_off(office, dx: float):
    """The state after frame 0, its previous pose ``dx`` metres off along x: the constant
    velocity prediction for frame 1 then lies about ``dx`` off, the previous pose is right."""
    st = _state(office)
    pose0 = office[0].pose_gt.to(torch.float32)
    away = pose0.clone()
    away[:3, 3] += torch.tensor([dx, 0.0, 0.0])
    st.poses.clear()
    st.set_pose(-1, away, office[0].timestamp - 1 / 30)
    st.set_pose(0, pose0, office[0].timestamp)
    return st


def test_restart_from_the_previous_pose_when_the_prediction_fails(office):
    # the two previous poses say the camera moved 1 m in one frame, so the constant
    # velocity prediction lies 1 m off; the frame itself is next to the previous pose
    st = _state_predicting_off(office, 1.0)
    frame = office[1]
    # measured: from the prediction the odometry ends 1.04 m off with 0.28 of the pixels
    # inliers (0.71 from the previous pose); min_fitness 0.4 makes that a failure
    kw = {"reference": "keyframe", "min_fitness": 0.4, "pyramid_iterations": [10, 5, 3]}
    plain = _odometry(**kw, restart=False).track(frame, st)
    assert plain.diverged
    res = _odometry(**kw, restart=True).track(frame, st)
    assert not res.diverged, res.message
    assert "from the previous pose" in res.message
    assert _point_error(frame, res.pose) < _point_error(frame, office[0].pose_gt)


def test_coarse_start_with_a_wide_gate_still_recovers_the_pose(office):
    st = _state(office)
    frame = office[2]
    res = _odometry(reference="keyframe", coarse_depth_diff=0.2).track(frame, st)
    assert not res.diverged, res.message
    assert _point_error(frame, res.pose) < _point_error(frame, office[0].pose_gt) / 2


def test_multi_start_keeps_the_start_with_more_inliers(office):
    # with 10 iterations at the coarsest level a prediction 20 cm off converges silently to a
    # pose 13 cm off (measured; fitness 0.53 against 0.71 from the previous pose):
    # multi_start tracks from both and keeps the better
    st = _state_predicting_off(office, 0.2)
    frame = office[1]
    kw = {"reference": "keyframe", "pyramid_iterations": [10, 5, 3], "restart": False}
    plain = _odometry(**kw).track(frame, st)
    multi = _odometry(**kw, multi_start=True).track(frame, st)
    assert not plain.diverged and not multi.diverged
    assert multi.message == "from the previous pose"
    assert _point_error(frame, multi.pose) < _point_error(frame, plain.pose) / 2
