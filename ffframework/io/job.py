"""What a job knows about itself: its output folder, its Hydra choices, its seed.

Every helper works outside a Hydra job too (it then answers with the fallback), so
library code and tests can call them directly.
"""

from __future__ import annotations

import random
from pathlib import Path

__all__ = [
    "hydra_choices",
    "hydra_job_label",
    "hydra_output_dir",
    "output_dir",
    "seed_everything",
    "set_on_command_line",
]


def seed_everything(seed: int) -> None:
    """Seed ``random``, numpy and torch (the job's global RNGs)."""
    import numpy as np
    import torch

    random.seed(seed)
    np.random.seed(seed % 2**32)
    torch.manual_seed(seed)


def hydra_output_dir() -> Path | None:
    """Hydra's runtime output directory when a Hydra job is running, else None."""
    try:
        from hydra.core.hydra_config import HydraConfig

        if HydraConfig.initialized():
            return Path(HydraConfig.get().runtime.output_dir)
    except ImportError:  # pragma: no cover - hydra is a dependency
        pass
    return None


def output_dir(fallback: str | Path = "outputs/run") -> Path:
    """The Hydra runtime output directory, or ``fallback`` outside a Hydra job."""
    return hydra_output_dir() or Path(fallback)


def hydra_choices() -> dict[str, str]:
    """The job's config-group choices (``{"frontend": "efficientnet_lite0", ...}``).

    Hydra's own groups are left out; empty outside a Hydra job.
    """
    try:
        from hydra.core.hydra_config import HydraConfig

        return {
            k: str(v)
            for k, v in HydraConfig.get().runtime.choices.items()
            if not k.startswith("hydra")
        }
    except (ImportError, ValueError):
        return {}


def set_on_command_line(key: str) -> bool:
    """True when the job's command line overrides ``key`` (False outside a Hydra job)."""
    try:
        from hydra.core.hydra_config import HydraConfig

        task = HydraConfig.get().overrides.task
    except (ImportError, ValueError):
        return False
    return any(str(o).lstrip("+~").split("=", 1)[0] == key for o in task)


def hydra_job_label() -> str | None:
    """``"run"`` or ``"run #3"`` (a sweep's job number) inside a Hydra job, else None."""
    try:
        from hydra.core.hydra_config import HydraConfig

        if HydraConfig.initialized():
            job = HydraConfig.get().job
            num = job.get("num", None)
            return f"{job.name}" + (f" #{num}" if num is not None else "")
    except (ImportError, ValueError):  # pragma: no cover
        pass
    return None
