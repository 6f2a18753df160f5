"""What a run reports: its trajectory, ATE, map error and ``metrics.json`` numbers.

Frames the tracker rejected have no pose (their recorded pose is only the last good
one): they are left out of the trajectory and the ATE and listed in ``lost.txt``. The
trajectory metrics and file formats themselves live in :mod:`ffframework.slam.metrics`.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import torch
from torch import Tensor

from ffframework.slam.state import SlamState

__all__ = [
    "params_bytes",
    "tracked_trajectory",
    "lost_frames",
    "write_trajectory",
    "trajectory_ate",
    "keyframe_depth_error",
    "rate_hz",
    "run_metrics",
]


def params_bytes(scene: Any, renderer: torch.nn.Module) -> int:
    """Bytes of the map's parameters (scene network + renderer, e.g. G)."""
    scene_bytes = (
        int(scene.param_bytes())
        if hasattr(scene, "param_bytes")
        else sum(p.numel() * p.element_size() for p in scene.parameters())
    )
    return scene_bytes + sum(p.numel() * p.element_size() for p in renderer.parameters())


def tracked_trajectory(state: SlamState) -> tuple[list[int], list[float], Tensor]:
    """Frame indices, timestamps and ``(N, 4, 4)`` poses of the frames with a pose."""
    idx, ts, poses = state.trajectory()
    with state.lock:
        keep = [k for k, i in enumerate(idx) if state.good.get(i, False)]
    return [idx[k] for k in keep], [ts[k] for k in keep], poses[keep]


def lost_frames(state: SlamState, reasons: Mapping[int, str]) -> list[tuple[int, float, str]]:
    """``(frame, time, reason)`` of every processed frame without a pose, in order.

    Args:
        state: The SLAM state.
        reasons: ``{frame: reason}`` of the frames whose tracking failed.
    """
    with state.lock:
        return [
            (i, state.timestamps[i], reasons.get(i, "tracking failed"))
            for i in sorted(state.poses)
            if not state.good.get(i, False)
        ]


def write_trajectory(
    out_dir: str | Path,
    timestamps: Sequence[float],
    poses: Tensor,
    lost: Sequence[tuple[int, float, str]],
) -> tuple[Path, Path]:
    """Write ``trajectory.txt`` (TUM, frames with a pose) and ``lost.txt`` (frames without).

    Args:
        out_dir: The run's output folder.
        timestamps: Times of the tracked frames.
        poses: ``(N, 4, 4)`` poses of the tracked frames.
        lost: ``(frame, time, reason)`` of the frames without a pose.

    Returns:
        The two paths.
    """
    from ffframework.slam.metrics import write_lost, write_tum

    out = Path(out_dir)
    return write_tum(out / "trajectory.txt", timestamps, poses), write_lost(out / "lost.txt", lost)


def trajectory_ate(
    frames: Sequence[int], poses: Tensor, gt_poses: Mapping[int, Tensor]
) -> dict[str, Any] | None:
    """ATE of tracked poses against their ground truth (None when no frame has one).

    Args:
        frames: Frame indices of the tracked poses.
        poses: ``(N, 4, 4)`` tracked poses.
        gt_poses: ``{frame: (4, 4) float64 ground-truth pose}``; missing frames count as
            without reference.
    """
    from ffframework.slam.metrics import ate

    if not frames or not any(i in gt_poses for i in frames):
        return None
    ref = torch.stack(
        [gt_poses.get(i, torch.full((4, 4), float("nan"), dtype=torch.float64)) for i in frames]
    )
    return ate(poses.to(torch.float64), ref)


def keyframe_depth_error(
    state: SlamState, max_keyframes: int = 8, target_rays: int = 1200
) -> float:
    """Mean absolute rendered-depth error (m) over up to ``max_keyframes`` keyframes.

    Args:
        state: The SLAM state (its map is snapshot, so this is safe during a live run).
        max_keyframes: Keyframes measured, spread evenly over the keyframe list.
        target_rays: About how many pixels are rendered per keyframe.

    Returns:
        The mean error, or NaN without keyframes or valid depth.
    """
    from ffframework.renderers.pixels import depth_error

    kfs = state.keyframe_list()
    if not kfs:
        return math.nan
    pick = [
        kfs[round(i)]
        for i in torch.linspace(0, len(kfs) - 1, min(max_keyframes, len(kfs))).tolist()
    ]
    scene, renderer, _ = state.snapshot_map()
    errs = []
    for kf in pick:
        h, w = kf.hw
        step = max(1, int(math.sqrt(h * w / target_rays)))
        e = depth_error(
            scene, renderer, kf.intrinsics, kf.pose(), kf.depth, state.near, state.far, step
        )
        if math.isfinite(e):
            errs.append(e)
    return float(sum(errs) / len(errs)) if errs else math.nan


def rate_hz(seconds: Sequence[float]) -> float | None:
    """Calls per second (1 / mean time per call), or None without (positive) timings."""
    return len(seconds) / sum(seconds) if seconds and sum(seconds) > 0 else None


def run_metrics(system: Any) -> dict[str, Any]:
    """The run's numbers (``metrics.json``); rates are 1 / mean time per call.

    Args:
        system: The :class:`~ffframework.slam.system.OnlineSystem` of the run.
    """
    state: SlamState = system.state
    c = dict(state.counters)
    timings = system.timings
    tracked = system.tracked_trajectory()
    lost = system.lost_frames()
    out: dict[str, Any] = {
        "mode": system.mode,
        "frames": c["frames"],
        "frames_dropped": c["frames_dropped"],
        "keyframes": state.num_keyframes,
        "tracking_hz": rate_hz(timings["track"]),
        "mapping_hz": rate_hz(timings["map"]),
        "features_ms": (1000 * sum(timings["features"]) / len(timings["features"]))
        if timings["features"]
        else None,
        "bootstrap_s": sum(timings["bootstrap"]) if timings["bootstrap"] else None,
        "wall_s": system.wall_s,
        "params_bytes": system.params_bytes(),
        "keyframe_bytes": state.keyframe_bytes(),
        "tracking_failures": c["tracking_failures"],
        "mapping_rounds": c["mapping_rounds"],
        "mapping_steps": c["mapping_steps"],
        "mapping_steps_skipped": c["mapping_steps_skipped"],
        "final_steps": c.get("final_steps", 0),
        "final_s": sum(timings["final"]) if timings.get("final") else None,
        "keyframes_evicted": c["keyframes_evicted"],
        "depth_values_invalidated": c["depth_values_invalidated"],
        "depth_values_out_of_range": c.get("depth_values_out_of_range", 0),
        "frames_skipped": c.get("frames_skipped", 0),
        "skipped_frames": list(system.skipped_frames[:1000]),
        "tracked_frames": len(tracked[0]),
        "tracking_lost_frames": len(lost),
        "tracking_lost_episodes": c.get("tracking_lost_episodes", 0),
        "relocalisations": c.get("relocalisations", 0),
        "lost_at_end": system.lost,
        "tracking_mostly_lost": len(lost) * 2 > c["frames"],
        "feature_dim": int(system.renderer.feature_dim),
        "classes": list(state.class_names),
        "clicks": len(state.clicks),
        "last_loss": system.last_loss if math.isfinite(system.last_loss) else None,
        "seed": system.seed,
        "device": str(system.device),
    }
    a = system.ate()
    if a is not None and a.get("n", 0) > 0:
        out["ate_rmse_m"] = a["rmse"]
        out["ate"] = a
        out["ate_frames"] = a["n"]  # tracked frames only: lost frames have no pose
    with state.lock:
        out["events"] = list(state.events[-200:])
    return out
