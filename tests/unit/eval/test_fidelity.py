"""Label-free feature fidelity on held-out frames: a fitted map scores above an unfitted one."""

from types import SimpleNamespace

import pytest
import torch
from spread import TEST_SEED
from torch import nn

from ffframework import geometry
from ffframework.encoders.fourier import FourierEncoder
from ffframework.eval.fidelity import (
    HeldOutFrame,
    click_features,
    feature_fidelity,
    held_out_indices,
)
from ffframework.frontends.sampling import feature_cell_centres
from ffframework.interfaces import FieldOutput, Intrinsics, SceneNetwork
from ffframework.renderers.latent import LatentRenderer

INTR = Intrinsics(fx=24.0, fy=24.0, cx=16.0, cy=12.0, width=32, height=24)
FEAT_HW = (6, 8)
K, H_LAT = 12, 16
WALL_Z = 1.5


class WallField(SceneNetwork):
    """A known wall at z = 1.5 and a learnable latent field (Fourier features + MLP)."""

    def __init__(self, seed: int):
        super().__init__()
        torch.manual_seed(seed)
        self.latent_dim = H_LAT
        self.num_classes = 0
        self.enc = FourierEncoder(scale=1.0, num_freqs=4)
        self.mlp = nn.Sequential(nn.Linear(self.enc.out_dim, 64), nn.ReLU(), nn.Linear(64, H_LAT))

    def forward(self, points, with_latent=True):
        density = 50.0 * torch.sigmoid((points[..., 2] - WALL_Z) / 0.01)
        lat = self.mlp(self.enc(points.reshape(-1, 3))).reshape(*points.shape[:-1], H_LAT)
        return FieldOutput(density, lat if with_latent else None, None)

    def add_class(self):
        raise NotImplementedError


def _pose(x: float, y: float) -> torch.Tensor:
    pose = torch.eye(4)
    pose[:3, 3] = torch.tensor([x, y, 0.0])
    return pose


def _frontend(pose: torch.Tensor, proj: torch.Tensor) -> torch.Tensor:
    """``(K, H', W')`` "front-end" features: a smooth function of the wall point seen."""
    uv = feature_cell_centres(FEAT_HW, (INTR.height, INTR.width))
    rays = geometry.generate_rays(uv, INTR, pose)
    pts = rays.origins + WALL_Z * rays.directions
    feats = torch.sin(pts[:, :2] @ proj[:2]) + 0.3 * torch.cos(2.0 * pts[:, :2] @ proj[2:4])
    return feats.T.reshape(K, *FEAT_HW)


def _frame(i: int, x: float, y: float, proj: torch.Tensor) -> HeldOutFrame:
    pose = _pose(x, y)
    depth = torch.full((INTR.height, INTR.width), WALL_Z)
    depth[:3] = 0.0  # rows without measured depth: rendered without a hint
    return HeldOutFrame(i, _frontend(pose, proj), pose, INTR, depth)


def _fit(scene, renderer, frames, steps: int) -> None:
    """Supervise the features at every cell centre of ``frames`` (the mapper's feature loss)."""
    opt = torch.optim.Adam([*scene.parameters(), *renderer.parameters()], lr=0.01)
    uv = feature_cell_centres(FEAT_HW, (INTR.height, INTR.width))
    for _ in range(steps):
        opt.zero_grad()
        loss = 0.0
        for fr in frames:
            rays = geometry.generate_rays(uv, INTR, fr.pose)
            out = renderer(scene, rays, 0.1, 4.0, torch.full((uv.shape[0],), WALL_Z))
            loss = loss + ((out.feature - fr.features.reshape(K, -1).T) ** 2).mean()
        loss.backward()
        opt.step()


@pytest.fixture(scope="module")
def setup():
    g = torch.Generator().manual_seed(TEST_SEED)
    proj = 2.0 * torch.randn(4, K, generator=g)
    keyframes = [_frame(i, x, y, proj) for i, (x, y) in enumerate([(-0.2, 0), (0.2, 0), (0, 0.15)])]
    held_out = [
        _frame(10 + i, x, y, proj) for i, (x, y) in enumerate([(0.05, 0.05), (-0.1, -0.05)])
    ]

    def build():
        scene = WallField(TEST_SEED)
        renderer = LatentRenderer(K, H_LAT, n_coarse=8, n_fine=4, sampling="depth_guided")
        return scene, renderer

    untrained = build()
    trained = build()
    _fit(*trained, keyframes, steps=150)
    return untrained, trained, held_out, keyframes


@pytest.mark.score
def test_a_fitted_map_reproduces_held_out_features(setup, score):
    untrained, trained, held_out, _ = setup
    before = feature_fidelity(*untrained, held_out, 0.1, 4.0, n_probes=6, seed=TEST_SEED)
    after = feature_fidelity(*trained, held_out, 0.1, 4.0, n_probes=6, seed=TEST_SEED)
    assert after["n_cells"] == 2 * 48 and after["n_frames"] == 2 and after["n_probes"] == 6
    assert after["probe_source"] == "held_out_cells"
    # measured over seeds 0-2 (1 thread): cosine before -0.04 .. 0.06, after 0.980 .. 0.988;
    # agreement before 0.08 .. 0.35, after 0.81 .. 0.98
    assert score("fidelity_cosine_after", after["mean_cosine"]) > 0.7, (before, after)
    assert after["mean_cosine"] > before["mean_cosine"] + 0.4, (before, after)
    assert score("fidelity_agreement_after", after["label_agreement"]) > 0.55, (before, after)
    assert after["label_agreement"] > before["label_agreement"] + 0.15, (before, after)


def test_click_probes_borders_and_errors(setup):
    _, trained, held_out, _ = setup
    probes = held_out[0].features.reshape(K, -1).T[[3, 20, 40]]
    rep = feature_fidelity(
        *trained, held_out, 0.1, 4.0, click_feats=probes, click_classes=torch.tensor([0, 1, 0])
    )
    assert rep["probe_source"] == "clicks" and rep["n_probes"] == 3
    assert 0.0 <= rep["label_agreement"] <= 1.0 and -1.0 <= rep["mean_cosine"] <= 1.0
    inner = feature_fidelity(*trained, held_out[:1], 0.1, 4.0, ignore_border=(1, 1))
    assert inner["n_cells"] == 4 * 6
    import json

    json.dumps(rep)  # a plain, serialisable dict
    with pytest.raises(ValueError, match="no held-out frames"):
        feature_fidelity(*trained, [], 0.1, 4.0)
    with pytest.raises(ValueError, match="leaves no cell"):
        feature_fidelity(*trained, held_out, 0.1, 4.0, ignore_border=(3, 0))
    with pytest.raises(ValueError, match="click features"):
        feature_fidelity(*trained, held_out, 0.1, 4.0, click_feats=torch.zeros(2, K + 1))


def test_held_out_indices_and_click_features_from_a_state(setup):
    _, _, held_out, keyframes = setup
    kfs = [
        SimpleNamespace(frame_index=i, features=keyframes[0].features, hw=(INTR.height, INTR.width))
        for i in (0, 4)
    ]
    clicks = [(SimpleNamespace(u=5.5, v=7.5, class_id=1), kfs[0])]
    state = SimpleNamespace(
        trajectory=lambda: (list(range(9)), [0.0] * 9, torch.eye(4).expand(9, 4, 4)),
        keyframe_list=lambda: kfs,
        active_clicks=lambda: clicks,
    )
    assert held_out_indices(state) == [1, 2, 3, 5, 6, 7, 8]
    assert held_out_indices(state, max_frames=3, exclude=[2]) == [1, 5, 7]
    feats, classes = click_features(state)
    assert feats.shape == (1, K) and classes.tolist() == [1]
    state.active_clicks = lambda: []
    assert click_features(state) == (None, None)
