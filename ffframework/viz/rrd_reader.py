"""Reading an ``.rrd`` recording of :class:`~ffframework.viz.rerun_viz.RerunVisualizer` back.

Uses rerun's own reader (``rerun.chunk.RrdReader``), so tests, docs pictures
(:mod:`ffframework.viz.snapshot`) and scripts see exactly what the viewer shows.
Entity paths and the timeline are the writer's (:data:`~ffframework.viz.rerun_viz.ENTITIES`,
:data:`~ffframework.viz.rerun_viz.TIMELINE`).
"""

from __future__ import annotations

import os
from typing import Any

import numpy as np

from ffframework.viz.rerun_viz import ENTITIES, TIMELINE

__all__ = ["read_class_names", "read_images", "recording_summary"]


def recording_summary(path: str | os.PathLike[str]) -> dict[str, Any]:
    """Read an ``.rrd`` with rerun's own reader (``rerun.chunk.RrdReader``).

    Returns:
        ``{"recording_ids": [...], "application_ids": [...], "entities": {path: sorted
        frame indices logged on the ``frame`` timeline ([] for static-only entities)}}``.
    """
    from rerun.chunk import RrdReader

    reader = RrdReader(str(path))
    stores = reader.recordings()
    entities: dict[str, set[int]] = {}
    for chunk in reader.stream():
        ent = chunk.entity_path.lstrip("/")
        if ent.startswith("__"):
            continue
        frames = entities.setdefault(ent, set())
        if TIMELINE in chunk.timeline_names:
            col = chunk.to_record_batch().column(TIMELINE)
            frames.update(int(x) for x in col.to_pylist() if x is not None)
    return {
        "recording_ids": [s.recording_id for s in stores],
        "application_ids": [s.application_id for s in stores],
        "entities": {k: sorted(v) for k, v in sorted(entities.items())},
    }


_CHANNEL_DTYPES = {
    6: np.uint8,
    7: np.int8,
    8: np.uint16,
    9: np.int16,
    10: np.uint32,
    11: np.int32,
    12: np.uint64,
    13: np.int64,
    33: np.float16,
    34: np.float32,
    35: np.float64,
}
_CHANNELS = {None: 1, 1: 1, 2: 3, 3: 4, 4: 3, 5: 4}


def read_images(path: str | os.PathLike[str], entity: str) -> dict[int, np.ndarray]:
    """Decode the raw images logged at ``entity`` of an ``.rrd`` (Image, Depth/SegmentationImage).

    Uses rerun's own reader; JPEG-compressed images are skipped.

    Returns:
        ``{frame: (H, W) or (H, W, C) array}`` in the dtype that was logged.
    """
    from rerun.chunk import RrdReader

    want = "/" + entity.lstrip("/")
    out: dict[int, np.ndarray] = {}
    for chunk in RrdReader(str(path)).stream():
        if chunk.entity_path != want or TIMELINE not in chunk.timeline_names:
            continue
        rb = chunk.to_record_batch()
        buf_col = next((n for n in rb.schema.names if n.endswith(":buffer")), None)
        fmt_col = next((n for n in rb.schema.names if n.endswith(":format")), None)
        if buf_col is None or fmt_col is None:
            continue
        frames = rb.column(TIMELINE).to_pylist()
        for f, buf, fmt in zip(
            frames, rb.column(buf_col).to_pylist(), rb.column(fmt_col).to_pylist(), strict=True
        ):
            if f is None or not buf or not fmt:
                continue
            info = fmt[0]
            dtype = _CHANNEL_DTYPES[int(info["channel_datatype"] or 6)]
            c = _CHANNELS[info.get("color_model")]
            arr = np.frombuffer(bytes(buf[0]), dtype=np.uint8).view(dtype)
            shape = (info["height"], info["width"]) + ((c,) if c > 1 else ())
            out[int(f)] = arr.reshape(shape)
    return out


def read_class_names(path: str | os.PathLike[str], frame: int | None = None) -> list[str]:
    """Class names of the annotation context at ``world`` in an ``.rrd`` (latest at ``frame``).

    Returns:
        Names in class-id order (the context's ``unlabelled`` entry, rerun id 0, left out).
    """
    from rerun.chunk import RrdReader

    best: tuple[int, list[str]] | None = None
    for chunk in RrdReader(str(path)).stream():
        if chunk.entity_path != "/" + ENTITIES["world"] or TIMELINE not in chunk.timeline_names:
            continue
        rb = chunk.to_record_batch()
        col = next((n for n in rb.schema.names if n.startswith("AnnotationContext")), None)
        if col is None:
            continue
        for f, ctx in zip(rb.column(TIMELINE).to_pylist(), rb.column(col).to_pylist(), strict=True):
            if f is None or ctx is None or (frame is not None and f > frame):
                continue
            if best is None or f >= best[0]:
                entries = sorted(
                    ctx[0] if ctx and isinstance(ctx[0], list) else ctx, key=lambda e: e["class_id"]
                )
                names = [
                    e["class_description"]["info"]["label"] for e in entries if e["class_id"] > 0
                ]
                best = (int(f), names)
    return [] if best is None else best[1]
