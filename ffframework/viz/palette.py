"""Class colours shared by the viewer, the exported meshes and the saved segmentations.

Class ids follow the label head: ``0..C-1`` for defined classes, ``-1`` for
"no class". Rerun class ids are unsigned, so the viewer (and every image this
module colours) uses ``rerun id = class id + 1`` with ``0`` meaning "no class".
:func:`blend_overlay` lays these colours over an image (the web UI's overlays, the
evaluation panels and the offline ``overlay_*.png`` files).
"""

from __future__ import annotations

import colorsys
from collections.abc import Sequence
from typing import Literal

import numpy as np

#: Colour of pixels/vertices without a class (``-1``).
UNLABELLED_RGB: tuple[int, int, int] = (0, 0, 0)

# Twenty well-separated colours (Tableau 20 reordered so neighbouring ids differ
# strongly); ids beyond these get golden-ratio hues, which never repeat.
_BASE: tuple[tuple[int, int, int], ...] = (
    (31, 119, 180),
    (255, 127, 14),
    (44, 160, 44),
    (214, 39, 40),
    (148, 103, 189),
    (140, 86, 75),
    (227, 119, 194),
    (188, 189, 34),
    (23, 190, 207),
    (127, 127, 127),
    (174, 199, 232),
    (255, 187, 120),
    (152, 223, 138),
    (255, 152, 150),
    (197, 176, 213),
    (196, 156, 148),
    (247, 182, 210),
    (219, 219, 141),
    (158, 218, 229),
    (199, 199, 199),
)


def class_colour(class_id: int) -> tuple[int, int, int]:
    """The RGB colour (0..255) of ``class_id``; :data:`UNLABELLED_RGB` for negative ids."""
    if class_id < 0:
        return UNLABELLED_RGB
    if class_id < len(_BASE):
        return _BASE[class_id]
    hue = (0.618033988749895 * (class_id - len(_BASE) + 1)) % 1.0
    r, g, b = colorsys.hsv_to_rgb(hue, 0.75, 0.95)
    return int(255 * r), int(255 * g), int(255 * b)


def palette(num_classes: int) -> np.ndarray:
    """``(num_classes + 1, 3)`` uint8 lookup table: row 0 "no class", row ``c + 1`` class ``c``."""
    lut = np.zeros((num_classes + 1, 3), dtype=np.uint8)
    lut[0] = UNLABELLED_RGB
    for c in range(num_classes):
        lut[c + 1] = class_colour(c)
    return lut


def colourise_labels(labels: np.ndarray, num_classes: int | None = None) -> np.ndarray:
    """Colour an array of class ids.

    Args:
        labels: ``(...)`` integer class ids, ``-1`` (or any negative) for no class.
        num_classes: Size of the palette; defaults to ``labels.max() + 1``.

    Returns:
        ``(..., 3)`` uint8 colours.
    """
    labels = np.asarray(labels)
    if not np.issubdtype(labels.dtype, np.integer):
        raise TypeError(f"colourise_labels: labels must be integers, got {labels.dtype}")
    n = int(labels.max()) + 1 if num_classes is None and labels.size else (num_classes or 0)
    n = max(n, int(labels.max()) + 1 if labels.size else 0)
    lut = palette(n)
    return lut[np.clip(labels, -1, None) + 1]


def annotation_infos(class_names: Sequence[str]) -> list[tuple[int, str, tuple[int, int, int]]]:
    """``(rerun id, label, colour)`` triples for a rerun ``AnnotationContext``.

    Rerun id ``0`` is ``"unlabelled"``; class ``c`` (named ``class_names[c]``) is ``c + 1``.
    """
    infos = [(0, "unlabelled", UNLABELLED_RGB)]
    infos += [(c + 1, str(name), class_colour(c)) for c, name in enumerate(class_names)]
    return infos


def blend_overlay(
    rgb: np.ndarray,
    labels: np.ndarray,
    alpha: float,
    *,
    num_classes: int | None = None,
    unlabelled: float = 1.0,
    rounding: Literal["floor", "nearest"] = "floor",
    dtype: type[np.floating] = np.float32,
) -> np.ndarray:
    """Blend class colours over an image.

    A labelled pixel becomes ``(1 - alpha) * rgb + alpha * class colour``; a pixel
    without a class keeps ``unlabelled * rgb`` (``1.0``: unchanged, below: dimmed).
    The arithmetic is done in ``dtype`` and labelled pixels are rounded as
    ``rounding`` says (pixels without a class are always floored), so each caller
    keeps the exact pixels it has always written.

    Args:
        rgb: ``(H, W, 3)`` uint8 image.
        labels: ``(h, w)`` integer class ids, negative for no class; upsampled
            (nearest) to ``(H, W)`` when smaller than the image.
        alpha: Opacity of the class colours, in ``[0, 1]``.
        num_classes: When given, ids ``>= num_classes`` (ignored / abstained) count as
            no class too.
        unlabelled: Brightness kept by pixels without a class.
        rounding: ``"floor"`` (truncate to uint8) or ``"nearest"`` for labelled pixels.
        dtype: Float type of the arithmetic.

    Returns:
        ``(H, W, 3)`` uint8 image.
    """
    rgb = np.asarray(rgb)
    labels = np.asarray(labels).astype(np.int64)
    h, w = rgb.shape[:2]
    if labels.shape != (h, w):
        rows = (np.arange(h) * labels.shape[0] // h).clip(0, labels.shape[0] - 1)
        cols = (np.arange(w) * labels.shape[1] // w).clip(0, labels.shape[1] - 1)
        labels = labels[rows][:, cols]
    base = rgb.astype(dtype)
    out = base * unlabelled
    valid = labels >= 0
    if num_classes is not None:
        valid &= labels < num_classes
    if valid.any():
        lut = palette(int(labels[valid].max()) + 1).astype(dtype)  # row c + 1 is class c
        mixed = base[valid] * (1 - alpha) + lut[labels[valid] + 1] * alpha
        out[valid] = mixed.round() if rounding == "nearest" else mixed
    return out.clip(0, 255).astype(np.uint8)
