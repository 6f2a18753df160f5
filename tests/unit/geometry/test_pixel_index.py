"""``geometry.pixel_index``: the one place an image coordinate becomes a pixel index.

Pixel ``i`` covers ``[i, i + 1)`` with its centre at ``i + 0.5`` (docs/architecture.md),
so the edge ``u = i`` belongs to pixel ``i`` and ``i + 1 - eps`` still to pixel ``i``.
"""

from __future__ import annotations

import numpy as np
import pytest
import torch

from ffframework import geometry
from ffframework.datasets.clicks import Click

#: (coordinate, pixel): centres, both edges of pixel 2, just inside them, the image's edges.
CASES = [(0.0, 0), (0.5, 0), (1.999, 1), (2.0, 2), (2.5, 2), (2.999, 2), (3.0, 3), (3.5, 3)]


@pytest.mark.parametrize(("coord", "pixel"), CASES)
def test_scalar_edges_belong_to_the_pixel_right_of_them(coord: float, pixel: int) -> None:
    got = geometry.pixel_index(coord)
    assert got == pixel and isinstance(got, int)


def test_arrays_and_tensors_agree_with_scalars() -> None:
    coords = [c for c, _ in CASES]
    want = [p for _, p in CASES]
    arr = geometry.pixel_index(np.asarray(coords))
    ten = geometry.pixel_index(torch.tensor(coords))
    assert arr.dtype == np.int64 and arr.tolist() == want
    assert ten.dtype == torch.int64 and ten.tolist() == want


def test_odd_and_even_edges_alike() -> None:
    """Round-half-to-even of ``u - 0.5`` would send edge 3 to pixel 2 and edge 2 to pixel 2."""
    edges = torch.arange(0, 9, dtype=torch.float32)
    assert geometry.pixel_index(edges).tolist() == list(range(9))


def test_clamped_to_the_image_when_a_size_is_given() -> None:
    assert geometry.pixel_index(-0.25, 4) == 0
    assert geometry.pixel_index(4.0, 4) == 3
    assert geometry.pixel_index(np.array([-1.0, 9.0]), 4).tolist() == [0, 3]
    assert geometry.pixel_index(torch.tensor([-1.0, 3.999, 9.0]), 4).tolist() == [0, 3, 3]
    assert geometry.pixel_index(-0.25) == -1  # unclamped: the caller checks bounds


def test_pixel_centres_map_back_to_their_pixel() -> None:
    uv = geometry.pixel_grid(3, 5)
    cols = geometry.pixel_index(uv[:, 0], 5).reshape(3, 5)
    rows = geometry.pixel_index(uv[:, 1], 3).reshape(3, 5)
    assert torch.equal(cols, torch.arange(5).expand(3, 5))
    assert torch.equal(rows, torch.arange(3)[:, None].expand(3, 5))


def test_a_click_on_a_pixel_edge_is_in_the_pixel_below_right() -> None:
    assert Click(0, 3.0, 2.0, "mug").pixel == (2, 3)
    assert Click(0, 2.999, 1.999, "mug").pixel == (1, 2)
