import math

import numpy as np
import pytest
import torch

from ffframework.encoders.fourier import FourierEncoder
from ffframework.encoders.gaussian import GaussianEncoder
from ffframework.encoders.hash_grid import HashGridEncoder
from ffframework.encoders.off_axis import OffAxisEncoder, icosahedron_basis
from ffframework.interfaces import Encoder
from ffframework.plugins.registry import build_by_name

NAMES = ["off_axis", "fourier", "gaussian", "hash_grid"]


@pytest.mark.parametrize("name", NAMES)
def test_registry_builds_with_defaults_and_shapes(name):
    enc = build_by_name("encoder", name)
    assert isinstance(enc, Encoder)
    out = enc(torch.randn(2, 5, 3))
    assert out.shape == (2, 5, enc.out_dim)
    assert torch.isfinite(out).all()


@pytest.mark.parametrize("name", NAMES)
def test_bad_points_raise(name):
    enc = build_by_name("encoder", name)
    with pytest.raises(ValueError, match=r"\(\.\.\., 3\)"):
        enc(torch.zeros(4, 2))


@pytest.mark.parametrize("name", NAMES)
def test_scale_rejects_nonpositive(name):
    # hydra wraps the constructor's ValueError; the message still names the field
    with pytest.raises(Exception, match="scale must be a positive"):
        build_by_name("encoder", name, {"scale": 0.0})


def test_icosahedron_basis_is_mipnerf360_21_directions():
    b = icosahedron_basis(2)
    assert b.shape == (21, 3)
    np.testing.assert_allclose(np.linalg.norm(b, axis=1), 1.0, atol=1e-12)
    # no two directions parallel or anti-parallel
    cos = np.abs(b @ b.T) - np.eye(21)
    assert cos.max() < 1 - 1e-6
    # the set is not the coordinate axes: most directions have >= 2 non-zero components
    off_axis = (np.abs(b) > 1e-6).sum(1) >= 2
    assert off_axis.sum() == 18
    assert icosahedron_basis(1).shape == (6, 3)


def test_off_axis_matches_formula():
    enc = OffAxisEncoder(scale=0.5, num_freqs=3, min_deg=1)
    p = torch.tensor([[0.3, -1.2, 2.0]])
    out = enc(p)[0]
    x = p[0] * 0.5
    y = torch.from_numpy(icosahedron_basis(2)).float() @ x
    assert out.shape[0] == 3 + 21 * 6
    torch.testing.assert_close(out[:3], x)
    enc_part = out[3:].reshape(21, 6)
    for j, f in enumerate([2.0, 4.0, 8.0]):
        torch.testing.assert_close(enc_part[:, j], torch.sin(f * y), atol=1e-5, rtol=0)
        torch.testing.assert_close(enc_part[:, 3 + j], torch.cos(f * y), atol=1e-5, rtol=0)


def test_fourier_matches_nerf_formula():
    enc = FourierEncoder(scale=0.25, num_freqs=4)
    p = torch.tensor([[1.0, 2.0, -3.0]])
    out = enc(p)[0]
    x = p[0] * 0.25
    assert enc.out_dim == 3 + 3 * 8 == out.shape[0]
    body = out[3:].reshape(3, 8)
    for o in range(4):
        torch.testing.assert_close(body[:, o], torch.sin(2**o * math.pi * x), atol=1e-5, rtol=0)
        torch.testing.assert_close(body[:, 4 + o], torch.cos(2**o * math.pi * x), atol=1e-5, rtol=0)


def test_gaussian_learnable_and_fixed():
    enc = GaussianEncoder(num_features=16, sigma=25.0, learnable=True, seed=3)
    p = torch.randn(7, 3)
    torch.testing.assert_close(enc(p), torch.sin(p @ enc.B.T))
    enc(p).sum().backward()
    assert enc.B.grad is not None and enc.B.grad.abs().sum() > 0
    fixed = GaussianEncoder(num_features=16, learnable=False, seed=3)
    assert list(fixed.parameters()) == []
    torch.testing.assert_close(fixed.B, enc.B.detach())  # same seed, same draw
    # the std of B is sigma
    big = GaussianEncoder(num_features=3000, sigma=25.0, learnable=False)
    assert abs(big.B.std().item() - 25.0) < 1.0


def test_hash_grid_dense_level_interpolates_trilinearly():
    enc = HashGridEncoder(
        scale=1.0,
        num_levels=1,
        features_per_level=1,
        log2_hashmap_size=12,
        base_resolution=4,
        max_resolution=4,
        init_std=1.0,
    )
    assert bool(enc._dense[0])  # 5^3 = 125 vertices <= 4096: directly indexed
    table = enc.table.detach()[:, 0]

    def vertex(i, j, k):
        return table[i + 5 * (j + 5 * k)]

    # grid vertex (i, j, k) sits at u = (i, j, k) / 4, i.e. p = 2u - 1
    def p_of(u):
        return torch.tensor([u], dtype=torch.float32) * 2 - 1

    torch.testing.assert_close(enc(p_of([0.25, 0.5, 0.75]))[0, 0], vertex(1, 2, 3))
    # half-way along an x edge: the mean of its two vertices
    torch.testing.assert_close(
        enc(p_of([0.375, 0.5, 0.75]))[0, 0], (vertex(1, 2, 3) + vertex(2, 2, 3)) / 2
    )
    # cell centre: the mean of the 8 corners
    corners = torch.stack(
        [vertex(1 + a, 2 + b, 3 + c) for a in (0, 1) for b in (0, 1) for c in (0, 1)]
    )
    torch.testing.assert_close(enc(p_of([0.375, 0.625, 0.875]))[0, 0], corners.mean())


def test_hash_grid_hashing_levels_gradients_and_clamping():
    enc = HashGridEncoder(
        num_levels=4, log2_hashmap_size=8, base_resolution=4, max_resolution=64, seed=1
    )
    assert enc.resolutions == [4, 10, 25, 64]
    assert enc._dense.tolist() == [True, False, False, False]
    assert enc.table.shape == (125 + 3 * 256, 2)
    p = (torch.rand(50, 3) * 6 - 3).requires_grad_(True)
    out = enc(p)
    torch.testing.assert_close(out, enc(p.detach()))  # deterministic
    out.square().sum().backward()
    assert enc.table.grad.abs().sum() > 0
    assert p.grad is not None and torch.isfinite(p.grad).all() and p.grad.abs().sum() > 0
    # outside the box |scale * p| <= 1 the encoding is clamped to the boundary
    far = torch.tensor([[100.0, 0.0, 0.0]])
    edge = torch.tensor([[4.0, 0.0, 0.0]])
    torch.testing.assert_close(enc(far), enc(edge))
    other = HashGridEncoder(
        num_levels=4, log2_hashmap_size=8, base_resolution=4, max_resolution=64, seed=2
    )
    assert not torch.equal(other.table, enc.table)


def test_encoders_run_in_float64():
    for enc in (
        OffAxisEncoder(num_freqs=2),
        FourierEncoder(num_freqs=2),
        GaussianEncoder(num_features=4),
    ):
        out = enc.double()(torch.randn(3, 3, dtype=torch.float64))
        assert out.dtype == torch.float64
