import torch

from ffframework.renderers.sampling import depth_band_samples, sample_pdf, stratified_samples


def test_stratified_one_sample_per_bin_sorted():
    near, far = torch.tensor([0.5, 1.0]), torch.tensor([4.5, 2.0])
    g = torch.Generator().manual_seed(0)
    t, edges = stratified_samples(near, far, 8, randomise=True, generator=g)
    assert t.shape == (2, 8) and edges.shape == (2, 9)
    assert ((t >= edges[:, :-1]) & (t <= edges[:, 1:])).all()
    assert (t.diff(dim=-1) >= 0).all()
    mid, _ = stratified_samples(near, far, 8, randomise=False)
    torch.testing.assert_close(mid, (edges[:, :-1] + edges[:, 1:]) / 2)
    g2 = torch.Generator().manual_seed(0)
    again, _ = stratified_samples(near, far, 8, randomise=True, generator=g2)
    assert torch.equal(t, again)


def test_sample_pdf_follows_weights():
    edges = torch.linspace(0, 4, 5)[None].repeat(3, 1)  # bins [0,1], [1,2], [2,3], [3,4]
    w = torch.tensor([[0.0, 0.0, 1.0, 0.0], [1.0, 1.0, 1.0, 1.0], [0.0, 1.0, 0.0, 1.0]])
    s = sample_pdf(edges, w, 200, randomise=False)
    assert (s.diff(dim=-1) >= 0).all()
    assert ((s[0] > 2 - 1e-3) & (s[0] < 3 + 1e-3)).float().mean() > 0.99
    torch.testing.assert_close(s[1], (torch.arange(200) + 0.5) / 200 * 4, atol=1e-4, rtol=0)
    in_b1 = ((s[2] >= 1) & (s[2] <= 2)).float().mean()
    assert 0.45 < in_b1 < 0.55
    g = torch.Generator().manual_seed(3)
    r = sample_pdf(edges, w, 50, randomise=True, generator=g)
    assert ((r[0] >= 2 - 1e-3) & (r[0] <= 3 + 1e-3)).float().mean() > 0.95


def test_depth_band_samples_stay_in_band_and_bounds():
    depth = torch.tensor([2.0, 0.55])
    s = depth_band_samples(
        depth, torch.tensor([0.5, 0.5]), torch.tensor([5.0, 5.0]), 6, 0.1, randomise=False
    )
    assert ((s[0] >= 1.9) & (s[0] <= 2.1)).all()
    assert ((s[1] >= 0.5) & (s[1] <= 0.65)).all()
