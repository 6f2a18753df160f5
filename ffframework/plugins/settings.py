"""Reading config nodes: settings dataclasses filled from a node, values by dotted key.

Every helper takes an OmegaConf node or a plain mapping alike, so code below the
command line does not depend on how its config was built.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any, TypeVar

T = TypeVar("T")

__all__ = ["config_value", "plain", "settings_from"]


def settings_from(cls: type[T], node: Any) -> T:
    """An instance of dataclass ``cls`` with ``node`` (a mapping or DictConfig) merged in.

    Unknown keys and wrongly typed values raise OmegaConf's validation errors, which
    name the key.
    """
    from omegaconf import OmegaConf

    base = OmegaConf.structured(cls)
    if node is not None:
        base = OmegaConf.merge(base, node)
    return cls(**OmegaConf.to_container(base, resolve=True))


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
    """``cfg`` as plain dicts and lists (interpolations resolved) when it is an OmegaConf node.

    Enum values become their names (plain data: a saved map holds no class to import).
    """
    from omegaconf import DictConfig, ListConfig, OmegaConf

    if isinstance(cfg, DictConfig | ListConfig):
        return OmegaConf.to_container(cfg, resolve=True, enum_to_str=True)
    return cfg
