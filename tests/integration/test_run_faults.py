"""Runs that fail, are interrupted or killed keep their work; bad map files run nothing.

A test-only dataset option (``fault_plugins.py``, registered through
``FFFRAMEWORK_PLUGINS`` like any uninstalled plugin) injects the fault at one frame:
an exception, or SIGINT / SIGTERM sent to the process itself. SIGKILL comes from the
test, at random moments (fixed seed), to ``ffusion run`` subprocesses. Scenes are
48x36 with a few frames and the mapper barely trains: the point is what is on disk.
"""

from __future__ import annotations

import contextlib
import io
import json
import os
import random
import signal
import struct
import subprocess
import sys
import time
import zipfile
from pathlib import Path

import pytest
import torch
from run_helpers import QUIET_RUN, TINY_MAP

from ffframework.cli.main import main
from ffframework.mapfile import format as persistence
from ffframework.plugins import registry

pytestmark = pytest.mark.slow

HERE = Path(__file__).resolve().parent
PLUGINS = "fault_plugins:SPECS"
TINY = [
    "dataset=faulty",
    "dataset.generator.width=48",
    "dataset.generator.height=36",
    "dataset.generator.supersample=1",
    "dataset.generator.instances=1",
    *TINY_MAP,
    "tracker=imap",
    "tracker.iterations=1",
    "tracker.n_pixels=64",
    # what is on disk is under test, not tracking: no frame may count as lost
    "tracker.min_valid_pixels=1",
    "tracker.max_loss_growth=1000",
    "tracker.max_translation=10",
    "tracker.max_rotation_deg=180",
    "mapper.bootstrap_iterations=5",
    "mapper.iterations=1",
    "mapper.rays_per_frame=32",
    "mapper.feature_rays_per_frame=8",
    "mapper.window=2",
    "segmentation.enabled=false",
    *QUIET_RUN,
]
FRAMES = "dataset.generator.frames=6"  # one cached scene for the in-process runs


@pytest.fixture(scope="module", autouse=True)
def fault_plugin():
    """``dataset=faulty`` registered through the environment, as an uninstalled plugin."""
    mp = pytest.MonkeyPatch()
    mp.syspath_prepend(str(HERE))
    mp.setenv(registry.ENV_VAR, PLUGINS)
    registry.discover(refresh=True)
    yield
    mp.undo()
    registry.discover(refresh=True)


def _main(*args):
    """``ffusion ARGS`` in this process: (exit code, stdout + stderr)."""
    buf = io.StringIO()
    n = torch.get_num_threads()
    try:
        with contextlib.redirect_stdout(buf), contextlib.redirect_stderr(buf):
            rc = main(list(args))
    finally:
        torch.set_num_threads(n)
    return rc, buf.getvalue()


def _metrics(out):
    return json.loads((out / "metrics.json").read_text())


@pytest.fixture(scope="module")
def failed_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("failed") / "run"
    rc, log = _main("run", *TINY, FRAMES, "dataset.fail_at=3", f"hydra.run.dir={out}")
    return rc, log, out


def test_an_exception_at_frame_k_leaves_a_map_of_the_frames_before(failed_run):
    from ffframework.mapfile.saved import load_saved_map
    from ffframework.slam.metrics import read_tum

    rc, log, out = failed_run
    assert rc != 0, log
    m = _metrics(out)
    assert m["status"] == "failed", log
    assert "injected fault at frame 3" in m["error"] and m["last_frame"] == 2
    data = persistence.load_map(out / "map.pt")
    assert data["next_frame"] == 3 and data["trajectory"]["frames"] == [0, 1, 2]
    ts = read_tum(out / "trajectory.txt")[0]  # tracked frames only (lost ones are left out)
    assert set(ts.tolist()) <= set(data["trajectory"]["timestamps"]) and len(ts) >= 1
    assert load_saved_map(out / "map.pt").keyframes
    assert "ffusion run: failed (RuntimeError: injected fault at frame 3)" in log
    modes = {(out / n).stat().st_mode & 0o777 for n in ("map.pt", "trajectory.txt", "metrics.json")}
    assert modes == {persistence.file_mode()}, [oct(x) for x in modes]


def test_a_failure_with_the_web_ui_stops_the_server_and_saves(tmp_path):
    import threading

    before = {t.name for t in threading.enumerate()}
    out = tmp_path / "run"
    rc, log = _main(
        "run",
        *TINY,
        FRAMES,
        "dataset.fail_at=1",
        "ui=web",
        "web.port=0",
        f"hydra.run.dir={out}",
    )
    assert rc == 1 and "ffusion web UI: http://127.0.0.1:" in log, log
    assert _metrics(out)["status"] == "failed"
    assert persistence.load_map(out / "map.pt")["next_frame"] == 1
    deadline = time.monotonic() + 30
    while {t.name for t in threading.enumerate()} - before and time.monotonic() < deadline:
        time.sleep(0.1)
    assert not {t.name for t in threading.enumerate()} - before, "the web UI is still serving"


@pytest.mark.parametrize("signame", ["SIGINT", "SIGTERM"])
def test_sigint_and_sigterm_save_and_exit_non_zero(tmp_path, signame):
    before = signal.getsignal(signal.SIGTERM), signal.getsignal(signal.SIGINT)
    out = tmp_path / "run"
    rc, log = _main(
        "run",
        *TINY,
        FRAMES,
        "dataset.fail_at=2",
        f"dataset.action={signame}",
        f"hydra.run.dir={out}",
    )
    signum = int(getattr(signal, signame))
    assert rc == 128 + signum, log
    m = _metrics(out)
    assert m["status"] == "interrupted" and signame in m["error"], m
    assert persistence.load_map(out / "map.pt")["next_frame"] == 2
    assert (signal.getsignal(signal.SIGTERM), signal.getsignal(signal.SIGINT)) == before


def test_ctrl_c_ends_a_live_stream_and_finishes_the_run(tmp_path):
    out = tmp_path / "run"
    rc, log = _main(
        "run",
        *TINY,
        FRAMES,
        "dataset.fail_at=3",
        "dataset.action=SIGINT",
        "dataset.live=true",
        f"hydra.run.dir={out}",
    )
    assert rc == 0, log
    m = _metrics(out)
    # a live source runs in real time by default: frames it was too busy for are dropped
    assert m["status"] == "ok" and m["mode"] == "realtime", m
    assert 1 <= m["frames"] and m["frames"] + m["frames_dropped"] <= 3, m
    assert persistence.load_map(out / "map.pt")["next_frame"] >= 1
    lines = (out / "trajectory.txt").read_text().splitlines()
    assert len([x for x in lines if x and not x.startswith("#")]) == m["tracked_frames"] >= 1


def _flip(blob: bytes, rng: random.Random) -> bytes:
    """Flip 8 bytes inside the stored data of the map's largest record (network weights).

    A flip anywhere in the file can land in the zip container's alignment padding, which
    no reader looks at; inside a record's data it changes the content.
    """
    with zipfile.ZipFile(io.BytesIO(blob)) as zf:
        info = max(zf.infolist(), key=lambda i: i.compress_size)
    # local file header: 30 bytes, then the name and the extra field (lengths at 26 and 28)
    name_len, extra_len = struct.unpack_from("<HH", blob, info.header_offset + 26)
    start = info.header_offset + 30 + name_len + extra_len
    at = rng.randrange(start, start + info.compress_size - 8)
    b = bytearray(blob)
    for j in range(at, at + 8):
        b[j] ^= 0x5A
    return bytes(b)


def test_crafted_or_corrupt_maps_are_one_line_cli_errors(failed_run, tmp_path):
    from ffframework.datasets.clicks import Click, save_clicks

    good = failed_run[2] / "map.pt"
    victim = tmp_path / "victim.txt"
    data = persistence.load_map(good)
    data["components"]["renderer"]["config"].update(
        {"_target_": "builtins.open", "file": str(victim), "mode": "w"}
    )
    crafted = {k: v for k, v in data.items() if k not in ("format", "format_version", "checksum")}
    blob = good.read_bytes()
    bad = {
        "foreign_target": persistence.save_map(tmp_path / "foreign.pt", crafted),
        "flipped": tmp_path / "flipped.pt",
        "truncated": tmp_path / "truncated.pt",
        "text": tmp_path / "text.pt",
    }
    bad["flipped"].write_bytes(_flip(blob, random.Random(7)))
    bad["truncated"].write_bytes(blob[: len(blob) * 2 // 3])
    bad["text"].write_text("renderer:\n  _target_: builtins.open\n")
    clicks = save_clicks(tmp_path / "clicks.json", [Click(0, 10.5, 10.5, "thing")])
    for name, path in bad.items():
        for cmd, extra in (("export", []), ("label", [f"clicks={clicks}"])):
            out = tmp_path / f"{cmd}_{name}"
            rc, log = _main(
                cmd, f"map={path}", *extra, f"out={out}", f"hydra.run.dir={tmp_path / 'h'}"
            )
            lines = [ln for ln in log.splitlines() if ln.strip()]
            assert rc == 1, (name, cmd, log)
            assert len(lines) == 1 and lines[0].startswith(f"ffusion {cmd}: {path}"), log
            assert "Traceback" not in log and not out.exists(), log
            assert not victim.exists()
    out = tmp_path / "resumed"
    rc, log = _main("run", *TINY, FRAMES, f"resume={bad['flipped']}", f"hydra.run.dir={out}")
    lines = [ln for ln in log.splitlines() if ln.strip() and "synthetic.generate" not in ln]
    assert rc == 1 and len(lines) == 1 and lines[0].startswith("ffusion run: "), log
    assert not (out / "map.pt").exists() and not (out / "metrics.json").exists()


def _spawn(out, *extra):
    env = dict(os.environ, PYTHONPATH=str(HERE), OMP_NUM_THREADS="1")
    env[registry.ENV_VAR] = PLUGINS
    return subprocess.Popen(
        [
            sys.executable,
            "-m",
            "ffframework.cli.main",
            "run",
            *TINY,
            *extra,
            f"hydra.run.dir={out}",
        ],
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )


def _wait_for_new_map(proc, path, after, deadline_s=240.0):
    end = time.monotonic() + deadline_s
    while time.monotonic() < end:
        if path.exists() and path.stat().st_mtime_ns > after:
            return
        if proc.poll() is not None:
            break
        time.sleep(0.05)
    proc.kill()
    raise AssertionError(f"no checkpoint of {path} appeared; output:\n{proc.communicate()[0]}")


def test_sigkill_at_random_moments_then_resume_continues(tmp_path):
    from ffframework.slam.metrics import read_tum

    frames = 8
    out = tmp_path / "run"
    path = out / "map.pt"
    slow = [f"dataset.generator.frames={frames}", "dataset.sleep_s=0.25"]
    ckpt = ["checkpoint.every_s=0.3", "checkpoint.every_keyframes=1"]
    rng = random.Random(2024)
    done = 0
    for attempt in range(2):  # two runs killed at random moments, each resuming the last
        resume = [f"resume={path}"] if attempt else []
        after = path.stat().st_mtime_ns if path.exists() else 0
        proc = _spawn(out, *slow, *ckpt, *resume)
        try:
            _wait_for_new_map(proc, path, after)
            time.sleep(rng.uniform(0.0, 0.6))
            proc.send_signal(signal.SIGKILL)
            log = proc.communicate(timeout=60)[0]
        finally:
            if proc.poll() is None:
                proc.kill()
        assert proc.returncode == -signal.SIGKILL, log
        data = persistence.load_map(path)  # never a broken map, whenever the kill came
        assert data["next_frame"] >= done, log
        done = data["next_frame"]
        assert done < frames, f"the run ended before the kill; make it slower\n{log}"
    rc, log = _main("run", *TINY, *slow[:1], f"resume={path}", f"hydra.run.dir={out}")
    assert rc == 0, log
    m = _metrics(out)
    assert m["status"] == "ok" and m["frames"] == frames, m
    assert m["tracking_failures"] == 0, m
    traj = persistence.load_map(path)["trajectory"]
    assert traj["frames"] == list(range(frames))  # each frame once, across the three runs
    ts = read_tum(out / "trajectory.txt")[0]
    assert set(ts.tolist()) <= set(traj["timestamps"]) and len(ts) >= 1
    assert not list(out.glob(".*.tmp")), list(out.iterdir())
