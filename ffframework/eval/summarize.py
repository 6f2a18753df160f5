"""One table of a sweep's results, mean and spread over seeds (``ffusion eval summarize DIR``).

Every ``results.json`` below ``DIR`` (one per job of ``ffusion eval -m ...``) is read.
Jobs that differ only in ``seed`` are pooled; other overrides of a job (read from its
``.hydra/overrides.yaml``, front-end excluded since method names carry it) name a
*variant* shown next to the method. For each method and scene the table gives the
mean mIoU over seeds ± the sample standard deviation, and a ``Mean`` column of the
per-seed means over scenes; a second table gives each job's margins of the fused system
over the baselines (``results.json``: ``margins``, points) with the same statistics over
seeds. Writes ``DIR/summary.json`` and ``DIR/summary.md``.
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ffframework.eval.report import fmt_pct
from ffframework.io.tables import markdown_table

__all__ = ["summarize", "to_markdown"]

_POOLED_KEYS = ("seed", "frontend", "eval.out", "hydra.", "eval.frontends")


def _overrides(job_dir: Path) -> dict[str, str]:
    """``{key: value}`` of a job's Hydra overrides (``.hydra/overrides.yaml``), pooled keys out."""
    path = job_dir / ".hydra" / "overrides.yaml"
    if not path.is_file():
        return {}
    import yaml

    out: dict[str, str] = {}
    for o in yaml.safe_load(path.read_text()) or []:
        key, _, value = str(o).lstrip("+~").partition("=")
        if not any(key.startswith(k) for k in _POOLED_KEYS):
            out[key] = value
    return out


def _variants(job_dirs: list[Path]) -> dict[Path, str]:
    """Name each job by the overrides that differ between the sweep's jobs (seeds pooled).

    Overrides shared by every job (the sweep's fixed settings) do not name a variant.
    """
    per_job = {d: _overrides(d) for d in job_dirs}
    keys = sorted({k for ov in per_job.values() for k in ov})
    varying = [k for k in keys if len({ov.get(k) for ov in per_job.values()}) > 1]
    return {d: " ".join(f"{k}={ov[k]}" for k in varying if k in ov) for d, ov in per_job.items()}


def summarize(root: Path) -> dict[str, Any]:
    """Gather every ``results.json`` under ``root``.

    Returns:
        ``{"jobs": n, "scenes": [...], "rows": {row: {scene: stats}}, "margins": {name:
        stats}}`` with ``stats`` = ``{"mean", "std", "n", "values"}``, where ``row`` is
        ``method`` or ``method [variant]``, ``"Mean"`` holds the per-seed mean over scenes,
        and ``margins`` the jobs' margins in points (``fused - baseline [variant]``).

    Raises:
        FileNotFoundError: No ``results.json`` under ``root``.
    """
    root = Path(root)
    files = sorted(root.rglob("results.json"))
    if not files:
        raise FileNotFoundError(f"ffusion eval summarize: no results.json under {root}")
    scenes: list[str] = []
    # row -> seed -> scene -> miou
    per: dict[str, dict[Any, dict[str, float]]] = {}
    margins: dict[str, list[float]] = {}
    experiments = set()
    variants = _variants([f.parent for f in files])
    for f in files:
        data = json.loads(f.read_text())
        experiments.add(data.get("experiment", "custom"))
        variant = variants[f.parent]
        seed = data.get("seed")
        for s in data.get("scenes", []):
            if s not in scenes:
                scenes.append(s)
        for name, points in (data.get("margins") or {}).items():
            if points is not None and math.isfinite(points):
                margins.setdefault(f"{name} [{variant}]" if variant else name, []).append(
                    float(points)
                )
        for method, by_scene in data.get("miou", {}).items():
            row = f"{method} [{variant}]" if variant else method
            slot = per.setdefault(row, {}).setdefault((str(f.parent), seed), {})
            for s, v in by_scene.items():
                if v is not None and math.isfinite(v):
                    slot[s] = float(v)
    rows: dict[str, dict[str, dict[str, Any]]] = {}
    for row, jobs in per.items():
        cells: dict[str, dict[str, Any]] = {}
        for s in scenes:
            vals = [v[s] for v in jobs.values() if s in v]
            cells[s] = _stats(vals)
        job_means = [
            float(np.mean([v[s] for s in scenes]))
            for v in jobs.values()
            if all(s in v for s in scenes)
        ]
        cells["Mean"] = _stats(job_means)
        rows[row] = cells
    return {
        "root": str(root),
        "jobs": len(files),
        "experiments": sorted(experiments),
        "scenes": scenes,
        "rows": rows,
        "margins": {name: _stats(vals) for name, vals in margins.items()},
    }


def _stats(vals: Sequence[float]) -> dict[str, Any]:
    if not vals:
        return {"mean": None, "std": None, "n": 0, "values": []}
    return {
        "mean": float(np.mean(vals)),
        "std": float(np.std(vals, ddof=1)) if len(vals) > 1 else 0.0,
        "n": len(vals),
        "values": [round(v, 6) for v in vals],
    }


def to_markdown(summary: dict[str, Any]) -> str:
    """The summary as a markdown table (percent, ``mean ± std (n)``)."""
    cols = [*summary["scenes"], "Mean"]
    recs = []
    for row, cells in summary["rows"].items():
        rec = {"Method": row}
        for c in cols:
            st = cells.get(c, {})
            rec[c] = (
                "-"
                if st.get("mean") is None
                else f"{fmt_pct(st['mean'])} ± {fmt_pct(st['std'])} ({st['n']})"
            )
        recs.append(rec)
    head = (
        f"# Sweep summary: {', '.join(summary['experiments'])}\n\n"
        f"{summary['jobs']} job(s) under `{summary['root']}`. mIoU (%), mean ± standard "
        "deviation over seeds (number of seeds); `Mean` is over scenes, per seed.\n\n"
    )
    text = head + markdown_table(recs, ["Method", *cols]) + "\n"
    if summary.get("margins"):
        rows = [
            {
                "Margin": name,
                "points": f"{st['mean']:+.1f} ± {st['std']:.1f} ({st['n']})",
                "per seed": ", ".join(f"{v:+.1f}" for v in st["values"]),
            }
            for name, st in summary["margins"].items()
            if st.get("mean") is not None
        ]
        text += (
            "\nMargins of the fused system over the baselines (mIoU points, mean over "
            "scenes per job), mean ± standard deviation over seeds:\n\n"
            + markdown_table(rows, ["Margin", "points", "per seed"])
            + "\n"
        )
    return text
