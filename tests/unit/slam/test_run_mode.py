from types import SimpleNamespace

import pytest
from omegaconf import OmegaConf

from ffframework.cli.run import run_mode


def test_a_live_source_runs_in_real_time_unless_the_command_line_says_lockstep():
    cfg = OmegaConf.create({"mode": "lockstep"})
    assert run_mode(cfg, SimpleNamespace()) == "lockstep"
    assert run_mode(cfg, SimpleNamespace(live=True)) == "realtime"
    assert run_mode(OmegaConf.create({"mode": "realtime"}), SimpleNamespace()) == "realtime"
    with pytest.raises(ValueError, match="mode must be 'lockstep' or 'realtime'"):
        run_mode(OmegaConf.create({"mode": "fast"}), SimpleNamespace())


def test_mode_on_the_command_line_wins_for_a_live_source(monkeypatch):
    from ffframework.cli import run as app

    monkeypatch.setattr(app, "set_on_command_line", lambda key: key == "mode")
    cfg = OmegaConf.create({"mode": "lockstep"})
    assert run_mode(cfg, SimpleNamespace(live=True)) == "lockstep"
