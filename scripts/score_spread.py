#!/usr/bin/env python
"""Run the score-asserting tests at several seeds and thread counts; print each score's spread.

Usage::

    .venv/bin/python scripts/score_spread.py [--seeds 0 1 2] [--threads 1 2]
        [--jobs 1] [--out docs/bench/test_score_spread.json] [-- PYTEST_ARGS...]

Each combination runs ``pytest -m score`` with ``FFUSION_TEST_SEED`` and
``FFUSION_TEST_THREADS`` set (see ``tests/spread.py``) and every recorded score
is collected. The table gives min / median / max per score over all runs; a
test's threshold belongs well inside the worst case. Failing tests do not stop
the sweep: their scores are what the table is for.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def main(argv: list[str] | None = None) -> int:
    """Run the sweep and print the table; returns 0 (a failing combination is reported)."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    parser.add_argument("--threads", type=int, nargs="+", default=[1, 2])
    parser.add_argument(
        "--out", type=Path, default=ROOT / "docs" / "bench" / "test_score_spread.json"
    )
    parser.add_argument("--jobs", type=int, default=1, help="combinations run at once")
    parser.add_argument("pytest_args", nargs="*", help="extra pytest arguments (after --)")
    args = parser.parse_args(argv)

    rows: list[dict] = []
    runs: list[dict] = []
    combos = [(seed, threads) for seed in args.seeds for threads in args.threads]
    with tempfile.TemporaryDirectory() as tmp:

        def run_one(combo: tuple[int, int]) -> dict:
            seed, threads = combo
            log = Path(tmp) / f"scores-{seed}-{threads}.jsonl"
            env = dict(
                os.environ,
                FFUSION_TEST_SEED=str(seed),
                FFUSION_TEST_THREADS=str(threads),
                OMP_NUM_THREADS=str(threads),
                FFUSION_SCORE_LOG=str(log),
            )
            cmd = [sys.executable, "-m", "pytest", "-q", "-m", "score", "-p", "no:cacheprovider"]
            t0 = time.monotonic()
            proc = subprocess.run(
                [*cmd, *args.pytest_args], cwd=ROOT, env=env, capture_output=True, text=True
            )
            wall = time.monotonic() - t0
            tail = proc.stdout.strip().splitlines()[-1:] if proc.stdout.strip() else []
            print(f"seed {seed} threads {threads}: pytest exit {proc.returncode}, {wall:.0f} s")
            print("  " + "".join(tail), flush=True)
            found = (
                [json.loads(x) for x in log.read_text().splitlines() if x] if log.is_file() else []
            )
            return {
                "seed": seed,
                "threads": threads,
                "rc": proc.returncode,
                "wall_s": wall,
                "summary": "".join(tail),
                "rows": found,
            }

        with ThreadPoolExecutor(max_workers=args.jobs) as pool:
            for result in pool.map(run_one, combos):
                rows += result.pop("rows")
                runs.append(result)

    groups: dict[tuple[str, str], list[dict]] = {}
    for row in rows:
        groups.setdefault((row["test"], row["name"]), []).append(row)
    summary = []
    print("\n| test | score | n | min | median | max |\n|---|---|---|---|---|---|")
    for (test, name), items in sorted(groups.items()):
        values = [r["value"] for r in items]
        entry = {
            "test": test,
            "name": name,
            "n": len(values),
            "min": min(values),
            "median": statistics.median(values),
            "max": max(values),
            "values": [{k: r[k] for k in ("seed", "threads", "value")} for r in items],
        }
        summary.append(entry)
        short = test.split("::")[-1]
        print(
            f"| {short} | {name} | {len(values)} | {entry['min']:.4g} | "
            f"{entry['median']:.4g} | {entry['max']:.4g} |"
        )
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps({"runs": runs, "scores": summary}, indent=1) + "\n")
    print(f"\nwritten: {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
