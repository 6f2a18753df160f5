"""Small analytic scenes for the SLAM and tracker unit tests.

``RoomScene`` is a parameter-free SceneNetwork whose density is a sharp sigmoid of
an exact signed distance (a box room with a sphere and a pillar), and
``render_room_frame`` ray-casts the same SDF (sphere tracing) into exact depth, so
tracking can be tested against a perfect map without training one.

A module of its own (not ``conftest.py``) so that ``from room_scene import ...``
finds it also when pytest has imported another folder's ``conftest`` first; it sits
next to ``tests/conftest.py``, so ``tests/unit/slam`` and ``tests/unit/trackers`` both
import it.
"""

from __future__ import annotations

import math

import torch
from omegaconf import OmegaConf
from torch import nn

from ffframework import geometry
from ffframework.interfaces import FieldOutput, Frame, Intrinsics, SceneNetwork
from ffframework.plugins import registry

INTR = Intrinsics(fx=50.0, fy=50.0, cx=40.0, cy=30.0, width=80, height=60)


_ROOM_LO, _ROOM_HI = (-2.0, -1.5, -1.0), (2.0, 1.5, 3.0)
_SPHERE_C, _SPHERE_R = (0.5, 0.3, 1.8), 0.45
_PILLAR_C, _PILLAR_H = (-0.8, 0.0, 2.2), (0.25, 1.5, 0.25)


def room_sdf(p: torch.Tensor) -> torch.Tensor:
    """Signed distance to the solid (negative inside walls/objects) of ``(..., 3)`` points."""

    def t(v):
        return torch.tensor(v, dtype=p.dtype, device=p.device)

    room = torch.minimum(p - t(_ROOM_LO), t(_ROOM_HI) - p).min(dim=-1).values  # > 0 inside the room
    sphere = (p - t(_SPHERE_C)).norm(dim=-1) - _SPHERE_R
    q = (p - t(_PILLAR_C)).abs() - t(_PILLAR_H)
    pillar = q.clamp_min(0).norm(dim=-1) + q.max(dim=-1).values.clamp_max(0)
    return torch.minimum(torch.minimum(room, sphere), pillar)


class RoomScene(SceneNetwork):
    """Parameter-free analytic map: density ``beta * sigmoid(-sdf / s)``."""

    def __init__(self, beta: float = 60.0, s: float = 0.01) -> None:
        super().__init__()
        self.beta, self.s = beta, s
        self.latent_dim = 0
        self.num_classes = 0
        self.dummy = nn.Parameter(torch.zeros(1))  # snapshot/optimiser code expects parameters

    def forward(self, points: torch.Tensor, with_latent: bool = True) -> FieldOutput:
        return FieldOutput(
            density=self.beta * torch.sigmoid(-room_sdf(points) / self.s) + 0 * self.dummy
        )

    def add_class(self) -> int:
        self.num_classes += 1
        return self.num_classes - 1


def render_room_depth(pose: torch.Tensor, intr: Intrinsics = INTR) -> torch.Tensor:
    """Exact ``(H, W)`` camera depth of the room (analytic ray intersections)."""
    uv = geometry.pixel_grid(intr.height, intr.width)
    rays = geometry.generate_rays(uv, intr, pose.to(torch.float32))
    o, d = rays.origins.to(torch.float64), rays.directions.to(torch.float64)
    inf = torch.full((o.shape[0],), math.inf, dtype=torch.float64)
    lo, hi = (
        torch.tensor(_ROOM_LO, dtype=torch.float64),
        torch.tensor(_ROOM_HI, dtype=torch.float64),
    )
    safe = torch.where(d.abs() < 1e-12, torch.full_like(d, 1e-12), d)
    t_room = (
        torch.where(d > 0, (hi - o) / safe, (lo - o) / safe).min(dim=-1).values
    )  # exit of the room
    c = torch.tensor(_SPHERE_C, dtype=torch.float64)
    oc = o - c
    a, b, cc = (d * d).sum(-1), 2 * (oc * d).sum(-1), (oc * oc).sum(-1) - _SPHERE_R**2
    disc = b * b - 4 * a * cc
    t_sph = torch.where(disc > 0, (-b - disc.clamp_min(0).sqrt()) / (2 * a), inf)
    t_sph = torch.where(t_sph > 0, t_sph, inf)
    pc, ph = (
        torch.tensor(_PILLAR_C, dtype=torch.float64),
        torch.tensor(_PILLAR_H, dtype=torch.float64),
    )
    t1, t2 = (pc - ph - o) / safe, (pc + ph - o) / safe
    t_near = torch.minimum(t1, t2).max(dim=-1).values
    t_far = torch.maximum(t1, t2).min(dim=-1).values
    t_pil = torch.where((t_near < t_far) & (t_near > 0), t_near, inf)
    return (
        torch.minimum(torch.minimum(t_room, t_sph), t_pil)
        .to(torch.float32)
        .reshape(intr.height, intr.width)
    )


def look_pose(
    x: float, y: float, z: float, yaw_deg: float = 0.0, pitch_deg: float = 0.0
) -> torch.Tensor:
    """Camera-to-world pose at ``(x, y, z)`` looking along +z, turned by yaw (about y) and pitch."""
    yaw, pitch = math.radians(yaw_deg), math.radians(pitch_deg)
    ry = torch.tensor(
        [[math.cos(yaw), 0, math.sin(yaw)], [0, 1, 0], [-math.sin(yaw), 0, math.cos(yaw)]]
    )
    rx = torch.tensor(
        [[1, 0, 0], [0, math.cos(pitch), -math.sin(pitch)], [0, math.sin(pitch), math.cos(pitch)]]
    )
    t = torch.eye(4)
    t[:3, :3] = ry @ rx
    t[:3, 3] = torch.tensor([x, y, z])
    return t


def room_frame(index: int, pose: torch.Tensor, intr: Intrinsics = INTR, fps: float = 10.0) -> Frame:
    """A frame of the room at ``pose`` (colour from a smooth function of the depth)."""
    depth = render_room_depth(pose, intr)
    rgb = torch.stack(
        [(depth / 4).clamp(0, 1), (1 - depth / 4).clamp(0, 1), torch.full_like(depth, 0.5)], -1
    )
    return Frame(index, index / fps, rgb, depth, intr, pose_gt=pose.to(torch.float64))


def small_cfg(**over) -> OmegaConf:
    """A tiny system config with real components (random projection, small MLP)."""

    def c(group, name, **ov):
        return OmegaConf.to_container(registry.config_for(group, name, ov))

    cfg = {
        "seed": 0,
        "device": "cpu",
        "features": True,
        "near": 0.1,
        "far": 6.0,
        "frontend": c("frontend", "random_projection", k=8, stride=8),
        "encoder": c("encoder", "fourier", num_freqs=4),
        "scene": c(
            "scene", "imap_mlp", hidden_dim=32, num_layers=2, skip_layers=[1], max_classes=4
        ),
        "renderer": c("renderer", "latent", n_coarse=12, n_fine=6, sampling="depth_guided"),
        "tracker": c("tracker", "imap", iterations=5, n_pixels=64),
        "keyframe": c("keyframe", "every_n", n=3),
        "mapper": {
            "iterations": 3,
            "bootstrap_iterations": 10,
            "rays_per_frame": 64,
            "feature_rays_per_frame": 16,
            "window": 3,
        },
    }
    cfg.update(over)
    return OmegaConf.create(cfg)
