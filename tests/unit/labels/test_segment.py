"""Segmentation of a view from an analytic field: click rays, refit, full-frame readout."""

from types import SimpleNamespace

import pytest
import torch
from floats import assert_labels_agree
from torch import nn

from ffframework.interfaces import FieldOutput, Frame, Intrinsics, SceneNetwork
from ffframework.labels.heads import FeatureCosineHead, FeatureNNHead, SemanticMLPHead
from ffframework.labels.segment import (
    classify_view,
    refit_head,
    render_clicks,
    segment_view,
)
from ffframework.plugins.registry import build_by_name
from ffframework.slam.state import ClickRecord, Keyframe

INTR = Intrinsics(fx=20.0, fy=20.0, cx=8.0, cy=6.0, width=16, height=12)
CLICKS = [(2.5, 3.5, "a"), (12.5, 9.5, "b"), (7.5, 1.5, "c")]


class WallScene(SceneNetwork):
    """Test double: an opaque wall at z = 1.5 whose latent and logits vary along it."""

    latent_dim = 16

    def __init__(self):
        super().__init__()
        g = torch.Generator().manual_seed(0)
        self.B = nn.Parameter(3.0 * torch.randn(3, 16, generator=g))
        self.C = nn.Parameter(torch.randn(3, 3, generator=g))
        self.num_classes = 3

    def forward(self, points, with_latent=True):
        density = 40.0 * torch.sigmoid((points[..., 2] - 1.5) / 0.01)
        return FieldOutput(density, torch.sin(points @ self.B), points @ self.C)

    def add_class(self):
        raise NotImplementedError


@pytest.fixture(scope="module")
def field():
    torch.manual_seed(0)
    scene = WallScene()
    renderer = build_by_name(
        "renderer", "latent", {"n_coarse": 16, "n_fine": 8}, feature_dim=6, latent_dim=16
    )
    pose = torch.eye(4)
    pose[:3, 3] = torch.tensor([0.1, -0.2, 0.3])
    depth = torch.full((12, 16), 1.5)
    depth[9, 12] = 0.0  # one click without depth
    frame = Frame(0, 0.0, torch.rand(12, 16, 3), depth, INTR)
    kf = Keyframe.from_frame(0, frame, pose, None, "cpu", fixed=True)
    records = [ClickRecord(0, u, v, c, i) for i, (u, v, c) in enumerate(CLICKS)]
    state = SimpleNamespace(
        scene=scene,
        renderer=renderer,
        near=0.1,
        far=4.0,
        class_names=["a", "b", "c"],
        active_clicks=lambda: [(r, kf) for r in records],
    )
    return state, kf


def test_click_rays_are_rendered_at_their_keyframe(field):
    state, _ = field
    render, labels = render_clicks(state)
    assert labels.tolist() == [0, 1, 2]
    assert render.feature.shape == (3, 6) and render.semantics.shape == (3, 3)
    empty = SimpleNamespace(**{**vars(state), "active_clicks": lambda: []})
    assert render_clicks(empty)[0] is None


def test_feature_nn_readout_gives_each_clicked_pixel_its_class(field):
    state, kf = field
    head = FeatureNNHead(feature_dim=6)
    refit_head(head, state)
    assert head.class_names == ["a", "b", "c"] and head.anchors.shape == (3, 6)
    pred = segment_view(
        head, state.scene, state.renderer, INTR, kf.pose(), state.near, state.far,
        depth=kf.depth, readout="full",
    )  # fmt: skip
    assert pred.shape == (12, 16)
    for i, (u, v, _) in enumerate(CLICKS):
        assert pred[int(v), int(u)] == i  # the pixel's ray is the click ray: its own anchor wins


def test_one_render_serves_every_head_and_chunking_does_not_matter(field):
    state, kf = field
    heads = {
        "nn": FeatureNNHead(6),
        "cos": FeatureCosineHead(6, steps=20),
        "sem": SemanticMLPHead(6),
    }
    for h in heads.values():
        refit_head(h, state)
    a = classify_view(
        heads, state.scene, state.renderer, INTR, kf.pose(), 0.1, 4.0, depth=kf.depth, chunk=4096,
        readout="full",
    )  # fmt: skip
    b = classify_view(
        heads, state.scene, state.renderer, INTR, kf.pose(), 0.1, 4.0, depth=kf.depth, chunk=7,
        readout="full",
    )  # fmt: skip
    for name in heads:
        assert_labels_agree(a[name], b[name])  # other chunking: near ties may flip
        assert ((a[name] >= 0) & (a[name] < 3)).all()
    # the scene stays in the mode it was in
    assert state.scene.training and state.renderer.training
    with pytest.raises(ValueError, match="depth must have shape"):
        classify_view(
            heads, state.scene, state.renderer, INTR, kf.pose(), 0.1, 4.0, depth=torch.ones(3, 3)
        )


def test_click_anchors_from_the_front_end_where_the_click_has_no_depth(field):
    from ffframework.frontends.sampling import sample_features

    state, kf = field
    fmap = torch.randn(6, 3, 4, generator=torch.Generator().manual_seed(1))
    kf_feat = Keyframe.from_frame(
        0, Frame(0, 0.0, kf.rgb, kf.depth, INTR), kf.pose(), fmap, "cpu", fixed=True
    )
    records = [ClickRecord(0, u, v, c, i) for i, (u, v, c) in enumerate(CLICKS)]
    with_feats = SimpleNamespace(
        **{**vars(state), "active_clicks": lambda: [(r, kf_feat) for r in records]}
    )
    rendered, _ = render_clicks(with_feats)
    uv = torch.tensor([[u, v] for u, v, _ in CLICKS])
    two_d = sample_features(kf_feat.features.float(), uv, (12, 16))  # as the keyframe keeps it
    auto, _ = render_clicks(with_feats, anchors="auto")
    # click "b" (12.5, 9.5) lands on the depth hole: its anchor is the front-end's feature
    torch.testing.assert_close(auto.feature[1], two_d[1])
    torch.testing.assert_close(auto.feature[[0, 2]], rendered.feature[[0, 2]])
    assert not torch.allclose(rendered.feature[1], two_d[1])
    every, _ = render_clicks(with_feats, anchors="features")
    torch.testing.assert_close(every.feature, two_d)
    head = FeatureNNHead(feature_dim=6)
    refit_head(head, with_feats, anchors="features")
    torch.testing.assert_close(head.anchors, two_d)
    with pytest.raises(ValueError, match="anchors must be one of"):
        render_clicks(with_feats, anchors="2d")
