"""feature_knn_2d: anchors read bilinearly at the clicks, full-resolution 1-NN cosine labels."""

import pytest
import torch
import torch.nn.functional as F

from ffframework.datasets.clicks import Click
from ffframework.interfaces import FrontEnd
from ffframework.labels.baselines import FeatureKNN2D


class PooledColour(FrontEnd):
    """Test double: 4x4 average-pooled colour (+ a constant) as a 4-channel feature map."""

    feature_dim = 4
    stride = 4

    def forward(self, rgb):
        pooled = F.avg_pool2d(rgb, 4)
        return torch.cat([pooled, torch.full_like(pooled[:, :1], 0.1)], dim=1)


def _image():
    # left half red, right half blue, a green square top-right
    img = torch.zeros(16, 24, 3)
    img[:, :12, 0] = 1.0
    img[:, 12:, 2] = 1.0
    img[0:8, 16:24] = torch.tensor([0.0, 1.0, 0.0])
    return img


def test_anchors_come_from_the_clicked_frame_at_the_click():
    img = _image()
    base = FeatureKNN2D(PooledColour())
    other = torch.zeros_like(img)
    frames = {0: img, 3: other}
    base.set_clicks(
        [Click(0, 2.0, 10.0, "red"), Click(0, 14.0, 14.0, "blue"), Click(3, 1.0, 1.0, "dark")],
        frames.__getitem__,
    )
    assert base.class_names == ["red", "blue", "dark"]
    assert base.anchors.shape == (3, 4)
    torch.testing.assert_close(base.anchors[0], torch.tensor([1.0, 0.0, 0.0, 0.1]))
    torch.testing.assert_close(base.anchors[1], torch.tensor([0.0, 0.0, 1.0, 0.1]))
    torch.testing.assert_close(base.anchors[2], torch.tensor([0.0, 0.0, 0.0, 0.1]))


def test_predict_labels_every_pixel_at_full_resolution():
    img = _image()
    base = FeatureKNN2D(PooledColour())
    base.set_clicks(
        [Click(0, 2.0, 10.0, "red"), Click(0, 14.0, 14.0, "blue"), Click(0, 20.0, 2.0, "green")],
        {0: img}.__getitem__,
    )
    pred = base.predict(img)
    assert pred.shape == (16, 24) and pred.dtype == torch.long
    assert (pred[:, :10] == 0).all()
    assert (pred[10:, 14:] == 1).all()
    assert (pred[:6, 18:] == 2).all()


def test_upsampled_dot_products_equal_classifying_upsampled_features():
    torch.manual_seed(0)
    fe = PooledColour()
    img = torch.rand(16, 24, 3)
    base = FeatureKNN2D(fe)
    clicks = [
        Click(0, float(u), float(v), f"c{i}")
        for i, (u, v) in enumerate([(3, 3), (20, 5), (9, 12), (15, 9)])
    ]
    base.set_clicks(clicks, {0: img}.__getitem__)
    pred = base.predict(img)
    fmap = fe(img.permute(2, 0, 1)[None])
    up = F.interpolate(fmap, size=(16, 24), mode="bilinear", align_corners=False)[0]
    feats = F.normalize(up.reshape(4, -1).T, dim=1)
    ref = (feats @ F.normalize(base.anchors, dim=1).T).argmax(1).reshape(16, 24)
    assert (pred == base.anchor_classes[ref]).float().mean() > 0.99


def test_no_clicks_abstains():
    base = FeatureKNN2D(PooledColour())
    assert (base.predict(_image()) == -1).all()


class OffsetColour(PooledColour):
    """Pooled colour on a large shared offset: raw cosines are all close to 1."""

    feature_dim = 3

    def forward(self, rgb):
        return F.avg_pool2d(rgb, 4) + 4.0


def test_centred_features_subtract_the_clicked_frames_mean():
    img = torch.zeros(16, 24, 3)
    img[:, :8] = torch.tensor([1.0, 1.0, 1.0])  # white
    img[:, 8:16] = torch.tensor([1.0, 0.0, 0.0])  # red
    img[:, 16:] = torch.tensor([0.25, 0.0, 0.0])  # dim red: red, not white
    clicks = [Click(0, 4.0, 8.0, "white"), Click(0, 12.0, 8.0, "red")]
    raw, centred = FeatureKNN2D(OffsetColour()), FeatureKNN2D(OffsetColour())
    raw.set_clicks(clicks, {0: img}.__getitem__)
    centred.set_clicks(clicks, {0: img}.__getitem__, centre=True)
    assert raw.centre is None
    mean = OffsetColour()(img.permute(2, 0, 1)[None])[0].flatten(1).mean(1)
    torch.testing.assert_close(centred.centre, mean)
    torch.testing.assert_close(centred.anchors, raw.anchors - mean)
    truth = torch.zeros(16, 24, dtype=torch.long)
    truth[:, 8:] = 1
    # away from the region borders (bilinear upsampling mixes the cells there)
    inner = torch.zeros(16, 24, dtype=torch.bool)
    inner[:, [1, 2, 3, 4, 5, 6, 9, 10, 11, 12, 13, 14, 17, 18, 19, 20, 21, 22]] = True
    assert bool((centred.predict(img)[inner] == truth[inner]).all())
    # the raw cosine calls the dim red white: the shared offset dominates its direction
    assert bool((raw.predict(img)[:, 17:23] == 0).all())


def test_centred_copy_and_one_pass_variants_match_separate_baselines():
    from ffframework.eval.runner import run_knn_2d_variants

    img = torch.zeros(16, 24, 3)
    img[:, :8] = torch.tensor([1.0, 1.0, 1.0])
    img[:, 8:16] = torch.tensor([1.0, 0.0, 0.0])
    img[:, 16:] = torch.tensor([0.25, 0.0, 0.0])
    clicks = [Click(0, 4.0, 8.0, "white"), Click(0, 12.0, 8.0, "red")]
    raw, centred = FeatureKNN2D(OffsetColour()), FeatureKNN2D(OffsetColour())
    raw.set_clicks(clicks, {0: img}.__getitem__)
    centred.set_clicks(clicks, {0: img}.__getitem__, centre=True)
    copy = raw.centred_copy()
    assert raw.centre is None  # the original stays raw
    torch.testing.assert_close(copy.anchors, centred.anchors)
    assert torch.equal(copy.predict(img), centred.predict(img))
    with pytest.raises(ValueError, match="raw anchors"):
        copy.centred_copy()

    class Frames:  # the two EvalFrames fields the runner reads
        frames = [0]
        rgb = {0: img}

    class Item:
        rgb = img

    runs = run_knn_2d_variants(OffsetColour(), [Item()], clicks, Frames(), ["white", "red"])
    assert set(runs) == {False, True}
    assert torch.equal(torch.from_numpy(runs[False].preds[0]).long(), raw.predict(img))
    assert torch.equal(torch.from_numpy(runs[True].preds[0]).long(), centred.predict(img))
    assert runs[True].wall_s > 0 and runs[False].info == {"anchors": 2}
