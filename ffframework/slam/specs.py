"""Plugin specs of the built-in keyframe options (no torch import).

The tracker options' specs are :mod:`ffframework.trackers.specs`'.
"""

from __future__ import annotations

from dataclasses import dataclass

from ffframework.plugins.spec import PluginSpec
from ffframework.trackers.specs import SPECS as _TRACKER_SPECS


@dataclass
class ImapKeyframeConfig:
    """Config of :class:`ffframework.slam.keyframes.ImapKeyframePolicy`.

    Attributes:
        depth_threshold: Normalised depth error ``|D - D^| / D`` under which a pixel is
            well explained by the map (iMAP: 0.1).
        min_good_fraction: Add a keyframe when the fraction of well-explained pixels
            falls below this (iMAP and the paper: 0.65).
        n_pixels: Pixels rendered for the statistic when the tracker did not compute it.
        min_interval: At least this many frames between two keyframes.
        max_keyframes: Cap on the number of keyframes (the lowest-loss one, never the
            first or the newest, is evicted beyond it).
        max_memory_mb: Cap on the memory the keyframes' images and feature maps take.
        selection: How the mapping window is chosen: ``loss`` (iMAP loss-guided),
            ``uniform`` or ``recent``.
        max_interval: Also add a frame this many frames after the newest keyframe (0 =
            the paper's rule alone). Our addition: on the default 80-frame orbit the
            rule alone kept one keyframe, as the small map extrapolated the table well.
    """

    _target_: str = "ffframework.slam.keyframes.ImapKeyframePolicy"
    depth_threshold: float = 0.1
    min_good_fraction: float = 0.65
    n_pixels: int = 200
    min_interval: int = 1
    max_keyframes: int = 100
    max_memory_mb: float = 1024.0
    selection: str = "loss"
    max_interval: int = 8


@dataclass
class EveryNKeyframeConfig:
    """Config of :class:`ffframework.slam.keyframes.EveryNKeyframePolicy`.

    Attributes:
        n: A keyframe every ``n`` frames (frame-index distance to the last one).
        max_keyframes: Cap on the number of keyframes.
        max_memory_mb: Cap on keyframe memory.
        selection: ``loss``, ``uniform`` or ``recent`` (see ``imap``).
    """

    _target_: str = "ffframework.slam.keyframes.EveryNKeyframePolicy"
    n: int = 10
    max_keyframes: int = 100
    max_memory_mb: float = 1024.0
    selection: str = "loss"


KEYFRAME_SPECS: list[PluginSpec] = [
    PluginSpec(
        "keyframe",
        "imap",
        ImapKeyframeConfig,
        "iMAP keyframes: add when < 65% of pixels have normalised depth error < 0.1",
        smoke_overrides={"max_keyframes": 4},
    ),
    PluginSpec(
        "keyframe",
        "every_n",
        EveryNKeyframeConfig,
        "a keyframe every n frames",
        smoke_overrides={"n": 2, "max_keyframes": 4},
    ),
]

#: The tracker options, for installs whose entry points were written before the trackers
#: moved to :mod:`ffframework.trackers` (``ffframework.tracker`` named this list then): an
#: editable install keeps its entry points until it is reinstalled. The same spec objects,
#: so the registry never sees an option twice.
TRACKER_SPECS: list[PluginSpec] = _TRACKER_SPECS
