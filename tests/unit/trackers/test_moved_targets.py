"""Configs that name the trackers' places before they moved (``ffframework.slam.*``) build.

Run configs, sweeps and saved maps written before the trackers had their own package
name ``ffframework.slam.tracker.ImapTracker`` and ``ffframework.slam.odometry.*``; the
registry's :data:`~ffframework.plugins.registry.MOVED_TARGETS` maps them to the classes'
new places (``docs/architecture.md``, "Config groups and the registry").
"""

from __future__ import annotations

import importlib.util
import warnings

import pytest
from omegaconf import OmegaConf

from ffframework.plugins import registry
from ffframework.trackers.imap import ImapTracker
from ffframework.trackers.odometry import HybridTracker, RgbdOdometryTracker

OLD = {
    "imap": ("ffframework.slam.tracker.ImapTracker", ImapTracker),
    "rgbd_odometry": ("ffframework.slam.odometry.RgbdOdometryTracker", RgbdOdometryTracker),
    "hybrid": ("ffframework.slam.odometry.HybridTracker", HybridTracker),
}


@pytest.mark.parametrize("option", sorted(OLD))
def test_a_config_with_the_old_target_builds_the_moved_tracker(option):
    old, cls = OLD[option]
    yaml_text = f"_target_: {old}\nmax_translation: 0.25\n"  # as a saved run config has it
    cfg = OmegaConf.create(yaml_text)
    with pytest.warns(FutureWarning, match="has moved to 'ffframework.trackers"):
        tracker = registry.build("tracker", cfg)
    assert type(tracker) is cls and tracker.max_translation == 0.25
    assert cfg._target_ == old  # the caller's config is left as it was
    assert registry.options_with_target("tracker", old) == [option]


def test_the_hybrid_trackers_nested_odometry_with_old_targets_builds():
    cfg = OmegaConf.create(
        {
            "near": 0.1,
            "tracker": {
                "_target_": OLD["hybrid"][0],
                "iterations": 1,
                "odometry": {
                    "_target_": OLD["rgbd_odometry"][0],
                    "width": 40,
                    "depth_max": "${near}",  # interpolations still resolve in the copy
                },
            },
        }
    )
    OmegaConf.set_readonly(cfg, True)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        tracker = registry.build("tracker", cfg.tracker)
    moved = [str(w.message) for w in caught if issubclass(w.category, FutureWarning)]
    assert len(moved) == 2 and all("has moved to" in m for m in moved)
    assert type(tracker) is HybridTracker and type(tracker.odometry) is RgbdOdometryTracker
    assert tracker.odometry.width == 40 and tracker.odometry.depth_max == 0.1
    assert cfg.tracker.odometry._target_ == OLD["rgbd_odometry"][0]


def test_current_configs_build_without_a_warning():
    with warnings.catch_warnings():
        warnings.simplefilter("error", FutureWarning)
        assert type(registry.build_by_name("tracker", "hybrid")) is HybridTracker


def test_data_may_name_the_old_target_of_its_own_option_only():
    old = OLD["imap"][0]
    tracker = registry.build_from_data("tracker", "imap", {"_target_": old, "iterations": 2})
    assert type(tracker) is ImapTracker and tracker.iterations == 2
    with pytest.raises(registry.PluginConfigError, match="is not the option's own"):
        registry.build_from_data("tracker", "rgbd_odometry", {"_target_": old})
    with pytest.raises(registry.PluginConfigError, match="is not the option's own"):
        registry.build_from_data("tracker", "imap", {"_target_": "ffframework.slam.tracker.Foo"})


def test_every_moved_target_names_a_registered_option_and_no_old_module_is_left():
    registered = {p.spec.target for opts in registry.discover().values() for p in opts.values()}
    assert set(registry.MOVED_TARGETS.values()) <= registered
    assert not set(registry.MOVED_TARGETS) & registered
    for old in registry.MOVED_TARGETS:
        # the table, not a module re-exporting the classes, is what keeps old names working
        assert importlib.util.find_spec(old.rpartition(".")[0]) is None, old
