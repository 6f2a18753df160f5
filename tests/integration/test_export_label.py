"""End to end: `ffusion synth` -> `run viz=rerun_save` -> `export` -> `label`.

Tiny sizes throughout (48x36 images, 4 frames, a 32-wide MLP): the point is that the
commands fit together and their files say what they should, not map quality.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch
from floats import assert_labels_agree
from run_helpers import TINY_MAP

from ffframework.cli.main import main

pytestmark = pytest.mark.slow

FRAMES = 4


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    root = tmp_path_factory.mktemp("e2e")
    scene = root / "scene"
    n = torch.get_num_threads()
    try:
        rc = main(
            [
                "synth",
                "width=48",
                "height=36",
                f"frames={FRAMES}",
                "supersample=1",
                "instances=1",
                f"out={scene}",
                f"hydra.run.dir={root / 'synth'}",
            ]
        )
        assert rc == 0
        rc = main(
            [
                "run",
                "dataset=synthetic",
                f"dataset.path={scene}",
                *TINY_MAP,
                "tracker=imap",
                "tracker.iterations=3",
                "tracker.n_pixels=64",
                "mapper.bootstrap_iterations=30",
                "mapper.iterations=3",
                "mapper.rays_per_frame=128",
                "mapper.feature_rays_per_frame=32",
                "mapper.window=2",
                "viz=rerun_save",
                "viz.background=false",
                "viz.render_every_n_frames=2",
                "viz.map_every_n_frames=2",
                "viz.render_downscale=2",
                "init_pose=gt",
                f"clicks={scene / 'clicks.json'}",
                "threads=1",
                "progress=false",
                f"hydra.run.dir={root / 'run'}",
            ]
        )
        assert rc == 0
    finally:
        torch.set_num_threads(n)
    return root


def test_run_records_the_entity_tree_on_the_frame_timeline(run_dir):
    from ffframework.viz.rerun_viz import ENTITIES
    from ffframework.viz.rrd_reader import recording_summary

    summary = recording_summary(run_dir / "run" / "recording.rrd")
    ents = summary["entities"]
    assert len(summary["recording_ids"]) == 1
    every = list(range(FRAMES))
    for key in ("camera", "image", "rgb", "depth", "clicks"):
        assert ents[ENTITIES[key]] == every, key
    assert ents[ENTITIES["keyframes"]] == [0, 2]  # on keyframes (every 2nd) and render frames
    for key in ("render", "render_depth", "features_pca", "segmentation"):
        assert ents[ENTITIES[key]] == [0, 2], key
    assert ents[ENTITIES["map_points"]] == [0, 2, FRAMES - 1]  # and once more at the end
    assert ents[ENTITIES["trajectory_est"]] == every[1:]
    assert ents[ENTITIES["trajectory_gt"]] == every[1:]
    assert ents[ENTITIES["image_clicks"]] == [0]  # the synthetic clicks are on frame 0
    assert ents[ENTITIES["world"]]  # annotation context with the clicked classes
    metrics = json.loads((run_dir / "run" / "metrics.json").read_text())
    assert metrics["frames"] == FRAMES


def test_export_labels_match_the_semantic_head(run_dir, tmp_path):
    import open3d as o3d

    from ffframework.mapfile.saved import load_saved_map
    from ffframework.viz.mesh import query_field

    out = tmp_path / "export"
    rc = main(
        [
            "export",
            f"map={run_dir / 'run' / 'map.pt'}",
            f"out={out}",
            "mesh.resolution=32",
            "points.downscale=2",
            f"hydra.run.dir={tmp_path / 'h'}",
        ]
    )
    assert rc == 0
    m = load_saved_map(run_dir / "run" / "map.pt")
    assert m.class_names  # the run's clicks defined classes
    pc = o3d.t.io.read_point_cloud(str(out / "mesh.ply"))
    verts = pc.point.positions.numpy().astype(np.float32)
    assert len(verts) > 0
    labels = pc.point["label"].numpy().ravel()
    expected = query_field(m.scene, torch.from_numpy(verts)).semantics.argmax(-1).numpy()
    assert_labels_agree(labels, expected)  # other batch shapes: near ties may flip
    classes = json.loads((out / "classes.json").read_text())
    assert [c["name"] for c in classes["classes"]] == m.class_names


def test_label_adds_a_class_where_the_click_says(run_dir, tmp_path):
    from ffframework.datasets.clicks import Click, save_clicks
    from ffframework.mapfile.saved import load_saved_map

    before = load_saved_map(run_dir / "run" / "map.pt")
    clicks = tmp_path / "new.json"
    save_clicks(clicks, [Click(0, 10.5, 30.5, "newthing")])
    out = tmp_path / "label"
    rc = main(
        [
            "label",
            f"map={run_dir / 'run' / 'map.pt'}",
            f"clicks={clicks}",
            f"out={out}",
            "frames=[0,1]",
            "render_downscale=1",
            "train.steps=150",
            "mesh.resolution=24",
            "points.enabled=false",
            f"hydra.run.dir={tmp_path / 'h'}",
        ]
    )
    assert rc == 0
    summary = json.loads((out / "label.json").read_text())
    assert summary["class_names"] == [*before.class_names, "newthing"]
    from PIL import Image

    ids = np.asarray(Image.open(out / "segmentations" / "labels_000000.png"))
    assert ids.shape == (36, 48)
    assert ids[30, 10] == len(before.class_names)  # the clicked pixel now shows the new class
    after = load_saved_map(out / "map.pt")
    assert after.class_names == summary["class_names"]
    assert (out / "mesh.ply").is_file() and not (out / "points.ply").exists()
