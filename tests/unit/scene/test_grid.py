"""The grid scene: a hash grid holding the field, a tiny decoder, its own learning rate."""

import pytest
import torch

from ffframework.assembly import build_map_by_name, latent_dim_of, scene_takes_encoder
from ffframework.interfaces import SceneNetwork
from ffframework.plugins.registry import build_by_name
from ffframework.renderers.latent import LatentRenderer
from ffframework.renderers.losses import feature_loss
from ffframework.scene.grid import GridField
from ffframework.scene.imap_mlp import ImapMLP

TINY = {"num_levels": 4, "log2_hashmap_size": 10, "base_resolution": 4, "max_resolution": 32}


def tiny(feature_dim=16, **kw):
    kw.setdefault("hidden_dim", 16)
    return GridField(feature_dim=feature_dim, **{**TINY, **kw})


def test_output_shapes_and_optional_heads():
    net = tiny(feature_dim=16, num_classes=3, colour=True)
    out = net(torch.randn(4, 6, 3))
    assert out.density.shape == (4, 6) and bool((out.density >= 0).all())
    assert out.latent.shape == (4, 6, 16) and out.semantics.shape == (4, 6, 3)
    assert out.colour.shape == (4, 6, 3)
    assert net(torch.randn(5, 3), with_latent=False).latent is None
    # the latent is the decoder's last activation when it has the decoder's width ...
    assert net.identity_latent and net.head.out_features == 1 + 3
    # ... and a linear head otherwise (naive rendering's k-dim features)
    wide = tiny(feature_dim=24)
    assert not wide.identity_latent and wide(torch.randn(7, 3)).latent.shape == (7, 24)
    assert wide(torch.randn(7, 3), with_latent=False).density.shape == (7,)
    assert tiny(feature_dim=0)(torch.randn(2, 3)).latent is None


def test_registry_builds_it_without_an_encoder_and_h_comes_from_its_settings():
    assert not scene_takes_encoder("grid") and scene_takes_encoder("imap_mlp")
    assert not scene_takes_encoder(("grid", {}))
    mods = build_map_by_name(8, 16, scene="grid", overrides={"scene": {**TINY, "hidden_dim": 16}})
    assert mods.encoder is None and isinstance(mods.scene, GridField)
    assert isinstance(mods.scene, SceneNetwork) and mods.scene.latent_dim == 16
    assert latent_dim_of({"scene": {"latent_dim": 32, "hidden_dim": 16}}) == 32
    assert latent_dim_of({"scene": {"hidden_dim": 16}}) == 16  # the MLP: its hidden width
    assert latent_dim_of({"latent_dim": 8, "scene": {"latent_dim": 32}}) == 8
    mlp = build_map_by_name(8, 16, encoder="fourier", overrides={"scene": {"hidden_dim": 16}})
    assert mlp.encoder is not None and isinstance(mlp.scene, ImapMLP)


def test_param_groups_give_the_grid_its_own_rate_and_cover_every_parameter_once():
    net = tiny(grid_lr_scale=4.0)
    groups = net.param_groups(0.01)
    assert [g["name"] for g in groups] == ["grid", "decoder"]
    assert groups[0]["lr"] == pytest.approx(0.04) and groups[1]["lr"] == pytest.approx(0.01)
    assert groups[0]["params"] == [net.grid.table]
    ids = [id(p) for g in groups for p in g["params"]]
    assert sorted(ids) == sorted(id(p) for p in net.parameters()) and len(set(ids)) == len(ids)
    # the MLP keeps the default: one group of everything
    mlp = build_by_name("scene", "imap_mlp", {"hidden_dim": 8, "num_layers": 1, "skip_layers": []},
                        encoder=net.grid, feature_dim=8)  # fmt: skip
    (only,) = mlp.param_groups(0.01)
    assert only["lr"] == 0.01 and len(only["params"]) == len(list(mlp.parameters()))


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_gradients_reach_the_grid_only_around_the_points(seed):
    net = tiny(num_classes=1, seed=seed)
    assert bool((net(torch.randn(50, 3)).density > 0).all())  # no dead density at the start
    pts = torch.tensor([[0.30, -0.20, 1.10], [0.31, -0.21, 1.12]])
    out = net(pts)
    (out.density.sum() + out.latent.square().sum() + out.semantics.sum()).backward()
    grad = net.grid.table.grad
    assert grad is not None and torch.isfinite(grad).all()
    touched = int((grad.abs().sum(1) > 0).sum())
    # two nearby points touch at most 8 vertices each per level: the update is local
    assert 0 < touched <= 2 * 8 * net.grid.num_levels
    assert touched < net.grid.table.shape[0] // 10
    for name, p in net.named_parameters():
        if name != "sem_weight":  # rows past num_classes are reserved
            assert p.grad is not None and p.grad.abs().sum() > 0, name


def test_a_tiny_fit_reduces_the_loss():
    torch.manual_seed(0)
    net = tiny(feature_dim=16, hidden_dim=16)
    renderer = LatentRenderer(feature_dim=8, latent_dim=16, n_coarse=8, n_fine=4)
    pts = torch.rand(256, 3) * 2 - 1
    target = torch.sin(3 * pts @ torch.randn(3, 8))  # a smooth feature field
    opt = torch.optim.Adam(
        net.param_groups(0.01) + [{"params": list(renderer.parameters()), "lr": 0.01}]
    )

    def loss() -> torch.Tensor:
        return feature_loss(renderer.decode(net(pts).latent), target)

    first = float(loss().detach())
    for _ in range(60):
        opt.zero_grad()
        value = loss()
        value.backward()
        opt.step()
    assert float(loss().detach()) < 0.5 * first


def test_classes_grow_without_changing_existing_logits():
    net = tiny(num_classes=1, max_classes=2)
    pts = torch.randn(5, 3)
    before = net(pts).semantics
    assert net.add_class() == 1
    after = net(pts).semantics
    torch.testing.assert_close(after[:, :1], before)
    with pytest.raises(RuntimeError, match="full"):
        net.add_class()


@pytest.mark.parametrize(
    ("kw", "msg"),
    [
        ({"hidden_dim": 128}, "hidden_dim"),
        ({"num_layers": 3}, "num_layers"),
        ({"grid_lr_scale": 0.0}, "grid_lr_scale"),
        ({"num_classes": 5, "max_classes": 4}, "num_classes"),
        ({"log2_hashmap_size": 31}, "log2_hashmap_size"),
    ],
)
def test_bad_settings_are_named(kw, msg):
    with pytest.raises(ValueError, match=msg):
        tiny(**kw)
    with pytest.raises(ValueError, match=r"\(\.\.\., 3\)"):
        tiny()(torch.zeros(4, 2))
