"""Trajectory metrics and files, through evo.

ATE (absolute trajectory error) follows the usual protocol (Sturm et al., TUM RGB-D
benchmark; iMAP reports it the same way): the estimated camera positions are
aligned to the reference positions by the least-squares rigid transform of
Umeyama's method (SE(3): rotation and translation, **no scale**, since an RGB-D
system observes metric scale), then the RMSE of the position differences is
reported, in metres. Frames whose reference pose is missing or not finite are left
out of both trajectories. With fewer than 3 usable poses, or when the positions are
degenerate (all on one point or line), the trajectories are compared unaligned.

The TUM format has no flag for a frame without a pose, so ``trajectory.txt`` holds
only tracked frames and ``lost.txt`` (:func:`write_lost`) lists the others.
"""

from __future__ import annotations

import os
import tempfile
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch

__all__ = ["ate", "part_means", "write_tum", "read_tum", "write_lost", "read_lost"]

#: Consecutive parts of a run that :func:`ate`'s ``curve`` averages over.
CURVE_PARTS = 10


def part_means(values: Sequence[float], parts: int = CURVE_PARTS) -> list[float]:
    """Mean of each of ``parts`` consecutive, (nearly) equal parts of ``values``.

    The course of a per-frame quantity over a run in a few numbers: a flat curve is
    constant, a rising one grows with the run (cost, drift). Fewer values than
    ``parts`` give one mean per value; none give an empty list.
    """
    n = len(values)
    if n == 0:
        return []
    parts = min(int(parts), n)
    bounds = [round(i * n / parts) for i in range(parts + 1)]
    return [
        float(sum(values[a:b]) / (b - a)) for a, b in zip(bounds, bounds[1:], strict=False) if b > a
    ]


def _as_se3_list(poses: torch.Tensor | np.ndarray) -> list[np.ndarray]:
    """``(N, 4, 4)`` poses to float64 arrays with exactly orthonormal rotations."""
    arr = poses.detach().cpu().numpy() if isinstance(poses, torch.Tensor) else np.asarray(poses)
    arr = arr.astype(np.float64)
    if arr.ndim != 3 or arr.shape[1:] != (4, 4):
        raise ValueError(f"trajectory: poses must be (N, 4, 4), got {arr.shape}")
    out = []
    for t in arr:
        u, _, vt = np.linalg.svd(t[:3, :3])
        r = u @ vt
        if np.linalg.det(r) < 0:
            u[:, -1] *= -1
            r = u @ vt
        m = np.eye(4)
        m[:3, :3], m[:3, 3] = r, t[:3, 3]
        out.append(m)
    return out


def ate(est: torch.Tensor | np.ndarray, ref: torch.Tensor | np.ndarray) -> dict[str, Any]:
    """ATE of ``est`` against ``ref`` after SE(3) Umeyama alignment of positions (see module doc).

    Args:
        est: ``(N, 4, 4)`` estimated camera-to-world poses.
        ref: ``(N, 4, 4)`` reference poses of the same frames (non-finite = missing).

    Returns:
        ``{"rmse", "mean", "median", "max", "n", "aligned", "curve"}`` (metres;
        ``curve``: the mean error in each tenth of the compared frames, in frame
        order, :func:`part_means`: drift shows as a rising curve), or ``{"n": 0}`` when
        no frame has a reference pose.
    """
    from evo.core import metrics
    from evo.core.geometry import GeometryException
    from evo.core.trajectory import PosePath3D

    est_a = est.detach().cpu().numpy() if isinstance(est, torch.Tensor) else np.asarray(est)
    ref_a = ref.detach().cpu().numpy() if isinstance(ref, torch.Tensor) else np.asarray(ref)
    if est_a.shape != ref_a.shape:
        raise ValueError(f"ate: estimate {est_a.shape} and reference {ref_a.shape} differ in shape")
    ok = np.isfinite(ref_a).all(axis=(1, 2)) & np.isfinite(est_a).all(axis=(1, 2))
    if not ok.any():
        return {"n": 0}
    p_est = PosePath3D(poses_se3=_as_se3_list(est_a[ok]))
    p_ref = PosePath3D(poses_se3=_as_se3_list(ref_a[ok]))
    aligned = False
    if int(ok.sum()) >= 3:
        try:
            p_est.align(p_ref, correct_scale=False)
            aligned = True
        except GeometryException:
            aligned = False
    ape = metrics.APE(metrics.PoseRelation.translation_part)
    ape.process_data((p_ref, p_est))
    s = ape.get_all_statistics()
    return {
        "rmse": float(s["rmse"]),
        "mean": float(s["mean"]),
        "median": float(s["median"]),
        "max": float(s["max"]),
        "n": int(ok.sum()),
        "aligned": aligned,
        "curve": part_means([float(e) for e in ape.error]),
    }


def write_tum(
    path: str | os.PathLike[str], timestamps: Sequence[float], poses: torch.Tensor | np.ndarray
) -> Path:
    """Write a TUM trajectory (``timestamp tx ty tz qx qy qz qw`` per line), atomically."""
    import logging

    from evo.core.trajectory import PoseTrajectory3D
    from evo.tools import file_interface

    logging.getLogger("evo").setLevel(logging.WARNING)  # no "Trajectory saved to <tmp>" lines
    path = Path(path)
    se3 = _as_se3_list(poses)
    if len(se3) != len(timestamps):
        raise ValueError(f"write_tum: {len(timestamps)} timestamps for {len(se3)} poses")
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    os.close(fd)
    try:
        if se3:
            traj = PoseTrajectory3D(
                poses_se3=se3, timestamps=np.asarray(timestamps, dtype=np.float64)
            )
            file_interface.write_tum_trajectory_file(tmp, traj)
        else:
            Path(tmp).write_text("")
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


def read_tum(path: str | os.PathLike[str]) -> tuple[np.ndarray, np.ndarray]:
    """Timestamps ``(N,)`` and ``(N, 4, 4)`` poses of a TUM trajectory file."""
    from evo.tools import file_interface

    traj = file_interface.read_tum_trajectory_file(str(path))
    return np.asarray(traj.timestamps), np.stack(traj.poses_se3)


def _write_atomic(path: Path, text: str) -> Path:
    from ffframework.io.atomic import write_text

    return write_text(path, text)


def write_lost(path: str | os.PathLike[str], frames: Sequence[tuple[int, float, str]]) -> Path:
    """Write the frames without a pose, one ``frame timestamp reason`` line each, atomically.

    Args:
        path: Output file (``lost.txt``).
        frames: ``(frame index, timestamp, reason)`` in frame order.

    Returns:
        ``path``.
    """
    lines = ["# frames without a pose (tracking failed or lost): frame timestamp reason\n"]
    for index, ts, reason in frames:
        one_line = " ".join(str(reason).split())
        lines.append(f"{int(index)} {float(ts):.6f} {one_line}\n")
    return _write_atomic(Path(path), "".join(lines))


def read_lost(path: str | os.PathLike[str]) -> list[tuple[int, float, str]]:
    """``(frame, timestamp, reason)`` rows of a :func:`write_lost` file."""
    rows = []
    for line in Path(path).read_text().splitlines():
        if not line.strip() or line.startswith("#"):
            continue
        parts = line.split(" ", 2)
        rows.append((int(parts[0]), float(parts[1]), parts[2] if len(parts) > 2 else ""))
    return rows
