import pytest
import torch

from ffframework.assembly import scene_kwargs
from ffframework.encoders.fourier import FourierEncoder
from ffframework.encoders.off_axis import OffAxisEncoder
from ffframework.interfaces import SceneNetwork
from ffframework.plugins.registry import build_by_name
from ffframework.scene.imap_mlp import ImapMLP


def tiny(feature_dim=8, **kw):
    kw.setdefault("hidden_dim", 32)
    return ImapMLP(FourierEncoder(num_freqs=2), feature_dim=feature_dim, **kw)


def test_builds_through_registry_with_contract_kwargs():
    net = build_by_name(
        "scene",
        "imap_mlp",
        {"hidden_dim": 16, "num_layers": 2, "skip_layers": [1]},
        **scene_kwargs(),
    )
    assert isinstance(net, SceneNetwork)
    assert net.latent_dim == 8 and net.num_classes == 0


def test_output_shapes_and_optional_heads():
    net = tiny(feature_dim=8, num_classes=3, colour=True)
    out = net(torch.randn(4, 6, 3))
    assert out.density.shape == (4, 6) and (out.density >= 0).all()
    assert out.latent.shape == (4, 6, 8)
    assert out.semantics.shape == (4, 6, 3)
    assert out.colour.shape == (4, 6, 3) and (out.colour >= 0).all() and (out.colour <= 1).all()
    bare = tiny(feature_dim=0)
    out = bare(torch.randn(5, 3))
    assert out.latent is None and out.semantics is None and out.colour is None
    assert out.density.shape == (5,)


def test_trunk_equals_concatenating_skip_implementation():
    net = tiny(feature_dim=0, num_layers=4, skip_layers=(2,))
    p = torch.randn(9, 3)
    enc = net.encoder(p)
    x = enc
    for i, layer in enumerate(net.layers):
        if i in net.skip_layers:
            x = torch.cat([x, enc], -1)
        x = torch.relu(layer(x))
    torch.testing.assert_close(net.trunk(p), x, atol=1e-6, rtol=1e-5)
    assert net.layers[2].in_features == 32 + net.encoder.out_dim


def test_latent_head_identity_when_feature_dim_is_hidden():
    net = tiny(feature_dim=32)
    assert net.identity_latent
    p = torch.randn(7, 3)
    torch.testing.assert_close(net(p).latent, net.trunk(p))
    lin = tiny(feature_dim=8)
    assert not lin.identity_latent
    assert lin.head.out_features == 1 + 8


def test_with_latent_false_skips_feature_head_only():
    net = tiny(feature_dim=8, num_classes=2, colour=True)
    p = torch.randn(11, 3)
    full, lean = net(p), net(p, with_latent=False)
    assert lean.latent is None
    torch.testing.assert_close(lean.density, full.density)
    torch.testing.assert_close(lean.semantics, full.semantics)
    torch.testing.assert_close(lean.colour, full.colour)


def test_add_class_keeps_existing_logits_and_optimiser_keeps_working():
    net = tiny(feature_dim=8, num_classes=2, max_classes=4)
    opt = torch.optim.SGD(net.parameters(), lr=0.1)  # built before the click
    p = torch.randn(20, 3)
    before = net(p).semantics.detach().clone()
    rows_before = net.sem_weight[:2].detach().clone()
    bias_before = net.sem_bias[:2].detach().clone()
    new = net.add_class()
    assert new == 2 and net.num_classes == 3
    after = net(p).semantics
    assert after.shape == (20, 3)
    # the structure: the old classes' weight rows are untouched (same tensor values,
    # no arithmetic in between, so exact equality is the property)
    assert torch.equal(net.sem_weight[:2].detach(), rows_before)
    assert torch.equal(net.sem_bias[:2].detach(), bias_before)
    # the logits: a matmul with one more output column may take another float32
    # kernel, so equal up to float32 rounding at the logits' scale
    torch.testing.assert_close(
        after[:, :2].detach(), before, rtol=1e-5, atol=1e-5 * float(before.abs().max())
    )
    # training the new class moves its logit through the optimiser created earlier
    target = torch.full((20,), 2)
    old_row = net.sem_weight[2].detach().clone()
    loss = torch.nn.functional.cross_entropy(after, target)
    loss.backward()
    opt.step()
    assert not torch.equal(net.sem_weight[2].detach(), old_row)
    # unused capacity rows get no gradient
    assert net.sem_weight.grad[3].abs().sum() == 0


def test_add_class_from_zero_and_capacity_error():
    net = tiny(max_classes=2)
    assert net(torch.zeros(1, 3)).semantics is None
    assert net.add_class() == 0
    assert net(torch.zeros(1, 3)).semantics.shape == (1, 1)
    net.add_class()
    with pytest.raises(RuntimeError, match="max_classes"):
        net.add_class()


def test_param_count_of_paper_model():
    net = ImapMLP(OffAxisEncoder(), feature_dim=256)  # h = 256, latent rendering
    d = net.encoder.out_dim
    assert d == 423
    trunk = (d * 256 + 256) + (256 * 256 + 256) + ((256 + d) * 256 + 256) + (256 * 256 + 256)
    heads = (256 + 1) + 64 * (256 + 1)
    assert net.param_count() == trunk + heads
    assert net.param_bytes() == 4 * net.param_count()
    g = 256 * 1536 + 1536  # the renderer's G for k = 1536
    total_mb = (net.param_bytes() + 4 * g) / 2**20
    assert 2.5 < total_mb < 3.5  # the paper's "scene representation of only 3 MB"


def test_seeded_init_is_reproducible_and_leaves_global_rng():
    state = torch.random.get_rng_state()
    a, b = tiny(seed=5), tiny(seed=5)
    assert torch.equal(torch.random.get_rng_state(), state)
    for pa, pb in zip(a.parameters(), b.parameters(), strict=True):
        assert torch.equal(pa, pb)
    c = tiny(seed=6)
    assert not torch.equal(a.layers[0].weight, c.layers[0].weight)


def test_bad_arguments_raise():
    with pytest.raises(ValueError, match=r"\(\.\.\., 3\)"):
        tiny()(torch.zeros(3, 4))
    with pytest.raises(ValueError, match="skip_layers"):
        tiny(skip_layers=(0,))
    with pytest.raises(TypeError, match="encoder"):
        ImapMLP("fourier", feature_dim=3)


def test_gradients_reach_every_used_parameter():
    net = tiny(feature_dim=8, num_classes=2, colour=True)
    out = net(torch.randn(30, 3))
    (
        out.density.sum() + out.latent.square().sum() + out.semantics.sum() + out.colour.sum()
    ).backward()
    for name, p in net.named_parameters():
        assert p.grad is not None, name
        assert p.grad.abs().sum() > 0, name
