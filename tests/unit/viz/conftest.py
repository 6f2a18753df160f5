"""Fixtures of the viz / export / offline-label tests: a tiny fitted map, saved once."""

from __future__ import annotations

import pytest
import torch
from scene_fixture import fit_system, make_frames
from spread import TEST_SEED, TEST_THREADS


@pytest.fixture(autouse=True)
def _one_torch_thread():
    """One torch thread: on a shared 2-core machine more threads only thrash."""
    n = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(n)


@pytest.fixture(scope="session")
def frames():
    """Six 40x30 frames of the two-box scene, with labels and true poses."""
    return make_frames(6)


@pytest.fixture(scope="session")
def fitted(frames):
    """``(system, map path)``: a map fitted at the true poses (keyframes 0, 2, 4), saved."""
    import tempfile
    from pathlib import Path

    n = torch.get_num_threads()
    torch.set_num_threads(TEST_THREADS)
    torch.manual_seed(TEST_SEED)
    try:
        system = fit_system(frames, steps=150, seed=TEST_SEED)
    finally:
        torch.set_num_threads(n)
    path = Path(tempfile.mkdtemp(prefix="ffusion-viz-")) / "map.pt"
    system.save_map(path)
    return system, path
