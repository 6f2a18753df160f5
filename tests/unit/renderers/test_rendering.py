import pytest
import torch
from render_analytic import AnalyticScene, forward_rays, uniform, wall

from ffframework.assembly import renderer_kwargs
from ffframework.encoders.fourier import FourierEncoder
from ffframework.geometry import generate_rays, se3_exp
from ffframework.interfaces import Intrinsics, Rays, Renderer
from ffframework.plugins.registry import build_by_name
from ffframework.renderers.latent import LatentRenderer
from ffframework.renderers.losses import feature_loss, geometric_loss
from ffframework.renderers.naive import NaiveRenderer
from ffframework.scene.imap_mlp import ImapMLP

MODES = ["hierarchical", "stratified", "depth_guided"]


@pytest.mark.parametrize("name", ["latent", "naive"])
def test_registry_builds_and_scene_feature_dim(name):
    r = build_by_name("renderer", name, {"n_coarse": 4, "n_fine": 2}, **renderer_kwargs())
    assert isinstance(r, Renderer)
    assert r.feature_dim == 8
    assert r.scene_feature_dim == (16 if name == "latent" else 8)
    if name == "latent":
        assert isinstance(r.G, torch.nn.Linear) and (r.G.in_features, r.G.out_features) == (16, 8)
        assert any(p is r.G.weight for p in r.parameters())
    assert LatentRenderer(feature_dim=0, latent_dim=16).scene_feature_dim == 0


@pytest.mark.parametrize("sampling", MODES)
def test_density_step_gives_its_depth(sampling):
    z0 = 2.3
    scene = AnalyticScene(wall(z0))
    rays = forward_rays(64, tilt=0.3)
    r = LatentRenderer(0, 4, n_coarse=32, n_fine=12, sampling=sampling).eval()
    out = r(scene, rays, 0.5, 5.0, depth_hint=torch.full((64,), z0))
    bin_w = 4.5 / (44 if sampling == "stratified" else 32)
    # the first sample at or behind the wall takes (almost) all the weight
    assert (out.depth - z0).abs().max() < bin_w
    torch.testing.assert_close(out.acc, torch.ones(64))
    assert out.depth_var.max() < bin_w**2
    first_in = (
        torch.where(out.z_vals >= z0, out.z_vals, torch.full_like(out.z_vals, 1e9)).min(-1).values
    )
    torch.testing.assert_close(out.depth, first_in, atol=1e-4, rtol=0)


def test_hierarchical_and_depth_guided_samples_concentrate_at_surface():
    z0 = 3.0
    scene = AnalyticScene(wall(z0))
    rays = forward_rays(16)
    near, far = 0.5, 5.0
    h = LatentRenderer(0, 4, n_coarse=32, n_fine=12, sampling="hierarchical").eval()
    out = h(scene, rays, near, far)
    bin_w = (far - near) / 32
    # coarse samples sit at bin centres; the wall lies between coarse samples 17 and 18
    t17, t18 = near + 17.5 * bin_w, near + 18.5 * bin_w
    assert t17 < z0 < t18
    n_between = ((out.z_vals > t17 + 1e-5) & (out.z_vals < t18 - 1e-5)).sum(-1)
    assert (n_between == 12).all()  # every fine sample lands in the interval holding the wall
    assert ((out.depth - z0) >= 0).all() and ((out.depth - z0) < bin_w / 12 + 1e-4).all()
    s = LatentRenderer(0, 4, n_coarse=32, n_fine=12, sampling="stratified").eval()
    assert ((s(scene, rays, near, far).depth - z0).abs() > 2 * (out.depth - z0).abs()).all()
    # depth-guided: fine samples in +-band around the hint where the hint is valid ...
    hint = torch.tensor([2.0] * 8 + [0.0] * 8)
    g = LatentRenderer(
        0, 4, n_coarse=32, n_fine=12, sampling="depth_guided", depth_band=0.05
    ).eval()
    og = g(scene, rays, near, far, depth_hint=hint)
    in_band = ((og.z_vals >= 1.95 - 1e-5) & (og.z_vals <= 2.05 + 1e-5)).sum(-1)
    assert (in_band[:8] >= 12).all()
    # ... and hierarchical importance samples (around the wall) where it is not
    torch.testing.assert_close(og.z_vals[8:], out.z_vals[8:])


def test_uniform_density_renderer_matches_analytic_transmittance():
    rho, near, far = 0.4, 0.5, 4.5
    rays = forward_rays(8, tilt=0.5)
    norm = rays.directions.norm(dim=-1)
    r = LatentRenderer(0, 4, n_coarse=20, n_fine=0).eval()
    out = r(AnalyticScene(uniform(rho)), rays, near, far)
    t = out.z_vals
    trans = torch.exp(-rho * norm[:, None] * (t - t[:, :1]))
    # the last interval is open: the last sample absorbs what is left
    delta = torch.cat([t[:, 1:] - t[:, :-1], torch.full_like(t[:, -1:], torch.inf)], -1)
    delta = delta * norm[:, None]
    torch.testing.assert_close(
        out.weights, trans * (1 - torch.exp(-rho * delta)), atol=1e-6, rtol=1e-5
    )
    # the weights before the open end: the analytic opacity up to the last sample
    torch.testing.assert_close(out.weights[:, :-1].sum(-1), 1 - trans[:, -1], atol=1e-6, rtol=1e-5)
    torch.testing.assert_close(out.acc, torch.ones_like(out.acc), atol=1e-6, rtol=1e-5)


def test_features_and_semantics_are_weighted_sums():
    scene = AnalyticScene(uniform(0.8), feature_dim=4)
    rays = forward_rays(5, tilt=0.2)
    r = NaiveRenderer(4, n_coarse=16, n_fine=8).eval()
    out = r(scene, rays, 0.5, 3.0)
    pts = rays.origins[:, None] + out.z_vals[..., None] * rays.directions[:, None]
    expect = (out.weights[..., None] * torch.cat([pts, torch.ones_like(pts[..., :1])], -1)).sum(1)
    torch.testing.assert_close(out.feature, expect, atol=1e-5, rtol=1e-5)
    torch.testing.assert_close(
        out.semantics[:, 0], (out.weights * pts[..., 2]).sum(1), atol=1e-5, rtol=1e-5
    )
    torch.testing.assert_close(out.depth, (out.weights * out.z_vals).sum(1))
    torch.testing.assert_close(
        out.depth_var, (out.weights * (out.z_vals - out.depth[:, None]) ** 2).sum(1)
    )


def test_latent_and_naive_agree_when_g_is_identity():
    h = 16
    scene = ImapMLP(FourierEncoder(num_freqs=2), feature_dim=h, hidden_dim=h, num_classes=2).eval()
    lat = LatentRenderer(feature_dim=h, latent_dim=h).eval()
    with torch.no_grad():
        lat.G.weight.copy_(torch.eye(h))
        lat.G.bias.zero_()
    nai = NaiveRenderer(feature_dim=h).eval()
    assert lat.scene_feature_dim == nai.scene_feature_dim == h
    rays = forward_rays(32, tilt=0.4)
    a, b = lat(scene, rays, 0.2, 4.0), nai(scene, rays, 0.2, 4.0)
    torch.testing.assert_close(a.feature, b.feature)
    torch.testing.assert_close(a.depth, b.depth)
    torch.testing.assert_close(a.semantics, b.semantics)


@pytest.mark.parametrize("cls", [LatentRenderer, NaiveRenderer])
def test_eval_is_deterministic_and_train_is_seeded_random(cls):
    r = cls(feature_dim=8, latent_dim=16, n_coarse=8, n_fine=4)
    scene = ImapMLP(FourierEncoder(num_freqs=2), feature_dim=r.scene_feature_dim, hidden_dim=16)
    rays = forward_rays(10, tilt=0.3)
    r.eval()
    a, b = r(scene, rays, 0.5, 3.0), r(scene, rays, 0.5, 3.0)
    assert torch.equal(a.z_vals, b.z_vals) and torch.equal(a.feature, b.feature)
    r.train()
    c = r(scene, rays, 0.5, 3.0, generator=torch.Generator().manual_seed(4))
    d = r(scene, rays, 0.5, 3.0, generator=torch.Generator().manual_seed(4))
    e = r(scene, rays, 0.5, 3.0, generator=torch.Generator().manual_seed(5))
    assert torch.equal(c.z_vals, d.z_vals) and torch.equal(c.feature, d.feature)
    assert not torch.equal(c.z_vals, e.z_vals)
    assert not torch.equal(c.z_vals, a.z_vals)


@pytest.mark.parametrize("cls", [LatentRenderer, NaiveRenderer])
def test_gradients_reach_network_renderer_and_camera_pose(cls):
    k = 8
    r = cls(feature_dim=k, latent_dim=16, n_coarse=8, n_fine=4)
    scene = ImapMLP(
        FourierEncoder(num_freqs=3), feature_dim=r.scene_feature_dim, hidden_dim=16, num_classes=2
    )
    with torch.no_grad():  # a tiny ReLU net can start with zero density everywhere
        scene.head.bias[0] = 1.0
    intr = Intrinsics(50.0, 50.0, 32.0, 24.0, 64, 48)
    xi = torch.zeros(6, requires_grad=True)
    t0 = torch.eye(4)
    t0[:3, 3] = torch.tensor([0.1, -0.2, 0.3])
    pose = t0 @ se3_exp(xi)
    pix = torch.rand(40, 2) * torch.tensor([64.0, 48.0])
    rays = generate_rays(pix, intr, pose)
    out = r(scene, rays, 0.3, 4.0, generator=torch.Generator().manual_seed(0))
    loss = geometric_loss(out, torch.rand(40) * 2 + 1) + feature_loss(
        out.feature, torch.randn(40, k)
    )
    loss = loss + out.semantics.square().mean()
    loss.backward()
    assert xi.grad is not None and torch.isfinite(xi.grad).all() and xi.grad.abs().sum() > 0
    for name, p in scene.named_parameters():
        assert p.grad is not None and p.grad.abs().sum() > 0, name
    for name, p in r.named_parameters():
        assert p.grad is not None and p.grad.abs().sum() > 0, name


@pytest.mark.parametrize("cls", [LatentRenderer, NaiveRenderer])
def test_k_1536(cls):
    r = cls(feature_dim=1536, latent_dim=32, n_coarse=8, n_fine=4)
    scene = ImapMLP(FourierEncoder(num_freqs=2), feature_dim=r.scene_feature_dim, hidden_dim=32)
    out = r(scene, forward_rays(6), 0.5, 3.0)
    assert out.feature.shape == (6, 1536)
    out.feature.sum().backward()
    expected_latent = 32 if cls is LatentRenderer else 1536
    assert out.latent.shape == (6, expected_latent)


def test_features_false_skips_feature_head():
    r = NaiveRenderer(feature_dim=8, n_coarse=8, n_fine=4).eval()
    scene = ImapMLP(FourierEncoder(num_freqs=2), feature_dim=8, hidden_dim=16, num_classes=1)
    full = r(scene, forward_rays(5), 0.5, 3.0)
    lean = r(scene, forward_rays(5), 0.5, 3.0, features=False)
    assert lean.feature is None and lean.latent is None
    torch.testing.assert_close(lean.depth, full.depth)
    torch.testing.assert_close(lean.semantics, full.semantics)
    # a scene without with_latent support still works
    lean2 = r(AnalyticScene(uniform(1.0), 8), forward_rays(5), 0.5, 3.0, features=False)
    assert lean2.feature is None


def test_per_ray_bounds_and_errors():
    r = LatentRenderer(0, 4, n_coarse=8, n_fine=4).eval()
    scene = AnalyticScene(wall(2.0))
    rays = forward_rays(4)
    out = r(scene, rays, torch.full((4,), 0.5), torch.tensor([3.0, 3.0, 4.0, 5.0]))
    assert (out.z_vals[:, -1] <= torch.tensor([3.0, 3.0, 4.0, 5.0])).all()
    with pytest.raises(ValueError, match="far must exceed near"):
        r(scene, rays, 2.0, 1.0)
    with pytest.raises(ValueError, match="NaN"):
        r(scene, Rays(torch.full((4, 3), float("nan")), rays.directions), 0.5, 3.0)
    with pytest.raises(ValueError, match="depth_hint"):
        r(scene, rays, 0.5, 3.0, depth_hint=torch.ones(3))
    with pytest.raises(ValueError, match="sampling"):
        LatentRenderer(0, 4, sampling="uniform")
    lat = LatentRenderer(8, 16).eval()
    with pytest.raises(ValueError, match="scene_feature_dim"):
        lat(AnalyticScene(uniform(1.0), feature_dim=4), rays, 0.5, 3.0)


def test_float64_pose_with_float32_network():
    r = LatentRenderer(feature_dim=4, latent_dim=16, n_coarse=6, n_fine=3).eval()
    scene = ImapMLP(FourierEncoder(num_freqs=2), feature_dim=16, hidden_dim=16)
    intr = Intrinsics(20.0, 20.0, 8.0, 6.0, 16, 12)
    rays = generate_rays(torch.rand(7, 2) * 10, intr, torch.eye(4, dtype=torch.float64))
    out = r(scene, rays, 0.5, 3.0)
    assert out.feature.shape == (7, 4) and torch.isfinite(out.depth).all()
