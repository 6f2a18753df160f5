"""Fixtures of the ui tests: the two-box scene and its fitted map (``scene_fixture``).

Tests that use them also ask for ``one_torch_thread`` (as the viz tests do).
"""

from __future__ import annotations

from scene_fixture import fitted, frames, one_torch_thread  # noqa: F401 - fixtures
