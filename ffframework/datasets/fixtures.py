"""Tiny datasets of every layout, written on demand (tests, the registry smoke test, docs).

The frames show one analytic scene, so that a reader's conventions can be checked
exactly: a textured ground plane ``z = 0`` (world, z up) seen from cameras at
different heights, positions and headings, all looking down at it. Back-projecting
any frame with its pose must land on ``z = 0``; a wrong pose direction, axis
convention, depth scale or principal point does not.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from ffframework.datasets import io as dio

#: Depth units per metre each layout's files use.
SCALES = {
    "tum": 5000.0,
    "threedmatch": 1000.0,
    "replica": 6553.5,
    "scannet": 1000.0,
    "open3d_recon": 1000.0,
}


def look_down_pose(k: int) -> np.ndarray:
    """Camera-to-world pose ``k`` of the fixture: 1.2-1.5 m high, 55-70 deg down, turning."""
    yaw = 0.35 * k
    pitch = np.radians(55 + 5 * (k % 4))
    eye = np.array([0.3 * np.cos(0.7 * k), 0.25 * np.sin(0.9 * k), 1.2 + 0.1 * (k % 3)])
    fwd = np.array([np.cos(yaw) * np.cos(pitch), np.sin(yaw) * np.cos(pitch), -np.sin(pitch)])
    right = np.cross(fwd, [0.0, 0.0, 1.0])
    right /= np.linalg.norm(right)
    down = np.cross(fwd, right)
    pose = np.eye(4)
    pose[:3, :3] = np.stack([right, down, fwd], axis=1)
    pose[:3, 3] = eye
    return pose


def render_plane(pose: np.ndarray, fx: float, fy: float, cx: float, cy: float, w: int, h: int):
    """Colour ``(H, W, 3)`` uint8 and depth ``(H, W)`` metres of the textured plane ``z = 0``.

    ``cx, cy`` are in the calibration-file convention (top-left pixel centre at 0), so the
    pixel in column ``j`` looks along ``((j - cx) / fx, (i - cy) / fy, 1)``.
    """
    v, u = np.meshgrid(
        np.arange(h, dtype=np.float64), np.arange(w, dtype=np.float64), indexing="ij"
    )
    d_cam = np.stack([(u - cx) / fx, (v - cy) / fy, np.ones_like(u)], axis=-1)
    d_world = d_cam @ pose[:3, :3].T
    t = -pose[2, 3] / np.minimum(d_world[..., 2], -1e-9)  # z-normalised rays: t is the camera depth
    pts = pose[:3, 3] + d_world * t[..., None]
    checker = ((np.floor(pts[..., 0] / 0.1) + np.floor(pts[..., 1] / 0.1)) % 2).astype(np.float64)
    r = 0.25 + 0.5 * checker + 0.2 * np.sin(pts[..., 0] * 9.0) ** 2
    g = 0.3 + 0.4 * (1 - checker) + 0.2 * np.cos(pts[..., 1] * 7.0) ** 2
    b = 0.5 + 0.3 * np.sin((pts[..., 0] + pts[..., 1]) * 5.0)
    rgb = (np.clip(np.stack([r, g, b], axis=-1), 0, 1) * 255).round().astype(np.uint8)
    depth = np.where((t > 0) & (t < 10), t, 0.0)
    return rgb, depth


def _u16(depth: np.ndarray, scale: float) -> np.ndarray:
    return np.clip(np.round(depth * scale), 0, 65535).astype(np.uint16)


def write_tum(root: Path, frames: int = 4, camera: str = "tum_fr1") -> Path:
    """A TUM folder (640x480, freiburg1 camera) with offset depth stamps and decoy poses."""
    from scipy.spatial.transform import Rotation

    from ffframework.datasets.cameras import PRESETS

    p = PRESETS[camera]
    root.mkdir(parents=True, exist_ok=True)
    (root / "rgb").mkdir(exist_ok=True)
    (root / "depth").mkdir(exist_ok=True)
    rgb_lines, depth_lines, gt_lines = (
        ["# color images"],
        ["# depth maps"],
        ["# timestamp tx ty tz qx qy qz qw"],
    )
    t0 = 1305031102.175304
    for k in range(frames):
        pose = look_down_pose(k)
        rgb, depth = render_plane(pose, p.fx, p.fy, p.cx, p.cy, p.width, p.height)
        ts, td = t0 + k / 30.0, t0 + k / 30.0 + 0.006
        dio.write_image(root / "rgb" / f"{ts:.6f}.png", rgb)
        dio.write_image(root / "depth" / f"{td:.6f}.png", _u16(depth, SCALES["tum"]))
        rgb_lines.append(f"{ts:.6f} rgb/{ts:.6f}.png")
        depth_lines.append(f"{td:.6f} depth/{td:.6f}.png")
        q = Rotation.from_matrix(pose[:3, :3]).as_quat()  # x y z w
        gt_lines.append(f"{ts + 0.002:.4f} " + " ".join(f"{x:.7f}" for x in [*pose[:3, 3], *q]))
        gt_lines.append(
            f"{ts + 0.015:.4f} 9 9 9 0 0 0 1"
        )  # a far-away pose 15 ms later: never chosen
    (root / "rgb.txt").write_text("\n".join(rgb_lines) + "\n")
    (root / "depth.txt").write_text("\n".join(depth_lines) + "\n")
    (root / "groundtruth.txt").write_text("\n".join(gt_lines) + "\n")
    return root


def write_threedmatch(root: Path, frames: int = 3, size: tuple[int, int] = (160, 120)) -> Path:
    """A 3DMatch folder (``camera-intrinsics.txt``, mm depth, PNG colour)."""
    w, h = size
    fx = fy = 0.9 * w
    cx, cy = w / 2 - 0.5, h / 2 - 0.5
    root.mkdir(parents=True, exist_ok=True)
    (root / "camera-intrinsics.txt").write_text(
        dio.format_matrix([[fx, 0, cx], [0, fy, cy], [0, 0, 1]])
    )
    for k in range(frames):
        pose = look_down_pose(k)
        rgb, depth = render_plane(pose, fx, fy, cx, cy, w, h)
        stem = root / f"frame-{k:06d}"
        dio.write_image(Path(f"{stem}.color.png"), rgb)
        dio.write_image(Path(f"{stem}.depth.png"), _u16(depth, SCALES["threedmatch"]))
        Path(f"{stem}.pose.txt").write_text(dio.format_matrix(pose))
    return root


def write_replica(root: Path, frames: int = 3) -> Path:
    """A NICE-SLAM Replica folder (1200x680 JPEG, depth/6553.5, ``traj.txt``)."""
    from ffframework.datasets.cameras import PRESETS

    p = PRESETS["replica"]
    (root / "results").mkdir(parents=True, exist_ok=True)
    lines = []
    for k in range(frames):
        pose = look_down_pose(k)
        rgb, depth = render_plane(pose, p.fx, p.fy, p.cx, p.cy, p.width, p.height)
        dio.write_image(root / "results" / f"frame{k:06d}.jpg", rgb)
        dio.write_image(root / "results" / f"depth{k:06d}.png", _u16(depth, SCALES["replica"]))
        lines.append(" ".join(f"{x:.9f}" for x in pose.reshape(-1)))
    (root / "traj.txt").write_text("\n".join(lines) + "\n")
    return root


def write_scannet(root: Path, frames: int = 3, depth_size: tuple[int, int] = (160, 120)) -> Path:
    """A ScanNet export: colour at twice the depth resolution, 4x4 intrinsics, pose files."""
    w, h = depth_size
    fx = fy = 0.9 * w
    cx, cy = w / 2 - 0.5, h / 2 - 0.5
    for sub in ("color", "depth", "pose", "intrinsic"):
        (root / sub).mkdir(parents=True, exist_ok=True)
    k4 = np.eye(4)
    k4[:3, :3] = [[fx, 0, cx], [0, fy, cy], [0, 0, 1]]
    (root / "intrinsic" / "intrinsic_depth.txt").write_text(dio.format_matrix(k4))
    kc = k4.copy()
    kc[0, 0] = kc[1, 1] = 2 * fx
    kc[0, 2], kc[1, 2] = 2 * cx + 0.5, 2 * cy + 0.5
    (root / "intrinsic" / "intrinsic_color.txt").write_text(dio.format_matrix(kc))
    for k in range(frames):
        pose = look_down_pose(k)
        rgb, _ = render_plane(pose, kc[0, 0], kc[1, 1], kc[0, 2], kc[1, 2], 2 * w, 2 * h)
        _, depth = render_plane(pose, fx, fy, cx, cy, w, h)
        dio.write_image(root / "color" / f"{k}.jpg", rgb)
        dio.write_image(root / "depth" / f"{k}.png", _u16(depth, SCALES["scannet"]))
        (root / "pose" / f"{k}.txt").write_text(dio.format_matrix(pose))
    return root


def write_open3d_recon(root: Path, frames: int = 3, with_json: bool = True) -> Path:
    """An Open3D reconstruction-system folder (640x480 PrimeSense camera, Redwood ``.log``)."""
    from ffframework.datasets.cameras import PRESETS

    p = PRESETS["primesense"]
    (root / "image").mkdir(parents=True, exist_ok=True)
    (root / "depth").mkdir(parents=True, exist_ok=True)
    log = []
    for k in range(frames):
        pose = look_down_pose(k)
        rgb, depth = render_plane(pose, p.fx, p.fy, p.cx, p.cy, p.width, p.height)
        dio.write_image(root / "image" / f"{k:05d}.jpg", rgb)
        dio.write_image(root / "depth" / f"{k:05d}.png", _u16(depth, SCALES["open3d_recon"]))
        log.append(f"{k} {k} {k + 1}")
        log += [" ".join(f"{x:.8f}" for x in row) for row in pose]
    (root / "trajectory.log").write_text("\n".join(log) + "\n")
    if with_json:
        mat = [p.fx, 0.0, 0.0, 0.0, p.fy, 0.0, p.cx, p.cy, 1.0]  # column-major, as Open3D writes it
        (root / "camera_intrinsic.json").write_text(
            json.dumps({"width": p.width, "height": p.height, "intrinsic_matrix": mat})
        )
    return root


# --------------------------------------------------------------------------- smoke factories


def smoke_tum(tmp: Path) -> dict:
    """Registry smoke test: a 2-frame TUM folder."""
    return {"path": str(write_tum(Path(tmp) / "rgbd_dataset_freiburg1_smoke", frames=2))}


def smoke_tum_desk(tmp: Path) -> dict:
    """Registry smoke test: a 2-frame TUM folder with a given labels folder (no generation)."""
    root = write_tum(Path(tmp) / "rgbd_dataset_freiburg1_smoke", frames=2)
    labels = Path(tmp) / "tum_desk_labels"
    labels.mkdir(parents=True, exist_ok=True)
    h, w = dio.read_depth_raw(next((root / "depth").iterdir())).shape
    dio.write_image(labels / "frame-000000.label.png", np.ones((h, w), np.uint8))
    dio.write_image(labels / "frame-000000.instance.png", np.ones((h, w), np.uint16))
    return {"path": str(root), "labels": str(labels)}


def smoke_threedmatch(tmp: Path) -> dict:
    """Registry smoke test: a 2-frame 3DMatch folder."""
    return {"path": str(write_threedmatch(Path(tmp) / "threedmatch", frames=2))}


def smoke_office_a(tmp: Path) -> dict:
    """Registry smoke test: a 2-frame 3DMatch folder with a given labels folder (no generation)."""
    root = write_threedmatch(Path(tmp) / "office_a", frames=2)
    labels = Path(tmp) / "office_a_labels"
    labels.mkdir(parents=True, exist_ok=True)
    h, w = dio.read_depth_raw(next(root.glob("frame-*.depth.png"))).shape
    dio.write_image(labels / "frame-000000.label.png", np.ones((h, w), np.uint8))
    dio.write_image(labels / "frame-000000.instance.png", np.ones((h, w), np.uint16))
    return {"path": str(root), "labels": str(labels)}


def smoke_replica(tmp: Path) -> dict:
    """Registry smoke test: a 2-frame Replica folder."""
    return {"path": str(write_replica(Path(tmp) / "replica", frames=2))}


def smoke_scannet(tmp: Path) -> dict:
    """Registry smoke test: a 2-frame ScanNet export."""
    return {"path": str(write_scannet(Path(tmp) / "scannet", frames=2))}


def smoke_open3d_recon(tmp: Path) -> dict:
    """Registry smoke test: a 2-frame Open3D reconstruction folder."""
    return {"path": str(write_open3d_recon(Path(tmp) / "open3d_recon", frames=2))}


def smoke_synthetic(tmp: Path) -> dict:
    """Registry smoke test: a 2-frame 128x96 generated scene (not the cache)."""
    from ffframework.datasets.synthetic import generate_scene

    cfg = {"width": 128, "height": 96, "frames": 2, "instances": 1, "supersample": 1}
    return {"path": str(generate_scene(Path(tmp) / "synthetic", cfg))}
