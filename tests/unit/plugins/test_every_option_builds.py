"""Every option of every group (built-ins and installed plugins) composes and builds on CPU."""

import importlib

import pytest

from ffframework.assembly import scene_takes_encoder
from ffframework.plugins import registry
from ffframework.plugins.spec import GROUPS

OPTIONS = [(g, n) for g, opts in registry.discover(refresh=True).items() for n in opts]


def _runtime_kwargs(group: str) -> dict:
    ref = GROUPS[group].runtime_kwargs
    if ref is None:
        return {}
    module, func = ref.split(":")
    return getattr(importlib.import_module(module), func)()


@pytest.mark.parametrize(("group", "name"), OPTIONS, ids=[f"{g}={n}" for g, n in OPTIONS])
def test_option_composes_and_builds(group, name, tmp_path):
    from hydra import compose, initialize_config_dir
    from hydra.core.global_hydra import GlobalHydra

    spec = registry.get(group, name).spec
    overrides = dict(spec.smoke_overrides)
    if spec.smoke_factory:
        module, func = spec.smoke_factory.split(":")
        overrides.update(getattr(importlib.import_module(module), func)(tmp_path))

    # compose through Hydra's ConfigStore exactly as the CLI does
    registry.register_configstore()
    GlobalHydra.instance().clear()
    with initialize_config_dir(config_dir=str(tmp_path), version_base="1.3"):
        cfg = compose(
            config_name=None,
            overrides=[f"+{group}={name}"]
            + [f"{group}.{k}={_fmt(v)}" for k, v in overrides.items()],
        )
    GlobalHydra.instance().clear()
    kwargs = _runtime_kwargs(group)
    if group == "scene" and not scene_takes_encoder(cfg[group]):
        kwargs.pop("encoder")  # a scene with its own encoding (a grid) is built without one
    obj = registry.build(group, cfg[group], **kwargs)
    assert isinstance(obj, registry.base_class(group))


def _fmt(v) -> str:
    if v is None:
        return "null"
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, list | tuple):
        return "[" + ",".join(_fmt(x) for x in v) + "]"
    if isinstance(v, str):
        return "'" + v.replace("'", "\\'") + "'"
    return str(v)


def test_every_group_has_an_option():
    table = registry.discover()
    empty = [g for g, opts in table.items() if not opts]
    assert not empty, f"groups without options: {empty}"
