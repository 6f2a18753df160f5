"""Label heads: nearest-anchor rule, cosine classifier, semantic argmax, class growth."""

import pytest
import torch

from ffframework.interfaces import RenderOutput
from ffframework.labels.heads import (
    FeatureCosineHead,
    FeatureNNHead,
    SemanticMLPHead,
    nearest_anchor,
)
from ffframework.plugins.registry import build_by_name


def _render(feature=None, semantics=None, n=None):
    n = n or (feature if feature is not None else semantics).shape[0]
    z = torch.zeros(n)
    return RenderOutput(
        depth=z,
        depth_var=z,
        weights=torch.zeros(n, 1),
        z_vals=torch.zeros(n, 1),
        feature=feature,
        semantics=semantics,
    )


def test_nearest_anchor_uses_cosine_not_euclidean():
    anchors = torch.tensor([[1.0, 0.0], [10.0, 10.0]])
    classes = torch.tensor([0, 1])
    # (0.2, 0.2) is Euclidean-closer to anchor 0 but points along anchor 1
    feats = torch.tensor([[0.2, 0.2], [5.0, 0.1], [0.0, 3.0]])
    assert nearest_anchor(feats, anchors, classes).tolist() == [1, 0, 1]


def test_nearest_anchor_without_anchors_abstains_and_checks_shapes():
    assert (
        nearest_anchor(
            torch.ones(3, 2), torch.zeros(0, 2), torch.zeros(0, dtype=torch.long)
        ).tolist()
        == [-1] * 3
    )
    with pytest.raises(ValueError, match="channels"):
        nearest_anchor(torch.ones(3, 2), torch.ones(1, 3), torch.zeros(1, dtype=torch.long))
    with pytest.raises(ValueError, match="anchor classes"):
        nearest_anchor(torch.ones(3, 2), torch.ones(2, 2), torch.zeros(1, dtype=torch.long))


def test_feature_nn_head_fit_and_predict():
    head = FeatureNNHead(feature_dim=3)
    assert head.predict(_render(torch.ones(2, 3))).tolist() == [-1, -1]
    assert head.add_class("mug") == 0 and head.add_class("book") == 1 and head.add_class("mug") == 0
    clicks = torch.tensor([[1.0, 0, 0], [0, 1.0, 0]])
    head.fit(_render(clicks), torch.tensor([0, 1]))
    pred = head.predict(_render(torch.tensor([[0.9, 0.1, 0.0], [0.1, 2.0, 0.3], [3.0, 0.0, 1.0]])))
    assert pred.tolist() == [0, 1, 0]


def test_fit_rejects_bad_labels_and_dims():
    head = FeatureNNHead(feature_dim=3)
    head.add_class("a")
    with pytest.raises(ValueError, match="call add_class"):
        head.fit(_render(torch.ones(1, 3)), torch.tensor([1]))
    with pytest.raises(ValueError, match="feature_dim=3"):
        head.fit(_render(torch.ones(1, 4)), torch.tensor([0]))
    with pytest.raises(
        ValueError, match=r"labels \(one per click ray\) must have shape \(2,\), got \(1,\)"
    ):
        head.fit(_render(torch.ones(2, 3)), torch.tensor([0]))
    with pytest.raises(ValueError, match="reads rendered 'feature'"):
        head.predict(_render(semantics=torch.ones(2, 1)))


def test_semantic_head_argmax_and_growth():
    head = SemanticMLPHead(feature_dim=0)
    sem = torch.tensor([[2.0, 1.0, 5.0], [0.0, 3.0, 1.0]])
    assert head.predict(_render(semantics=sem)).tolist() == [-1, -1]
    head.sync_classes(["a", "b"])
    # a third logit the head does not know yet is never predicted
    assert head.predict(_render(semantics=sem)).tolist() == [0, 1]
    head.sync_classes(["a", "b", "c"])
    assert head.predict(_render(semantics=sem)).tolist() == [2, 1]
    with pytest.raises(ValueError, match="does not extend"):
        head.sync_classes(["b"])


def test_cosine_head_learns_margin_beyond_nearest_anchor():
    torch.manual_seed(0)
    head = FeatureCosineHead(feature_dim=2, temperature=10.0, steps=200, lr=0.05)
    for n in ("a", "b"):
        head.add_class(n)
    # two clicks per class; class "b" clicks lie on both sides of a class-"a" click
    feats = torch.tensor([[1.0, 0.05], [1.0, -0.05], [1.0, 0.6], [1.0, 0.8]])
    labels = torch.tensor([0, 0, 1, 1])
    head.fit(_render(feats), labels)
    assert head.last_loss is not None and head.last_loss < 0.3
    assert head.predict(_render(feats)).tolist() == labels.tolist()
    # deterministic: no random initialisation
    w = head.weight.clone()
    head.fit(_render(feats), labels)
    torch.testing.assert_close(head.weight, w)


def test_heads_build_through_the_registry_with_feature_dim():
    for name, cls in [
        ("semantic_mlp", SemanticMLPHead),
        ("feature_nn", FeatureNNHead),
        ("feature_cosine", FeatureCosineHead),
    ]:
        head = build_by_name("label_head", name, feature_dim=5)
        assert isinstance(head, cls) and head.feature_dim == 5 and head.num_classes == 0
