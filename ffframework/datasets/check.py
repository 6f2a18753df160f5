"""Check that a dataset loads and that its conventions are right.

``ffusion check dataset=OPTION dataset.path=DIR`` (:mod:`ffframework.cli.check`) builds dataset
option ``OPTION`` (``tum``, ``threedmatch``, ...) on ``DIR`` with the given
overrides, prints a summary (frames, intrinsics, depth range and coverage, poses)
and compares two frames: their depth back-projected and moved by their poses must
describe the same surfaces. A small median nearest-neighbour distance means the
depth scale, intrinsics and pose direction are right; if the poses inverted fit
better, the files hold world-to-camera poses.

It also decodes every frame (:func:`scan_frames`; ``--no-scan`` skips this) and lists
each one a run would skip: a colour or depth image that does not decode completely
(truncated or corrupt, checked by a full Pillow decode) or a depth image without a
valid value. The exit status is 1 when it finds any (or the dataset does not load).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from ffframework.interfaces import Frame, RGBDDataset

__all__ = ["pair_agreement", "scan_frames", "summary", "verdict"]


def _world_points(frame: Frame, invert: bool) -> np.ndarray:
    from ffframework.geometry import backproject, invert_pose, transform_points

    pose = invert_pose(frame.pose_gt) if invert else frame.pose_gt
    pts = backproject(frame.depth.double(), frame.intrinsics)[frame.depth > 0]
    return transform_points(pose, pts).numpy()


def pair_agreement(a: Frame, b: Frame, subsample: int = 4) -> dict[str, float]:
    """Median nearest-neighbour distances (metres) from ``a``'s world points to ``b``'s.

    Returns:
        ``{"median_nn": ..., "median_nn_inverted_poses": ...}``.

    Raises:
        ValueError: A frame has no pose.
    """
    from scipy.spatial import cKDTree

    if a.pose_gt is None or b.pose_gt is None:
        raise ValueError("pair_agreement needs frames with poses")
    out = {}
    for key, inv in (("median_nn", False), ("median_nn_inverted_poses", True)):
        pa, pb = _world_points(a, inv), _world_points(b, inv)
        out[key] = float(np.median(cKDTree(pb).query(pa[::subsample])[0]))
    return out


def scan_frames(ds: RGBDDataset, thorough: bool = True) -> list[dict[str, Any]]:
    """Every frame of ``ds`` that a run would skip, without running SLAM.

    Args:
        ds: The dataset.
        thorough: Also decode every colour and depth file completely with Pillow (finds
            corrupt data inside a file that ends properly), when the dataset lists its files.

    Returns:
        ``{"frame", "id", "file", "reason"}`` per bad frame, in frame order.
    """
    from ffframework.datasets import io as dio
    from ffframework.datasets.base import BadFrameError

    records = getattr(ds, "records", None)
    bad: list[dict[str, Any]] = []
    for i in range(len(ds)):
        found = None
        if thorough and records is not None:
            rec = records[i]
            for path in (rec.colour, rec.depth):
                reason = dio.image_problem(path, thorough=True)
                if reason is not None:
                    found = {"frame": i, "id": rec.id, "file": str(path), "reason": reason}
                    break
        if found is None:
            try:
                ds[i]
            except BadFrameError as exc:
                found = {"frame": i, "id": exc.frame_id, "file": exc.path, "reason": exc.reason}
        if found is not None:
            bad.append(found)
    return bad


def summary(
    ds: RGBDDataset, pair: tuple[int, int] | None = None, bad: Sequence[int] = ()
) -> dict[str, Any]:
    """Facts about ``ds`` and, with poses, the agreement of frames ``pair``.

    Args:
        ds: The dataset.
        pair: Frames to compare; default the first usable frame and the one 10 later.
        bad: Frames to leave out (:func:`scan_frames`); the facts come from the first other.

    Raises:
        ValueError: Every frame is bad, or a frame of ``pair`` is.
    """
    bad_set = set(bad)
    good = [i for i in range(len(ds)) if i not in bad_set]
    if not good:
        raise ValueError(f"none of the {len(ds)} frames of {ds!r} can be used")
    first = good[0]
    f0 = ds[first]
    valid = f0.depth > 0
    info: dict[str, Any] = {
        "dataset": repr(ds),
        "frames": len(ds),
        "intrinsics": ds.intrinsics,
        "depth_valid_fraction": float(valid.float().mean()),
        "depth_median_m": float(f0.depth[valid].median()),
        "depth_range_m": (float(f0.depth[valid].min()), float(f0.depth[valid].max())),
        "has_poses": f0.pose_gt is not None,
        "labels": f0.labels is not None,
        "class_names": dict(ds.class_names) if ds.class_names else None,
    }
    if first:
        info["first_usable_frame"] = first
    if f0.pose_gt is not None and len(good) > 1:
        if pair is None:
            later = [g for g in good if g <= first + 10]
            i, j = first, later[-1] if len(later) > 1 else good[1]
        else:
            i, j = pair
            if bad_set & {i, j}:
                raise ValueError(f"--pair {i} {j}: frame {sorted(bad_set & {i, j})} is bad")
        info["pair"] = (i, j)
        info.update(pair_agreement(ds[i], ds[j]))
    return info


def verdict(info: dict[str, Any]) -> str:
    """A one-line reading of :func:`summary`'s agreement numbers."""
    if "median_nn" not in info:
        return "no poses: only loading was checked"
    right, inv = info["median_nn"], info["median_nn_inverted_poses"]
    if inv < 0.7 * right:
        return (
            "the poses fit better inverted: the files probably hold world-to-camera poses; "
            "invert them (ffframework expects camera-to-world)"
        )
    if right < 0.03:
        return "consistent: depth, intrinsics and poses agree"
    return (
        "the two frames disagree: check the depth scale (dataset.depth_scale/depth_decoder), the "
        "intrinsics, and the pose convention (OpenCV axes: x right, y down, z forward); far, "
        "noisy depth also raises this number (try dataset.depth_trunc=3)"
    )
