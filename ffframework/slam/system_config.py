"""The online system's own settings and their defaults, stated once (no torch import).

:class:`~ffframework.slam.system.OnlineSystem` reads these keys of the run config and
falls back to :data:`SYSTEM_DEFAULTS` for a config that leaves one out (a plain dict in
a test); the run schema (:class:`ffframework.config.run.RunConfig`) takes its defaults
from here, so the two cannot drift apart.
"""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["SYSTEM_DEFAULTS", "SystemDefaults"]


@dataclass(frozen=True)
class SystemDefaults:
    """Defaults of the system-level run keys (their meaning: ``RunConfig``)."""

    device: str = "cpu"
    seed: int = 0
    features: bool = True
    mode: str = "lockstep"
    init_pose: str = "identity"
    map_every: int = 1
    features_every: int = 1
    near: float = 0.1
    far: float = 6.0
    relocalise_min_explained: float = 0.3


#: The one instance everyone reads.
SYSTEM_DEFAULTS = SystemDefaults()
