"""Running a Hydra-driven subcommand: validation, ConfigStore wiring, ``hydra.main``."""

from __future__ import annotations

import functools
import importlib
import re
import sys
from collections.abc import Callable, Sequence
from typing import Any

from ffframework.cli.targets import load_target
from ffframework.config.compose import CONF_DIR, register_schemas
from ffframework.plugins import registry
from ffframework.plugins.spec import GROUPS

#: Hydra's YAML tree: ``ffframework/conf`` (a link to the repository's ``conf/`` in a
#: checkout, a copy inside an installed wheel).

_SIMPLE_VALUE = re.compile(r"^[A-Za-z0-9_\-]+(,[A-Za-z0-9_\-]+)*$")


def validate_group_overrides(overrides: Sequence[str]) -> None:
    """Fail early, with the list of available names, on ``group=unknown`` overrides.

    Only plain ``group=name`` and comma sweeps ``group=a,b`` are checked; Hydra
    reports anything more elaborate itself.

    Raises:
        registry.UnknownPluginError: An override names an option no plugin provides.
    """
    for ov in overrides:
        if ov.startswith("-") or "=" not in ov:
            continue
        key, value = ov.split("=", 1)
        key = key.lstrip("+~")
        if key not in GROUPS or not _SIMPLE_VALUE.match(value):
            continue
        for name in value.split(","):
            if name != "null":
                registry.get(key, name)


def one_line_errors(name: str, task: Callable[[Any], Any]) -> Callable[[Any], Any]:
    """``task`` with a bad map file reported as one line (``ffusion NAME: ...``), exit 1.

    A :class:`ffframework.mapfile.format.MapFormatError` (an unreadable, corrupt or
    crafted map) is the user's input, not a bug: no traceback.
    """

    @functools.wraps(task)
    def wrapped(cfg: Any) -> Any:
        try:
            return task(cfg)
        except Exception as exc:
            persistence = sys.modules.get("ffframework.mapfile.format")
            if persistence is not None and isinstance(exc, persistence.MapFormatError):
                raise SystemExit(f"ffusion {name}: {exc}") from exc
            raise

    return wrapped


def run_preflights(overrides: Sequence[str]) -> None:
    """Call the ``preflight`` of every option selected by a plain ``group=name`` override.

    Not when the command only prints (``--cfg``, ``--help``, ``--info``).
    """
    if any(a.split("=")[0] in ("--cfg", "-c", "--help", "-h", "--info", "-i") for a in overrides):
        return
    for ov in overrides:
        key, _, value = ov.partition("=")
        key = key.lstrip("+~")
        if ov.startswith("-") or key not in GROUPS or not _SIMPLE_VALUE.match(value):
            continue
        for opt in value.split(","):
            spec = registry.get(key, opt).spec if opt != "null" else None
            if spec is not None and spec.preflight:
                module, func = spec.preflight.split(":")
                getattr(importlib.import_module(module), func)(list(overrides))


def run_hydra_command(name: str, config_name: str, target: str, args: Sequence[str]) -> int:
    """Run ``ffusion NAME args...`` through ``hydra.main`` with primary config ``config_name``."""
    try:
        validate_group_overrides(args)
    except registry.PluginError as exc:
        print(f"ffusion {name}: {exc}", file=sys.stderr)
        return 2
    from ffframework.ui.launch import check_web_overrides

    try:  # before Hydra writes the overrides into the output directory
        check_web_overrides(args)
    except ValueError as exc:
        print(f"ffusion {name}: {exc}", file=sys.stderr)
        return 2
    try:  # options that need hardware check it before anything is written
        run_preflights(args)
    except Exception as exc:  # noqa: BLE001 - the option's own one-line message
        print(f"ffusion {name}: {exc}", file=sys.stderr)
        return 1
    import hydra

    register_schemas()
    task = one_line_errors(name, load_target(target))
    argv0 = sys.argv
    sys.argv = [f"ffusion {name}", *args]
    try:
        hydra.main(config_path=str(CONF_DIR), config_name=config_name, version_base="1.3")(task)()
    except SystemExit as exc:
        if isinstance(exc.code, str):  # a task's message for the user (e.g. a missing map=)
            print(exc.code, file=sys.stderr)
            return 1
        return int(exc.code or 0)
    finally:
        sys.argv = argv0
    return 0
