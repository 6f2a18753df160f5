"""Ground truth for the one-click protocol: dataset label ids -> the clicked classes.

The clicks define the classes, by name. A dataset's label images carry its own
ids, named by ``classes.json`` in the labels folder (``{"id": "name"}``) or by a
``label_names`` mapping in the config; without either an id's name is its number
(``"48"``). Ground-truth classes that no click names are not scored (paper Sec. IV-G:
"we annotate some image regions as an ignore class").

Specialization splits a class into parts: pixels of the parent class whose part id
is the clicked part's take the part's class (e.g. ``mug`` -> ``mug`` + ``mug_handle``).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import torch
from torch import Tensor

__all__ = ["label_names", "remap_labels", "split_part", "PartSplit", "IGNORE"]

#: Ignore value of remapped ground truth (also the datasets' default ``ignore_label``).
IGNORE = 255


@dataclass(frozen=True)
class PartSplit:
    """A class split into a part (the specialization experiment).

    Attributes:
        parent: Name of the whole-object class (``mug``).
        part_class: Name of the part class the part click defines (``mug_handle``).
        part_values: Part ids (``extras["part"]``) of that part.
    """

    parent: str
    part_class: str
    part_values: tuple[int, ...]


def label_names(
    dataset_names: Mapping[int, str] | None, override: Mapping | None = None
) -> dict[int, str]:
    """Dataset label id -> class name: ``override`` first, then ``classes.json``.

    Args:
        dataset_names: The dataset's :attr:`~ffframework.interfaces.RGBDDataset.class_names`.
        override: Config ``label_names`` (keys may be strings of ints).

    Returns:
        The mapping (ids not in it are named by their number, see :func:`remap_labels`).
    """
    out = {int(k): str(v) for k, v in (dataset_names or {}).items()}
    for k, v in (override or {}).items():
        try:
            out[int(k)] = str(v)
        except (TypeError, ValueError) as exc:
            raise ValueError(f"label_names: keys must be integer label ids, got {k!r}") from exc
    return out


def remap_labels(
    labels: Tensor,
    id_to_name: Mapping[int, str],
    scored: Sequence[str],
    ignore_label: int | None = 255,
) -> Tensor:
    """Map dataset label ids to indices of ``scored`` class names; the rest becomes :data:`IGNORE`.

    Args:
        labels: ``(H, W)`` integer dataset label ids.
        id_to_name: Label id -> name; ids missing here are named ``str(id)``.
        scored: The clicked class names, in class-id order.
        ignore_label: The dataset's ignore value (always ignored).

    Returns:
        ``(H, W)`` int64 ids in ``[0, len(scored))`` or :data:`IGNORE`.
    """
    labels = labels.long()
    out = torch.full_like(labels, IGNORE)
    index = {n: i for i, n in enumerate(scored)}
    for value in torch.unique(labels).tolist():
        if ignore_label is not None and value == ignore_label:
            continue
        name = id_to_name.get(int(value), str(int(value)))
        if name in index:
            out[labels == value] = index[name]
    return out


def split_part(
    gt: Tensor, parts: Tensor, parent: int, part_value: int | Sequence[int], part_class: int
) -> Tensor:
    """Give the ``part_class`` to the pixels of class ``parent`` whose part id is ``part_value``.

    Args:
        gt: ``(H, W)`` remapped ground truth (see :func:`remap_labels`).
        parts: ``(H, W)`` part ids of the frame.
        parent: Class id of the whole object (e.g. ``mug``).
        part_value: Part id(s) of the clicked part (e.g. the handle's).
        part_class: Class id of the part class (e.g. ``mug_handle``).

    Returns:
        A new ``(H, W)`` ground truth.
    """
    values = [part_value] if isinstance(part_value, int) else list(part_value)
    in_part = torch.zeros_like(gt, dtype=torch.bool)
    for v in values:
        in_part |= parts.long() == int(v)
    out = gt.clone()
    out[(gt == parent) & in_part] = part_class
    return out
