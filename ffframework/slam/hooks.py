"""What the system hands its frame hooks and visualisers after every processed frame.

:func:`frame_items` builds the ``items`` dict (keys of :mod:`ffframework.viz.items`)
and :func:`emit` calls every hook with it. A failing hook never stops the SLAM loop:
its error is recorded as a ``hook_error`` event and warned about once per hook.
"""

from __future__ import annotations

import warnings
from collections.abc import Callable, Iterable
from typing import Any

from ffframework.interfaces import Frame, TrackResult
from ffframework.slam.report import rate_hz
from ffframework.slam.state import SlamState

__all__ = ["FrameHook", "frame_items", "emit"]

#: ``hook(frame_index, items)`` called after every processed frame.
FrameHook = Callable[[int, dict[str, Any]], None]


def frame_items(
    system: Any, frame: Frame, tr: TrackResult, added: bool, stats: dict[str, float]
) -> dict[str, Any]:
    """What hooks and visualisers receive for one frame.

    Cheap to build: the map itself is passed as ``state`` (visualisers snapshot it
    with ``state.snapshot_map()`` when they render), never rendered here.

    Args:
        system: The :class:`~ffframework.slam.system.OnlineSystem`.
        frame: The processed frame.
        tr: Its track result.
        added: Whether it became a keyframe.
        stats: The mapping round's statistics (empty when none ran).
    """
    state: SlamState = system.state
    metrics = {
        "tracking_loss": float(tr.loss),
        "mapping_loss": float(system.last_loss),
        "tracking_hz": rate_hz(system.timings["track"][-20:]) or 0.0,
        "mapping_hz": rate_hz(system.timings["map"][-5:]) or 0.0,
        "keyframes": float(state.num_keyframes),
        "lost": float(system.lost),
    }
    kfs = state.keyframe_list()
    return {
        "frame": frame,
        "pose": tr.pose,
        "pose_gt": frame.pose_gt,
        "is_keyframe": added,
        "keyframe_poses": {kf.frame_index: kf.pose() for kf in kfs},
        "class_names": list(state.class_names),
        "clicks": list(state.clicks),
        "metrics": metrics,
        "state": state,
        "near": state.near,
        "far": state.far,
        # SLAM-specific extras (ignored by visualisers)
        "track": tr,
        "mapping": stats,
        "keyframe_ids": [kf.id for kf in kfs],
        "system": system,
    }


def emit(
    hooks: Iterable[FrameHook],
    state: SlamState,
    frame_index: int,
    items: dict[str, Any],
    warned: set[int],
) -> None:
    """Call every hook; an error in one is recorded and warned about once.

    Args:
        hooks: The hooks, in call order.
        state: The SLAM state (records ``hook_error`` events).
        frame_index: The processed frame.
        items: What the hooks receive (:func:`frame_items`).
        warned: ``id()`` of the hooks already warned about; updated in place.
    """
    for fn in hooks:
        try:
            fn(frame_index, items)
        except Exception as exc:  # noqa: BLE001 - a viewer must not stop the SLAM loop
            key = id(fn)
            state.record_event("hook_error", frame_index, message=f"{type(exc).__name__}: {exc}")
            if key not in warned:
                warned.add(key)
                warnings.warn(f"frame hook {fn!r} failed: {exc}", RuntimeWarning, stacklevel=3)
