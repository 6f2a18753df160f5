"""Reading run-config values the same way from DictConfigs and plain mappings."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

__all__ = ["config_value", "plain"]


def config_value(cfg: Any, key: str, default: Any = None) -> Any:
    """``cfg.key`` (dotted) or ``default`` when missing/None, for DictConfig and plain mappings."""
    node = cfg
    for part in key.split("."):
        if node is None:
            return default
        try:
            node = (
                node.get(part)
                if isinstance(node, Mapping) or hasattr(node, "get")
                else getattr(node, part)
            )
        except Exception:  # noqa: BLE001 - missing keys of structured configs
            return default
    return default if node is None else node


def plain(cfg: Any) -> Any:
    """``cfg`` as plain dicts and lists (interpolations resolved) when it is an OmegaConf node."""
    from omegaconf import DictConfig, ListConfig, OmegaConf

    if isinstance(cfg, DictConfig | ListConfig):
        return OmegaConf.to_container(cfg, resolve=True)
    return cfg
