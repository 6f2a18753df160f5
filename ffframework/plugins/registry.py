"""Plugin discovery (entry points and an environment variable) and the builder.

Discovery is explicit: nothing registers by import side effect. Every option,
built-in or third-party, is found through an entry point in group
``ffframework.<group>`` whose value is a :class:`~ffframework.plugins.spec.PluginSpec`
or a list of them. Code that is not installed can register through the
environment variable ``FFFRAMEWORK_PLUGINS``: a comma-separated list of
``module:attribute`` references importable from ``sys.path``/``PYTHONPATH``.

This module imports no torch; :func:`build` imports the implementation lazily.
"""

from __future__ import annotations

import dataclasses
import importlib
import importlib.metadata as metadata
import os
import warnings
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from typing import Any

from ffframework.plugins.spec import GROUPS, PluginSpec

ENV_VAR = "FFFRAMEWORK_PLUGINS"
ENTRY_POINT_PREFIX = "ffframework."

#: Implementations that moved, ``{old _target_: new _target_}``. Configs, sweeps and saved
#: maps written before a move name the old path; :func:`build` builds the class at the new
#: one (with a ``FutureWarning``), :func:`options_with_target` finds its option and
#: :func:`check_config_fields` accepts the old name as the option's own. The old modules
#: are gone: only this table knows the names, and each new one is a registered option's.
MOVED_TARGETS: dict[str, str] = {
    "ffframework.slam.tracker.ImapTracker": "ffframework.trackers.imap.ImapTracker",
    "ffframework.slam.odometry.RgbdOdometryTracker": (
        "ffframework.trackers.odometry.RgbdOdometryTracker"
    ),
    "ffframework.slam.odometry.HybridTracker": "ffframework.trackers.odometry.HybridTracker",
}


def current_target(target: Any) -> Any:
    """Where the implementation ``target`` names lives now (:data:`MOVED_TARGETS`).

    Anything but a moved name (another string, or not a string at all) is returned as is.
    """
    return MOVED_TARGETS.get(target, target) if isinstance(target, str) else target


class PluginError(Exception):
    """Base class of registry errors."""


class UnknownGroupError(PluginError, KeyError):
    """A config group that does not exist."""

    def __str__(self) -> str:  # KeyError quotes its message otherwise
        return str(self.args[0])


class UnknownPluginError(PluginError, KeyError):
    """An option name that no installed or registered plugin provides."""

    def __str__(self) -> str:
        return str(self.args[0])


class PluginLoadError(PluginError):
    """An entry point or environment reference that could not be loaded."""


class PluginTypeError(PluginError, TypeError):
    """A built object that is not an instance of its group's base class."""


@dataclass(frozen=True)
class RegisteredPlugin:
    """A spec together with where it came from.

    Attributes:
        spec: The plugin spec.
        provider: Distribution name and version (``"ffframework 0.1.0"``), or
            ``"$FFFRAMEWORK_PLUGINS (module)"`` for environment registrations.
        source: The entry point or environment reference that exported it.
    """

    spec: PluginSpec
    provider: str
    source: str


_CACHE: dict[str, dict[str, RegisteredPlugin]] | None = None
_LOAD_ERRORS: list[str] = []


def _as_specs(obj: Any, source: str) -> list[PluginSpec]:
    if isinstance(obj, PluginSpec):
        return [obj]
    if isinstance(obj, Iterable) and not isinstance(obj, str | bytes | Mapping):
        specs = list(obj)
        bad = [s for s in specs if not isinstance(s, PluginSpec)]
        if not bad:
            return specs
    raise PluginLoadError(f"{source} must export a PluginSpec or a list of them, got {type(obj)!r}")


def _iter_entry_points() -> Iterable[tuple[str, metadata.EntryPoint]]:
    eps = metadata.entry_points()
    for group in GROUPS:
        for ep in eps.select(group=ENTRY_POINT_PREFIX + group):
            yield group, ep


def _load_reference(ref: str) -> Any:
    if ":" not in ref:
        raise PluginLoadError(f"{ENV_VAR} entry {ref!r} must look like 'module:attribute'")
    module_name, attr = ref.split(":", 1)
    try:
        module = importlib.import_module(module_name)
    except Exception as exc:  # noqa: BLE001 - reported with context
        raise PluginLoadError(
            f"{ENV_VAR} entry {ref!r}: cannot import {module_name!r}: {exc}"
        ) from exc
    try:
        return getattr(module, attr)
    except AttributeError as exc:
        raise PluginLoadError(f"{ENV_VAR} entry {ref!r}: {module_name} has no {attr!r}") from exc


def _add(
    table: dict[str, dict[str, RegisteredPlugin]], spec: PluginSpec, provider: str, source: str
) -> None:
    existing = table[spec.group].get(spec.name)
    if existing is not None and existing.spec is not spec:
        raise PluginLoadError(
            f"option {spec.group}={spec.name} is provided twice: by {existing.provider} "
            f"({existing.source}) and by {provider} ({source}); uninstall or rename one"
        )
    table[spec.group][spec.name] = RegisteredPlugin(spec, provider, source)


def discover(refresh: bool = False) -> dict[str, dict[str, RegisteredPlugin]]:
    """Find every plugin of every group.

    Args:
        refresh: Re-read entry points and the environment variable instead of
            using the cached result.

    Returns:
        ``{group: {name: RegisteredPlugin}}`` for all groups in :data:`GROUPS`,
        names sorted.

    Raises:
        PluginLoadError: Two plugins claim the same group and name.
    """
    global _CACHE
    if _CACHE is not None and not refresh:
        return _CACHE
    _LOAD_ERRORS.clear()
    table: dict[str, dict[str, RegisteredPlugin]] = {g: {} for g in GROUPS}
    for group, ep in _iter_entry_points():
        dist = getattr(ep, "dist", None)
        provider = f"{dist.name} {dist.version}" if dist is not None else "unknown distribution"
        source = f"entry point {ep.group}:{ep.name} = {ep.value}"
        try:
            specs = _as_specs(ep.load(), source)
        except Exception as exc:  # noqa: BLE001 - a broken plugin must not hide the others
            msg = f"could not load {source} from {provider}: {exc}"
            _LOAD_ERRORS.append(msg)
            warnings.warn(msg, RuntimeWarning, stacklevel=2)
            continue
        for spec in specs:
            if spec.group != group:
                msg = f"{source} exports {spec.group}/{spec.name} under group {group!r}"
                _LOAD_ERRORS.append(msg)
                warnings.warn(msg, RuntimeWarning, stacklevel=2)
                continue
            _add(table, spec, provider, source)
    for ref in filter(None, (r.strip() for r in os.environ.get(ENV_VAR, "").split(","))):
        specs = _as_specs(_load_reference(ref), f"{ENV_VAR} entry {ref!r}")
        for spec in specs:
            _add(table, spec, f"${ENV_VAR} ({ref.split(':')[0]})", f"{ENV_VAR}={ref}")
    _CACHE = {g: dict(sorted(opts.items())) for g, opts in table.items()}
    return _CACHE


def load_errors() -> list[str]:
    """Messages for entry points that failed to load during the last discovery."""
    return list(_LOAD_ERRORS)


def available(group: str) -> list[str]:
    """Sorted option names of a group."""
    return list(_group_table(group))


def _group_table(group: str) -> dict[str, RegisteredPlugin]:
    if group not in GROUPS:
        raise UnknownGroupError(f"unknown config group {group!r}; groups are: {', '.join(GROUPS)}")
    return discover()[group]


def get(group: str, name: str) -> RegisteredPlugin:
    """Look up one option.

    Raises:
        UnknownGroupError: ``group`` is not a config group.
        UnknownPluginError: No plugin provides ``name``; the message lists the
            available names and how to refresh entry points.
    """
    table = _group_table(group)
    if name not in table:
        names = ", ".join(table) or "(none)"
        raise UnknownPluginError(
            f"unknown {group} {name!r}; available {group} options: {names}. "
            f"If it comes from a plugin package, (re)install that package so its entry points "
            f"are registered (pip install -e PATH), or add it to ${ENV_VAR}."
        )
    return table[name]


def register_configstore() -> None:
    """Store every option's structured config in Hydra's ConfigStore (``group/name``)."""
    from hydra.core.config_store import ConfigStore

    cs = ConfigStore.instance()
    for group, options in discover().items():
        for name, plugin in options.items():
            cs.store(group=group, name=name, node=plugin.spec.config, provider=plugin.provider)


def base_class(group: str) -> type:
    """Import and return the base class every option of ``group`` must subclass."""
    if group not in GROUPS:
        raise UnknownGroupError(f"unknown config group {group!r}; groups are: {', '.join(GROUPS)}")
    module_name, cls_name = GROUPS[group].base.split(":")
    return getattr(importlib.import_module(module_name), cls_name)


def config_for(group: str, name: str, overrides: Mapping[str, Any] | None = None) -> Any:
    """A structured ``DictConfig`` for ``group/name`` with ``overrides`` merged in.

    Raises:
        UnknownPluginError: ``name`` is not an option of ``group``.
        omegaconf.errors.ConfigKeyError: An override names a field the config lacks.
    """
    from omegaconf import OmegaConf

    spec = get(group, name).spec
    cfg = OmegaConf.structured(spec.config)
    if overrides:
        cfg = OmegaConf.merge(cfg, OmegaConf.create(dict(overrides)))
    return cfg


def build(group: str, cfg: Any, **runtime_kwargs: Any) -> Any:
    """Build a component: the one place where configs become objects.

    Args:
        group: Config group of the component.
        cfg: The option's config (``DictConfig``, dict or dataclass instance) with a ``_target_``.
        **runtime_kwargs: Objects the system passes at build time (e.g. ``encoder=``).

    Returns:
        The built object, checked against the group's base class.

    Raises:
        PluginTypeError: The object is not an instance of the group's base class.
    """
    from hydra.utils import instantiate
    from omegaconf import DictConfig, OmegaConf

    if dataclasses.is_dataclass(cfg) and not isinstance(cfg, type):
        cfg = OmegaConf.structured(cfg)
    elif isinstance(cfg, Mapping) and not isinstance(cfg, DictConfig):
        cfg = OmegaConf.create(dict(cfg))
    target = cfg.get("_target_") if isinstance(cfg, DictConfig) else None
    if not target:
        raise PluginError(f"{group} config has no _target_: {cfg}")
    cfg = _with_current_targets(group, cfg)
    obj = instantiate(cfg, _convert_="object", **runtime_kwargs)
    base = base_class(group)
    if not isinstance(obj, base):
        raise PluginTypeError(
            f"{group} option built from {target!r} is a {type(obj).__module__}."
            f"{type(obj).__qualname__}, not a {base.__module__}.{base.__qualname__}; "
            f"a {group} plugin must subclass {base.__qualname__}"
        )
    return obj


def _moved_targets(node: Any) -> list[tuple[Any, str]]:
    """``(config node, old target)`` of every ``_target_`` in ``node`` naming a moved class.

    Walks the config tree without resolving interpolations (nested components, such as
    the ``hybrid`` tracker's ``odometry``, carry ``_target_`` keys of their own).
    """
    from omegaconf import DictConfig, ListConfig

    if isinstance(node, ListConfig):
        children = [node._get_node(i) for i in range(len(node))]
    elif isinstance(node, DictConfig) and not node._is_none() and not node._is_missing():
        children = [node._get_node(k) for k in node.keys() if k != "_target_"]
    else:
        return []
    found: list[tuple[Any, str]] = []
    if isinstance(node, DictConfig) and "_target_" in node:
        target = node._get_node("_target_")
        value = None if target._is_interpolation() else target._value()
        if isinstance(value, str) and value in MOVED_TARGETS:
            found.append((node, value))
    for child in children:
        if isinstance(child, DictConfig | ListConfig) and not child._is_interpolation():
            found.extend(_moved_targets(child))
    return found


def _with_current_targets(group: str, cfg: Any) -> Any:
    """``cfg``, or a copy whose moved ``_target_`` values name the classes' new places.

    Warns (``FutureWarning``) for each old name: the config still builds, but should be
    updated. The caller's config is never changed.
    """
    import copy

    from omegaconf import read_write

    if not _moved_targets(cfg):
        return cfg
    fresh = copy.deepcopy(cfg)
    fresh._set_parent(cfg._get_parent())  # interpolations resolve as in the original
    with read_write(fresh):
        for node, old in _moved_targets(fresh):
            node["_target_"] = MOVED_TARGETS[old]
            warnings.warn(
                f"{group} config: _target_ {old!r} has moved to {MOVED_TARGETS[old]!r}; it "
                "still builds, but update the config (or select the option by name)",
                FutureWarning,
                stacklevel=3,
            )
    return fresh


def build_by_name(
    group: str, name: str, overrides: Mapping[str, Any] | None = None, **runtime_kwargs: Any
) -> Any:
    """Build ``group/name`` from its default config plus ``overrides``."""
    return build(group, config_for(group, name, overrides), **runtime_kwargs)


# ---------------------------------------------------------------------- data-only configs


class PluginConfigError(PluginError, ValueError):
    """Option settings from untrusted data (e.g. a saved map) that do not fit the option."""


#: Keys Hydra gives a meaning of its own; never accepted from data.
_HYDRA_KEYS = frozenset({"_target_", "_args_", "_recursive_", "_convert_", "_partial_"})


def _type_name(tp: Any) -> str:
    return getattr(tp, "__name__", None) or str(tp).replace("typing.", "")


def _check_value(value: Any, tp: Any, where: str) -> None:
    """Raise :class:`PluginConfigError` unless ``value`` is plain data of type ``tp``."""
    import types
    import typing

    if tp is Any or tp is object:
        _check_plain(value, where)
        return
    origin = typing.get_origin(tp)
    args = typing.get_args(tp)
    if origin is typing.Union or (hasattr(types, "UnionType") and origin is types.UnionType):
        for alt in args:
            try:
                _check_value(value, alt, where)
                return
            except PluginConfigError:
                continue
        raise PluginConfigError(
            f"{where}: expected {_type_name(tp)}, got {type(value).__name__} {value!r:.60}"
        )
    if tp is type(None):
        if value is not None:
            raise PluginConfigError(f"{where}: expected None, got {type(value).__name__}")
        return
    if origin is typing.Literal:
        if value not in args:
            raise PluginConfigError(f"{where}: expected one of {list(args)}, got {value!r:.60}")
        return
    if dataclasses.is_dataclass(tp) and isinstance(tp, type):
        if not isinstance(value, Mapping):
            raise PluginConfigError(f"{where}: expected a mapping, got {type(value).__name__}")
        check_config_fields(tp, value, where)
        return
    if origin in (list, tuple) or tp in (list, tuple):
        if not isinstance(value, list | tuple):
            raise PluginConfigError(f"{where}: expected a list, got {type(value).__name__}")
        if origin is tuple and args and args[-1] is not Ellipsis:
            if len(args) != len(value):
                raise PluginConfigError(f"{where}: expected {len(args)} items, got {len(value)}")
            for i, (v, a) in enumerate(zip(value, args, strict=True)):
                _check_value(v, a, f"{where}[{i}]")
            return
        item = args[0] if args else Any
        for i, v in enumerate(value):
            _check_value(v, item, f"{where}[{i}]")
        return
    if origin is dict or tp is dict:
        if not isinstance(value, Mapping):
            raise PluginConfigError(f"{where}: expected a mapping, got {type(value).__name__}")
        ktp, vtp = args if len(args) == 2 else (Any, Any)
        for k, v in value.items():
            _check_value(k, ktp, f"{where} key")
            _check_value(v, vtp, f"{where}.{k}")
        return
    if tp is bool:
        ok = isinstance(value, bool)
    elif tp is int:
        ok = isinstance(value, int) and not isinstance(value, bool)
    elif tp is float:
        ok = isinstance(value, int | float) and not isinstance(value, bool)
    elif tp is str:
        ok = isinstance(value, str)
    elif isinstance(tp, type) and issubclass(tp, str):  # str enums
        ok = isinstance(value, str) and value in {getattr(m, "value", m) for m in tp}
    else:
        raise PluginConfigError(f"{where}: fields of type {_type_name(tp)} cannot come from data")
    if not ok:
        raise PluginConfigError(
            f"{where}: expected {_type_name(tp)}, got {type(value).__name__} {value!r:.60}"
        )
    if isinstance(value, str) and "${" in value:
        raise PluginConfigError(f"{where}: interpolations ('${{...}}') are not accepted in data")


def _check_plain(value: Any, where: str) -> None:
    """Accept only JSON-like data without Hydra's special keys or interpolations."""
    if value is None or isinstance(value, bool | int | float):
        return
    if isinstance(value, str):
        if "${" in value:
            raise PluginConfigError(f"{where}: interpolations ('${{...}}') are not accepted")
        return
    if isinstance(value, list | tuple):
        for i, v in enumerate(value):
            _check_plain(v, f"{where}[{i}]")
        return
    if isinstance(value, Mapping):
        for k, v in value.items():
            if not isinstance(k, str) or k in _HYDRA_KEYS:
                raise PluginConfigError(f"{where}: key {k!r} is not accepted in data")
            _check_plain(v, f"{where}.{k}")
        return
    raise PluginConfigError(f"{where}: a {type(value).__name__} is not plain data")


def check_config_fields(config_cls: type, values: Mapping[str, Any], where: str) -> None:
    """Check that ``values`` are settings of the structured config ``config_cls``.

    Every key must be a field of the dataclass and every value must have the field's
    type (plain data only: numbers, strings, booleans, None, lists, mappings). Hydra's
    special keys (``_target_``, ``_args_``, ...) are refused, except a ``_target_``
    equal to the dataclass's own (or its name before it moved: :data:`MOVED_TARGETS`).

    Raises:
        PluginConfigError: An unknown key, a wrong type, or a foreign ``_target_``.
    """
    import typing

    if not isinstance(values, Mapping):
        raise PluginConfigError(f"{where}: expected a mapping, got {type(values).__name__}")
    hints = typing.get_type_hints(config_cls)
    names = {f.name for f in dataclasses.fields(config_cls)}
    own_target = getattr(config_cls, "_target_", None)
    for key, value in values.items():
        if key == "_target_":
            if current_target(value) != own_target:
                raise PluginConfigError(
                    f"{where}: _target_ {value!r} is not the option's own ({own_target!r})"
                )
            continue
        if not isinstance(key, str) or key in _HYDRA_KEYS or key not in names:
            known = ", ".join(sorted(n for n in names if n != "_target_"))
            raise PluginConfigError(f"{where}: unknown setting {key!r} (known: {known})")
        _check_value(value, hints.get(key, Any), f"{where}.{key}")


def options_with_target(group: str, target: str) -> list[str]:
    """Names of the options of ``group`` whose implementation is ``target`` (sorted).

    A ``target`` that moved (:data:`MOVED_TARGETS`) finds the options of its new place.
    """
    target = current_target(target)
    return [n for n, p in _group_table(group).items() if p.spec.target == target]


def build_from_data(group: str, name: str, values: Mapping[str, Any], **runtime_kwargs: Any) -> Any:
    """Build the registered option ``group/name`` with settings read from untrusted data.

    Unlike :func:`build`, what runs is decided by the registry only: the option is
    looked up by name, ``values`` are checked against its structured config
    (:func:`check_config_fields`) and the ``_target_`` is the registered one.

    Raises:
        UnknownPluginError: No such option.
        PluginConfigError: ``values`` do not fit the option's config.
        PluginTypeError: The built object is not an instance of the group's base class.
    """
    spec = get(group, name).spec
    where = f"{group}={name}"
    check_config_fields(spec.config, values, where)
    clean = {k: v for k, v in values.items() if k != "_target_"}
    try:
        cfg = config_for(group, name, clean)
    except Exception as exc:  # noqa: BLE001 - OmegaConf validation errors, reported as data errors
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise PluginConfigError(f"{where}: {first}") from exc
    if cfg.get("_target_") != spec.target:
        raise PluginConfigError(f"{where}: the config's _target_ is not the registered one")
    return build(group, cfg, **runtime_kwargs)
