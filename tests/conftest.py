"""Shared fixtures: fixed seeds, paths to shared data, a temporary cache dir."""

from __future__ import annotations

import os
import random
from pathlib import Path

import pytest
from spread import TEST_SEED, TEST_THREADS, record_score

REPO_ROOT = Path(__file__).resolve().parents[1]
SHARED_DATA = Path(os.environ.get("FFUSION_SHARED_DATA", REPO_ROOT.parent / "shared" / "data"))


@pytest.fixture(autouse=True)
def _fixed_seeds():
    """Every test starts from the same seeds (``FFUSION_TEST_SEED``, default 0)."""
    random.seed(TEST_SEED)
    try:
        import numpy as np

        np.random.seed(TEST_SEED)
    except ImportError:  # pragma: no cover
        pass
    try:
        import torch

        torch.manual_seed(TEST_SEED)
        # one thread by default: far faster than two threads fighting over a busy
        # 2-core machine; FFUSION_TEST_THREADS=2 checks the other float kernels
        torch.set_num_threads(TEST_THREADS)
    except ImportError:  # pragma: no cover
        pass
    yield


@pytest.fixture
def score(request):
    """``score(name, value)`` records a measured score for ``scripts/score_spread.py``.

    Returns the value, so a test writes ``assert score("recall[mug]", r) > 0.2``.
    """

    def record(name: str, value: float) -> float:
        return record_score(request.node.nodeid, name, value)

    return record


@pytest.fixture(scope="session")
def shared_data() -> Path:
    """``../shared/data``; tests using it skip with a reason when it is absent."""
    if not SHARED_DATA.is_dir():
        pytest.skip(f"shared data folder {SHARED_DATA} is absent (set FFUSION_SHARED_DATA)")
    return SHARED_DATA


@pytest.fixture(scope="session", autouse=True)
def _session_cache(tmp_path_factory):
    """Keep generated scenes/converted weights of the suite out of the user's cache, unless set."""
    if "FFUSION_CACHE" not in os.environ:
        os.environ["FFUSION_CACHE"] = str(REPO_ROOT / ".venv" / "ffusion-cache")
    yield
