"""Geometry helpers: SE(3) exp/log, back-projection, ray generation.

Conventions are those of :mod:`ffframework.interfaces` (OpenCV axes, camera-to-world
poses, pixel centres at +0.5, z-normalised ray directions). Twists are ordered
``xi = (rho, phi)``: translation part first, rotation (axis-angle) second, as in
Barfoot's *State Estimation for Robotics*; ``T = exp(xi^)``.
"""

from __future__ import annotations

import math

import numpy as np
import torch
from torch import Tensor

from ffframework.interfaces import Intrinsics, Rays

_EPS = 1e-6


def skew(v: Tensor) -> Tensor:
    """``(..., 3)`` vectors to ``(..., 3, 3)`` skew-symmetric matrices ``[v]_x``."""
    x, y, z = v.unbind(-1)
    o = torch.zeros_like(x)
    return torch.stack([o, -z, y, z, o, -x, -y, x, o], dim=-1).reshape(*v.shape[:-1], 3, 3)


def _so3_coeffs(theta: Tensor) -> tuple[Tensor, Tensor, Tensor]:
    """A = sin t / t, B = (1 - cos t) / t^2, C = (t - sin t) / t^3, Taylor-safe near 0."""
    t2 = theta * theta
    small = theta < 1e-3
    ts = torch.where(small, torch.ones_like(theta), theta)
    a = torch.where(small, 1 - t2 / 6 + t2 * t2 / 120, torch.sin(ts) / ts)
    b = torch.where(small, 0.5 - t2 / 24 + t2 * t2 / 720, (1 - torch.cos(ts)) / (ts * ts))
    c = torch.where(small, 1.0 / 6 - t2 / 120 + t2 * t2 / 5040, (ts - torch.sin(ts)) / (ts**3))
    return a, b, c


def so3_exp(phi: Tensor) -> Tensor:
    """Rodrigues' formula: ``(..., 3)`` axis-angle to ``(..., 3, 3)`` rotation."""
    theta = phi.norm(dim=-1)
    a, b, _ = _so3_coeffs(theta)
    k = skew(phi)
    eye = torch.eye(3, dtype=phi.dtype, device=phi.device).expand(k.shape)
    return eye + a[..., None, None] * k + b[..., None, None] * (k @ k)


def so3_log(rot: Tensor) -> Tensor:
    """``(..., 3, 3)`` rotation to ``(..., 3)`` axis-angle with angle in ``[0, pi]``."""
    tr = rot.diagonal(dim1=-2, dim2=-1).sum(-1)
    cos = ((tr - 1) / 2).clamp(-1.0, 1.0)
    theta = torch.acos(cos)
    vee = torch.stack(
        [
            rot[..., 2, 1] - rot[..., 1, 2],
            rot[..., 0, 2] - rot[..., 2, 0],
            rot[..., 1, 0] - rot[..., 0, 1],
        ],
        dim=-1,
    )
    a, _, _ = _so3_coeffs(theta)
    phi = vee / (2 * a[..., None])
    # Near pi, sin(theta) -> 0 and the antisymmetric part vanishes: read the axis
    # from the symmetric part R + R^T = 2 cos I + 2 (1 - cos) n n^T instead.
    near_pi = theta > math.pi - 1e-3
    if bool(near_pi.any()):
        sym = (rot + rot.transpose(-1, -2)) / 2
        nn_t = (sym - cos[..., None, None] * torch.eye(3, dtype=rot.dtype, device=rot.device)) / (
            (1 - cos)[..., None, None].clamp_min(_EPS)
        )
        diag = nn_t.diagonal(dim1=-2, dim2=-1).clamp_min(0)
        idx = diag.argmax(-1, keepdim=True)
        col = torch.gather(nn_t, -1, idx[..., None, :].expand(*nn_t.shape[:-1], 1)).squeeze(-1)
        axis = col / col.norm(dim=-1, keepdim=True).clamp_min(_EPS)
        # fix the sign with the (small) antisymmetric part when available
        sign = torch.sign((axis * vee).sum(-1, keepdim=True))
        sign = torch.where(sign == 0, torch.ones_like(sign), sign)
        phi = torch.where(near_pi[..., None], axis * sign * theta[..., None], phi)
    return phi


def se3_exp(xi: Tensor) -> Tensor:
    """``(..., 6)`` twist ``(rho, phi)`` to ``(..., 4, 4)`` rigid transform."""
    rho, phi = xi[..., :3], xi[..., 3:]
    theta = phi.norm(dim=-1)
    a, b, c = _so3_coeffs(theta)
    k = skew(phi)
    k2 = k @ k
    eye = torch.eye(3, dtype=xi.dtype, device=xi.device).expand(k.shape)
    rot = eye + a[..., None, None] * k + b[..., None, None] * k2
    v = eye + b[..., None, None] * k + c[..., None, None] * k2
    t = (v @ rho[..., None]).squeeze(-1)
    out = torch.zeros(*xi.shape[:-1], 4, 4, dtype=xi.dtype, device=xi.device)
    out[..., :3, :3] = rot
    out[..., :3, 3] = t
    out[..., 3, 3] = 1
    return out


def se3_log(T: Tensor) -> Tensor:  # noqa: N803 - standard name
    """``(..., 4, 4)`` rigid transform to ``(..., 6)`` twist ``(rho, phi)``."""
    phi = so3_log(T[..., :3, :3])
    theta = phi.norm(dim=-1)
    k = skew(phi)
    k2 = k @ k
    a, b, _ = _so3_coeffs(theta)
    small = theta < 1e-3
    ts = torch.where(small, torch.ones_like(theta), theta)
    # V^-1 = I - K/2 + (1/t^2) (1 - A / (2B)) K^2 ; the bracket -> 1/12 as t -> 0
    coeff = torch.where(small, 1.0 / 12 + theta * theta / 720, (1 - a / (2 * b)) / (ts * ts))
    eye = torch.eye(3, dtype=T.dtype, device=T.device).expand(k.shape)
    v_inv = eye - 0.5 * k + coeff[..., None, None] * k2
    rho = (v_inv @ T[..., :3, 3:4]).squeeze(-1)
    return torch.cat([rho, phi], dim=-1)


def is_rigid(T: Tensor, atol: float = 1e-3) -> bool:  # noqa: N803
    """True when ``T`` (4x4) has an orthonormal, right-handed rotation and a [0 0 0 1] last row."""
    T = T.to(torch.float64)
    if tuple(T.shape[-2:]) != (4, 4) or not bool(torch.isfinite(T).all()):
        return False
    rot = T[..., :3, :3]
    eye = torch.eye(3, dtype=T.dtype)
    ortho = torch.allclose(rot @ rot.transpose(-1, -2), eye.expand(rot.shape), atol=atol)
    det = torch.allclose(
        torch.linalg.det(rot), torch.ones(rot.shape[:-2], dtype=T.dtype), atol=atol
    )
    last = torch.allclose(
        T[..., 3, :],
        torch.tensor([0, 0, 0, 1.0], dtype=T.dtype).expand(T[..., 3, :].shape),
        atol=atol,
    )
    return bool(ortho and det and last)


def invert_pose(T: Tensor) -> Tensor:  # noqa: N803
    """Inverse of ``(..., 4, 4)`` rigid transforms (cheaper and exacter than a general inverse)."""
    rot = T[..., :3, :3]
    t = T[..., :3, 3:]
    out = torch.zeros_like(T)
    out[..., :3, :3] = rot.transpose(-1, -2)
    out[..., :3, 3:] = -rot.transpose(-1, -2) @ t
    out[..., 3, 3] = 1
    return out


def transform_points(T: Tensor, points: Tensor) -> Tensor:  # noqa: N803
    """Apply ``(4, 4)`` (or broadcastable ``(..., 4, 4)``) transforms to ``(..., 3)`` points."""
    return (T[..., :3, :3] @ points[..., None]).squeeze(-1) + T[..., :3, 3]


def pixel_grid(height: int, width: int, device: torch.device | str | None = None) -> Tensor:
    """``(H * W, 2)`` pixel-centre coordinates ``(u, v)`` in row-major order."""
    v, u = torch.meshgrid(
        torch.arange(height, device=device, dtype=torch.float32) + 0.5,
        torch.arange(width, device=device, dtype=torch.float32) + 0.5,
        indexing="ij",
    )
    return torch.stack([u.reshape(-1), v.reshape(-1)], dim=-1)


def pixel_index(
    coord: float | np.ndarray | Tensor, size: int | None = None
) -> int | np.ndarray | Tensor:
    """Index of the pixel a continuous image coordinate falls in: ``floor(coord)``.

    Pixel ``i`` covers ``[i, i + 1)`` and has its centre at ``i + 0.5`` (the convention of
    :mod:`ffframework.interfaces`), so a coordinate on the edge between two pixels belongs
    to the pixel to its right (below). This is the one place an image coordinate ``u``
    (column) or ``v`` (row) becomes an index.

    Args:
        coord: ``u`` or ``v``: a float, a numpy array or a tensor of any shape.
        size: Width (for ``u``) or height (for ``v``): the index is clamped to
            ``[0, size - 1]``. None: not clamped (the caller checks the bounds).

    Returns:
        Of ``coord``'s kind: an int, an int64 array or an int64 tensor.
    """
    if isinstance(coord, Tensor):
        idx = torch.floor(coord).long()
        return idx if size is None else idx.clamp(0, size - 1)
    if isinstance(coord, np.ndarray):
        arr = np.floor(coord).astype(np.int64)
        return arr if size is None else np.clip(arr, 0, size - 1)
    i = int(math.floor(float(coord)))
    return i if size is None else min(max(i, 0), size - 1)


def camera_directions(pixels: Tensor, intrinsics: Intrinsics | Tensor) -> Tensor:
    """Z-normalised camera-frame directions ``((u - cx)/fx, (v - cy)/fy, 1)`` for ``(N, 2)`` pixels.

    ``intrinsics`` is an :class:`Intrinsics` or an ``(N, 4)``/``(4,)`` tensor ``(fx, fy, cx, cy)``.
    """
    if isinstance(intrinsics, Intrinsics):
        k = intrinsics.to_tensor(pixels.device).to(pixels.dtype)
    else:
        k = intrinsics.to(pixels)
    fx, fy, cx, cy = k.unbind(-1)
    x = (pixels[..., 0] - cx) / fx
    y = (pixels[..., 1] - cy) / fy
    return torch.stack([x, y, torch.ones_like(x)], dim=-1)


def backproject(depth: Tensor, intrinsics: Intrinsics) -> Tensor:
    """Back-project an ``(H, W)`` depth map to ``(H, W, 3)`` camera points (invalid stay 0)."""
    h, w = depth.shape
    if (h, w) != (intrinsics.height, intrinsics.width):
        raise ValueError(
            f"backproject: depth is {w}x{h} but intrinsics are for "
            f"{intrinsics.width}x{intrinsics.height}"
        )
    dirs = camera_directions(pixel_grid(h, w, depth.device), intrinsics).reshape(h, w, 3)
    return dirs * depth[..., None]


def project(points_cam: Tensor, intrinsics: Intrinsics) -> tuple[Tensor, Tensor]:
    """Project ``(..., 3)`` camera points to ``(..., 2)`` pixels ``(u, v)`` and depth ``(...,)``."""
    z = points_cam[..., 2]
    zs = torch.where(z.abs() < _EPS, torch.full_like(z, _EPS), z)
    u = intrinsics.fx * points_cam[..., 0] / zs + intrinsics.cx
    v = intrinsics.fy * points_cam[..., 1] / zs + intrinsics.cy
    return torch.stack([u, v], dim=-1), z


def generate_rays(
    pixels: Tensor,
    intrinsics: Intrinsics | Tensor,
    pose: Tensor,
    frame_ids: Tensor | None = None,
) -> Rays:
    """World-frame rays through ``(N, 2)`` pixels.

    Args:
        pixels: ``(N, 2)`` pixel coordinates ``(u, v)`` (centres at +0.5).
        intrinsics: Camera intrinsics, or ``(N, 4)`` per-ray ``(fx, fy, cx, cy)``.
        pose: ``(4, 4)`` camera-to-world pose, or ``(N, 4, 4)`` per-ray poses.
            Differentiable: gradients flow to the pose.
        frame_ids: Optional ``(N,)`` ids stored on the rays.

    Returns:
        Rays whose direction ``d`` satisfies: the point at parameter ``t`` has camera depth ``t``.
    """
    dirs_c = camera_directions(pixels, intrinsics).to(pose.dtype)
    rot = pose[..., :3, :3]
    dirs_w = (rot @ dirs_c[..., None]).squeeze(-1)
    origins = pose[..., :3, 3].expand_as(dirs_w)
    return Rays(origins, dirs_w, pixels, frame_ids)


def rotation_angles(rotations: Tensor) -> Tensor:
    """Angles in radians of ``(..., 3, 3)`` rotation matrices (trace formula), ``(...)``."""
    cos = ((rotations.diagonal(dim1=-2, dim2=-1).sum(-1) - 1) / 2).clamp(-1.0, 1.0)
    return torch.acos(cos)


def rotation_angle(rotation: Tensor) -> float:
    """Angle in radians of the ``(3, 3)`` rotation matrix ``rotation`` (trace formula)."""
    return float(rotation_angles(rotation))


def pose_difference(a: Tensor, b: Tensor) -> tuple[float, float]:
    """Translation (metres) and rotation angle (radians) between ``(4, 4)`` poses ``a``, ``b``.

    Both are read off ``a^-1 b`` in float64, so the result does not depend on the
    frame the two poses are expressed in.
    """
    rel = invert_pose(a.to(torch.float64)) @ b.to(torch.float64)
    return float(rel[:3, 3].norm()), rotation_angle(rel[:3, :3])


#: Metres of :func:`pose_distances` per radian of rotation.
METRES_PER_RADIAN = 0.3


def pose_distances(a: Tensor, poses: Tensor) -> Tensor:
    """Translation plus :data:`METRES_PER_RADIAN` per radian from ``(4, 4)`` ``a`` to each pose.

    One number to rank camera poses by how far apart their views are: a 30 cm step and
    a turn of one radian count alike. Read off ``a^-1 pose`` in float64, as
    :func:`pose_difference`.

    Args:
        a: ``(4, 4)`` pose.
        poses: ``(N, 4, 4)`` poses.

    Returns:
        ``(N,)`` float64 distances.
    """
    rel = invert_pose(a.to(torch.float64)) @ poses.to(torch.float64)
    return rel[..., :3, 3].norm(dim=-1) + METRES_PER_RADIAN * rotation_angles(rel[..., :3, :3])
