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
