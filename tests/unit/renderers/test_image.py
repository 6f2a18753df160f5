import torch

from ffframework.encoders.fourier import FourierEncoder
from ffframework.interfaces import Intrinsics
from ffframework.renderers.image import render_image
from ffframework.renderers.latent import LatentRenderer
from ffframework.scene.imap_mlp import ImapMLP


def test_render_image_shapes_call_styles_and_modes():
    intr = Intrinsics(20.0, 20.0, 8.0, 6.0, 16, 12)
    r = LatentRenderer(feature_dim=5, latent_dim=16, n_coarse=6, n_fine=3)
    scene = ImapMLP(
        FourierEncoder(num_freqs=2), feature_dim=r.scene_feature_dim, hidden_dim=16, num_classes=2
    )
    pose = torch.eye(4)
    a = render_image(scene, intr, pose, 0.3, 3.0, 50, renderer=r)
    assert a["depth"].shape == (12, 16) and a["acc"].shape == (12, 16)
    assert a["feature"].shape == (12, 16, 5) and a["semantics"].shape == (12, 16, 2)
    assert a["latent"].shape == (12, 16, 16)
    assert r.training and scene.training  # modes restored
    b = render_image(r, scene, intr, pose, 0.3, 3.0, 7)  # renderer first, other chunking
    c = r.render_image(scene, intr, pose, 0.3, 3.0)
    for key in a:
        torch.testing.assert_close(a[key], b[key])
        torch.testing.assert_close(a[key], c[key])
    small = render_image(scene, intr, pose, 0.3, 3.0, renderer=r, size=(8, 6))
    assert small["feature"].shape == (6, 8, 5)
    bare = render_image(scene, intr, pose, 0.3, 3.0)  # default renderer: no decoded features
    assert "feature" not in bare and bare["latent"].shape == (12, 16, 16)
    assert bare["depth"].shape == (12, 16) and torch.isfinite(bare["depth"]).all()
    guided = LatentRenderer(
        feature_dim=5, latent_dim=16, n_coarse=6, n_fine=3, sampling="depth_guided"
    )
    g = render_image(scene, intr, pose, 0.3, 3.0, renderer=guided, depth=torch.full((12, 16), 1.5))
    assert g["depth"].shape == (12, 16)
