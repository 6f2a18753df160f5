"""Reading the ``eval`` options of a config, whether a Hydra ``DictConfig`` or a plain mapping.

The evaluation reads a handful of keys (``eval.methods``, ``eval.part``, ``clicks``...)
that may be OmegaConf nodes, plain Python values or missing; these helpers give
plain values with defaults, so that the rest of :mod:`ffframework.eval` does not
depend on how the config was built.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from ffframework.plugins.settings import config_value, plain

__all__ = ["option", "plain", "as_list", "absolute_path"]


def option(cfg: Any, key: str, default: Any = None) -> Any:
    """``cfg.key`` (dotted, e.g. ``"eval.part"``), or ``default`` when missing or None."""
    return config_value(cfg, key, default)


def as_list(x: Any) -> list:
    """``x`` as a list: ``[]`` for None, the items of a list or tuple, else ``[x]``."""
    x = plain(x)
    if x is None:
        return []
    return list(x) if isinstance(x, list | tuple) else [x]


def absolute_path(path: str) -> Path:
    """``path`` resolved against the directory ``ffusion`` was started in.

    Under Hydra the working directory may be the run directory, so a relative path
    given on the command line is resolved with Hydra's original working directory;
    outside Hydra it is resolved against the current one.
    """
    try:
        from hydra.utils import to_absolute_path

        return Path(to_absolute_path(str(path)))
    except (ImportError, ValueError):
        return Path(path).expanduser().resolve()
