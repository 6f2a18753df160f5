"""Runs that meet bad input: skipped frames, lost tracking, too many clicked classes.

Real frames (a few of ``sun3d-office-a``, copied into a temporary folder and resized to
80x60) with damaged files, and with frames swapped for unrelated images (the ICL-NUIM
living room) in the middle of the sequence, run through ``ffusion run``'s task with a
tiny geometry-only system.
"""

from __future__ import annotations

import json
import math
import shutil
from pathlib import Path

import numpy as np
import pytest
from room_scene import look_pose, room_frame, small_cfg
from run_helpers import QUIET_RUN

from ffframework.config.compose import compose_config
from ffframework.datasets import io as dio
from ffframework.datasets.base import BadFrameError
from ffframework.interfaces import Tracker, TrackResult
from ffframework.slam.metrics import read_lost, read_tum
from ffframework.slam.system import ClassLimitError, OnlineSystem

pytestmark = pytest.mark.shared_data

TINY = [
    "dataset=threedmatch",
    "dataset.resize=[80,60]",
    "features=false",
    "encoder=fourier",
    "encoder.num_freqs=6",
    "scene.hidden_dim=64",
    "renderer.n_coarse=12",
    "renderer.n_fine=6",
    "renderer.sampling=depth_guided",
    "tracker=imap",
    "tracker.iterations=10",
    "tracker.n_pixels=150",
    "keyframe=every_n",
    "keyframe.n=3",
    "mapper.iterations=3",
    "mapper.bootstrap_iterations=100",
    "mapper.rays_per_frame=100",
    "mapper.window=3",
    "clicks=null",
    *QUIET_RUN,
]
#: A frame that does not fit the map is a tracking failure (off by default).
STRICT = ["tracker.min_good_fraction=0.4", "tracker.lost_after=2"]


def sequence(shared: Path, dst: Path, n: int, unrelated: tuple[int, ...] = ()) -> Path:
    """``n`` frames of sun3d-office-a (every 2nd), those in ``unrelated`` from ICL-NUIM."""
    office, icl = shared / "sun3d-office-a", shared / "icl-livingroom-micro"
    dst.mkdir(parents=True)
    shutil.copyfile(office / "camera-intrinsics.txt", dst / "camera-intrinsics.txt")
    for k in range(n):
        src = 935 + 2 * k
        if k in unrelated:
            j = 40 + 7 * k
            shutil.copyfile(icl / "image" / f"{j:05d}.jpg", dst / f"frame-{k:06d}.color.jpg")
            shutil.copyfile(icl / "depth" / f"{j:05d}.png", dst / f"frame-{k:06d}.depth.png")
        else:
            for ext in ("color.png", "depth.png"):
                shutil.copyfile(office / f"frame-{src:06d}.{ext}", dst / f"frame-{k:06d}.{ext}")
        shutil.copyfile(office / f"frame-{src:06d}.pose.txt", dst / f"frame-{k:06d}.pose.txt")
    return dst


def _truncate(path: Path) -> None:
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])


def _run(overrides, out):
    from ffframework.cli.run import run_task

    return run_task(compose_config("run", [*TINY, *overrides]), out_dir=out)


def test_bad_frames_are_skipped_with_a_warning_and_counted(shared_data, tmp_path):
    from PIL import Image

    root = sequence(shared_data, tmp_path / "seq", 6)
    dio.write_image(root / "frame-000000.depth.png", np.zeros((480, 640), np.uint16))
    jpg = root / "frame-000002.color.jpg"
    with Image.open(root / "frame-000002.color.png") as img:
        img.save(jpg, quality=90)
    (root / "frame-000002.color.png").unlink()
    _truncate(jpg)
    _truncate(root / "frame-000003.color.png")
    bad = {
        0: root / "frame-000000.depth.png",
        2: jpg,
        3: root / "frame-000003.color.png",
    }
    out = tmp_path / "out"
    with pytest.warns(RuntimeWarning) as caught:  # the map's quality is not under test here
        m = _run([f"dataset.path={root}", "mapper.bootstrap_iterations=20"], out)
    messages = [str(w.message) for w in caught]
    for i, path in bad.items():
        assert any(f"frame {i} skipped" in t and str(path) in t for t in messages), (i, messages)
    on_disk = json.loads((out / "metrics.json").read_text())
    assert on_disk["frames_skipped"] == m["frames_skipped"] == 3
    assert [(s["frame"], s["file"]) for s in on_disk["skipped_frames"]] == [
        (i, str(p)) for i, p in bad.items()
    ]
    # the first usable frame (1) started the map; 4 and 5 were tracked
    assert on_disk["frames"] == 3 and on_disk["tracking_lost_frames"] == 0
    assert len(read_tum(out / "trajectory.txt")[0]) == 3 and read_lost(out / "lost.txt") == []


def test_on_bad_frame_error_stops_at_the_bad_frame(shared_data, tmp_path):
    root = sequence(shared_data, tmp_path / "seq", 3)
    _truncate(root / "frame-000002.depth.png")
    with pytest.raises(BadFrameError, match=r"frame-000002\.depth\.png: truncated"):
        _run(
            [f"dataset.path={root}", "dataset.on_bad_frame=error", "mapper.bootstrap_iterations=5"],
            tmp_path / "out",
        )


def test_tracking_loss_is_a_state_that_stops_mapping_and_relocalises(
    shared_data, tmp_path, monkeypatch, capsys
):
    from ffframework.slam.state import SlamState

    root = sequence(shared_data, tmp_path / "seq", 8, unrelated=(3, 4, 5))
    mapped_while_lost, keyframes = [], []
    original_map_round, original_add = OnlineSystem.map_round, SlamState.add_keyframe

    def map_round(self, *args, **kwargs):
        mapped_while_lost.append(self.lost)
        return original_map_round(self, *args, **kwargs)

    def add_keyframe(self, frame, *args, **kwargs):
        keyframes.append(frame.index)
        return original_add(self, frame, *args, **kwargs)

    monkeypatch.setattr(OnlineSystem, "map_round", map_round)
    monkeypatch.setattr(SlamState, "add_keyframe", add_keyframe)
    out = tmp_path / "out"
    with pytest.warns(RuntimeWarning) as caught:
        m = _run([f"dataset.path={root}", *STRICT], out)
    messages = [str(w.message) for w in caught]
    assert any(t.startswith("tracking lost at frame 4 after 2 consecutive") for t in messages)
    assert any(t.startswith("tracking found again at frame 6") for t in messages)
    assert [row[0] for row in read_lost(out / "lost.txt")] == [3, 4, 5]
    ts, _ = read_tum(out / "trajectory.txt")
    tracked = [0, 1, 2, 6, 7]
    assert np.allclose(ts, [k / 30.0 for k in tracked])  # threedmatch: position / fps
    assert m["tracking_lost_frames"] == 3 and m["tracked_frames"] == 5
    assert m["tracking_lost_episodes"] == 1 and m["relocalisations"] == 1
    assert m["ate_frames"] == 5 and m["ate"]["n"] == 5 and m["ate_rmse_m"] < 0.1
    assert not m["lost_at_end"] and not m["tracking_mostly_lost"]
    kinds = {e["kind"]: e["frame"] for e in m["events"] if e["kind"] != "tracking_failure"}
    assert kinds["tracking_lost"] == 4 and kinds["relocalised"] == 6
    assert not set(keyframes) & {3, 4, 5} and mapped_while_lost and not any(mapped_while_lost)
    assert json.loads((out / "metrics.json").read_text())["tracking_lost_frames"] == 3
    line = next(t for t in capsys.readouterr().out.splitlines() if t.startswith("ffusion run:"))
    assert "3 frames without a pose (lost.txt)" in line and "over the 5 tracked frames" in line


def test_a_run_lost_for_most_frames_exits_non_zero_with_its_outputs(shared_data, tmp_path, capsys):
    from ffframework.cli.main import main

    root = sequence(shared_data, tmp_path / "seq", 5, unrelated=(2, 3, 4))
    out = tmp_path / "out"
    with pytest.warns(RuntimeWarning, match="tracking lost at frame 2"):
        code = main(
            ["run", *TINY, *STRICT, f"dataset.path={root}", "tracker.lost_after=1"]
            + [f"hydra.run.dir={out}"]
        )
    assert code == 1  # after writing every output
    assert "tracking was lost for 3 of 5 frames" in capsys.readouterr().err
    m = json.loads((out / "metrics.json").read_text())
    assert m["tracking_mostly_lost"] and m["lost_at_end"] and m["tracking_lost_frames"] == 3
    assert [row[0] for row in read_lost(out / "lost.txt")] == [2, 3, 4]
    assert len(read_tum(out / "trajectory.txt")[0]) == 2 and (out / "map.pt").is_file()


def test_clicks_over_the_class_limit_are_refused_before_the_run(shared_data, tmp_path):
    from ffframework.datasets.clicks import Click, save_clicks

    root = sequence(shared_data, tmp_path / "seq", 2)
    names = ["chair", "desk", "bin", "wall", "floor"]
    clicks = save_clicks(tmp_path / "clicks.json", [Click(0, 10.5, 10.5, n) for n in names])
    out = tmp_path / "out"
    with pytest.raises(ClassLimitError, match=r"5 classes .*scene.max_classes=4"):
        _run([f"dataset.path={root}", "scene.max_classes=4", f"clicks={clicks}"], out)
    assert not (out / "metrics.json").exists() and not (out / "trajectory.txt").exists()


def test_a_live_click_over_the_class_limit_is_refused_and_the_run_goes_on():
    s = OnlineSystem(small_cfg())  # max_classes=4
    frames = [room_frame(i, look_pose(0.02 * i, 0, 0.01 * i)) for i in range(3)]
    s.process_frame(frames[0])
    for name in ("a", "b", "c"):
        s.add_click(0, 10.5, 10.5, name)
    assert s.add_click(2, 5.5, 5.5, "d") is None  # pending, still within the limit
    with pytest.raises(ClassLimitError, match="5 classes.*max_classes=4"):
        s.add_click(0, 20.5, 20.5, "e")
    s.add_click(0, 20.5, 20.5, "a")  # a known class is always fine
    for f in frames[1:]:
        s.process_frame(f)
    assert s.state.class_names == ["a", "b", "c", "d"] and s.scene.num_classes == 4


class ScriptedTracker(Tracker):
    """Any tracker option: fails on ``bad`` frames, else reports the true pose.

    It takes its prior from the state as trackers do, and records it, so the test sees
    which poses the system relocalised from.
    """

    def __init__(self, bad):
        self.bad, self.priors = set(bad), []

    def track(self, frame, state):
        prior = state.recent_good_poses(1)[-1][0]
        self.priors.append((frame.index, prior))
        if frame.index in self.bad:
            return TrackResult(state.last_good_pose.clone(), math.nan, 0, True, "scripted")
        return TrackResult(frame.pose_gt.float(), 0.01, 1, good_fraction=1.0)


def test_the_lost_state_is_the_systems_for_any_tracker():
    from ffframework.slam.loop import run_lockstep

    cfg = small_cfg()
    cfg.tracker.lost_after = 2
    s = OnlineSystem(cfg)
    s.tracker = ScriptedTracker(bad={3, 4, 5})
    frames = [room_frame(i, look_pose(0.02 * i, 0, 0.01 * i)) for i in range(8)]
    lost_when_mapped = []
    s.hooks.append(lambda i, items: lost_when_mapped.append((i, s.lost, bool(items["mapping"]))))
    with pytest.warns(RuntimeWarning) as caught:
        run_lockstep(s, frames, progress=False)
    assert {str(w.message).split(" after")[0] for w in caught} == {
        "tracking lost at frame 4",
        "tracking found again at frame 6",
    }
    # 3 fails (not lost yet), 4 fails (lost); 5 and 6 are tried from the last good pose
    # (frame 2) and from the nearest keyframe (frame 0); 6 is found again
    assert [p for p in s.tracker.priors if p[0] >= 3] == [
        (3, 2), (4, 2), (5, 2), (5, 0), (6, 2), (6, 0), (7, 6)
    ]  # fmt: skip
    assert [f for f, _, _ in s.lost_frames()] == [3, 4, 5]
    # a round after every frame (frame 0 is the bootstrap) except those of the lost state
    assert [i for i, _, mapped in lost_when_mapped if mapped] == [1, 2, 3, 6, 7]
    assert [i for i, lost, _ in lost_when_mapped if lost] == [4, 5]
    assert s.tracked_trajectory()[0] == [0, 1, 2, 6, 7] and not s.lost
    m = s.metrics()
    assert m["tracking_lost_episodes"] == 1 and m["relocalisations"] == 1 and m["ate_frames"] == 5


class _Flaky:
    """Room frames; ``bad`` ones raise :class:`BadFrameError` as a reader does."""

    name = "room"

    def __init__(self, n, bad, policy="skip"):
        self.frames = [room_frame(i, look_pose(0.02 * i, 0, 0.01 * i)) for i in range(n)]
        self.bad, self.on_bad_frame = set(bad), policy

    def __len__(self):
        return len(self.frames)

    def __getitem__(self, i):
        if i in self.bad:
            raise BadFrameError(f"frame {i}: f{i}.png: truncated", index=i, path=f"f{i}.png")
        return self.frames[i]

    def timestamps(self):
        return [f.timestamp for f in self.frames]


def test_realtime_skips_bad_frames_including_the_first():
    from ffframework.slam.loop import run_realtime

    s = OnlineSystem(small_cfg())
    with pytest.warns(RuntimeWarning) as caught:
        run_realtime(s, _Flaky(5, bad={0, 3}), fps=20.0, progress=False)
    skipped = sorted(str(w.message) for w in caught if "skipped" in str(w.message))
    assert skipped == [
        "frame 0 skipped: frame 0: f0.png: truncated",
        "frame 3 skipped: frame 3: f3.png: truncated",
    ]
    assert s.state.keyframe_list()[0].frame_index == 1  # the first usable frame
    assert s.metrics()["frames_skipped"] == 2 and 3 not in s.state.poses
    with pytest.raises(BadFrameError, match="f0.png"):
        run_realtime(OnlineSystem(small_cfg()), _Flaky(3, {0}, "error"), fps=20.0, progress=False)
