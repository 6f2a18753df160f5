"""Fixtures of the viz tests: the two-box scene and its fitted map (``scene_fixture``)."""

from __future__ import annotations

import pytest
from scene_fixture import fitted, frames, one_torch_thread  # noqa: F401 - fixtures


@pytest.fixture(autouse=True)
def _one_torch_thread(one_torch_thread):  # noqa: F811 - the fixture, not the import
    """Every viz test runs on one torch thread."""
    yield
