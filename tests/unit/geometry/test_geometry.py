import math

import pytest
import torch

from ffframework import geometry as G
from ffframework.interfaces import Frame, Intrinsics, Rays


def test_se3_exp_known_values():
    # pure rotation of 90 degrees about z
    xi = torch.tensor([0, 0, 0, 0, 0, math.pi / 2], dtype=torch.float64)
    T = G.se3_exp(xi)
    expected = torch.tensor(
        [[0, -1, 0, 0], [1, 0, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]], dtype=torch.float64
    )
    assert torch.allclose(T, expected, atol=1e-12)
    # pure translation
    T = G.se3_exp(torch.tensor([1.0, -2.0, 3.0, 0, 0, 0], dtype=torch.float64))
    assert torch.allclose(T[:3, 3], torch.tensor([1.0, -2.0, 3.0], dtype=torch.float64))
    assert torch.allclose(T[:3, :3], torch.eye(3, dtype=torch.float64))
    # screw motion: rotate pi about z while translating rho = (0, 0, 1): t = V rho = (0, 0, 1)
    T = G.se3_exp(torch.tensor([0, 0, 1.0, 0, 0, math.pi], dtype=torch.float64))
    assert torch.allclose(T[:3, 3], torch.tensor([0, 0, 1.0], dtype=torch.float64), atol=1e-12)
    # rotation about z of a translation along x bends it: t = V rho
    th = 1.0
    T = G.se3_exp(torch.tensor([1.0, 0, 0, 0, 0, th], dtype=torch.float64))
    t_expected = torch.tensor(
        [math.sin(th) / th, (1 - math.cos(th)) / th, 0.0], dtype=torch.float64
    )
    assert torch.allclose(T[:3, 3], t_expected, atol=1e-12)


@pytest.mark.parametrize("scale", [1e-8, 1e-4, 0.3, 2.0, math.pi - 1e-5])
def test_se3_log_inverts_exp(scale):
    g = torch.Generator().manual_seed(1)
    xi = torch.randn(64, 6, generator=g, dtype=torch.float64)
    xi[:, 3:] = xi[:, 3:] / xi[:, 3:].norm(dim=-1, keepdim=True) * scale
    back = G.se3_log(G.se3_exp(xi))
    assert torch.allclose(back, xi, atol=1e-6), (back - xi).abs().max()


def test_so3_log_at_pi():
    phi = torch.tensor([0.0, 0.0, math.pi], dtype=torch.float64)
    R = G.so3_exp(phi)
    back = G.so3_log(R)
    assert torch.allclose(G.so3_exp(back), R, atol=1e-9)
    assert math.isclose(back.norm().item(), math.pi, rel_tol=1e-9)


def test_exp_is_differentiable():
    xi = torch.zeros(6, dtype=torch.float64, requires_grad=True)
    T = G.se3_exp(xi)
    T[:3, 3].sum().backward()
    assert torch.allclose(xi.grad[:3], torch.ones(3, dtype=torch.float64))


def test_is_rigid_and_invert():
    T = G.se3_exp(torch.tensor([0.3, -0.2, 0.1, 0.4, 0.5, -0.6], dtype=torch.float64))
    assert G.is_rigid(T)
    assert torch.allclose(G.invert_pose(T) @ T, torch.eye(4, dtype=torch.float64), atol=1e-12)
    bad = T.clone()
    bad[0, 0] *= 1.5
    assert not G.is_rigid(bad)
    mirrored = T.clone()
    mirrored[:3, 0] *= -1  # det -1
    assert not G.is_rigid(mirrored)


def test_backproject_project_roundtrip_and_pixel_centres():
    K = Intrinsics(fx=100.0, fy=120.0, cx=32.0, cy=24.0, width=64, height=48)
    depth = torch.full((48, 64), 2.0)
    pts = G.backproject(depth, K)
    # pixel (col 32, row 24) has centre (32.5, 24.5): x = 0.5 / 100 * 2
    assert torch.allclose(pts[24, 32], torch.tensor([0.01, 2.0 * 0.5 / 120, 2.0]))
    uv, z = G.project(pts.reshape(-1, 3), K)
    assert torch.allclose(uv, G.pixel_grid(48, 64), atol=1e-4)
    assert torch.allclose(z, torch.full_like(z, 2.0))
    with pytest.raises(ValueError, match="intrinsics are for"):
        G.backproject(torch.zeros(10, 10), K)


def test_rays_hit_backprojected_points():
    K = Intrinsics(fx=50.0, fy=50.0, cx=20.0, cy=15.0, width=40, height=30)
    pose = G.se3_exp(torch.tensor([0.5, 0.1, -0.3, 0.2, -0.1, 0.3]))
    pix = torch.tensor([[0.5, 0.5], [20.0, 15.0], [39.5, 29.5]])
    depth = torch.tensor([1.0, 2.5, 0.7])
    rays = G.generate_rays(pix, K, pose)
    world = rays.origins + rays.directions * depth[:, None]
    cam = G.transform_points(G.invert_pose(pose), world)
    uv, z = G.project(cam, K)
    assert torch.allclose(uv, pix, atol=1e-4) and torch.allclose(z, depth, atol=1e-5)
    # per-ray poses broadcast
    rays2 = G.generate_rays(pix, K, pose.expand(3, 4, 4))
    assert torch.allclose(rays2.directions, rays.directions)


def test_data_type_validation():
    with pytest.raises(ValueError, match="principal point"):
        Intrinsics(10, 10, 100, 5, 20, 20)
    with pytest.raises(ValueError, match="focal"):
        Intrinsics(0, 10, 5, 5, 20, 20)
    K = Intrinsics(10, 10, 5, 5, 10, 10)
    with pytest.raises(ValueError, match="depth has shape"):
        Frame(0, 0.0, torch.zeros(10, 10, 3), torch.zeros(9, 10), K)
    with pytest.raises(ValueError, match=r"must both be \(N, 3\)"):
        Rays(torch.zeros(4, 3), torch.zeros(4, 2))
    half = K.scaled(5, 5)
    assert (half.fx, half.cx, half.width) == (5.0, 2.5, 5)


def test_pose_difference_is_translation_and_angle_of_the_relative_pose():
    pose_difference, rotation_angle = G.pose_difference, G.rotation_angle
    a = torch.eye(4, dtype=torch.float64)
    a[:3, 3] = torch.tensor([1.0, 2.0, 3.0])
    c, s = math.cos(0.3), math.sin(0.3)
    turn = torch.eye(4, dtype=torch.float64)
    turn[:2, :2] = torch.tensor([[c, -s], [s, c]])
    turn[:3, 3] = torch.tensor([0.0, 0.4, 0.0])
    t, r = pose_difference(a, a @ turn)
    assert t == pytest.approx(0.4) and r == pytest.approx(0.3)
    assert pose_difference(a, a) == pytest.approx((0.0, 0.0), abs=1e-6)
    assert rotation_angle(turn[:3, :3].float()) == pytest.approx(0.3, abs=1e-6)
    # one number to rank poses by: 0.4 m plus 0.3 m per radian of the 0.3 rad turn
    assert float(G.pose_distances(a, (a @ turn)[None])[0]) == pytest.approx(
        0.4 + G.METRES_PER_RADIAN * 0.3
    )
    many = torch.stack([a, a @ turn, (a @ turn).float()])
    assert G.pose_distances(a, many).tolist() == pytest.approx([0.0, 0.49, 0.49], abs=1e-6)
