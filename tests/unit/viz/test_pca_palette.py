import numpy as np
import pytest
import torch
from floats import assert_pixels_match

from ffframework.interfaces import check_shape
from ffframework.viz.palette import (
    annotation_infos,
    blend_overlay,
    class_colour,
    colourise_labels,
    palette,
)
from ffframework.viz.pca import apply_pca, fit_pca, pca_image


def test_pca_is_deterministic_and_sign_stable():
    gen = torch.Generator().manual_seed(1)
    feats = torch.randn(20, 30, 16, generator=gen)
    a, basis_a = pca_image(feats)
    b, basis_b = pca_image(feats.clone())
    assert np.array_equal(a, b)
    assert torch.equal(basis_a.components, basis_b.components)
    # sign fix: each component's largest-magnitude entry is positive
    idx = basis_a.components.abs().argmax(dim=0)
    assert (basis_a.components[idx, torch.arange(3)] > 0).all()
    # negating the data keeps the basis directions (signs fixed) and flips the projections
    neg = fit_pca(-feats)
    assert torch.allclose(neg.components, basis_a.components, atol=1e-5)


def test_pca_finds_the_dominant_direction():
    gen = torch.Generator().manual_seed(2)
    direction = torch.zeros(8)
    direction[3] = 1.0
    t = torch.linspace(-1, 1, 500)[:, None]
    feats = t * direction * 10 + 0.01 * torch.randn(500, 8, generator=gen)
    basis = fit_pca(feats)
    assert abs(float(basis.components[3, 0])) > 0.99
    rgb = apply_pca(feats, basis)
    assert rgb.shape == (500, 3) and float(rgb.min()) >= 0 and float(rgb.max()) <= 1
    # the first channel follows t monotonically (up to the clipped tails)
    first = rgb[:, 0].numpy()
    assert np.corrcoef(first, t[:, 0].numpy())[0, 1] > 0.95


def test_pca_handles_small_k_masks_and_bad_input():
    feats = torch.rand(4, 5, 2)
    img, basis = pca_image(feats)
    assert img.shape == (4, 5, 3) and img.dtype == np.uint8
    assert torch.all(basis.components[:, 2] == 0)  # padded third component
    mask = torch.zeros(4, 5, dtype=torch.bool)
    mask[:2] = True
    img, _ = pca_image(feats, mask=mask)
    assert img[2:].max() == 0
    with pytest.raises(ValueError, match="channels"):
        apply_pca(torch.rand(3, 4), basis)
    with pytest.raises(ValueError, match="no finite"):
        fit_pca(torch.full((3, 4), float("nan")))
    with pytest.raises(ValueError, match=r"\(H, W, k\)"):
        pca_image(torch.rand(5, 4))


def test_palette_ids_and_colours():
    assert class_colour(-1) == (0, 0, 0)
    first = [class_colour(i) for i in range(40)]
    assert len(set(first)) == 40  # base colours then golden-ratio hues, no repeats
    lut = palette(3)
    assert lut.shape == (4, 3) and tuple(lut[0]) == (0, 0, 0) and tuple(lut[1]) == class_colour(0)
    labels = np.array([[-1, 0], [2, 1]])
    rgb = colourise_labels(labels)
    assert tuple(rgb[0, 0]) == (0, 0, 0) and tuple(rgb[1, 0]) == class_colour(2)
    with pytest.raises(TypeError):
        colourise_labels(np.zeros((2, 2), np.float32))
    infos = annotation_infos(["mug", "book"])
    assert infos[0][:2] == (0, "unlabelled")
    assert infos[2] == (2, "book", class_colour(1))


def _old_ui_blend(rgb, labels, alpha=0.55):
    """The web UI's overlay as it was written before ``blend_overlay`` (reference)."""
    h, w = rgb.shape[:2]
    if labels.shape != (h, w):
        rows = (np.arange(h) * labels.shape[0] // h).clip(0, labels.shape[0] - 1)
        cols = (np.arange(w) * labels.shape[1] // w).clip(0, labels.shape[1] - 1)
        labels = labels[rows][:, cols]
    out = rgb.astype(np.float32) * 0.6
    valid = labels >= 0
    if valid.any():
        lut = palette(int(labels.max()) + 1).astype(np.float32)
        out[valid] = rgb[valid].astype(np.float32) * (1 - alpha) + lut[labels[valid] + 1] * alpha
    return out.clip(0, 255).astype(np.uint8)


def _old_report_blend(base, ids, num_classes, alpha=0.55):
    """The evaluation panels' overlay as it was written before ``blend_overlay``."""
    colour = colourise_labels(np.where(ids >= num_classes, -1, ids).astype(np.int64))
    valid = ((ids >= 0) & (ids < num_classes))[..., None]
    blend = np.where(valid, (alpha * colour + (1 - alpha) * base).round(), base * 0.35)
    return blend.astype(np.uint8)


def _old_offline_blend(rgb, seg, num_classes):
    """The offline ``overlay_*.png`` as written before ``blend_overlay``."""
    colour = colourise_labels(seg, num_classes)
    blend = (0.5 * rgb.astype(np.float32) + 0.5 * colour.astype(np.float32)).astype(np.uint8)
    blend[seg < 0] = rgb[seg < 0]
    return blend


def test_blend_overlay_gives_each_caller_its_old_pixels():
    from ffframework.ui.system_session import OVERLAY_ALPHA, OVERLAY_UNLABELLED

    rng = np.random.default_rng(0)
    # every colour value against every class colour channel: the blends round differently
    rgb = np.broadcast_to(np.arange(256, dtype=np.uint8)[:, None, None], (256, 24, 3)).copy()
    labels = np.broadcast_to(np.arange(-2, 22)[None, :], (256, 24)).copy()
    for alpha in (0.55, 0.3, 0.7):
        new = blend_overlay(rgb, labels, alpha, unlabelled=OVERLAY_UNLABELLED)
        assert_pixels_match(new, _old_ui_blend(rgb, labels, alpha))
        new = blend_overlay(
            rgb,
            labels,
            alpha,
            num_classes=12,
            unlabelled=0.35,
            rounding="nearest",
            dtype=np.float64,
        )
        assert_pixels_match(new, _old_report_blend(rgb, labels, 12, alpha))
    assert_pixels_match(blend_overlay(rgb, labels, 0.5), _old_offline_blend(rgb, labels, 22))
    # the web UI renders labels smaller than the image: upsampled (nearest)
    small = rng.integers(-1, 5, (8, 6))
    image = rng.integers(0, 256, (32, 24, 3)).astype(np.uint8)
    new = blend_overlay(image, small, OVERLAY_ALPHA, unlabelled=OVERLAY_UNLABELLED)
    assert_pixels_match(new, _old_ui_blend(image, small))
    assert new.dtype == np.uint8 and new.shape == (32, 24, 3)


def test_shape_checks_name_the_value_and_both_shapes():
    check_shape(torch.zeros(4, 5, 3), ("H", "W", 3), "rgb")
    check_shape(np.zeros((2, 3)), (None, 3), "points")
    check_shape(torch.zeros(2, 7, 3), (..., 3), "points")
    check_shape(torch.zeros(5), (np.int64(5),), "labels")
    with pytest.raises(ValueError, match=r"^rgb must have shape \(H, W, 3\), got \(4, 5\)$"):
        check_shape(torch.zeros(4, 5), ("H", "W", 3), "rgb")
    with pytest.raises(ValueError, match=r"^labels must have shape \(4,\), got \(5,\)$"):
        check_shape(torch.zeros(5), (4,), "labels")
    with pytest.raises(ValueError, match=r"must have shape \(\*, 3\), got \(2, 4\)"):
        check_shape(torch.zeros(2, 4), (None, 3), "points")
    with pytest.raises(ValueError, match=r"must have shape \(\.\.\., 3\), got \(\)"):
        check_shape(torch.zeros(()), (..., 3), "points")
    with pytest.raises(ValueError, match=r"pca_image: mask must have shape \(4, 5\), got \(4, 4\)"):
        pca_image(torch.rand(4, 5, 2), mask=torch.ones(4, 4, dtype=torch.bool))


def test_evaluation_panels_keep_their_overlay_pixels(tmp_path):
    from PIL import Image

    from ffframework.eval.report import overlay_panel

    rng = np.random.default_rng(1)
    rgb = rng.integers(0, 256, (30, 40, 3)).astype(np.uint8)
    ids = rng.integers(-1, 6, (30, 40))  # 4 and 5: ignored / abstained with 4 classes
    path = overlay_panel(tmp_path / "p.png", rgb, {"gt": ids}, 4, ["a", "b", "c", "d"])
    tile = np.asarray(Image.open(path).convert("RGB"))[14 : 14 + 30, 40:80]
    assert_pixels_match(tile, _old_report_blend(rgb, ids, 4))
