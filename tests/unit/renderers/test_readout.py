"""The full-frame readout: the cheap band / coarse-hole path against the full render."""

import ast
from pathlib import Path

import pytest
import torch
from floats import assert_labels_agree, label_agreement
from spread import TEST_SEED
from torch import nn

from ffframework.interfaces import FieldOutput, Intrinsics, SceneNetwork
from ffframework.labels.heads import FeatureCosineHead, FeatureNNHead, SemanticMLPHead
from ffframework.labels.segment import as_render_output, classify_view, latent_classifier
from ffframework.renderers.latent import LatentRenderer
from ffframework.renderers.readout import measured_mask, readout_image, readout_view, render_frame

INTR = Intrinsics(fx=30.0, fy=30.0, cx=16.0, cy=12.0, width=32, height=24)
WALL_Z = 1.5


class BoxScene(SceneNetwork):
    """Test double: a wall at z = 1.5 with a box in front; latent and logits vary in space."""

    def __init__(self, seed: int, latent_dim: int = 16, classes: int = 3):
        super().__init__()
        g = torch.Generator().manual_seed(seed)
        self.latent_dim = latent_dim
        self.B = nn.Parameter(2.0 * torch.randn(3, latent_dim, generator=g))
        self.C = nn.Parameter(torch.randn(latent_dim, classes, generator=g))
        self.num_classes = classes

    def forward(self, points, with_latent=True):
        x, y, z = points[..., 0], points[..., 1], points[..., 2]
        wall = torch.sigmoid((z - WALL_Z) / 0.01)
        box = (
            torch.sigmoid((z - 1.0) / 0.01)
            * torch.sigmoid((0.2 - x.abs()) / 0.01)
            * torch.sigmoid((0.15 - y.abs()) / 0.01)
        )
        density = 60.0 * torch.maximum(wall, box)
        latent = torch.sin(points @ self.B)
        return FieldOutput(density, latent if with_latent else None, latent @ self.C)

    def add_class(self):
        raise NotImplementedError


def _view(seed: int):
    scene = BoxScene(seed)
    renderer = LatentRenderer(
        feature_dim=24,
        latent_dim=16,
        n_coarse=16,
        n_fine=8,
        sampling="depth_guided",
        seed=seed,
    )
    pose = torch.eye(4)
    full = render_frame(renderer, scene, INTR, pose, 0.1, 4.0)
    depth = full["depth"].clone()  # the measured depth: here the true surface
    depth[2:9, 3:14] = 0.0  # a hole across the box edge
    depth[:, -2:] = 0.0  # and a strip at the border
    return scene, renderer, pose, depth


def _heads(scene, renderer, pose, depth, seed):
    """Feature and semantic heads fitted on the full render of a few pixels."""
    g = torch.Generator().manual_seed(seed)
    ref = as_render_output(render_frame(renderer, scene, INTR, pose, 0.1, 4.0, depth=depth))
    pix = torch.randperm(INTR.width * INTR.height, generator=g)[:6]
    labels = torch.tensor([0, 1, 2, 0, 1, 2])
    n = ref.depth.shape[0]
    click = type(ref)(
        **{k: v[pix] if v is not None and v.shape[:1] == (n,) else v for k, v in vars(ref).items()}
    )
    heads = {
        "nn": FeatureNNHead(24),
        "cos": FeatureCosineHead(24, steps=20),
        "sem": SemanticMLPHead(24),
    }
    for h in heads.values():
        for name in "abc":
            h.add_class(name)
        h.fit(click, labels)
    return heads


@pytest.mark.score
def test_fast_readout_agrees_with_the_full_render(score):
    scene, renderer, pose, depth = _view(TEST_SEED)
    heads = _heads(scene, renderer, pose, depth, TEST_SEED)
    full = classify_view(heads, scene, renderer, INTR, pose, 0.1, 4.0, depth=depth, readout="full")
    fast = classify_view(
        heads, scene, renderer, INTR, pose, 0.1, 4.0, depth=depth, readout="fast", hole_stride=2
    )
    for name in heads:
        assert fast[name].shape == (24, 32) and bool((fast[name] >= 0).all())
        agree = label_agreement(fast[name], full[name])
        # measured over seeds 0-2 (1 thread): nn 0.983 .. 0.996, cos 0.990 .. 0.993,
        # sem 0.982 .. 0.992
        assert score(f"fast_vs_full[{name}]", agree) > 0.9, (name, agree)


def test_band_pixels_match_the_full_render_and_holes_are_filled():
    scene, renderer, pose, depth = _view(TEST_SEED)
    full = render_frame(renderer, scene, INTR, pose, 0.1, 4.0, depth=depth)
    fast = readout_image(
        renderer, scene, INTR, pose, 0.1, 4.0, depth=depth, band_samples=4, hole_stride=4
    )
    assert set(fast) == set(full)
    for key in full:
        assert fast[key].shape == full[key].shape, key
    has = depth > 0
    # away from the box's silhouette (where the full render blends two surfaces and the
    # "measured" depth is that blend) the band finds the same surface
    err = (fast["depth"][has] - full["depth"][has]).abs()
    assert float(err.median()) < 0.01 and float((err < 0.02).float().mean()) > 0.9
    cos = torch.nn.functional.cosine_similarity(fast["feature"][has], full["feature"][has], dim=1)
    assert float(cos.median()) > 0.99 and float((cos > 0.95).float().mean()) > 0.9
    # holes are interpolated from the coarse grid: the surface is still found
    assert float(fast["acc"][~has].min()) > 0.99
    assert float((fast["depth"][~has] - full["depth"][~has]).abs().median()) < 0.05
    # hole_stride=1 renders holes at full resolution through the renderer's own pipeline
    one = readout_image(renderer, scene, INTR, pose, 0.1, 4.0, depth=depth, hole_stride=1)
    nohint = render_frame(renderer, scene, INTR, pose, 0.1, 4.0)
    torch.testing.assert_close(one["latent"][~has], nohint["latent"][~has])
    # scene and renderer are back in training mode
    assert scene.training and renderer.training


def test_skip_holes_renders_only_the_measured_pixels():
    scene, renderer, pose, depth = _view(TEST_SEED)
    depth[0, 0] = 9.0  # beyond far: no band inside the bounds, a hole too
    has = measured_mask(depth, 0.1, 4.0)
    assert not bool(has[0, 0]) and not bool(has[2, 3]) and bool(has[20, 20])
    got = []
    readout_view(
        renderer, scene, INTR, pose, 0.1, 4.0, lambda idx, out: got.append(idx),
        depth=depth, skip_holes=True,
    )  # fmt: skip
    seen = torch.cat(got).sort().values
    torch.testing.assert_close(seen, torch.nonzero(has.reshape(-1)).squeeze(1))
    heads = _heads(scene, renderer, pose, depth, TEST_SEED)
    kept = classify_view(
        heads, scene, renderer, INTR, pose, 0.1, 4.0, depth=depth, readout="fast",
        skip_holes=True,
    )  # fmt: skip
    every = classify_view(heads, scene, renderer, INTR, pose, 0.1, 4.0, depth=depth, readout="fast")
    for name in heads:
        assert bool((kept[name][~has] == -1).all()) and bool((kept[name][has] >= 0).all())
        assert torch.equal(kept[name][has], every[name][has])  # one code path, same chunks


def test_no_depth_all_holes_and_latent_only():
    scene, renderer, pose, _ = _view(TEST_SEED)
    none = readout_image(renderer, scene, INTR, pose, 0.1, 4.0, depth=None, hole_stride=3)
    zeros = torch.zeros(24, 32)
    zero = readout_image(renderer, scene, INTR, pose, 0.1, 4.0, depth=zeros, hole_stride=3)
    for key in none:
        torch.testing.assert_close(none[key], zero[key])
    assert none["latent"].shape == (24, 32, 16) and float(none["acc"].min()) > 0.99
    lat = readout_image(renderer, scene, INTR, pose, 0.1, 4.0, decode=False, hole_stride=3)
    assert "feature" not in lat and "latent" in lat
    geo = readout_image(renderer, scene, INTR, pose, 0.1, 4.0, features=False)
    assert "latent" not in geo and geo["depth"].shape == (24, 32)
    # a depth beyond the bounds is a hole, not a band outside [near, far]
    far = readout_image(renderer, scene, INTR, pose, 0.1, 4.0, depth=torch.full((24, 32), 9.0))
    assert float(far["acc"].min()) > 0.99


def test_latent_classifier_is_the_head_on_decoded_features():
    scene, renderer, pose, depth = _view(TEST_SEED)
    ref = as_render_output(render_frame(renderer, scene, INTR, pose, 0.1, 4.0, depth=depth))
    heads = _heads(scene, renderer, pose, depth, TEST_SEED)
    for name in ("nn", "cos"):
        fold = latent_classifier(heads[name], renderer)
        assert fold is not None
        assert_labels_agree(fold(ref.latent), heads[name].predict(ref))
    assert latent_classifier(heads["sem"], renderer) is None
    assert latent_classifier(FeatureNNHead(24), renderer)(ref.latent).eq(-1).all()


def test_bad_settings_are_refused():
    scene, renderer, pose, depth = _view(TEST_SEED)
    with pytest.raises(ValueError, match="unknown mode"):
        readout_image(renderer, scene, INTR, pose, 0.1, 4.0, mode="cheap")
    with pytest.raises(ValueError, match="band_samples"):
        readout_image(renderer, scene, INTR, pose, 0.1, 4.0, band_samples=0)
    with pytest.raises(ValueError, match="hole_stride"):
        readout_image(renderer, scene, INTR, pose, 0.1, 4.0, hole_stride=0)
    with pytest.raises(ValueError, match="depth must have shape"):
        readout_image(renderer, scene, INTR, pose, 0.1, 4.0, depth=torch.ones(3, 3))
    with pytest.raises(ValueError, match="unknown readout"):
        classify_view({}, scene, renderer, INTR, pose, 0.1, 4.0, readout="cheap")


def test_renderer_modules_import_without_a_cycle():
    root = Path(__file__).resolve().parents[3] / "ffframework" / "renderers"
    graph = {}
    for path in root.glob("*.py"):
        deps = set()
        for node in ast.walk(ast.parse(path.read_text())):  # function-level imports count too
            if isinstance(node, ast.ImportFrom) and node.module:
                if node.module.startswith("ffframework.renderers."):
                    deps.add(node.module.rsplit(".", 1)[1])
                elif node.module == "ffframework.renderers":
                    deps |= {a.name for a in node.names}
        graph[path.stem] = deps & {p.stem for p in root.glob("*.py")}

    def visit(mod, stack):
        assert mod not in stack, f"import cycle: {' -> '.join([*stack, mod])}"
        for dep in graph.get(mod, ()):
            visit(dep, [*stack, mod])

    for mod in graph:
        visit(mod, [])
