"""The online system end to end on a tiny synthetic scene, and ``ffusion run`` itself.

Lockstep mode, 160x120 frames of the generated tabletop (a 20-degree arc of the
orbit), the random-projection front-end and a 64-wide MLP: small enough for a
shared 2-core machine, large enough that tracking and mapping have to work.
"""

from __future__ import annotations

import json
import math

import pytest
import torch
from run_helpers import ffusion
from spread import TEST_SEED, TEST_THREADS

from ffframework.config.compose import compose_config
from ffframework.plugins import registry

pytestmark = pytest.mark.slow

FRAMES = 16
BAD = 6  # this frame's depth is replaced by NaN
SCENE = [
    "dataset=synthetic",
    "dataset.generator.width=160",
    "dataset.generator.height=120",
    f"dataset.generator.frames={FRAMES}",
    "dataset.generator.orbit_degrees=20",
    "dataset.generator.supersample=1",
]
TINY = [
    "frontend=random_projection",
    "frontend.k=16",
    "encoder=fourier",
    "encoder.num_freqs=6",
    "scene.hidden_dim=64",
    "renderer.sampling=depth_guided",
    "renderer.n_coarse=16",
    "renderer.n_fine=8",
    "tracker=imap",
    "tracker.iterations=20",
    "tracker.n_pixels=300",
    "tracker.lr=0.01",
    "mapper.bootstrap_iterations=400",
    "mapper.iterations=5",
    "mapper.lr=0.005",
    "mapper.rays_per_frame=150",
    "mapper.feature_rays_per_frame=48",
    "mapper.window=3",
    # geometry and tracking are under test here: the default feature weight (10, chosen
    # for labelling) pulls this 64-wide trunk towards the 16-d features (ATE 4.5 vs 2.9 cm)
    "mapper.feature_weight=1",
    f"threads={TEST_THREADS}",  # FFUSION_TEST_THREADS
    "progress=false",
]


class Corrupted:
    """The dataset with one frame's depth replaced by NaN (a sensor glitch)."""

    def __init__(self, ds, bad):
        self.ds, self.bad, self.name = ds, bad, ds.name

    def __len__(self):
        return len(self.ds)

    def __getitem__(self, i):
        f = self.ds[i]
        if i == self.bad:
            f.depth = torch.full_like(f.depth, float("nan"))
        return f

    def timestamps(self):
        return self.ds.timestamps()


def _view_error(system, frames):
    """|rendered - exact depth| of each of some views at its ground-truth pose (init_pose=gt)."""
    from ffframework.renderers.pixels import depth_error

    scene, renderer, _ = system.state.snapshot_map()
    errs = [
        depth_error(
            scene, renderer, f.intrinsics, f.pose_gt.float(), f.extras["depth_gt"], 0.1, 6.0, step=6
        )
        for f in frames
    ]
    return errs


@pytest.fixture(scope="module")
def lockstep_run():
    from ffframework.slam.loop import run_lockstep
    from ffframework.slam.system import build_system

    n = torch.get_num_threads()
    cfg = compose_config("run", [*SCENE, *TINY, "init_pose=gt", f"seed={TEST_SEED}"])
    ds = registry.build("dataset", cfg.dataset)
    probe = [ds[i] for i in (0, 5, 10, 15)]
    system = build_system(cfg)
    errors = {}
    system.hooks.append(
        lambda i, items: (
            errors.__setitem__(i, _view_error(system, probe)) if i in (0, FRAMES - 1) else None
        )
    )
    try:
        run_lockstep(system, Corrupted(ds, BAD), progress=False)
    finally:
        torch.set_num_threads(n)
    return system, ds, errors


@pytest.mark.score
def test_tracked_trajectory_stays_close_to_ground_truth(lockstep_run, score):
    from ffframework.slam.metrics import ate

    system, ds, _ = lockstep_run
    idx, _, poses = system.state.trajectory()
    assert idx == list(range(FRAMES))
    good = [i for i in idx if system.state.good[i]]
    assert len(good) == FRAMES - 1
    gt = torch.stack([ds[i].pose_gt for i in good])
    res = ate(poses[good].double(), gt)
    # with init_pose=gt no alignment is needed either: the map lives in the dataset's frame
    raw = (poses[good, :3, 3].double() - gt[:, :3, 3]).norm(dim=1)
    score("ate_rmse_m", res["rmse"])
    score("max_raw_error_m", float(raw.max()))
    # measured over seeds 0-2 x threads 1, 2: ATE 2.2 .. 2.9 cm, worst frame 4.5 .. 6.9 cm
    assert res["rmse"] < 0.05, res
    assert float(raw.max()) < 0.1


@pytest.mark.score
def test_rendered_depth_error_falls_over_the_run(lockstep_run, score):
    _, _, errors = lockstep_run
    first, last = errors[0], errors[FRAMES - 1]
    ratio = sum(last) / sum(first)
    # the views the map had not seen yet at frame 0 (frames 5, 10, 15)
    unseen = sum(last[1:]) / sum(first[1:])
    score("depth_error_ratio", ratio)
    score("depth_error_ratio_unseen_views", unseen)
    # measured over seeds 0-2 x threads 1, 2: all views 0.62 .. 0.94, unseen views
    # 0.57 .. 0.84: the map of frame 0 alone explains views 5-15 worst, so they are the test
    assert unseen < 0.95, errors
    assert ratio < 1.0, errors


def test_corrupted_frame_does_not_corrupt_the_map(lockstep_run):
    system, _, _ = lockstep_run
    m = system.metrics()
    assert m["tracking_failures"] == 1 and not system.state.good[BAD]
    assert m["depth_values_invalidated"] == 160 * 120
    assert all(bool(torch.isfinite(p).all()) for p in system.state.iter_params())
    assert BAD not in [k.frame_index for k in system.state.keyframe_list()]
    assert all(system.state.good[i] for i in range(BAD + 1, FRAMES))
    assert m["mapping_steps_skipped"] == 0


def test_run_task_writes_outputs_and_resumes(tmp_path):
    from ffframework.cli.run import run_task
    from ffframework.slam.metrics import read_tum

    base = [
        *SCENE,
        *TINY,
        "mapper.bootstrap_iterations=20",
        "tracker.iterations=3",
        "mapper.iterations=2",
    ]
    first = run_task(compose_config("run", [*base, "max_frames=3"]), out_dir=tmp_path / "a")
    for name in ("metrics.json", "trajectory.txt", "map.pt"):
        assert (tmp_path / "a" / name).is_file(), name
    m = json.loads((tmp_path / "a" / "metrics.json").read_text())
    assert m == json.loads(json.dumps(first))
    for key in (
        "frames",
        "frames_dropped",
        "keyframes",
        "tracking_hz",
        "mapping_hz",
        "wall_s",
        "params_bytes",
        "ate_rmse_m",
    ):
        assert key in m, key
    assert m["frames"] == 3 and m["params_bytes"] > 0 and math.isfinite(m["ate_rmse_m"])
    ts, poses = read_tum(tmp_path / "a" / "trajectory.txt")
    assert len(ts) == 3 and poses.shape == (3, 4, 4)
    second = run_task(
        compose_config("run", [*base, "max_frames=5", f"resume={tmp_path / 'a' / 'map.pt'}"]),
        out_dir=tmp_path / "b",
    )
    assert second["frames"] == 5
    # the resumed map keeps its clicks; the dataset's own are not queued a second time
    assert second["clicks"] == first["clicks"] > 0
    assert len(read_tum(tmp_path / "b" / "trajectory.txt")[0]) == 5


def test_cli_run_end_to_end(tmp_path):
    out = tmp_path / "run"
    quick = [
        "mapper.bootstrap_iterations=10",
        "tracker.iterations=2",
        "mapper.iterations=1",
        "max_frames=3",
        "keyframe=every_n",  # frames 1 and 2 are no keyframes: feature fidelity is measured
        "keyframe.n=3",
    ]
    r = ffusion("run", *SCENE, *TINY, *quick, f"hydra.run.dir={out}", cwd=tmp_path, timeout=600)
    assert r.returncode == 0, r.stderr[-3000:]
    assert {p.name for p in out.iterdir()} >= {"metrics.json", "trajectory.txt", "map.pt", ".hydra"}
    assert "ffusion run: 3 frames" in r.stdout
    m = json.loads((out / "metrics.json").read_text())
    assert m["components"]["frontend"] == "random_projection" and m["mode"] == "lockstep"
    # the scene's own clicks (clicks=dataset) are used and the segmentation is scored
    assert m["clicks"] > 0 and m["classes"] and m["head"] == "feature_nn"
    assert set(m["per_class_iou"]) == set(m["classes"]) and 0.0 <= m["miou"] <= 1.0
    assert m["feature_knn_2d"]["scored_frames"] == m["scored_frames"] == [1, 2]
    assert len(list((out / "segmentation").glob("frame*.png"))) == 2
    assert "segmentation (feature_nn head" in r.stdout and "vs feature_knn_2d" in r.stdout
    # label-free fidelity on the non-keyframes, probed by the clicks' features
    fid = m["feature_fidelity"]
    assert fid["frames"] == [1, 2] and fid["n_frames"] == 2 and fid["probe_source"] == "clicks"
    assert -1.0 <= fid["mean_cosine"] <= 1.0 and 0.0 <= fid["label_agreement"] <= 1.0
    assert fid["n_cells"] > 0 and "feature fidelity on 2 non-keyframes" in r.stdout


def test_run_without_clicks_or_with_scoring_off_has_no_segmentation_scores(tmp_path):
    from ffframework.cli.run import run_task

    quick = ["mapper.bootstrap_iterations=5", "tracker.iterations=1", "mapper.iterations=1"]
    quick += ["keyframe=every_n", "keyframe.n=3"]  # frame 1 is no keyframe
    m = run_task(
        compose_config("run", [*SCENE, *TINY, *quick, "max_frames=2", "clicks=null", "viz=none"]),
        out_dir=tmp_path,
    )
    assert m["clicks"] == 0 and "miou" not in m and not (tmp_path / "segmentation").exists()
    assert m["feature_fidelity"]["probe_source"] == "held_out_cells"  # no clicks: probe cells
    off = run_task(
        compose_config(
            "run",
            [
                *SCENE,
                *TINY,
                *quick,
                "max_frames=2",
                "segmentation.enabled=false",
                "fidelity.enabled=false",
                "viz=none",
            ],
        ),
        out_dir=tmp_path / "off",
    )
    assert (
        off["clicks"] > 0 and "miou" not in off and not (tmp_path / "off" / "segmentation").exists()
    )
    assert "feature_fidelity" not in off


def test_cli_cfg_job_prints_the_composed_config(tmp_path):
    r = ffusion(
        "run",
        "--cfg",
        "job",
        "mode=realtime",
        "frontend=random_projection",
        cwd=tmp_path,
        timeout=600,
    )
    assert r.returncode == 0, r.stderr[-2000:]
    for text in (
        "mode: realtime",
        "_target_: ffframework.trackers.odometry.RgbdOdometryTracker",  # the default tracker
        "mapper:",
        "bootstrap_iterations",
    ):
        assert text in r.stdout, text
    assert not (tmp_path / "outputs").exists()


def test_cli_multirun_with_the_joblib_launcher_makes_one_dir_per_job(tmp_path):
    quick = [
        "mapper.bootstrap_iterations=5",
        "tracker.iterations=1",
        "mapper.iterations=1",
        "max_frames=2",
        "save_map=false",
    ]
    r = ffusion(
        "run",
        "-m",
        *SCENE,
        *TINY,
        *quick,
        "seed=0,1",
        "hydra/launcher=joblib",
        "hydra.launcher.n_jobs=2",
        f"hydra.sweep.dir={tmp_path / 'sweep'}",
        "hydra.sweep.subdir=${hydra.job.num}_seed${seed}",
        cwd=tmp_path,
        timeout=600,
    )
    assert r.returncode == 0, r.stderr[-3000:]
    jobs = sorted(
        p for p in (tmp_path / "sweep").iterdir() if p.is_dir() and not p.name.startswith(".")
    )
    assert [p.name.split("_")[0] for p in jobs] == ["0", "1"]
    seeds = [json.loads((p / "metrics.json").read_text())["seed"] for p in jobs]
    assert seeds == [0, 1]


def test_clicks_on_classes_the_ground_truth_does_not_name_are_not_scored(tmp_path, capsys):
    from ffframework.cli.run import run_task
    from ffframework.datasets.clicks import Click, save_clicks

    clicks = save_clicks(tmp_path / "clicks.json", [Click(0, 80.5, 60.5, "my_thing")])
    quick = ["mapper.bootstrap_iterations=5", "tracker.iterations=1", "mapper.iterations=1"]
    quick += ["keyframe=every_n", "keyframe.n=3"]  # frame 1 is no keyframe
    m = run_task(
        compose_config(
            "run", [*SCENE, *TINY, *quick, "max_frames=3", f"clicks={clicks}", "viz=none"]
        ),
        out_dir=tmp_path / "out",
    )
    assert m["classes"] == ["my_thing"] and m["miou"] is None
    assert m["per_class_iou"] == {"my_thing": None}
    assert "not scored" in capsys.readouterr().out
    assert json.loads((tmp_path / "out" / "metrics.json").read_text())["miou"] is None


def test_a_grid_map_runs_end_to_end_and_its_saved_map_opens(tmp_path):
    from ffframework.cli.run import run_task
    from ffframework.mapfile.saved import load_saved_map
    from ffframework.scene.grid import GridField

    grid = ["scene=grid", "scene.num_levels=4", "scene.log2_hashmap_size=12"]
    quick = ["mapper.bootstrap_iterations=10", "tracker.iterations=2", "mapper.iterations=1"]
    quick += ["keyframe=every_n", "keyframe.n=3", "max_frames=3", "viz=none"]
    m = run_task(compose_config("run", [*SCENE, *TINY, *grid, *quick]), out_dir=tmp_path)
    assert 0.0 <= m["miou"] <= 1.0 and m["feature_fidelity"]["n_cells"] > 0
    saved = load_saved_map(tmp_path / "map.pt")
    assert isinstance(saved.scene, GridField) and saved.scene.grid.num_levels == 4
