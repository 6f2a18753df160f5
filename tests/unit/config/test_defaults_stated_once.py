"""Each default is stated once: every library default equals its schema's default.

A component's defaults live in its config (``specs.py``, ``*_config.py``); the library
functions and classes read them, and the run schema composes them. These tests compare
the two sides, so a default restated by hand and later changed on one side fails here.
"""

from __future__ import annotations

import dataclasses
import importlib
import inspect
from collections import defaultdict
from typing import Any

import pytest

from ffframework.config import run as run_schema
from ffframework.eval.runner import readout_settings
from ffframework.labels import segment
from ffframework.labels.segment_config import SEGMENT_DEFAULTS
from ffframework.plugins import registry
from ffframework.renderers import readout
from ffframework.renderers.readout_config import READOUT_DEFAULTS


def _plain(value: Any) -> Any:
    """Lists as tuples, enums as their strings: how a default compares with its schema's."""
    if isinstance(value, list | tuple):
        return tuple(_plain(v) for v in value)
    return str(value) if isinstance(value, str) else value


def _targets() -> dict[tuple[str, str], list[Any]]:
    """``(group, _target_)`` -> the default configs of every option building that class."""
    out: dict[tuple[str, str], list[Any]] = defaultdict(list)
    for group, options in registry.discover().items():
        for plugin in options.values():
            out[(group, plugin.spec.target)].append(plugin.spec.config())
    return dict(out)


TARGETS = _targets()


def _load(target: str) -> type:
    module, _, name = target.rpartition(".")
    return getattr(importlib.import_module(module), name)


def _signature_defaults(fn: Any) -> dict[str, Any]:
    return {
        name: p.default
        for name, p in inspect.signature(fn).parameters.items()
        if p.default is not inspect.Parameter.empty
    }


@pytest.mark.parametrize(("group", "target"), sorted(TARGETS), ids=lambda x: str(x))
def test_every_option_class_defaults_to_its_config(group: str, target: str) -> None:
    """A constructor's default for a config key is that key's default in the option's config.

    Several options may build one class with different settings (``efficientnet_lite1``
    is ``variant=lite1``): the class's default must be one of theirs. A nested config
    (a dataclass) that the constructor takes as ``None`` means "its defaults" and is not
    compared.
    """
    configs = TARGETS[(group, target)]
    lib = _signature_defaults(_load(target).__init__)
    disagree = {}
    for field in dataclasses.fields(configs[0]):
        if field.name.startswith("_") or field.name not in lib:
            continue
        schema = [getattr(c, field.name) for c in configs]
        if lib[field.name] is None and dataclasses.is_dataclass(schema[0]):
            continue
        if _plain(lib[field.name]) not in [_plain(s) for s in schema]:
            disagree[field.name] = (lib[field.name], schema)
    assert not disagree, f"{target}: library default vs config default(s): {disagree}"


def test_the_defaults_comparison_can_fail() -> None:
    """The comparison sees a restated default that drifted (here: a made-up class)."""

    @dataclasses.dataclass
    class Config:
        steps: int = 8

    class Drifted:
        def __init__(self, steps: int = 0) -> None:
            self.steps = steps

    assert _plain(_signature_defaults(Drifted.__init__)["steps"]) != _plain(Config().steps)


READOUT_KEYS = {"band_samples": "band_samples", "band": "band", "hole_stride": "hole_stride"}


@pytest.mark.parametrize(
    ("fn", "mode_key"),
    [(readout.readout_view, "mode"), (segment.classify_view, "readout")],
    ids=["readout_view", "classify_view"],
)
def test_view_readouts_default_to_the_readout_schema(fn: Any, mode_key: str) -> None:
    got = _signature_defaults(fn)
    assert got[mode_key] == READOUT_DEFAULTS.mode
    for param, key in READOUT_KEYS.items():
        assert got[param] == getattr(READOUT_DEFAULTS, key), param


def test_click_anchors_default_to_the_segmentation_schema() -> None:
    for fn in (segment.render_clicks, segment.refit_head):
        assert _signature_defaults(fn)["anchors"] == SEGMENT_DEFAULTS.anchors, fn.__name__


def test_the_run_schema_composes_the_components_defaults() -> None:
    seg = run_schema.SegmentationConfig()
    assert seg.readout == READOUT_DEFAULTS.mode
    for key in READOUT_KEYS.values():
        assert getattr(seg, key) == getattr(READOUT_DEFAULTS, key), key
    for field in dataclasses.fields(SEGMENT_DEFAULTS):
        assert getattr(seg, field.name) == getattr(SEGMENT_DEFAULTS, field.name), field.name
    # one enum per choice, at the component's layer (the run schema re-exports it)
    assert run_schema.ReadoutMode is readout.ReadoutMode
    assert readout.READOUT_MODES == tuple(m.value for m in run_schema.ReadoutMode)
    assert segment.ANCHOR_SOURCES == tuple(a.value for a in run_schema.AnchorSource)


def test_readout_settings_fill_a_missing_key_with_the_schema_default() -> None:
    seg = run_schema.SegmentationConfig()
    got = readout_settings({"segmentation": {"readout": "fast"}})
    want = {
        "anchors": seg.anchors,
        "holes": seg.holes,
        "readout": "fast",
        "band_samples": seg.band_samples,
        "band": seg.band,
        "hole_stride": seg.hole_stride,
    }
    assert got == want
