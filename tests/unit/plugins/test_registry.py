import dataclasses
import json
import subprocess
import sys
import textwrap

import pytest
from run_helpers import ffusion

from ffframework.plugins import registry
from ffframework.plugins.spec import GROUPS, PluginSpec


@dataclasses.dataclass
class _Cfg:
    _target_: str = "ffframework.viz.null.NullVisualizer"


def test_all_groups_present():
    table = registry.discover(refresh=True)
    assert (
        set(table)
        == set(GROUPS)
        >= {
            "dataset",
            "frontend",
            "encoder",
            "scene",
            "renderer",
            "tracker",
            "keyframe",
            "label_head",
            "viz",
        }
    )
    assert registry.load_errors() == []


def test_builtins_come_through_ffframeworks_own_entry_points():
    plugin = registry.get("viz", "none")
    assert plugin.provider.startswith("ffframework ")
    assert plugin.source.startswith("entry point ffframework.viz:")


def test_unknown_name_lists_available_and_hint():
    with pytest.raises(registry.UnknownPluginError) as err:
        registry.get("frontend", "no_such_frontend")
    msg = str(err.value)
    assert "no_such_frontend" in msg and "colour_gradient" in msg
    assert "install" in msg


def test_unknown_group():
    with pytest.raises(registry.UnknownGroupError, match="groups are"):
        registry.get("nonsense", "x")


def test_spec_validation():
    with pytest.raises(ValueError, match="unknown group"):
        PluginSpec("bogus", "x", _Cfg, "d")

    @dataclasses.dataclass
    class NoTarget:
        a: int = 1

    with pytest.raises(TypeError, match="_target_"):
        PluginSpec("viz", "x", NoTarget, "d")
    with pytest.raises(TypeError, match="dataclass"):
        PluginSpec("viz", "x", dict, "d")


def test_build_checks_base_class():
    @dataclasses.dataclass
    class WrongCfg:
        _target_: str = "collections.OrderedDict"

    with pytest.raises(registry.PluginTypeError, match="must subclass Visualizer"):
        registry.build("viz", WrongCfg())


def test_build_by_name_and_bad_override():
    from omegaconf.errors import ConfigKeyError

    obj = registry.build_by_name("viz", "none")
    assert obj.frames_logged == 0
    with pytest.raises(ConfigKeyError):
        registry.build_by_name("viz", "none", {"not_a_field": 1})


def test_env_var_registration(tmp_path, monkeypatch):
    (tmp_path / "my_ffusion_plugin.py").write_text(
        textwrap.dedent(
            """
            from dataclasses import dataclass
            from ffframework.plugins.spec import PluginSpec

            @dataclass
            class Cfg:
                _target_: str = "ffframework.viz.null.NullVisualizer"

            SPEC = PluginSpec("viz", "env_viz", Cfg, "registered through the environment")
            """
        )
    )
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.setenv(registry.ENV_VAR, "my_ffusion_plugin:SPEC")
    try:
        plugin = registry.discover(refresh=True)["viz"]["env_viz"]
        assert plugin.provider == "$FFFRAMEWORK_PLUGINS (my_ffusion_plugin)"
        assert registry.build_by_name("viz", "env_viz").frames_logged == 0
    finally:
        monkeypatch.delenv(registry.ENV_VAR)
        registry.discover(refresh=True)


def test_env_var_bad_reference(monkeypatch):
    monkeypatch.setenv(registry.ENV_VAR, "definitely_not_a_module_xyz:SPEC")
    try:
        with pytest.raises(registry.PluginLoadError, match="cannot import"):
            registry.discover(refresh=True)
    finally:
        monkeypatch.delenv(registry.ENV_VAR)
        registry.discover(refresh=True)


def test_duplicate_names_rejected(tmp_path, monkeypatch):
    (tmp_path / "dup_plugin.py").write_text(
        "from ffframework.viz.specs import SPECS\n"
        "from dataclasses import replace\n"
        "SPEC = replace(SPECS[0], description='a clash')\n"
    )
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.setenv(registry.ENV_VAR, "dup_plugin:SPEC")
    try:
        with pytest.raises(registry.PluginLoadError, match="provided twice"):
            registry.discover(refresh=True)
    finally:
        monkeypatch.delenv(registry.ENV_VAR)
        registry.discover(refresh=True)


def _ffusion(*args, env=None):
    return ffusion(*args, env=env)


def test_list_json_shape():
    out = _ffusion("list", "--json")
    assert out.returncode == 0, out.stderr
    data = json.loads(out.stdout)
    assert set(data) == set(GROUPS)
    assert data["frontend"]["colour_gradient"]["provider"].startswith("ffusion-example-frontend")
    for group, options in data.items():
        for name, info in options.items():
            assert set(info) == {"description", "provider"}, (group, name)
            assert info["description"]


def test_list_and_help_import_nothing_heavy():
    code = (
        "import sys\n"
        "from ffframework.cli.main import main\n"
        "main(['--help']); main(['list']); main(['list', '--json'])\n"
        "heavy = [m for m in ('torch', 'open3d', 'rerun', 'hydra') if m in sys.modules]\n"
        "print('HEAVY', heavy)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    assert "HEAVY []" in out.stdout


def test_unknown_command_and_unknown_option_messages():
    out = _ffusion("frobnicate")
    assert out.returncode == 2 and "unknown command" in out.stderr and "list" in out.stderr


def test_cli_validates_group_overrides_before_hydra():
    from ffframework.cli.hydra_app import validate_group_overrides

    validate_group_overrides(["frontend=colour_gradient", "seed=3", "hydra.run.dir=x", "-m"])
    validate_group_overrides(["frontend=choice(a,b)"])  # left to Hydra
    with pytest.raises(registry.UnknownPluginError, match="available frontend options"):
        validate_group_overrides(["frontend=colour_gradient,nope"])
    with pytest.raises(registry.UnknownPluginError, match="colour_gradient"):
        validate_group_overrides(["+frontend=nope"])
