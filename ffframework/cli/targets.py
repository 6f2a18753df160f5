"""Resolving a command's ``"module:function"`` target."""

from __future__ import annotations

import importlib
from typing import Any

__all__ = ["load_target"]


def load_target(target: str) -> Any:
    """The function ``target`` names (``"ffframework.cli.run:run_task"``), imported now."""
    module, func = target.split(":")
    return getattr(importlib.import_module(module), func)
