"""`ffusion synth` writes a scene that both `dataset=synthetic` and `dataset=threedmatch` read."""

import json

import pytest
import torch
from run_helpers import ffusion

from ffframework.config.compose import compose_config
from ffframework.plugins import registry

TINY = ["width=128", "height=96", "frames=3", "instances=1", "supersample=1", "seed=2"]


def _ffusion(*args, cwd):
    return ffusion("synth", *args, cwd=cwd, timeout=300)


def _build(group_option: str, overrides: dict):
    """Build the dataset of the run config with `dataset=<option>`, as `ffusion run` does."""
    cfg = compose_config(
        "run",
        [f"dataset={group_option}"] + [f"dataset.{k}={v}" for k, v in overrides.items()],
    )
    return registry.build("dataset", cfg.dataset)


def test_synth_out_dir_read_by_both_readers(tmp_path):
    out = tmp_path / "scene"
    res = _ffusion(
        *TINY,
        "trajectory=explore",
        "instances=2",
        f"out={out}",
        f"hydra.run.dir={tmp_path / 'run'}",
        cwd=tmp_path,
    )
    assert res.returncode == 0, res.stderr[-2000:]
    assert str(out) in res.stdout
    meta = json.loads((out / "scene.json").read_text())
    assert meta["params"]["trajectory"] == "explore" and meta["params"]["seed"] == 2
    syn = _build("synthetic", {"path": str(out)})
    tdm = _build("threedmatch", {"path": str(out)})
    assert type(syn).__name__ == "SyntheticDataset" and type(tdm).__name__ == "ThreeDMatchDataset"
    assert len(syn) == len(tdm) == 3
    for i in range(3):
        a, b = syn[i], tdm[i]
        assert (
            torch.equal(a.rgb, b.rgb)
            and torch.equal(a.depth, b.depth)
            and torch.equal(a.pose_gt, b.pose_gt)
        )
        assert a.labels is not None and "instance" in a.extras and b.labels is None


def test_synth_defaults_to_the_run_dir(tmp_path):
    run = tmp_path / "outputs" / "synth-run"
    res = _ffusion(*TINY, f"hydra.run.dir={run}", cwd=tmp_path)
    assert res.returncode == 0, res.stderr[-2000:]
    assert (run / "scene.json").is_file() and (run / "frame-000002.color.png").is_file()
    assert (run / ".hydra" / "config.yaml").is_file()
    # a second run into the same folder refuses to mix two scenes
    res = _ffusion(*TINY, f"out={run}", f"hydra.run.dir={tmp_path / 'other'}", cwd=tmp_path)
    assert res.returncode != 0 and "already holds a scene" in res.stderr


def test_unknown_parameter_is_rejected(tmp_path):
    res = _ffusion("colours=3", f"hydra.run.dir={tmp_path / 'r'}", cwd=tmp_path)
    assert res.returncode != 0 and "colours" in res.stderr


@pytest.mark.parametrize("bad", ["trajectory=spiral", "lights=5", "trajectory=explore"])
def test_bad_values_fail_before_rendering(tmp_path, bad):
    res = _ffusion(*TINY, bad, f"hydra.run.dir={tmp_path / 'r'}", cwd=tmp_path)
    assert res.returncode != 0 and bad.split("=")[1] in res.stderr


def test_dataset_synthetic_without_path_uses_the_cache(tmp_path, monkeypatch):
    monkeypatch.setenv("FFUSION_CACHE", str(tmp_path / "cache"))
    gen = {
        "generator.width": 96,
        "generator.height": 72,
        "generator.frames": 2,
        "generator.instances": 2,
        "generator.trajectory": "explore",
        "generator.seed": 4,
    }
    ds = _build("synthetic", gen)
    assert ds.root.parent == tmp_path / "cache" / "scenes"
    meta = json.loads((ds.root / "scene.json").read_text())
    assert meta["params"]["trajectory"] == "explore" and meta["params"]["seed"] == 4
    assert len(ds) == 2 and ds[1].labels is not None
    assert _build("synthetic", gen).root == ds.root  # the same parameters reuse the scene
