"""Composing the packaged configs outside a Hydra job (benchmarks, scripts, tests)."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

__all__ = ["CONF_DIR", "compose_config", "register_schemas"]

#: The packaged primary configs (``run.yaml``, ``eval.yaml``, ...) and their pieces.
CONF_DIR = Path(__file__).resolve().parents[1] / "conf"


def register_schemas() -> None:
    """Store every structured config in Hydra's ConfigStore (plug-in options, run schema)."""
    from ffframework.config import run
    from ffframework.plugins import registry

    registry.register_configstore()
    run.register()


def compose_config(config_name: str = "run", overrides: Sequence[str] = ()) -> Any:
    """The composed ``conf/<config_name>.yaml`` with ``overrides``, as a Hydra job would see it.

    Args:
        config_name: Primary config (``run``, ``eval``, ``label``, ``export``, ``synth``).
        overrides: Hydra overrides, e.g. ``["dataset=tum", "mapper.iterations=5"]``.

    Returns:
        The ``DictConfig`` (Hydra's own ``hydra`` node is not included).
    """
    from hydra import compose, initialize_config_dir
    from hydra.core.global_hydra import GlobalHydra

    register_schemas()
    GlobalHydra.instance().clear()
    try:
        with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
            return compose(config_name, overrides=list(overrides))
    finally:
        GlobalHydra.instance().clear()
