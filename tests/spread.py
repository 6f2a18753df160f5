"""Seed and thread settings of a test run, and the log of measured scores.

Every test that asserts a score (an IoU, a recall, an ATE, a loss ratio) takes its
seed and thread count from here and records the value it measured, so that
``scripts/score_spread.py`` can run those tests at several seeds and thread counts
and print each score's spread. The thresholds in the tests are set well inside the
worst case of that spread, which is written next to each threshold.

Environment:
    FFUSION_TEST_SEED: The seed of every seeded run in the tests (default 0).
    FFUSION_TEST_THREADS: torch intra-op threads of the tests (default 1).
    FFUSION_SCORE_LOG: A JSON-lines file; when set, :func:`record_score` appends to it.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

TEST_SEED = int(os.environ.get("FFUSION_TEST_SEED", "0"))
TEST_THREADS = int(os.environ.get("FFUSION_TEST_THREADS", "1"))


def run_overrides() -> list[str]:
    """Hydra overrides that give a ``ffusion`` command the test's seed and thread count."""
    return [f"seed={TEST_SEED}", f"threads={TEST_THREADS}"]


def record_score(test: str, name: str, value: float) -> float:
    """Append one measured score to ``FFUSION_SCORE_LOG`` (when set) and return it.

    Args:
        test: The test that asserts on the value (its node id or function name).
        name: What the value is, e.g. ``"recall[book]"``.
        value: The measured value.

    Returns:
        ``value``, so the call can stand inside the assertion's expression.
    """
    log = os.environ.get("FFUSION_SCORE_LOG")
    if log:
        row = {
            "test": test,
            "name": name,
            "value": float(value),
            "seed": TEST_SEED,
            "threads": TEST_THREADS,
        }
        with Path(log).open("a", encoding="utf-8") as fh:
            fh.write(json.dumps(row) + "\n")
    return value
