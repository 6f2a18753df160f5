"""A tiny RGB-D scene for the viz, ui and label tests: two coloured boxes on a floor.

Rendered with open3d ray casting (exact depth, per-object ids), so tests need no
dataset on disk. Objects: 0 = floor (grey), 1 = red box, 2 = blue box.

The fixtures :func:`frames`, :func:`fitted` and :func:`one_torch_thread` are
registered by the ``conftest.py`` of ``tests/unit/viz``, ``tests/unit/ui`` and
``tests/unit/labels`` (``from scene_fixture import ...``; this module sits next to
``tests/conftest.py``, so it is importable from every test folder). The scene and
the fitted map are made once per test process and shared by all three folders.
"""

from __future__ import annotations

import functools
import math
import tempfile
from pathlib import Path

import numpy as np
import pytest
import torch
from spread import TEST_SEED, TEST_THREADS

from ffframework.interfaces import Frame, Intrinsics

COLOURS = np.array([[0.55, 0.55, 0.55], [0.85, 0.15, 0.1], [0.1, 0.25, 0.9]], dtype=np.float32)
NAMES = ("floor", "red_box", "blue_box")


def _scene():
    import open3d as o3d

    scene = o3d.t.geometry.RaycastingScene()
    parts = [
        ((2.0, 2.0, 0.05), (-1.0, -1.0, -0.05)),  # floor, top at z = 0
        ((0.3, 0.3, 0.3), (-0.45, -0.15, 0.0)),  # red box
        ((0.25, 0.25, 0.4), (0.2, -0.1, 0.0)),  # blue box
    ]
    for size, origin in parts:
        m = o3d.geometry.TriangleMesh.create_box(*size)
        m.translate(origin)
        scene.add_triangles(o3d.t.geometry.TriangleMesh.from_legacy(m))
    return scene


def look_at(eye: np.ndarray, target: np.ndarray) -> np.ndarray:
    """Camera-to-world pose (OpenCV axes) at ``eye`` looking at ``target``, world z up."""
    z = target - eye
    z = z / np.linalg.norm(z)
    x = np.cross(z, np.array([0.0, 0.0, 1.0]))
    x = x / np.linalg.norm(x)
    y = np.cross(z, x)
    T = np.eye(4)
    T[:3, 0], T[:3, 1], T[:3, 2], T[:3, 3] = x, y, z, eye
    return T


def make_frames(
    n: int = 8, width: int = 40, height: int = 30, arc_deg: float = 40.0
) -> list[Frame]:
    """``n`` frames on an arc around the boxes; ``labels`` hold the object ids."""
    import open3d as o3d

    scene = _scene()
    K = Intrinsics(0.9 * width, 0.9 * width, width / 2, height / 2, width, height)
    frames = []
    for i in range(n):
        a = math.radians(-90 - arc_deg / 2 + arc_deg * i / max(n - 1, 1))
        eye = np.array([1.3 * math.cos(a), 1.3 * math.sin(a), 0.9])
        T = look_at(eye, np.array([0.0, 0.0, 0.15]))
        u, v = np.meshgrid(np.arange(width) + 0.5, np.arange(height) + 0.5)
        d_c = np.stack([(u - K.cx) / K.fx, (v - K.cy) / K.fy, np.ones_like(u)], -1).reshape(-1, 3)
        d_w = d_c @ T[:3, :3].T
        rays = np.concatenate([np.broadcast_to(T[:3, 3], d_w.shape), d_w], 1).astype(np.float32)
        hit = scene.cast_rays(o3d.core.Tensor(rays))
        t = hit["t_hit"].numpy()
        gid = hit["geometry_ids"].numpy().astype(np.int64)
        ok = np.isfinite(t)
        depth = (
            np.where(ok, t, 0.0).reshape(height, width).astype(np.float32)
        )  # z-normalised: t = depth
        labels = np.where(ok, gid, 255).reshape(height, width)
        rgb = np.where(ok[:, None], COLOURS[np.clip(gid, 0, 2)], 0.0).reshape(height, width, 3)
        frames.append(
            Frame(
                index=i,
                timestamp=i / 10.0,
                rgb=torch.from_numpy(rgb.astype(np.float32)),
                depth=torch.from_numpy(depth),
                intrinsics=K,
                pose_gt=torch.from_numpy(T),
                labels=torch.from_numpy(labels),
            )
        )
    return frames


def system_config(device: str = "cpu", seed: int = 0, frontend: dict | None = None) -> dict:
    """A tiny run config for :class:`ffframework.slam.system.OnlineSystem`.

    ``frontend`` replaces the default random projection (a config dict with ``_target_``).
    """
    cfg = {
        "device": device,
        "seed": seed,
        "features": True,
        "near": 0.2,
        "far": 3.0,
        "init_pose": "gt",
        "map_every": 1,
        "latent_dim": None,
        "frontend": {
            "_target_": "ffframework.frontends.random_projection.RandomProjectionFrontEnd",
            "k": 8,
            "stride": 4,
            "seed": 0,
        },
        "encoder": {"_target_": "ffframework.encoders.fourier.FourierEncoder", "num_freqs": 4},
        "scene": {
            "_target_": "ffframework.scene.imap_mlp.ImapMLP",
            "hidden_dim": 64,
            "num_layers": 3,
            "skip_layers": [1],
        },
        "renderer": {
            "_target_": "ffframework.renderers.latent.LatentRenderer",
            "n_coarse": 24,
            "n_fine": 8,
        },
        "tracker": {
            "_target_": "ffframework.trackers.imap.ImapTracker",
            "iterations": 3,
            "n_pixels": 64,
        },
        "keyframe": {"_target_": "ffframework.slam.keyframes.EveryNKeyframePolicy", "n": 2},
        "mapper": {
            "iterations": 20,
            "bootstrap_iterations": 150,
            "rays_per_frame": 400,
            "feature_rays_per_frame": 60,
        },
    }
    if frontend is not None:
        cfg["frontend"] = dict(frontend)
    return cfg


def fit_system(
    frames: list[Frame],
    keyframe_every: int = 2,
    steps: int = 150,
    rays: int = 512,
    seed: int = 0,
    frontend: dict | None = None,
):
    """An :class:`OnlineSystem` whose map is fitted to ``frames`` at their true poses.

    Skips tracking (the SLAM tests cover it): every ``keyframe_every``-th frame becomes a
    keyframe at its ground-truth pose, then scene + renderer are fitted with the
    geometric and feature losses of the paper for ``steps`` Adam steps.
    """
    from omegaconf import OmegaConf

    from ffframework.frontends.sampling import sample_features
    from ffframework.geometry import generate_rays, pixel_grid
    from ffframework.renderers.losses import feature_loss, geometric_loss
    from ffframework.slam.system import OnlineSystem

    system = OnlineSystem(OmegaConf.create(system_config(seed=seed, frontend=frontend)))
    st = system.state
    for f in frames:
        st.set_pose(f.index, f.pose_gt.float(), f.timestamp)
        if f.index % keyframe_every == 0:
            st.add_keyframe(f, f.pose_gt.float(), None)
        system.gt_poses[f.index] = f.pose_gt
    system.next_frame = frames[-1].index + 1
    system.fill_keyframe_features()
    kfs = st.keyframe_list()
    h, w = kfs[0].hw
    pix = pixel_grid(h, w)
    scene, renderer = system.scene, system.renderer
    opt = torch.optim.Adam([*scene.parameters(), *renderer.parameters()], lr=3e-3)
    gen = torch.Generator().manual_seed(seed)
    scene.train()
    renderer.train()
    for step in range(steps):
        kf = kfs[step % len(kfs)]
        idx = torch.randint(0, h * w, (rays,), generator=gen)
        r = generate_rays(pix[idx], kf.intrinsics, kf.pose())
        out = renderer(scene, r, st.near, st.far, generator=gen)
        loss = geometric_loss(out, kf.depth.reshape(-1)[idx])
        target = sample_features(kf.features.float(), pix[idx], (h, w))
        loss = loss + feature_loss(out.feature, target)
        opt.zero_grad()
        loss.backward()
        opt.step()
    scene.eval()
    renderer.eval()
    st.map_version += 1
    return system


def object_click(frame: Frame, obj: int, name: str):
    """A click at the middle pixel (in raster order) of object ``obj`` in ``frame``."""
    from ffframework.datasets.clicks import Click

    rows, cols = np.nonzero(frame.labels.numpy() == obj)
    i = len(rows) // 2
    return Click(int(frame.index), float(cols[i]) + 0.5, float(rows[i]) + 0.5, name)


@functools.cache
def _shared_frames() -> tuple[Frame, ...]:
    return tuple(make_frames(6))


@functools.cache
def _shared_fitted() -> tuple[object, Path]:
    from ffframework.mapfile.system import save_system

    frames = list(_shared_frames())
    n = torch.get_num_threads()
    torch.set_num_threads(TEST_THREADS)
    torch.manual_seed(TEST_SEED)
    try:
        system = fit_system(frames, steps=150, seed=TEST_SEED)
    finally:
        torch.set_num_threads(n)
    path = Path(tempfile.mkdtemp(prefix="ffusion-viz-")) / "map.pt"
    save_system(system, path)
    return system, path


@pytest.fixture
def one_torch_thread():
    """One torch thread: on a shared 2-core machine more threads only thrash."""
    n = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(n)


@pytest.fixture(scope="session")
def frames() -> list[Frame]:
    """Six 40x30 frames of the two-box scene, with labels and true poses."""
    return list(_shared_frames())


@pytest.fixture(scope="session")
def fitted():
    """``(system, map path)``: a map fitted at the true poses (keyframes 0, 2, 4), saved."""
    return _shared_fitted()
