"""``ffusion bench readout`` writes JSON and its docs section (tiny view, no timing assertions)."""

import json

import torch

from ffframework.bench.readout import CASES, make_view
from ffframework.cli.bench import main as bench_main


def test_the_view_has_the_asked_share_of_holes():
    intr, pose, depth = make_view(640, 480, 0.1, seed=0)
    assert (intr.width, intr.height) == (640, 480) and torch.equal(pose, torch.eye(4))
    holes = float((depth == 0).float().mean())
    assert 0.05 < holes < 0.15, holes  # 16x16 blocks drawn with probability 0.1
    assert float(depth[depth > 0].min()) >= 1.2 and float(depth.max()) <= 3.0
    assert float((make_view(64, 48, 0.0)[2] == 0).float().mean()) == 0.0


def test_bench_writes_json_and_docs_section(tmp_path):
    out, page = tmp_path / "readout.json", tmp_path / "benchmarks.md"
    page.write_text("# Benchmarks\n\n<!-- bench:render -->\nkeep me\n<!-- /bench:render -->\n")
    argv = ["readout", "--out", str(out), "--docs-page", str(page), "--width", "32"]
    argv += ["--height", "24", "--warmup", "0", "--repeats", "1", "--feature-dim", "16"]
    argv += ["scene.hidden_dim=16", "renderer.n_coarse=4", "renderer.n_fine=2"]
    assert bench_main(argv) == 0
    data = json.loads(out.read_text())
    assert data["benchmark"] == "readout"
    assert [r["case"] for r in data["records"]] == [name for name, _ in CASES]
    assert all(r["s_per_view"] > 0 and r["pixels"] == 32 * 24 for r in data["records"])
    text = page.read_text()
    assert "keep me" in text and "<!-- bench:readout -->" in text and "| full |" in text
    assert bench_main(["readout", "--out", str(out), "--holes", "1.5", "--no-docs"]) == 2
