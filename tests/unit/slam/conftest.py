"""Fixtures of the SLAM unit tests; the analytic scenes live in ``tests/room_scene.py``."""

from __future__ import annotations

import pytest
import torch
from room_scene import (  # noqa: F401 - kept importable as ``conftest`` names
    INTR,
    RoomScene,
    look_pose,
    render_room_depth,
    room_frame,
    room_sdf,
    small_cfg,
)


@pytest.fixture(autouse=True)
def _one_thread():
    """The suite shares two cores: one torch thread avoids OpenMP oversubscription."""
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)
