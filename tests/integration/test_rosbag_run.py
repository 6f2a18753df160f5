"""``ffusion run dataset=rosbag`` on a re-packed shared sequence tracks like the folder version."""

from __future__ import annotations

import json

import numpy as np
import pytest
from run_helpers import QUIET_RUN, ffusion, one_thread_env

pytestmark = [pytest.mark.slow, pytest.mark.shared_data]

FRAMES = 10
SMALL = [
    "dataset.resize=[160,120]",
    "frontend=random_projection",
    "frontend.k=8",
    "encoder=fourier",
    "encoder.num_freqs=4",
    "scene.hidden_dim=32",
    "renderer.n_coarse=8",
    "renderer.n_fine=4",
    "tracker=imap",
    "tracker.iterations=6",
    "tracker.n_pixels=200",
    "mapper.bootstrap_iterations=20",
    "mapper.iterations=2",
    "mapper.rays_per_frame=100",
    "mapper.feature_rays_per_frame=32",
    "mapper.window=3",
    *QUIET_RUN,
    "clicks=null",
    "save_map=false",
    f"max_frames={FRAMES}",
]


def _run(args, cwd):
    r = ffusion("run", *args, cwd=cwd, timeout=600, env=one_thread_env())
    assert r.returncode == 0, r.stderr[-3000:]
    return r


def test_rosbag_run_matches_the_folder_ate(shared_data, tmp_path):
    from ffframework.datasets import io as dio
    from ffframework.datasets.bag_fixtures import TOPICS, BagFrame, write_rosbag
    from ffframework.datasets.threedmatch import ThreeDMatchDataset

    folder = shared_data / "sun3d-office-a"
    if not folder.is_dir():
        pytest.skip(f"{folder} is absent")
    ds = ThreeDMatchDataset(path=str(folder), max_frames=FRAMES)
    frames = [
        BagFrame(
            50.0 + i / 30,
            (dio.read_colour(r.colour) * 255).round().astype(np.uint8),
            dio.read_depth_raw(r.depth),
            r.pose,
        )
        for i, r in enumerate(ds.records)
    ]
    bag = write_rosbag(
        tmp_path / "office.bag", frames, dio.read_matrix(folder / "camera-intrinsics.txt", (3, 3))
    )
    topics = [f"dataset.{k}={v}" for k, v in TOPICS.items()]
    from ffframework.cli.run import run_task
    from ffframework.config.compose import compose_config

    cfg = compose_config("run", ["dataset=threedmatch", f"dataset.path={folder}", *SMALL])
    run_task(cfg, out_dir=tmp_path / "a")  # the folder in-process, the bag through the CLI
    r = _run(
        ["dataset=rosbag", f"dataset.path={bag}", *topics, *SMALL, "hydra.run.dir=b"], tmp_path
    )
    a = json.loads((tmp_path / "a" / "metrics.json").read_text())
    b = json.loads((tmp_path / "b" / "metrics.json").read_text())
    assert a["frames"] == b["frames"] == FRAMES and b["dataset"] == "rosbag"
    assert np.isfinite(a["ate_rmse_m"]) and a["ate_rmse_m"] < 0.5  # it tracked, roughly
    assert abs(a["ate_rmse_m"] - b["ate_rmse_m"]) < 0.005, (a["ate_rmse_m"], b["ate_rmse_m"])
    assert f"ffusion run: {FRAMES} frames" in r.stdout
    print(f"ATE folder {100 * a['ate_rmse_m']:.3f} cm, bag {100 * b['ate_rmse_m']:.3f} cm")
