"""The one place the map is wired together: renderer(k, h) -> [encoder] -> scene([encoder], k').

A map is three components whose sizes depend on each other (Sec. III-B, latent
rendering): the renderer decodes ``k`` feature channels (the front-end's ``feature_dim``)
from an ``h``-dim rendered latent, so the scene network must output the per-point
feature size the renderer asks for (``renderer.scene_feature_dim``: ``h`` for latent
rendering, ``k`` for naive rendering). A scene network that holds its own encoding (a
feature grid: ``SceneNetwork.takes_encoder`` False) is built without an encoder.
:func:`build_map` is used by the online system,
map loading, the benchmarks and the plug-in contracts alike; the functions at the end
state, in a tiny CPU form, the build-time keyword arguments each group receives (the
smoke test of every option, built-in or plug-in, builds it with them).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

from ffframework.interfaces import Encoder, Renderer, SceneNetwork
from ffframework.plugins.settings import config_value

__all__ = [
    "Builder",
    "MapModules",
    "build_map",
    "build_map_by_name",
    "label_head_kwargs",
    "latent_dim_of",
    "renderer_kwargs",
    "scene_kwargs",
    "scene_takes_encoder",
]

#: ``builder(group, node, runtime_kwargs) -> component``: how one component is built
#: (by default :func:`ffframework.plugins.registry.build` on the config node).
Builder = Callable[[str, Any, dict[str, Any]], Any]

#: Latent width when neither ``latent_dim`` nor the scene's settings say (the paper's h).
DEFAULT_LATENT_DIM = 256


@dataclass
class MapModules:
    """The built map: its renderer, the encoder (None for a scene with its own) and scene."""

    renderer: Renderer
    encoder: Encoder | None
    scene: SceneNetwork


def latent_dim_of(cfg: Any) -> int:
    """``h``: ``cfg.latent_dim``, else the scene's ``latent_dim``, else its ``hidden_dim``.

    A scene option whose latent is not its hidden width (a grid) states ``latent_dim`` in
    its settings; the iMAP MLP's latent is its last hidden activation (``hidden_dim``).
    256 (the paper's h) when none of them is set.
    """
    value = (
        config_value(cfg, "latent_dim")
        or config_value(cfg, "scene.latent_dim")
        or config_value(cfg, "scene.hidden_dim")
        or DEFAULT_LATENT_DIM
    )
    if not isinstance(value, int) or isinstance(value, bool) or value <= 0:
        raise ValueError(f"latent_dim must be a positive integer, got {value!r}")
    return int(value)


def _registry_builder(group: str, node: Any, kwargs: dict[str, Any]) -> Any:
    from ffframework.plugins import registry

    return registry.build(group, node, **kwargs)


def scene_takes_encoder(node: Any) -> bool:
    """Whether the scene option of ``node`` is built with an ``encoder=``.

    ``node`` is a scene config with a ``_target_``, an ``(option name, settings)`` pair
    (saved maps) or an option name; the implementation's ``takes_encoder`` decides (True
    when it cannot be found: the build then reports the problem).
    """
    from ffframework.plugins import registry

    target = None
    if isinstance(node, tuple) and node and isinstance(node[0], str):
        node = node[0]
    if isinstance(node, str):
        try:
            target = registry.get("scene", node).spec.target
        except registry.PluginError:
            return True
    else:
        target = config_value(node, "_target_")
    if not isinstance(target, str) or "." not in target:
        return True
    try:
        from hydra.utils import get_class

        return bool(getattr(get_class(target), "takes_encoder", True))
    except Exception:  # noqa: BLE001 - an unimportable target: the build names it
        return True


def build_map(
    cfg: Any,
    feature_dim: int,
    *,
    latent_dim: int | None = None,
    builder: Builder | None = None,
) -> MapModules:
    """Build renderer, encoder and scene network of a map, sized for each other.

    Args:
        cfg: Config with ``renderer``, ``encoder`` and ``scene`` entries (a run config,
            or what ``builder`` understands) and optionally ``latent_dim``.
        feature_dim: ``k``, the channels the renderer decodes (0: geometry only).
        latent_dim: ``h``; None takes :func:`latent_dim_of` ``(cfg)``.
        builder: How one component is built; default: the registry on the config node.

    Returns:
        The three modules (on the CPU; move them with ``.to(device)``).
    """
    build = builder or _registry_builder
    h = int(latent_dim) if latent_dim is not None else latent_dim_of(cfg)
    renderer = build(
        "renderer", cfg["renderer"], {"feature_dim": int(feature_dim), "latent_dim": h}
    )
    kwargs: dict[str, Any] = {"feature_dim": int(renderer.scene_feature_dim)}
    encoder = None
    if scene_takes_encoder(cfg["scene"]):
        encoder = build("encoder", cfg["encoder"], {})
        kwargs["encoder"] = encoder
    scene = build("scene", cfg["scene"], kwargs)
    return MapModules(renderer=renderer, encoder=encoder, scene=scene)


def build_map_by_name(
    feature_dim: int,
    latent_dim: int,
    *,
    renderer: str = "latent",
    encoder: str = "off_axis",
    scene: str = "imap_mlp",
    overrides: Mapping[str, Mapping[str, Any]] | None = None,
) -> MapModules:
    """:func:`build_map` from option names (benchmarks, tests): ``overrides[group]`` settings."""
    from ffframework.plugins import registry

    overrides = overrides or {}

    def by_name(group: str, name: str, kwargs: dict[str, Any]) -> Any:
        return registry.build_by_name(group, name, overrides.get(group), **kwargs)

    names = {"renderer": renderer, "encoder": encoder, "scene": scene}
    return build_map(names, feature_dim, latent_dim=latent_dim, builder=by_name)


# ---------------------------------------------------------------- build-time contracts


def scene_kwargs() -> dict[str, Any]:
    """A scene network is built with ``encoder=`` and ``feature_dim=`` (per-point feature size).

    A scene with ``takes_encoder`` False gets no ``encoder=`` (:func:`scene_takes_encoder`).
    """
    from ffframework.plugins.registry import build_by_name

    return {"encoder": build_by_name("encoder", "fourier", {"num_freqs": 2}), "feature_dim": 8}


def renderer_kwargs() -> dict[str, Any]:
    """A renderer is built with ``feature_dim=`` (k) and ``latent_dim=`` (h)."""
    return {"feature_dim": 8, "latent_dim": 16}


def label_head_kwargs() -> dict[str, Any]:
    """A label head is built with ``feature_dim=`` (k of the decoded features)."""
    return {"feature_dim": 8}
