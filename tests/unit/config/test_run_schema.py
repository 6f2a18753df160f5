"""The typed run schema (``ffframework/config/run.py``) and the configs built on it."""

from __future__ import annotations

import dataclasses
import json
import subprocess
import sys

import pytest
from hydra.errors import ConfigCompositionException
from omegaconf import MISSING, OmegaConf
from omegaconf.errors import ConfigKeyError, ValidationError
from run_helpers import ffusion

from ffframework.config.compose import CONF_DIR, compose_config
from ffframework.config.run import (
    LABEL_WEB_KEYS,
    EvalRunConfig,
    MapperConfig,
    RunConfig,
    RunMode,
    WebConfig,
)

#: Keys ``conf/eval.yaml`` sets differently from the run on purpose.
EVAL_OWN = {"mode", "progress", "save_map", "clicks"}


@pytest.fixture(scope="module")
def run_cfg():
    return compose_config("run")


def _composition_error(overrides: list[str]) -> str:
    """The message (with its cause) of composing the run config with ``overrides``."""
    with pytest.raises(ConfigCompositionException) as info:
        compose_config("run", overrides)
    return f"{info.value}\n{info.value.__cause__}"


def _schema_defaults(cls: type) -> dict:
    """``{field: default}`` of a schema, MISSING (filled by the defaults list) left out."""
    node = OmegaConf.structured(cls)
    return {k: node[k] for k in node if not OmegaConf.is_missing(node, k)}


# ------------------------------------------------------------------ what it rejects


@pytest.mark.parametrize(
    ("override", "named"),
    [("mapper.iteratons=5", "iteratons"), ("web.prot=1", "prot"), ("nearr=0.2", "nearr")],
)
def test_a_misspelt_key_is_rejected_naming_it(override, named):
    message = _composition_error([override])
    assert named in message


def test_a_config_file_with_a_misspelt_key_or_a_wrong_type_is_rejected_by_the_schema():
    schema = OmegaConf.structured(RunConfig)
    with pytest.raises(ConfigKeyError, match="iteratons"):
        OmegaConf.merge(schema, {"mapper": {"iteratons": 5}})
    with pytest.raises(ValidationError, match="realtime.speed"):
        OmegaConf.merge(schema, {"realtime": {"speed": "fast"}})


@pytest.mark.parametrize(
    ("override", "named"),
    [
        ("near=abc", "near"),
        ("mapper.iterations=ten", "mapper.iterations"),
        ("web.port=x", "web.port"),
        ("save_map=maybe", "save_map"),
    ],
)
def test_a_value_of_the_wrong_type_is_rejected_naming_the_key(override, named):
    message = _composition_error([override])
    assert f"full_key: {named}" in message


@pytest.mark.parametrize(
    ("override", "choices"),
    [
        ("mode=lockstpe", "lockstep, realtime"),
        ("init_pose=ground_truth", "identity, gt"),
        ("ui=browser", "none, web"),
    ],
)
def test_an_enum_outside_its_choices_is_rejected_listing_them(override, choices):
    message = _composition_error([override])
    assert override.split("=")[1] in message and choices in message


def test_the_command_line_reports_a_bad_mode_in_one_clear_message():
    out = ffusion("run", "--cfg", "job", "mode=lockstpe")
    assert out.returncode != 0
    assert "Invalid value 'lockstpe', expected one of [lockstep, realtime]" in out.stderr
    assert "full_key: mode" in out.stderr


def test_valid_values_still_compose(run_cfg):
    cfg = compose_config("run", ["mode=realtime", "checkpoint.every_s=0.5", "ui=web"])
    assert cfg.mode == "realtime" and str(cfg.mode) == "realtime"
    assert cfg.checkpoint.every_s == 0.5 and cfg.ui == "web"


# ------------------------------------------------------------------ one place per default


def test_the_schema_has_every_top_level_key_of_the_run_config(run_cfg):
    fields = [f.name for f in dataclasses.fields(RunConfig)]
    assert list(run_cfg.keys()) == fields


def test_each_schema_default_is_what_the_composed_run_config_holds(run_cfg):
    defaults = _schema_defaults(RunConfig)
    assert defaults, "the schema holds no defaults"
    for key, value in defaults.items():
        held = run_cfg[key]
        if OmegaConf.is_config(value):
            assert OmegaConf.to_container(held) == OmegaConf.to_container(value), key
        else:
            assert held == value, key
    assert dataclasses.asdict(MapperConfig()) == OmegaConf.to_container(run_cfg.mapper)


def test_the_mapper_defaults_are_the_runs():
    cfg = MapperConfig()
    # the measured demo defaults (docs/benchmarks.md: fast tracker, short mapping rounds)
    assert cfg.iterations == 3 and cfg.bootstrap_iterations == 100 and cfg.feature_weight == 10.0


def test_mapper_config_is_reexported_by_the_mapper():
    from ffframework.slam import mapper, mapper_config

    assert mapper.MapperConfig is mapper_config.MapperConfig is MapperConfig


def test_run_yaml_restates_no_schema_default():
    data = OmegaConf.load(CONF_DIR / "run.yaml")
    schema_keys = set(_schema_defaults(RunConfig))
    assert not schema_keys & set(data.keys()), "run.yaml restates a default of RunConfig"


def test_every_schema_field_is_documented():
    for cls in (RunConfig, EvalRunConfig, WebConfig, MapperConfig):
        doc = cls.__doc__ or ""
        for f in dataclasses.fields(cls):
            if cls is EvalRunConfig and f.name != "eval":
                continue  # the inherited fields are documented in RunConfig
            assert f"    {f.name}:" in doc, f"{cls.__name__}.{f.name} has no doc"


def test_enum_values_serialise_as_plain_strings(run_cfg):
    plain = OmegaConf.to_container(run_cfg, resolve=True)
    assert json.loads(json.dumps(plain))["mode"] == "lockstep"
    assert isinstance(run_cfg.mode, RunMode) and f"{run_cfg.init_pose}" == "identity"


def test_composing_imports_no_torch():
    code = (
        "import sys\n"
        "from ffframework.config.compose import compose_config\n"
        "compose_config('run'); compose_config('eval')\n"
        "print('TORCH', 'torch' in sys.modules)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    assert "TORCH False" in out.stdout


# ------------------------------------------------------------------ configs built on it


def test_eval_holds_the_runs_values_but_its_own(run_cfg):
    ev = compose_config("eval")
    assert list(ev.keys()) == [f.name for f in dataclasses.fields(EvalRunConfig)]
    for key in run_cfg:
        if key not in EVAL_OWN:
            assert OmegaConf.to_container(OmegaConf.create({"v": ev[key]})) == (
                OmegaConf.to_container(OmegaConf.create({"v": run_cfg[key]}))
            ), key
    assert ev.progress is True and ev.save_map is False and ev.clicks is None


def test_eval_rejects_a_misspelt_run_key():
    with pytest.raises(ConfigCompositionException):
        compose_config("eval", ["mapper.iteratons=5"])


def test_label_and_export_share_mesh_and_points():
    label = compose_config("label", ["map=x"])
    export = compose_config("export", ["map=x"])
    assert label.mesh == export.mesh and label.points == export.points
    for name in ("label.yaml", "export.yaml"):
        own = OmegaConf.load(CONF_DIR / name)
        assert "mesh" not in own and "points" not in own, f"{name} copies a shared block"
        assert {"shared/mesh", "shared/points"} <= set(own.defaults)


def test_the_shared_blocks_are_the_export_settings_defaults():
    from ffframework.viz.export import MeshSettings, PointSettings

    export = compose_config("export", ["map=x"])
    assert OmegaConf.to_container(export.mesh) == dataclasses.asdict(MeshSettings())
    assert OmegaConf.to_container(export.points) == dataclasses.asdict(PointSettings())


def test_label_web_shares_the_runs_server_settings(run_cfg):
    label = compose_config("label", ["map=x"])
    for key in LABEL_WEB_KEYS:
        assert label.web[key] == run_cfg.web[key], key
    assert label.web.keep_open_s == -1  # label's own: serve until Ctrl-C
    assert set(label.web) == {*LABEL_WEB_KEYS, "keep_open_s"}


def test_a_web_token_in_the_config_is_still_no_key_of_the_schema():
    with pytest.raises(ConfigKeyError, match="token"):
        OmegaConf.merge(OmegaConf.structured(RunConfig), {"web": {"token": "secret"}})


# ------------------------------------------------------------------ renderer options


def test_the_renderer_options_take_one_set_of_defaults():
    from ffframework.renderers.specs import (
        LatentRendererConfig,
        NaiveRendererConfig,
        RendererConfig,
    )

    shared = {k: v for k, v in dataclasses.asdict(RendererConfig()).items() if k != "_target_"}
    for cls in (LatentRendererConfig, NaiveRendererConfig):
        own = dataclasses.asdict(cls())
        assert own.pop("_target_") not in ("", MISSING)
        assert own == shared
        assert [f.name for f in dataclasses.fields(cls)][0] == "_target_"


def test_the_paper_preset_restores_the_published_configuration(run_cfg):
    paper = compose_config("run", ["preset=paper"])
    assert paper.scene.hidden_dim == 256 and run_cfg.scene.hidden_dim == 128
    assert (paper.renderer.n_coarse, paper.renderer.n_fine) == (32, 12)
    assert paper.renderer.sampling == "hierarchical"
    assert paper.tracker._target_.endswith("ImapTracker")
    assert paper.encoder._target_.endswith("OffAxisEncoder")
    assert (paper.encoder.tessellation, paper.encoder.num_freqs) == (2, 10)
    assert paper.features_every == 1
    assert (paper.segmentation.readout, paper.segmentation.holes) == ("full", "map")
    # a command-line value still wins over the preset, and eval takes it too
    assert compose_config("run", ["preset=paper", "scene.hidden_dim=64"]).scene.hidden_dim == 64
    assert compose_config("eval", ["preset=paper"]).scene.hidden_dim == 256
    with pytest.raises(ConfigCompositionException):
        compose_config("run", ["preset=fastest"])


def test_eval_keeps_every_key_a_preset_sets(run_cfg):
    """``ffusion eval preset=NAME`` applies the preset's run-level keys, not only components."""
    paper = compose_config("eval", ["preset=paper"])
    assert (paper.segmentation.readout, paper.segmentation.holes) == ("full", "map")
    cpu = compose_config("eval", ["experiment=coverage", "preset=cpu_eval"])
    assert cpu.tracker._target_.endswith("ImapTracker") and cpu.keyframe.n == 4
    assert (cpu.tracker.n_coarse, cpu.tracker.n_fine, cpu.tracker.iterations) == (16, 8, 30)
    assert (cpu.mapper.iterations, cpu.mapper.window, cpu.mapper.bootstrap_iterations) == (
        10,
        4,
        300,
    )
    assert (cpu.mapper.feature_rays_per_frame, cpu.threads) == (50, 1)
    # the experiment's and the command line's values still come after the preset's
    assert cpu.eval.name == "coverage"
    assert compose_config("eval", ["preset=cpu_eval", "threads=2"]).threads == 2
    # without a preset, eval takes the run's values
    plain = compose_config("eval", [])
    assert plain.mapper.iterations == run_cfg.mapper.iterations and plain.threads is None


def test_the_fast_preset_shrinks_the_map_and_keeps_the_rest(run_cfg):
    fast = compose_config("run", ["preset=fast"])
    assert fast.scene.hidden_dim == 64 and fast.encoder._target_.endswith("FourierEncoder")
    assert (fast.mapper.iterations, fast.mapper.window) == (5, 3)
    assert (fast.mapper.rays_per_frame, fast.mapper.feature_rays_per_frame) == (100, 50)
    # what the preset does not name stays at the defaults of conf/run.yaml
    assert fast.tracker._target_ == run_cfg.tracker._target_
    assert fast.renderer.n_coarse == run_cfg.renderer.n_coarse
    assert fast.segmentation.readout == run_cfg.segmentation.readout
