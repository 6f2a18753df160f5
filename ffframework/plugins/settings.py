"""Settings dataclasses filled from a config node (defaults first, the node merged on top)."""

from __future__ import annotations

from typing import Any, TypeVar

T = TypeVar("T")

__all__ = ["settings_from"]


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
