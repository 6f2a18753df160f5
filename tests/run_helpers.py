"""What the run tests share: the ``ffusion`` command in a subprocess and tiny-run overrides.

Importable from every test folder as ``run_helpers`` (``tests/`` is on ``sys.path``
through ``tests/conftest.py``, as for :mod:`spread`); composing a run config in-process
is :func:`ffframework.config.compose.compose_config`.
"""

from __future__ import annotations

import os
import subprocess
import sys
from collections.abc import Mapping
from pathlib import Path

__all__ = ["ffusion", "one_thread_env", "TINY_MAP", "QUIET_RUN"]

#: The smallest map the end-to-end runs build: 8 random-projection features at stride 4,
#: a 4-frequency Fourier encoder, a 32-wide MLP and a keyframe every 2nd frame.
TINY_MAP = [
    "frontend=random_projection",
    "frontend.k=8",
    "frontend.stride=4",
    "encoder=fourier",
    "encoder.num_freqs=4",
    "scene.hidden_dim=32",
    "keyframe=every_n",
    "keyframe.n=2",
]

#: No viewer, one torch thread, no progress bar: a run that only writes its files.
QUIET_RUN = ["viz=none", "threads=1", "progress=false"]


def ffusion(
    *args: str,
    cwd: str | Path | None = None,
    env: Mapping[str, str] | None = None,
    timeout: float | None = None,
) -> subprocess.CompletedProcess[str]:
    """Run ``python -m ffframework.cli.main *args`` and capture its text output.

    Args:
        *args: The command and its arguments, e.g. ``"run", "dataset=synthetic"``.
        cwd: Working folder (Hydra writes ``outputs/`` there unless told otherwise).
        env: The whole environment of the command (default: this process's).
        timeout: Seconds before the command is killed (default: none).

    Returns:
        The finished process (``returncode``, ``stdout``, ``stderr``).
    """
    return subprocess.run(
        [sys.executable, "-m", "ffframework.cli.main", *args],
        cwd=cwd,
        capture_output=True,
        text=True,
        env=None if env is None else dict(env),
        timeout=timeout,
    )


def one_thread_env() -> dict[str, str]:
    """This process's environment with ``OMP_NUM_THREADS=1`` (for a command on a busy CPU)."""
    return {**os.environ, "OMP_NUM_THREADS": "1"}
