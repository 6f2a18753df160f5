"""Text queries in the evaluation: every scored class is queried by its name (``queries=text``).

The fused map of a vision-language front-end (``frontend=clip``) is read out by
:class:`ffframework.labels.text.TextQueries`: each class name (``_`` read as a space) is
embedded with the front-end's prompt templates, every pixel of a scored frame takes the
class whose embedding is most cosine-similar to the pixel's decoded feature, or none when
no class reaches ``eval.text_threshold`` (default ``-1``: the closed-set argmax of
zero-shot CLIP evaluation). The predictions are scored exactly as the click methods'
(mIoU over the same frames and classes).
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch

from ffframework.eval.frames import EvalFrames
from ffframework.labels.text import TextQueries

__all__ = ["QUERY_MODES", "check_queries", "class_phrase", "text_readout"]

#: ``queries=``: clicks (the heads), text (class names), both (every head and text).
QUERY_MODES = ("clicks", "text", "both")


def check_queries(value: Any) -> str:
    """The ``queries`` mode, or a clear error naming the choices."""
    mode = str(value or "clicks")
    if mode not in QUERY_MODES:
        raise ValueError(f"queries must be one of {', '.join(QUERY_MODES)}, got {value!r}")
    return mode


def class_phrase(name: str) -> str:
    """The phrase a class name is queried by (``coffee_table`` -> ``coffee table``)."""
    return " ".join(str(name).replace("_", " ").split())


def text_readout(
    system: Any, frames: EvalFrames, intrinsics: Any, threshold: float = -1.0, chunk: int = 4096
) -> dict[int, np.ndarray]:
    """Segment every scored frame by the class names.

    Args:
        system: The online system after its run; its front-end must embed text.
        frames: The scored frames (their ``classes`` are the phrases).
        intrinsics: The dataset's camera (scaled to the frames' size if needed).
        threshold: Cosine below which a pixel is left without a class.
        chunk: Rays per render call.

    Returns:
        frame -> ``(H, W)`` int16 class ids of ``frames.classes`` (-1: none).

    Raises:
        ValueError: The front-end has no text tower, or a frame has no pose.
    """
    from ffframework.viz.render import render_view

    fe = getattr(system, "frontend", None)
    if fe is None or not hasattr(fe, "embed_text"):
        raise ValueError(
            "eval queries=text needs a vision-language front-end (frontend=clip "
            f"frontend.weights=DIR), not {type(fe).__name__}"
        )
    phrases = [class_phrase(c) for c in frames.classes]
    queries = TextQueries(phrases, fe.embed_text(phrases), threshold)
    state = system.state
    idx, _, poses = state.trajectory()
    pose_of = dict(zip(idx, poses, strict=True))
    out: dict[int, np.ndarray] = {}
    for i in frames.frames:
        if i not in pose_of:
            raise ValueError(f"eval: scored frame {i} has no estimated pose")
        h, w = (int(s) for s in frames.rgb[i].shape[:2])
        intr = (
            intrinsics
            if (intrinsics.height, intrinsics.width) == (h, w)
            else intrinsics.scaled(w, h)
        )
        with torch.no_grad():
            r = render_view(
                system.scene, system.renderer, intr, pose_of[i], state.near, state.far, chunk
            )
        feature = r.get("feature")
        if feature is None:
            raise ValueError("eval queries=text: the map renders no features (features=false?)")
        ids = queries.labels(feature.reshape(h * w, -1)).reshape(h, w)
        out[i] = ids.numpy().astype(np.int16)
    return out
