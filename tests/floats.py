"""Comparisons of results that come out of different code paths.

Two float32 computations of the same quantity along different paths (another batch
size or chunking, another matrix shape, another thread count) may differ in the
last bits, because the CPU picks other kernels for them. PyTorch does not promise
bit identity there, so such results are compared with a tolerance, and labels
(argmax of logits) with an agreement rate: a near tie may flip either way.
"""

from __future__ import annotations

import numpy as np
import torch


def label_agreement(a, b) -> float:
    """Share of positions where the label arrays ``a`` and ``b`` (same shape) agree."""
    a = a.numpy() if isinstance(a, torch.Tensor) else np.asarray(a)
    b = b.numpy() if isinstance(b, torch.Tensor) else np.asarray(b)
    assert a.shape == b.shape, (a.shape, b.shape)
    return float((a == b).mean()) if a.size else 1.0


def assert_labels_agree(a, b, min_fraction: float = 0.99) -> None:
    """Labels from two code paths agree on all but near ties (``min_fraction`` of positions)."""
    agree = label_agreement(a, b)
    assert agree >= min_fraction, f"labels agree on {agree:.4f} of positions (< {min_fraction})"


def assert_pixels_match(a, b, min_fraction: float = 0.999) -> None:
    """uint8 images from two code paths: within one level everywhere, identical nearly everywhere.

    Each pixel is a float blend rounded to an integer; two paths of the same formula can
    land on the two sides of a rounding boundary only where the value sits on it.
    """
    a, b = np.asarray(a), np.asarray(b)
    assert a.shape == b.shape and a.dtype == b.dtype, (a.shape, a.dtype, b.shape, b.dtype)
    diff = np.abs(a.astype(np.int16) - b.astype(np.int16))
    assert diff.max(initial=0) <= 1, f"pixels differ by up to {diff.max()} levels"
    same = float((diff == 0).mean()) if diff.size else 1.0
    assert same >= min_fraction, f"only {same:.5f} of the values are identical (< {min_fraction})"
