import re
import socket
import urllib.request

import numpy as np
import pytest
import torch
from floats import assert_labels_agree

from ffframework.interfaces import TrackResult
from ffframework.plugins import registry
from ffframework.viz import rerun_viz
from ffframework.viz.rerun_viz import ENTITIES, RerunVisualizer
from ffframework.viz.rrd_reader import read_class_names, read_images, recording_summary

LIGHT = ["rgb", "depth", "camera", "image"]
RENDER = ["render", "render_depth", "features_pca", "segmentation"]


def _fake_render(intr, pose):
    h, w = intr.height, intr.width
    sem = torch.zeros(h, w, 2)
    sem[:, : w // 2, 1] = 1.0  # left half class 1, right half class 0
    return {"depth": torch.full((h, w), 1.5), "feature": torch.rand(h, w, 6), "semantics": sem}


def _items(frame, **extra):
    return {
        "frame": frame,
        "pose": frame.pose_gt.float(),
        "class_names": ["box", "floor"],
        "clicks": [{"frame": 0, "u": 10.5, "v": 20.5, "class": "floor"}],
        "keyframe_poses": {0: frame.pose_gt},
        "metrics": {"track_loss": 0.5 + frame.index},
        "render_fn": _fake_render,
        "map": {
            "points": np.random.default_rng(0).random((50, 3)),
            "labels": np.arange(50) % 3 - 1,
        },
        **extra,
    }


def test_saved_recording_has_the_entity_tree_and_throttles_heavy_items(tmp_path, frames):
    path = tmp_path / "rec.rrd"
    viz = registry.build_by_name(
        "viz",
        "rerun_save",
        {
            "path": str(path),
            "render_every_n_frames": 2,
            "map_every_n_frames": 3,
            "render_downscale": 2,
            "background": False,
        },
    )
    assert isinstance(viz, RerunVisualizer) and viz.rec is None  # nothing opened by building
    for f in frames:
        viz.log_frame(f.index, _items(f))
    viz.close()
    summary = recording_summary(path)
    ents = summary["entities"]
    assert summary["application_ids"] == ["ffframework"] and len(summary["recording_ids"]) == 1
    n = len(frames)
    for key in LIGHT:
        assert ents[ENTITIES[key]] == list(range(n)), key
    for key in RENDER:
        assert ents[ENTITIES[key]] == [0, 2, 4], key
    # map every 3 frames, and once more on close at the last frame
    assert ents[ENTITIES["map_points"]] == [0, 3, n - 1]
    assert ents[ENTITIES["trajectory_est"]] == list(range(1, n))
    assert ents[ENTITIES["trajectory_gt"]] == list(range(1, n))
    assert ents[ENTITIES["image_clicks"]] == [0]  # 2D click only on its own frame
    assert ents[ENTITIES["clicks"]] == list(range(n))  # 3D click from frame 0's depth
    assert ents["metrics/track_loss"] == list(range(n))
    assert ents[ENTITIES["world"]] == [0]  # annotation context, logged when classes change
    assert read_class_names(path) == ["box", "floor"]
    # what was logged is what was given: the segmentation image holds class id + 1
    seg = read_images(path, ENTITIES["segmentation"])
    h, w = frames[0].height // 2, frames[0].width // 2
    assert seg[0].shape == (h, w)
    assert (seg[0][:, : w // 2] == 2).all() and (seg[0][:, w // 2 :] == 1).all()
    rgb = read_images(path, ENTITIES["rgb"])
    expected = (frames[3].rgb.numpy() * 255 + 0.5).astype(np.uint8)
    assert np.array_equal(rgb[3], expected)
    depth = read_images(path, ENTITIES["depth"])
    assert np.array_equal(depth[5], frames[5].depth.numpy())


def test_each_instance_records_its_own_id_in_the_output_dir(tmp_path, frames, monkeypatch):
    monkeypatch.setattr(rerun_viz, "hydra_output_dir", lambda: tmp_path / "job")
    ids = []
    for _ in range(2):
        viz = RerunVisualizer(mode="save", map_every_n_frames=0)
        viz.log_frame(0, {"frame": frames[0], "pose": frames[0].pose_gt})
        viz.close()
        assert viz.output_path == tmp_path / "job" / "recording.rrd"
        ids.append(recording_summary(viz.output_path)["recording_ids"][0])
    assert ids[0] != ids[1]


def test_online_system_items_render_the_map(tmp_path, frames, fitted):
    system, _ = fitted
    if system.scene.num_classes == 0:
        system.scene.add_class()
        system.scene.add_class()
    system.state.class_names = ["red", "blue"]
    system.state.clicks = []
    system.state.add_click(0, 14.5, 16.5, "red")
    path = tmp_path / "sys.rrd"
    viz = RerunVisualizer(
        mode="save",
        path=str(path),
        render_every_n_frames=3,
        map_every_n_frames=5,
        map_max_points=300,
        background=False,
    )
    for f in frames:
        tr = TrackResult(f.pose_gt.float(), loss=0.1, iterations=3)
        items = system.frame_items(f, tr, f.index % 2 == 0, {"loss": 0.2, "depth": 0.1})
        viz.log_frame(f.index, items)
    viz.close()
    ents = recording_summary(path)["entities"]
    for key in RENDER:
        assert ents[ENTITIES[key]] == [0, 3], key
    assert ents[ENTITIES["keyframes"]]  # logged on keyframe and render frames
    assert ents[ENTITIES["clicks"]] == list(range(len(frames)))  # 3D click from keyframe 0's depth
    assert ents[ENTITIES["map_points"]] == [0, 5]
    for name in ("tracking_loss", "tracking_hz", "keyframes"):
        assert f"metrics/{name}" in ents, name
    # the logged segmentation is the argmax of the map's rendered semantics
    from ffframework.viz.render import render_view

    K = frames[3].intrinsics
    small = K.scaled(K.width // 4, K.height // 4)
    sem = render_view(system.scene, system.renderer, small, frames[3].pose_gt.float(), 0.2, 3.0)[
        "semantics"
    ]
    seg = read_images(path, ENTITIES["segmentation"])[3]
    # rendered in the run and here with other batch shapes: near ties may flip
    assert_labels_agree(seg.astype(np.int64), sem.argmax(-1).numpy() + 1)


def test_background_worker_drops_jobs_while_busy_and_close_waits(tmp_path, frames):
    import threading

    started, release = threading.Event(), threading.Event()
    calls = []

    def slow_render(intr, pose):
        calls.append(threading.current_thread().name)
        started.set()
        release.wait(30)
        return _fake_render(intr, pose)

    path = tmp_path / "bg.rrd"
    viz = RerunVisualizer(
        mode="save", path=str(path), render_every_n_frames=1, map_every_n_frames=0
    )
    for f in frames:
        viz.log_frame(f.index, _items(f, render_fn=slow_render, map=None))
        started.wait(30)  # the first job is running in the worker from now on
    assert viz.heavy_skipped == len(frames) - 1  # every later job found the worker busy
    release.set()
    viz.close()
    assert len(calls) == 1 and calls[0].startswith("ffusion-viz")
    ents = recording_summary(path)["entities"]
    assert ents[ENTITIES["segmentation"]] == [0]  # logged at its own frame, from the worker
    assert ents[ENTITIES["rgb"]] == list(range(len(frames)))


def test_background_errors_reach_the_loop(tmp_path, frames):
    def broken(intr, pose):
        raise ZeroDivisionError("no render today")

    viz = RerunVisualizer(mode="save", path=str(tmp_path / "err.rrd"), render_every_n_frames=1)
    viz.log_frame(0, _items(frames[0], render_fn=broken, map=None))
    viz._future.exception(timeout=30)  # wait for the job to fail
    with pytest.raises(RuntimeError, match="no render today"):
        viz.log_frame(1, _items(frames[1], render_fn=broken, map=None))
    viz._future = None
    viz.close()


def test_legacy_items_are_normalised():
    from ffframework.viz.items import normalise_items

    class _State:
        pass

    class _System:
        state = _State()

    tr = TrackResult(torch.eye(4), loss=0.25, iterations=7, diverged=True)
    out = normalise_items(
        {
            "system": _System(),
            "keyframe_added": 1,
            "track": tr,
            "mapping": {"loss": 0.5, "bad": float("nan")},
            "keyframe_ids": [0, 3],
        }
    )
    assert out["state"] is _System.state and out["is_keyframe"] is True
    assert out["metrics"] == {
        "track_loss": 0.25,
        "track_iterations": 7.0,
        "tracking_failed": 1.0,
        "map_loss": 0.5,
        "keyframes": 2.0,
    }
    given = normalise_items({"metrics": {"x": 1.0}, "track": tr})
    assert given["metrics"] == {"x": 1.0}  # explicit metrics win


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_serve_mode_serves_a_web_viewer(frames):
    grpc, web = _free_port(), _free_port()
    viz = RerunVisualizer(mode="serve", grpc_port=grpc, web_port=web, map_every_n_frames=0)
    viz.log_frame(0, {"frame": frames[0], "pose": frames[0].pose_gt})
    # the server's own address: /proxy before rerun 0.47, /relay since
    assert re.fullmatch(rf"rerun\+http://127\.0\.0\.1:{grpc}/(proxy|relay)", viz.server_uri)
    with urllib.request.urlopen(f"http://127.0.0.1:{web}", timeout=20) as resp:
        assert resp.status == 200
        assert b"rerun" in resp.read().lower()
    viz.close()


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"mode": "movie"}, "unknown mode"),
        ({"every_n_frames": 0}, "every_n_frames"),
        ({"map_kind": "voxels"}, "map_kind"),
        ({"align_ground_truth": "best"}, "align_ground_truth"),
        ({"jpeg_quality": 0}, "jpeg_quality"),
    ],
)
def test_bad_options_are_rejected(kwargs, match):
    with pytest.raises(ValueError, match=match):
        RerunVisualizer(**kwargs)
