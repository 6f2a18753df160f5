import math

import pytest
import torch

from ffframework.interfaces import RenderOutput
from ffframework.renderers.losses import (
    feature_loss,
    geometric_loss,
    normalised_depth_error,
    photometric_loss,
    semantic_loss,
)


def render(depth, var):
    depth = torch.tensor(depth, requires_grad=True)
    var = torch.tensor(var)
    n = depth.shape[0]
    return RenderOutput(
        depth=depth, depth_var=var, weights=torch.ones(n, 1), z_vals=torch.ones(n, 1)
    )


def test_geometric_loss_is_imap_normalised_l1_over_valid_depth():
    r = render([1.0, 2.0, 3.0], [0.01, 0.04, 1.0])
    gt = torch.tensor([1.1, 0.0, 2.0])  # the middle pixel has no depth
    loss = geometric_loss(r, gt, var_eps=0.0)
    expected = (0.1 / 0.1 + 1.0 / 1.0) / 2
    assert math.isclose(loss.item(), expected, rel_tol=1e-5)
    loss.backward()
    assert r.depth.grad[1] == 0 and r.depth.grad[0] != 0


def test_geometric_loss_without_valid_depth_is_zero_but_differentiable():
    r = render([1.0, 2.0], [0.1, 0.1])
    loss = geometric_loss(r, torch.zeros(2))
    assert loss.item() == 0.0
    loss.backward()
    with pytest.raises(ValueError, match="does not match"):
        geometric_loss(r, torch.zeros(3))


def test_feature_loss_l2_with_mask():
    pred = torch.tensor([[1.0, 2.0], [0.0, 0.0]])
    target = torch.tensor([[0.0, 0.0], [5.0, 5.0]])
    assert math.isclose(feature_loss(pred, target).item(), (1 + 4 + 25 + 25) / 4)
    mask = torch.tensor([True, False])
    assert math.isclose(feature_loss(pred, target, mask).item(), (1 + 4) / 2)
    assert feature_loss(pred, target, torch.tensor([False, False])).item() == 0.0
    with pytest.raises(ValueError, match=r"\(N, k\)"):
        feature_loss(pred, target[:, :1])


def test_feature_loss_cosine_ignores_norm_and_sums_with_l2():
    pred = torch.tensor([[2.0, 0.0], [0.0, 1.0]])
    target = torch.tensor([[5.0, 0.0], [1.0, 0.0]])  # same direction; orthogonal
    assert math.isclose(feature_loss(pred, target, kind="cosine").item(), (0 + 1) / 2)
    scaled = feature_loss(3 * pred, target, kind="cosine")  # a feature's norm does not count
    assert math.isclose(scaled.item(), 0.5, rel_tol=1e-6)
    both = feature_loss(pred, target, kind="l2+cosine").item()
    assert math.isclose(both, feature_loss(pred, target).item() + 0.5, rel_tol=1e-6)
    mask = torch.tensor([True, False])
    assert feature_loss(pred, target, mask, kind="cosine").item() == pytest.approx(0.0, abs=1e-6)
    pred.requires_grad_(True)
    feature_loss(pred, target, kind="cosine").backward()
    assert torch.isfinite(pred.grad).all() and pred.grad.abs().sum() > 0
    with pytest.raises(ValueError, match="kind must be one of"):
        feature_loss(pred, target, kind="cos")


def test_feature_loss_l2_normalised_weighs_every_cell_alike():
    # targets of norms 1 and 3 along x and y: both rescaled to the mean norm 2
    target = torch.tensor([[1.0, 0.0], [0.0, 3.0]])
    pred = torch.tensor([[2.0, 0.0], [0.0, 2.0]])
    assert feature_loss(pred, target, kind="l2_normalised").item() == pytest.approx(0.0, abs=1e-6)
    assert feature_loss(pred, target).item() == pytest.approx((1 + 1) / 4)
    # a cell's error counts the same whatever its target's norm
    off = feature_loss(torch.tensor([[2.0, 1.0], [0.0, 2.0]]), target, kind="l2_normalised")
    off2 = feature_loss(torch.tensor([[2.0, 0.0], [1.0, 2.0]]), target, kind="l2_normalised")
    assert off.item() == pytest.approx(off2.item()) == pytest.approx(1 / 4)
    # a zero target stays finite
    zero = feature_loss(pred, torch.zeros(2, 2), kind="l2_normalised")
    assert torch.isfinite(zero)


def test_semantic_loss_ignores_and_validates():
    logits = torch.tensor([[2.0, 0.0], [0.0, 2.0], [5.0, -5.0]])
    labels = torch.tensor([0, -1, 1])
    expected = torch.nn.functional.cross_entropy(logits[[0, 2]], labels[[0, 2]])
    torch.testing.assert_close(semantic_loss(logits, labels), expected)
    assert semantic_loss(logits, torch.full((3,), -1)).item() == 0.0
    with pytest.raises(ValueError, match="labels must lie"):
        semantic_loss(logits, torch.tensor([0, 1, 2]))


def test_photometric_loss_l1():
    assert math.isclose(photometric_loss(torch.zeros(2, 3), torch.full((2, 3), 0.5)).item(), 0.5)
    with pytest.raises(ValueError):
        photometric_loss(torch.zeros(2, 4), torch.zeros(2, 4))


def test_normalised_depth_error_nan_where_invalid():
    r = render([1.0, 2.0, 3.0], [0.1, 0.1, 0.1])
    err = normalised_depth_error(r, torch.tensor([2.0, 0.0, 3.0]))
    assert math.isclose(err[0].item(), 0.5)
    assert math.isnan(err[1].item())
    assert err[2].item() == 0.0
