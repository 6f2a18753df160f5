import json

from ffframework.bench import render as bench


def test_bench_render_quick_writes_records_and_docs_section(tmp_path):
    out, page = tmp_path / "render.json", tmp_path / "benchmarks.md"
    page.write_text("# Benchmarks\n\n<!-- bench:frontend -->\nkeep me\n<!-- /bench:frontend -->\n")
    rc = bench.main(
        [
            "--quick",
            "--rays",
            "8",
            "--n-coarse",
            "4",
            "--n-fine",
            "2",
            "--ks",
            "0",
            "1536",
            "--warmup",
            "0",
            "--matmul-size",
            "128",
            "--out",
            str(out),
            "--docs",
            str(page),
        ]
    )
    assert rc == 0
    data = json.loads(out.read_text())
    recs = data["records"]
    assert {(r["renderer"], r["k"]) for r in recs} == {
        (n, k) for n in ("naive", "latent") for k in (0, 1536)
    }
    for r in recs:
        for key in ("renderer", "k", "step_ms", "peak_mem_mb", "achieved_gflops", "machine_gflops"):
            assert key in r
        assert r["step_ms"] > 0 and r["machine_gflops"] > 0 and r["achieved_gflops"] > 0
    # latent rendering keeps the per-sample network size; naive grows it by k
    by = {(r["renderer"], r["k"]): r for r in recs}
    assert by["latent", 1536]["scene_params"] == by["latent", 0]["scene_params"]
    assert by["naive", 1536]["scene_params"] > by["naive", 0]["scene_params"] + 256 * 1536
    assert by["latent", 1536]["renderer_params"] == 256 * 1536 + 1536
    assert {r["encoder"] for r in data["encoder_records"]} == {
        "off_axis",
        "fourier",
        "gaussian",
        "hash_grid",
    }
    assert len(data["hash_grid_records"]) == 2
    assert len(data["targets"]) == 3
    assert data["layer_shape_gflops"] > 0 and recs[0]["layer_shape_gflops"] > 0
    text = page.read_text()
    assert "<!-- bench:render -->" in text and "keep me" in text
    assert "latent@1536" in text
