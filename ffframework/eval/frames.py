"""Which frames are scored, and what is read of them to score them.

The paper densely annotated about 5% of the frames of each sequence, sampled at
random (Sec. IV-A). Here the subset is evenly spread over the frames that have
ground truth, so that it is the same for every method, seed and front-end of an
experiment (a random draw per run would make runs incomparable) and covers the
whole trajectory (an even spread is the unbiased choice for a camera moving
steadily).

The scored frames are then read once per scene (:class:`EvalFrames`: images, ground
truth remapped to the clicked classes, instance ids) and shared by every method, so
that all methods are scored on the same pixels.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import Tensor

from ffframework.eval.groundtruth import PartSplit, remap_labels, split_part

__all__ = ["select_eval_frames", "labelled_frames", "FramePrefix", "EvalFrames"]


def select_eval_frames(
    candidates: Sequence[int],
    *,
    frames: Sequence[int] | None = None,
    fraction: float = 0.05,
    count: int | None = None,
    min_count: int = 3,
    exclude: Iterable[int] = (),
    start_fraction: float = 0.0,
) -> list[int]:
    """Pick the scored frames.

    Args:
        candidates: Frame indices that have ground truth, in any order.
        frames: Explicit frame list (must be candidates); overrides everything else.
        fraction: Share of the candidates to score (the paper's ~5%).
        count: Number of frames to score instead of ``fraction``.
        min_count: At least this many frames with ``fraction`` (when there are enough candidates).
        exclude: Frames to leave out when possible (e.g. the clicked frames).
        start_fraction: Only candidates after this share of the sequence are used
            (e.g. ``0.5`` scores the second half, as in the exploration experiment).

    Returns:
        Sorted frame indices.

    Raises:
        ValueError: No candidate, or an explicit frame without ground truth.
    """
    cand = sorted(set(int(c) for c in candidates))
    if not cand:
        raise ValueError("eval: no frame has ground-truth labels to score")
    if frames is not None:
        missing = [int(f) for f in frames if int(f) not in cand]
        if missing:
            raise ValueError(
                f"eval.frames {missing} have no ground-truth labels (labelled: {cand})"
            )
        return sorted(set(int(f) for f in frames))
    if not 0.0 <= start_fraction < 1.0:
        raise ValueError(f"eval: start_fraction must be in [0, 1), got {start_fraction}")
    lo = cand[0] + start_fraction * (cand[-1] - cand[0])
    pool = [c for c in cand if c >= lo] or cand
    excluded = set(int(e) for e in exclude)
    pool = [c for c in pool if c not in excluded] or pool
    if count is None:
        if not 0.0 < fraction <= 1.0:
            raise ValueError(f"eval: fraction must be in (0, 1], got {fraction}")
        count = max(int(round(fraction * len(cand))), int(min_count))
    n = min(len(pool), max(int(count), 1))
    # evenly spread, including both ends of the pool
    pick = np.linspace(0, len(pool) - 1, n).round().astype(int)
    return sorted(set(pool[i] for i in pick))


def labelled_frames(dataset: Any, limit: int | None = None) -> list[int]:
    """Indices of the frames that have a label image.

    When the dataset exposes its label layout (``labels_dir``, ``records``,
    ``label_pattern``) only the files are checked, without reading any image.

    Args:
        dataset: The scene's dataset.
        limit: Only the first ``limit`` frames are considered.

    Returns:
        Frame indices in increasing order.
    """
    n = len(dataset) if limit is None else min(len(dataset), int(limit))
    labels_dir = getattr(dataset, "labels_dir", None)
    records = getattr(dataset, "records", None)
    pattern = getattr(dataset, "label_pattern", None)
    if labels_dir is not None and records is not None and pattern is not None:
        return [
            i for i in range(n) if (Path(labels_dir) / pattern.format(id=records[i].id)).is_file()
        ]
    return [i for i in range(n) if dataset[i].labels is not None]


class FramePrefix:
    """The first ``n`` frames of a dataset (``max_frames``); other attributes are the dataset's."""

    def __init__(self, dataset: Any, n: int) -> None:
        self._ds, self._n = dataset, int(n)

    def __len__(self) -> int:
        return self._n

    def __getitem__(self, i: int) -> Any:
        if not 0 <= i < self._n:
            raise IndexError(f"frame {i} out of range (max_frames={self._n})")
        return self._ds[i]

    def __getattr__(self, name: str) -> Any:
        return getattr(self._ds, name)


@dataclass
class EvalFrames:
    """Scored frames: ``rgb``, ``depth`` and ``gt`` (class ids of ``classes`` or 255) per frame.

    Attributes:
        classes: Scored class names in id order (the clicks' classes).
        frames: Frame indices.
        rgb: frame -> ``(H, W, 3)`` float image.
        depth: frame -> ``(H, W)`` depth.
        gt: frame -> ``(H, W)`` int64 remapped ground truth.
        instance: frame -> ``(H, W)`` instance ids when the dataset has them.
    """

    classes: list[str]
    frames: list[int]
    rgb: dict[int, Tensor] = field(default_factory=dict)
    depth: dict[int, Tensor] = field(default_factory=dict)
    gt: dict[int, Tensor] = field(default_factory=dict)
    instance: dict[int, Tensor] = field(default_factory=dict)

    @classmethod
    def load(
        cls,
        dataset: Sequence,
        frames: Sequence[int],
        classes: Sequence[str],
        id_to_name: Mapping[int, str],
        part: PartSplit | None = None,
    ) -> EvalFrames:
        """Read the frames and remap their labels to ``classes`` (splitting ``part`` if given).

        Raises:
            ValueError: A frame has no label image, or no part ids when ``part`` is given.
        """
        out = cls(list(classes), [int(f) for f in frames])
        for i in out.frames:
            f = dataset[i]
            if f.labels is None:
                raise ValueError(f"eval: frame {i} has no label image")
            gt = remap_labels(f.labels, id_to_name, out.classes, f.ignore_label)
            if part is not None:
                parts = f.extras.get("part")
                if parts is None:
                    raise ValueError(
                        "eval: the part split needs part ids (frame.extras['part']); "
                        f"frame {i} has none"
                    )
                gt = split_part(
                    gt,
                    torch.as_tensor(parts),
                    out.classes.index(part.parent),
                    part.part_values,
                    out.classes.index(part.part_class),
                )
            out.rgb[i] = f.rgb
            out.depth[i] = f.depth
            out.gt[i] = gt
            if "instance" in f.extras:
                out.instance[i] = torch.as_tensor(f.extras["instance"])
        return out
