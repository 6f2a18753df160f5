"""Which runs ``eval.methods`` makes and how their rows are named (the runs themselves stubbed)."""

from __future__ import annotations

import pytest

from ffframework.eval import methods as M
from ffframework.eval.clicks import SceneClicks
from ffframework.eval.runner import MethodRun


def _clicks() -> SceneClicks:
    return SceneClicks(clicks=[], source="test", problems=[], classes=["mug"])


def test_the_geometry_only_field_runs_without_features_and_colour(monkeypatch):
    calls = []

    def fake_run_fused(cfg, dataset, clicks, frames, heads, *, frontend, overrides=None, **kw):
        calls.append((tuple(heads), frontend, overrides))
        return {h: MethodRun({}, 0.0, {}) for h in heads}, None

    monkeypatch.setattr(M, "run_fused", fake_run_fused)
    cfg = {"eval": {"methods": ["ilabel", "no_features"], "frontends": ["random_projection"]}}
    runs = M.run_methods(cfg, [], _clicks(), None, scene="s", log=lambda _: None)
    assert list(runs) == ["ilabel", "no_features"]
    assert calls == [
        (("semantic_mlp",), None, M.ILABEL_OVERRIDES),
        (("semantic_mlp",), None, {"features": False}),
    ]
    with pytest.raises(ValueError, match="unknown"):
        M.run_methods({"eval": {"methods": ["nofeatures"]}}, [], _clicks(), None, scene="s")
