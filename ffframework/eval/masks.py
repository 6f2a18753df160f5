"""Pixel subsets scored separately: the instances not visible at click time, or not clicked.

Both subsets are "every pixel except those of some instances": the instances seen
in the clicked frames (``eval.unseen``) or those under the clicks (``eval.unclicked``),
plus the background instances (``eval.background_instances``, the room) that are not
objects (:func:`subset_masks` reads which subsets are asked for).
:func:`instance_mask` builds such a mask from the scored frames' instance ids; the
scoring then applies it on top of the ground truth, so a pixel in the mask
whose ground truth is ignored is still not scored.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from typing import Any

import torch
from torch import Tensor

from ffframework.datasets.clicks import Click
from ffframework.eval.clicks import SceneClicks
from ffframework.eval.frames import EvalFrames
from ffframework.eval.options import as_list, option

__all__ = ["instance_mask", "visible_instances", "clicked_instances", "subset_masks"]


def instance_mask(frames: EvalFrames, excluded: Iterable[int]) -> dict[int, Tensor]:
    """Per scored frame, the pixels whose instance id is not one of ``excluded``.

    Args:
        frames: The scored frames (their ``instance`` ids are used).
        excluded: Instance ids left out (e.g. the clicked instances and the background).

    Returns:
        frame -> ``(H, W)`` bool mask, True where the pixel is scored.

    Raises:
        ValueError: A scored frame has no instance ids.
    """
    ids = sorted({int(e) for e in excluded})
    out: dict[int, Tensor] = {}
    for i in frames.frames:
        inst = frames.instance.get(i)
        if inst is None:
            raise ValueError(
                "eval.unseen / eval.unclicked need instance ids (frame.extras['instance']); "
                f"scored frame {i} has none"
            )
        out[i] = ~torch.isin(inst, torch.tensor(ids, dtype=inst.dtype))
    return out


def visible_instances(dataset: Any, frames: Sequence[int]) -> set[int]:
    """Instance ids that appear anywhere in ``frames`` (what the user could see).

    Raises:
        ValueError: One of the frames has no instance ids.
    """
    seen: set[int] = set()
    for i in frames:
        inst = dataset[i].extras.get("instance")
        if inst is None:
            raise ValueError(
                f"eval.unseen needs instance ids (frame.extras['instance']); frame {i} has none"
            )
        seen |= set(torch.unique(torch.as_tensor(inst)).tolist())
    return seen


def clicked_instances(dataset: Any, clicks: Sequence[Click]) -> set[int]:
    """Instance ids under the clicks (what the user actually pointed at).

    Raises:
        ValueError: A clicked frame has no instance ids.
    """
    out: set[int] = set()
    for c in clicks:
        inst = dataset[c.frame].extras.get("instance")
        if inst is None:
            raise ValueError(
                "eval.unclicked needs instance ids (frame.extras['instance']); "
                f"frame {c.frame} has none"
            )
        r, col = c.pixel
        out.add(int(torch.as_tensor(inst)[r, col]))
    return out


def subset_masks(
    ev: Any, dataset: Any, clicks: SceneClicks, frames: EvalFrames
) -> dict[str, dict[int, Tensor]]:
    """The pixel subsets the ``eval`` config asks to score separately.

    Args:
        ev: The ``eval`` config (``unseen``, ``unclicked``, ``background_instances``).
        dataset: The scene's dataset (instance ids of the clicked frames).
        clicks: The scene's clicks.
        frames: The scored frames.

    Returns:
        ``{"unseen": masks, "unclicked": masks}``, each only when asked for: the
        instances not visible in any clicked frame, and the instances that no
        one-click-per-class click landed on (background instances in neither).
    """
    out: dict[str, dict[int, Tensor]] = {}
    unseen, unclicked = bool(option(ev, "unseen", False)), bool(option(ev, "unclicked", False))
    if not (unseen or unclicked):
        return out
    background = {int(b) for b in as_list(option(ev, "background_instances", [0]))}
    if unseen:
        seen = visible_instances(dataset, sorted({c.frame for c in clicks.clicks}))
        out["unseen"] = instance_mask(frames, seen | background)
    if unclicked:
        # a part click defines a part, not a new instance: the instance it lands on
        # still counts as unclicked
        clicked = clicked_instances(dataset, clicks.coverage_clicks)
        out["unclicked"] = instance_mask(frames, clicked | background)
    return out
