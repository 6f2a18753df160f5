"""End to end: a lockstep run with ``ui=web``, driven by a real headless Chromium.

Debian's chromium (installed by the set-up) is driven by Playwright with
``executable_path``; no browser is downloaded at run time. The page is used as a
person would: pick the first keyframe, click on an object, type a class name.
"""

from __future__ import annotations

import json
import os
import queue
import re
import shutil
import subprocess
import sys
import threading
import time
from pathlib import Path

import httpx
import pytest

pytestmark = [pytest.mark.browser, pytest.mark.slow]

CHROMIUM = shutil.which("chromium") or "/usr/bin/chromium"
ARTIFACTS = Path(__file__).resolve().parents[2] / "test-artifacts"


def _reader(stream, lines: queue.Queue) -> None:
    for line in iter(stream.readline, ""):
        lines.put(line)
    stream.close()


@pytest.fixture(scope="module")
def scene(tmp_path_factory) -> Path:
    from ffframework.datasets.synthetic import generate_scene

    cfg = {"width": 160, "height": 120, "frames": 14, "instances": 2, "supersample": 1, "seed": 3}
    return generate_scene(tmp_path_factory.mktemp("web") / "scene", cfg)


def test_click_in_browser_reaches_running_system(scene: Path, tmp_path: Path):
    if not os.path.exists(CHROMIUM):
        pytest.skip("Debian chromium is not installed (scripts/setup.sh installs it when root)")
    from playwright.sync_api import sync_playwright

    out = tmp_path / "run"
    cmd = [
        sys.executable,
        "-m",
        "ffframework.cli.main",
        "run",
        "dataset=synthetic",
        f"dataset.path={scene}",
        "frontend=random_projection",
        "viz=none",
        "ui=web",
        "web.port=0",
        "web.frame_delay_s=1.5",
        "web.keep_open_s=4",
        "clicks=null",  # the page's click is the only one (the scene ships its own clicks)
        "progress=false",
        "mapper.bootstrap_iterations=60",
        "mapper.iterations=6",
        # the page and the server are under test, not the map: a small, fast network
        "scene.hidden_dim=64",
        "renderer.n_coarse=12",
        "renderer.n_fine=6",
        "tracker=imap",
        "tracker.iterations=8",
        f"hydra.run.dir={out}",
    ]
    env = dict(os.environ, OMP_NUM_THREADS="1")
    proc = subprocess.Popen(
        cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=env
    )
    lines: queue.Queue = queue.Queue()
    threading.Thread(target=_reader, args=(proc.stdout, lines), daemon=True).start()
    log: list[str] = []
    url = None
    try:
        deadline = time.monotonic() + 180
        while url is None and time.monotonic() < deadline:
            try:
                line = lines.get(timeout=1)
            except queue.Empty:
                assert proc.poll() is None, "run exited early:\n" + "".join(log)
                continue
            log.append(line)
            m = re.search(r"ffusion web UI: (http://\S+)", line)
            url = m.group(1) if m else None
        assert url, "no web UI address printed:\n" + "".join(log)
        base, token = url.split("?token=")  # the printed address logs the browser in
        auth = {"Authorization": f"Bearer {token}"}  # scripts send the token as a header

        clicks = json.loads((scene / "clicks.json").read_text())
        target = clicks[0]  # an interior pixel of an object on frame 0 (= keyframe 0)
        with sync_playwright() as p:
            browser = p.chromium.launch(
                executable_path=CHROMIUM,
                args=[
                    "--no-sandbox",
                    "--disable-gpu",
                    "--disable-background-networking",
                    "--disable-component-update",
                    "--disable-sync",
                    "--no-first-run",
                ],
            )
            page = browser.new_page(viewport={"width": 1200, "height": 700})
            page.goto(url)
            # the token became an HttpOnly cookie: gone from the address, hidden from scripts
            assert page.url == base and "token" not in page.evaluate("document.cookie")
            page.wait_for_selector("#strip img[data-keyframe='0']", timeout=60_000)
            page.click("#strip img[data-keyframe='0']")
            img = page.locator("#clickable")
            # size and box read together, in one evaluation, once the keyframe's image has
            # loaded (the page replaces it every refresh: two separate reads can straddle one)
            geom = page.wait_for_function(
                "() => { const i = document.getElementById('clickable');"
                " if (!(i.complete && i.src.includes('keyframe=0'))) return null;"
                " const r = i.getBoundingClientRect();"
                " if (!(i.naturalWidth > 0 && i.naturalHeight > 0 && r.width > 0 && r.height > 0))"
                "   return null;"
                " return {nw: i.naturalWidth, nh: i.naturalHeight, w: r.width, h: r.height}; }",
                timeout=60_000,
            ).json_value()
            img.click(
                position={
                    "x": target["u"] / geom["nw"] * geom["w"],
                    "y": target["v"] / geom["nh"] * geom["h"],
                }
            )
            page.fill("#classname", "my_object")
            page.click("#ok")
            page.wait_for_selector("#legend >> text=my_object", timeout=30_000)
            status = page.inner_text("#status")
            assert "added click 'my_object'" in status

            # the run's click list holds it, at the clicked pixel
            state = httpx.get(base + "api/state", headers=auth, timeout=30).json()
            mine = [c for c in state["clicks"] if c["class"] == "my_object"]
            assert len(mine) == 1 and mine[0]["frame"] == 0
            assert abs(mine[0]["u"] - target["u"]) < 1.5 and abs(mine[0]["v"] - target["v"]) < 1.5

            # the next segmentation includes the new class
            counts: dict = {}
            for _ in range(60):
                counts = httpx.get(
                    base + "api/segmentation", params={"keyframe": 0}, headers=auth, timeout=120
                ).json()["counts"]
                if counts.get("my_object", 0) > 0:
                    break
                time.sleep(0.5)
            assert counts.get("my_object", 0) > 0, counts
            page.wait_for_timeout(4500)  # the page refreshes overlays every 2 s
            ARTIFACTS.mkdir(exist_ok=True)
            page.screenshot(path=str(ARTIFACTS / "web_ui.png"))
            browser.close()

        try:  # generous: 14 paced frames take minutes on a loaded 2-core machine
            rc = proc.wait(timeout=600)
        finally:
            while not lines.empty():
                log.append(lines.get())
            if proc.poll() is None:
                print("run did not finish; its output:\n" + "".join(log))
        assert rc == 0, "".join(log)
        import torch

        saved = torch.load(out / "map.pt", map_location="cpu", weights_only=False)
        saved_classes = json.dumps(saved, default=str)
        assert "my_object" in saved_classes
        # the token is in no file the run wrote (map, Hydra's saved config and overrides)
        assert token not in saved_classes
        for path in out.rglob("*"):
            if path.is_file():
                assert token.encode() not in path.read_bytes(), path
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(timeout=10)
