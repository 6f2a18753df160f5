"""Benchmark output goes where the user says: JSON to ``--out``, tables only with ``--table``."""

from __future__ import annotations

import argparse
from pathlib import Path

from ffframework.bench import render as bench
from ffframework.bench.report import add_table_argument, update_docs_section


def _parse(*argv: str) -> argparse.Namespace:
    p = argparse.ArgumentParser()
    add_table_argument(p)
    return p.parse_args(list(argv))


def test_no_table_unless_asked_and_the_old_names_still_work():
    assert _parse().table is None
    assert _parse("--no-docs").table is None
    assert _parse("--table", "a.md").table == "a.md"
    assert _parse("--docs-page", "b.md").table == "b.md"
    assert _parse("--docs", "c.md").table == "c.md"


def test_a_section_is_replaced_and_the_rest_of_the_page_kept(tmp_path):
    page = tmp_path / "sub" / "bench.md"
    update_docs_section("x", "first", page)  # created with its folder
    page.write_text(page.read_text() + "\nhand-written note\n")
    update_docs_section("x", "second", page)
    text = page.read_text()
    assert "second" in text and "first" not in text and "hand-written note" in text


def test_a_benchmark_without_table_writes_only_its_json(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    beside_package = Path(bench.__file__).resolve().parents[2] / "docs" / "benchmarks.md"
    before = beside_package.stat().st_mtime_ns if beside_package.exists() else None
    out = tmp_path / "out" / "render.json"
    argv = ["--quick", "--rays", "4", "--n-coarse", "2", "--n-fine", "1", "--ks", "0"]
    argv += ["--warmup", "0", "--matmul-size", "32", "--no-hash-grid", "--out", str(out)]
    assert bench.main(argv) == 0
    written = sorted(p.relative_to(tmp_path).as_posix() for p in tmp_path.rglob("*") if p.is_file())
    assert written == ["out/render.json"]
    after = beside_package.stat().st_mtime_ns if beside_package.exists() else None
    assert after == before  # nothing written next to the installed package
