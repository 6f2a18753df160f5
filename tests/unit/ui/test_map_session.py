"""``ffusion label map=PATH ui=web``: the web UI's session on a saved map (no SLAM running).

Uses the tiny fitted map of ``tests/scene_fixture.py`` (keyframes 0, 2, 4 of 40x30, no classes).
"""

from __future__ import annotations

import contextlib
import hashlib
import io
import json
import os
import queue
import re
import signal
import subprocess
import sys
import threading
import time

import pytest
import torch
from PIL import Image
from scene_fixture import object_click

pytest.importorskip("fastapi")  # the `ui` extra

from ffframework.labels.offline import RelabelSettings, relabel  # noqa: E402
from ffframework.mapfile.saved import load_saved_map  # noqa: E402
from ffframework.ui.map_session import MapSession, _Published  # noqa: E402
from ffframework.ui.session import SessionError  # noqa: E402

pytestmark = pytest.mark.usefixtures("one_torch_thread")

STEPS = 120
WAIT_S = 120


def _sha(path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _png_size(data: bytes) -> tuple[int, int]:
    assert data[:4] == b"\x89PNG"
    return Image.open(io.BytesIO(data)).size


@pytest.fixture
def session(fitted, tmp_path):
    _, path = fitted
    s = MapSession(
        load_saved_map(path),
        RelabelSettings(steps=STEPS),
        map_path=tmp_path / "out" / "map.pt",
        export_dir=tmp_path / "out",
        overlay_width=20,
    )
    yield s
    s.close()


def test_state_of_a_saved_map(session):
    st = session.state()
    assert st.keyframes == [0, 2, 4] and st.frame == 0
    assert st.classes == [] and st.clicks == [] and st.colours == []
    assert st.source == "map" and not st.running and not st.training
    assert st.tracking_hz == 0.0 and st.mapping_hz == 0.0
    assert session.image_size(2) == (40, 30)
    assert _png_size(session.image_png("rgb", 2)) == (40, 30)
    assert _png_size(session.image_png("overlay")) == (40, 30)  # newest = first keyframe
    assert session.segmentation_counts(4) == {}
    with pytest.raises(SessionError) as err:
        session.image_png("rgb", 3)  # a tracked frame, but no keyframe
    assert err.value.status == 404
    assert not session.unsaved


def test_click_adds_a_class_and_undo_restores_the_previous_state(session, frames):
    from ffframework.viz.palette import class_colour

    red = object_click(frames[0], 1, "red")
    rec = session.add_click(0, red.u, red.v, " red ")
    assert rec == {"frame": 0, "u": red.u, "v": red.v, "class": "red", "keyframe": 0}
    st = session.state()  # listed at once, trained in the background
    assert st.classes == ["red"] and st.colours == [list(class_colour(0))]
    assert st.clicks == [{"frame": 0, "u": red.u, "v": red.v, "class": "red"}]
    assert session.wait_idle(WAIT_S) and not session.state().training
    after_red = session.segmentation_counts(0)
    assert after_red.get("red", 0) > 0 and set(after_red) == {"red"}

    blue = object_click(frames[2], 2, "blue")
    session.add_click(2, blue.u, blue.v, "blue")
    assert session.wait_idle(WAIT_S)
    st = session.state()
    assert st.classes == ["red", "blue"] and st.frame == 2  # the newest view: last clicked
    counts = session.segmentation_counts(2)
    assert counts.get("blue", 0) > 0 and counts.get("red", 0) > 0
    gt = frames[2].labels.numpy()[::2, ::2][:15, :20]  # the overlay is 20x15
    _, labels = session._overlay(session._keyframe(2))
    assert labels.shape == (15, 20) and (labels[gt == 2] == 1).mean() > 0.5
    assert session.unsaved

    assert session.undo_click()["class"] == "blue"
    assert session.state().classes == ["red"]
    assert session.segmentation_counts(0) == after_red  # exactly the state before the click
    assert session.undo_click()["class"] == "red"
    assert session.state().classes == [] and session.state().clicks == []
    assert session.segmentation_counts(0) == {}
    with pytest.raises(SessionError) as err:
        session.undo_click()
    assert err.value.status == 409
    assert not session.unsaved


def test_undo_of_a_click_still_in_training(session, frames):
    red = object_click(frames[0], 1, "red")
    session.add_click(0, red.u, red.v, "red")
    session.add_click(0, red.u + 1, red.v, "red")
    assert session.undo_click()["u"] == red.u + 1
    assert session.undo_click()["u"] == red.u
    assert session.wait_idle(WAIT_S)
    st = session.state()
    assert st.classes == [] and st.clicks == [] and not st.training
    assert session.segmentation_counts(0) == {}


@pytest.mark.parametrize(
    ("keyframe", "u", "v", "cls", "status", "detail"),
    [
        (0, 40.0, 3.0, "x", 400, "outside"),
        (0, -0.5, 3.0, "x", 400, "outside"),
        (2, 1.0, 30.0, "x", 400, "outside"),
        (1, 1.0, 1.0, "x", 404, "unknown keyframe 1"),  # tracked, but no keyframe
        (9, 1.0, 1.0, "x", 404, "unknown keyframe 9"),
        (0, 1.0, 1.0, "   ", 400, "empty"),
    ],
)
def test_bad_clicks_change_nothing(session, keyframe, u, v, cls, status, detail):
    before = session.state()
    with pytest.raises(SessionError, match=detail) as err:
        session.add_click(keyframe, u, v, cls)
    assert err.value.status == status
    assert session.state() == before and not session.training


def test_save_map_writes_the_relabelled_map_and_leaves_the_input(session, fitted, frames):
    _, path = fitted
    digest = _sha(path)
    red = object_click(frames[0], 1, "red")
    session.add_click(0, red.u, red.v, "red")
    saved = session.save_map()  # waits for the training
    assert saved == str(session.map_path) and not session.unsaved
    out = load_saved_map(saved)
    assert out.class_names == ["red"] and len(out.clicks) == 1
    assert _sha(path) == digest and load_saved_map(path).class_names == []
    # the same training as offline relabelling (`ffusion label clicks=FILE`)
    offline = load_saved_map(path)
    relabel(offline, [red], RelabelSettings(steps=STEPS), seed=0)
    sd_web, sd_off = out.scene.state_dict(), offline.scene.state_dict()
    for k in sd_off:  # the same steps, though the web session trains in its own thread
        torch.testing.assert_close(sd_web[k], sd_off[k], rtol=1e-4, atol=1e-6)
    # pointed at the input file, it writes next to it instead
    other = MapSession(load_saved_map(path), map_path=path)
    try:
        assert other.map_path == path.with_name("map_relabelled.pt")
    finally:
        other.close()


def test_export_writes_the_labelled_mesh(fitted, frames, tmp_path):
    from ffframework.viz.export import MeshSettings, PointSettings

    s = MapSession(
        load_saved_map(fitted[1]),
        RelabelSettings(steps=30),
        export_dir=tmp_path / "exp",
        mesh=MeshSettings(resolution=24),
        points=PointSettings(downscale=4),
    )
    try:
        red = object_click(frames[0], 1, "red")
        s.add_click(0, red.u, red.v, "red")
        mesh = s.export_mesh()
    finally:
        s.close()
    assert (
        mesh == str(tmp_path / "exp" / "mesh.ply") and (tmp_path / "exp" / "points.ply").is_file()
    )
    classes = json.loads((tmp_path / "exp" / "classes.json").read_text())
    assert "red" in json.dumps(classes)


TOKEN = "map-session-token-0123456789"


def test_server_over_a_map_session(fitted, frames, tmp_path):
    """Real HTTP against uvicorn: a click with a non-ASCII class name, then the export."""
    import httpx

    from ffframework.ui.server import WebUI
    from ffframework.viz.export import MeshSettings, PointSettings
    from ffframework.viz.ply import read_ply

    s = MapSession(
        load_saved_map(fitted[1]),
        RelabelSettings(steps=30),
        export_dir=tmp_path / "exp",
        overlay_width=20,
        mesh=MeshSettings(resolution=24),
        points=PointSettings(downscale=4),
    )
    ui = WebUI(s, port=0, token=TOKEN).start()
    try:
        with httpx.Client(
            base_url=ui.base_url, headers={"Authorization": f"Bearer {TOKEN}"}, timeout=WAIT_S
        ) as client:
            st = client.get("/api/state").json()
            assert st["keyframes"] == [0, 2, 4] and st["classes"] == [] and st["source"] == "map"
            assert st["training"] is False
            red = object_click(frames[2], 1, "Stuhl-ä")
            click = {"keyframe": 2, "u": red.u, "v": red.v, "class": "Stuhl-ä"}
            bad = client.post("/api/clicks", json={**click, "u": 41})
            assert bad.status_code == 400 and client.get("/api/state").json() == st
            bad = client.post("/api/clicks", json={**click, "class": "Stuhl\nä"})
            assert bad.status_code == 400 and "control character" in bad.json()["detail"]
            r = client.post("/api/clicks", json=click)
            assert r.status_code == 200 and r.json()["class"] == "Stuhl-ä"
            assert client.get("/api/state").json()["classes"] == ["Stuhl-ä"]
            assert s.wait_idle(WAIT_S)
            assert client.get("/api/state").json()["training"] is False
            counts = client.get("/api/segmentation", params={"keyframe": 2}).json()["counts"]
            assert counts.get("Stuhl-ä", 0) > 0
            r = client.get("/api/image/overlay.png", params={"keyframe": 2})
            assert r.status_code == 200 and _png_size(r.content) == (40, 30)
            assert client.get("/api/segmentation", params={"keyframe": 3}).status_code == 404
            r = client.post("/api/export")
            assert r.status_code == 200, r.text
            assert r.json()["path"] == str(tmp_path / "exp" / "mesh.ply")
            classes = json.loads((tmp_path / "exp" / "classes.json").read_text(encoding="utf-8"))
            assert [c["name"] for c in classes["classes"]] == ["Stuhl-ä"]
            assert read_ply(tmp_path / "exp" / "mesh.ply").class_names == ("Stuhl-ä",)
            assert read_ply(tmp_path / "exp" / "points.ply").class_names == ("Stuhl-ä",)
            assert client.delete("/api/clicks/last").json()["class"] == "Stuhl-ä"
            assert client.get("/api/state").json()["classes"] == []
    finally:
        s.close()
        ui.stop()


def _gated(session):
    """Make the session's training wait for the returned event (fast, without training)."""
    gate = threading.Event()

    def train(base, click):
        assert gate.wait(WAIT_S)
        return _Published(
            base.scene,
            (*base.class_names, *([click.cls] if click.cls not in base.class_names else [])),
            (*base.clicks, click.to_dict()),
        )

    session._train = train
    return gate


def test_click_queue_is_bounded(fitted, tmp_path):
    s = MapSession(load_saved_map(fitted[1]), map_path=tmp_path / "m.pt", max_pending=2)
    gate = _gated(s)
    try:
        s.add_click(0, 1.0, 1.0, "a")
        s.add_click(0, 2.0, 1.0, "a")
        with pytest.raises(SessionError, match="2 clicks are still waiting") as err:
            s.add_click(0, 3.0, 1.0, "a")
        assert err.value.status == 429 and len(s.state().clicks) == 2
        gate.set()
        assert s.wait_idle(WAIT_S)
        s.add_click(0, 3.0, 1.0, "a")  # accepted again once trained
        assert s.wait_idle(WAIT_S) and len(s.state().clicks) == 3
    finally:
        gate.set()
        s.close()


def test_undo_history_is_bounded(fitted, tmp_path):
    s = MapSession(load_saved_map(fitted[1]), map_path=tmp_path / "m.pt", max_history=2)
    _gated(s).set()
    try:
        for i in range(5):
            s.add_click(0, 1.0 + i, 1.0, f"c{i % 2}")
            assert s.wait_idle(WAIT_S)
        assert len(s._history) == 3  # the oldest kept state and the last two clicks
        assert s.undo_click()["u"] == 5.0 and s.undo_click()["u"] == 4.0
        with pytest.raises(SessionError, match="only the last 2 clicks") as err:
            s.undo_click()
        assert err.value.status == 409
        assert [c["u"] for c in s.state().clicks] == [1.0, 2.0, 3.0]
    finally:
        s.close()


def test_class_over_the_limit_is_refused_with_409(fitted, tmp_path):
    m = load_saved_map(fitted[1])
    m.scene.max_classes = 1  # this copy only
    s = MapSession(m, map_path=tmp_path / "m.pt")
    gate = _gated(s)
    try:
        s.add_click(0, 1.0, 1.0, "mug")
        with pytest.raises(SessionError, match="semantic head is full \\(1 classes\\)") as err:
            s.add_click(0, 2.0, 1.0, "bowl")
        assert err.value.status == 409 and s.state().classes == ["mug"]
        s.add_click(0, 2.0, 1.0, "mug")  # an existing class still works
        gate.set()
        assert s.wait_idle(WAIT_S) and len(s.state().clicks) == 2
    finally:
        gate.set()
        s.close()


def test_label_ui_web_starts_and_exits(fitted, tmp_path, capsys):
    from ffframework.cli.main import main

    _, path = fitted
    digest = _sha(path)
    args = [
        "label",
        f"map={path}",
        "ui=web",
        "web.port=0",
        "web.keep_open_s=0",
        f"out={tmp_path / 'lab'}",
        f"hydra.run.dir={tmp_path / 'h'}",
    ]
    assert main(args) == 0
    out = capsys.readouterr().out
    assert re.search(r"ffusion web UI: http://127\.0\.0\.1:\d+/\?token=[\w-]{16,}\n", out), out
    assert _sha(path) == digest and not (tmp_path / "lab" / "map.pt").exists()
    assert main([*args[:2], "ui=tk", *args[3:]]) == 1
    assert "ui='tk' is not known; choose one of none, web" in capsys.readouterr().err
    assert main([*args[:2], *args[3:]]) == 1  # ui=none still needs clicks=FILE
    assert "ffusion label: give clicks=PATH" in capsys.readouterr().err


def _reader(stream, lines: queue.Queue) -> None:
    for line in iter(stream.readline, ""):
        lines.put(line)
    stream.close()


@contextlib.contextmanager
def _label_web(map_path, tmp_path, *overrides):
    """``ffusion label map=... ui=web`` with the test's token: ``(process, lines, log)``.

    The process is killed on the way out if it still runs.
    """
    cmd = [
        sys.executable,
        "-m",
        "ffframework.cli.main",
        "label",
        f"map={map_path}",
        "ui=web",
        "web.port=0",
        *overrides,
        f"out={tmp_path / 'lab'}",
        f"hydra.run.dir={tmp_path / 'h'}",
    ]
    env = dict(os.environ, OMP_NUM_THREADS="1", FFUSION_WEB_TOKEN=TOKEN)
    # A suite started in the background (`make test &`, nohup) has SIGINT ignored, and a
    # child inherits an ignored signal: it would never see the test's Ctrl-C. A handler
    # in this process is reset to the default in the child, so set one while spawning.
    ignored = signal.getsignal(signal.SIGINT) == signal.SIG_IGN
    if ignored:
        signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        proc = subprocess.Popen(
            cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=env
        )
    finally:
        if ignored:
            signal.signal(signal.SIGINT, signal.SIG_IGN)
    lines: queue.Queue = queue.Queue()
    threading.Thread(target=_reader, args=(proc.stdout, lines), daemon=True).start()
    try:
        yield proc, lines, []
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(timeout=10)


def _wait_for_url(proc, lines, log, deadline_s=180.0):
    """The web UI address the process prints (generous deadline: a loaded machine)."""
    url, deadline = None, time.monotonic() + deadline_s
    while url is None and time.monotonic() < deadline:
        try:
            log.append(lines.get(timeout=1))
        except queue.Empty:
            assert proc.poll() is None, "label exited early:\n" + "".join(log)
            continue
        m = re.search(r"ffusion web UI: (http://\S+)", log[-1])
        url = m.group(1) if m else None
    assert url, "no web UI address printed:\n" + "".join(log)
    return url


def _wait_after_ctrl_c(proc, lines, log, deadline_s=120.0):
    """The exit code after SIGINT; fails with the process's output when it does not stop.

    The deadline is generous for a loaded 2-core machine, and far below what a training
    or render that Ctrl-C waited for would take.
    """
    try:
        rc = proc.wait(timeout=deadline_s)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait(timeout=10)
        rc = None
    while not lines.empty():
        log.append(lines.get())
    assert rc is not None, f"still running {deadline_s:.0f} s after Ctrl-C:\n" + "".join(log)
    return rc


def test_label_ui_web_command_serves_until_ctrl_c(fitted, frames, tmp_path):
    import httpx

    from ffframework.datasets.clicks import save_clicks

    _, path = fitted
    clicks = tmp_path / "clicks.json"
    save_clicks(clicks, [object_click(frames[0], 2, "blue_box")])
    with _label_web(path, tmp_path, f"clicks={clicks}", "train.steps=20") as (proc, lines, log):
        url = _wait_for_url(proc, lines, log)
        base, token = url.split("?token=")
        assert token == TOKEN  # the environment's token
        assert httpx.get(base + "api/state", timeout=30).status_code == 401
        auth = {"Authorization": f"Bearer {TOKEN}"}
        state = httpx.get(base + "api/state", headers=auth, timeout=30).json()
        assert state["classes"] == ["blue_box"] and state["keyframes"] == [0, 2, 4]
        rgb = httpx.get(
            base + "api/image/rgb.png", params={"keyframe": 4}, headers=auth, timeout=30
        )
        assert rgb.status_code == 200 and _png_size(rgb.content) == (40, 30)
        proc.send_signal(signal.SIGINT)  # Ctrl-C
        rc = _wait_after_ctrl_c(proc, lines, log)
        assert rc == 0, "".join(log)
        assert "not saved" in "".join(log)  # the file's clicks were trained in, not saved
    assert not (tmp_path / "lab" / "map.pt").exists()
    saved = [p for p in (tmp_path / "h").rglob("*") if p.is_file()]
    assert any(p.name == "config.yaml" for p in saved), saved
    for p in saved:  # Hydra's saved config and overrides never hold the token
        assert TOKEN.encode() not in p.read_bytes(), p


def test_ctrl_c_stops_label_ui_web_while_a_click_is_training(fitted, frames, tmp_path):
    """SIGINT does not wait for the training in progress (here: a million steps)."""
    import httpx

    _, path = fitted
    with _label_web(path, tmp_path, "train.steps=1000000") as (proc, lines, log):
        url = _wait_for_url(proc, lines, log)
        base = url.split("?token=")[0]
        headers = {"Authorization": f"Bearer {TOKEN}", "Origin": base.rstrip("/")}
        click = object_click(frames[0], 2, "blue_box")
        body = {"keyframe": 0, "u": click.u, "v": click.v, "class": "blue_box"}
        r = httpx.post(base + "api/clicks", json=body, headers=headers, timeout=60)
        assert r.status_code == 200, r.text
        state = httpx.get(base + "api/state", headers=headers, timeout=60).json()
        assert state["training"], state  # a million steps: hours on this machine
        proc.send_signal(signal.SIGINT)  # Ctrl-C
        rc = _wait_after_ctrl_c(proc, lines, log)
        assert rc == 0, "".join(log)
        assert "not saved" in "".join(log)
    assert not (tmp_path / "lab" / "map.pt").exists()
