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
