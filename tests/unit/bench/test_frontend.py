"""``ffusion bench frontend`` writes JSON and its docs section (tiny run, no timing assertions)."""

import json

from ffframework.cli.bench import main as bench_main


def test_bench_writes_json_and_docs_section(tmp_path):
    out, page = tmp_path / "frontend.json", tmp_path / "benchmarks.md"
    page.write_text("# Benchmarks\n\n<!-- bench:render -->\nkeep me\n<!-- /bench:render -->\n")
    argv = [
        "frontend",
        "--out",
        str(out),
        "--docs-page",
        str(page),
        "--options",
        "random_projection",
    ]
    argv += ["dino_vits16", "--width", "64", "--height", "48", "--warmup", "0", "--repeats", "2"]
    assert bench_main(argv) == 0
    data = json.loads(out.read_text())
    assert data["benchmark"] == "frontend" and data["frame"] == "64x48"
    recs = {r["option"]: r for r in data["records"]}
    assert (
        recs["random_projection"]["output"] == "8x6"
        and recs["random_projection"]["feature_dim"] == 64
    )
    assert recs["dino_vits16"]["stride"] == 16 and "random weights" in recs["dino_vits16"]["note"]
    assert all(r["ms_median"] > 0 and r["repeats"] == 2 for r in recs.values())
    text = page.read_text()
    assert (
        "keep me" in text and "<!-- bench:frontend -->" in text and "| random_projection |" in text
    )
