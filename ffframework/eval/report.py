"""Writing results: ``results.json``, ``results.md`` (Table I layout) and overlay images."""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from PIL import Image, ImageDraw

from ffframework.io.atomic import write_json
from ffframework.io.tables import markdown_table
from ffframework.viz.palette import blend_overlay, class_colour, colourise_labels

__all__ = [
    "colourise",
    "overlay_panel",
    "results_table",
    "write_results",
    "fmt_pct",
]


def fmt_pct(x: float | None, digits: int = 1) -> str:
    """``0.615 -> "61.5"``; ``None``/``nan`` -> ``"-"``."""
    if x is None or not math.isfinite(float(x)):
        return "-"
    return f"{100.0 * float(x):.{digits}f}"


def colourise(ids: np.ndarray, valid_below: int | None = None) -> np.ndarray:
    """``(H, W)`` class ids -> ``(H, W, 3)`` uint8 colours (ids < 0 or >= ``valid_below`` black).

    The colours are the viewer's and the exported meshes' (:mod:`ffframework.viz.palette`).
    """
    ids = np.asarray(ids).astype(np.int64)
    if valid_below is not None:
        ids = np.where(ids >= valid_below, -1, ids)
    return colourise_labels(ids)


def _to_uint8(rgb: Any) -> np.ndarray:
    a = rgb.detach().cpu().numpy() if hasattr(rgb, "detach") else np.asarray(rgb)
    if a.dtype != np.uint8:
        a = (np.clip(a, 0, 1) * 255).round().astype(np.uint8)
    return a


def overlay_panel(
    path: Path,
    rgb: Any,
    panels: Mapping[str, Any],
    num_classes: int,
    class_names: Sequence[str],
    alpha: float = 0.55,
    clicks: Sequence[tuple[float, float, int]] = (),
) -> Path:
    """Save one PNG: the image, then each labelling blended over it, side by side, titled.

    Args:
        path: Output file.
        rgb: ``(H, W, 3)`` image (float in [0, 1] or uint8).
        panels: Title -> ``(H, W)`` class ids (ground truth first, then methods); ids
            outside ``[0, num_classes)`` (ignored / abstained) are left unblended.
        num_classes: Number of valid class ids.
        class_names: Names for the legend.
        alpha: Opacity of the labels.
        clicks: ``(u, v, class id)`` dots drawn on the image panel.
    """
    base = _to_uint8(rgb)
    h, w = base.shape[:2]
    title_h = 14
    tiles = []
    img = Image.fromarray(base)
    draw = ImageDraw.Draw(img)
    for u, v, c in clicks:
        r = max(2, w // 80)
        col = class_colour(int(c))
        draw.ellipse([u - r, v - r, u + r, v + r], fill=col, outline=(255, 255, 255))
    tiles.append(("image", np.asarray(img)))
    for title, ids in panels.items():
        ids = np.asarray(ids.detach().cpu().numpy() if hasattr(ids, "detach") else ids)
        blend = blend_overlay(
            base,
            ids,
            alpha,
            num_classes=num_classes,
            unlabelled=0.35,
            rounding="nearest",
            dtype=np.float64,
        )
        tiles.append((title, blend))
    legend_h = title_h
    canvas = Image.new("RGB", (w * len(tiles), h + title_h + legend_h), (255, 255, 255))
    d = ImageDraw.Draw(canvas)
    for i, (title, tile) in enumerate(tiles):
        canvas.paste(Image.fromarray(tile), (i * w, title_h))
        d.text((i * w + 3, 1), title[: max(8, w // 6)], fill=(0, 0, 0))
    x = 3
    for c, name in enumerate(class_names):
        col = class_colour(c)
        d.rectangle([x, h + title_h + 3, x + 8, h + title_h + 11], fill=col)
        d.text((x + 11, h + title_h + 1), name, fill=(0, 0, 0))
        x += 16 + 6 * len(name)
    path.parent.mkdir(parents=True, exist_ok=True)
    canvas.save(path)
    return path


def results_table(
    miou: Mapping[str, Mapping[str, float | None]],
    methods: Sequence[str],
    scenes: Sequence[str],
    spread: Mapping[str, Mapping[str, float | None]] | None = None,
) -> str:
    """Markdown table of methods (rows) by scenes (columns) with a mean column (Table I).

    Args:
        miou: ``{method: {scene: mIoU in [0, 1]}}``.
        methods: Row order.
        scenes: Column order.
        spread: Optional ``{method: {scene: std}}`` printed as ``mean ± std``.

    Returns:
        The table (values in percent, one decimal); the best value of each column is bold.
    """
    cols = [*scenes, "Mean"]
    values: dict[str, dict[str, float | None]] = {}
    for m in methods:
        row = {s: miou.get(m, {}).get(s) for s in scenes}
        finite = [v for v in row.values() if v is not None and math.isfinite(v)]
        row["Mean"] = float(np.mean(finite)) if finite and len(finite) == len(scenes) else None
        values[m] = row
    best = {
        c: max((values[m][c] for m in methods if values[m][c] is not None), default=None)
        for c in cols
    }
    rows = []
    for m in methods:
        cells = {"Method": m}
        for c in cols:
            v = values[m][c]
            txt = fmt_pct(v)
            if spread is not None and c != "Mean":
                sd = spread.get(m, {}).get(c)
                if sd is not None and math.isfinite(sd):
                    txt += f" ± {fmt_pct(sd)}"
            if (
                v is not None
                and best[c] is not None
                and abs(v - best[c]) < 1e-12
                and len(methods) > 1
            ):
                txt = f"**{txt}**"
            cells[c] = txt
        rows.append(cells)
    return markdown_table(rows, ["Method", *cols])


def write_results(out_dir: Path, results: dict[str, Any], markdown: str) -> tuple[Path, Path]:
    """Write ``results.json`` (atomically) and ``results.md`` into ``out_dir``."""
    out_dir.mkdir(parents=True, exist_ok=True)
    js = out_dir / "results.json"
    write_json(js, results)
    md = out_dir / "results.md"
    md.write_text(markdown)
    return js, md


def load_results(path: Path) -> dict[str, Any]:
    """Read a ``results.json`` written by :func:`write_results`."""
    return json.loads(Path(path).read_text())
