"""``ffusion export map=PATH [format=ply] [mesh.resolution=192] ...``: a saved map as files.

Writes ``mesh.ply``, ``points.ply``, ``classes.json`` and ``export.json`` into the output
directory (Hydra's, or ``out=DIR``); what each holds is described in
:mod:`ffframework.viz.export`, which does the work.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import torch

from ffframework.mapfile.saved import load_saved_map
from ffframework.plugins.settings import settings_from
from ffframework.viz.export import MeshSettings, PointSettings, export_map

__all__ = ["export_task", "output_dir"]


def output_dir(cfg: Any) -> Path:
    """``cfg.out`` when set, else Hydra's runtime output directory (else ``./export``)."""
    if cfg.get("out"):
        return Path(str(cfg.out)).expanduser()
    from ffframework.io.job import hydra_output_dir

    return hydra_output_dir() or Path("export")


def export_task(cfg: Any) -> None:
    """Hydra task of ``ffusion export`` (primary config ``conf/export.yaml``)."""
    from omegaconf import OmegaConf

    if OmegaConf.is_missing(cfg, "map") or not cfg.get("map"):
        raise SystemExit(
            "ffusion export: give the saved map, e.g. `ffusion export map=outputs/run/.../map.pt`"
        )
    torch.manual_seed(int(cfg.get("seed", 0)))
    m = load_saved_map(str(cfg.map), device=str(cfg.get("device", "cpu")))
    summary = export_map(
        m,
        output_dir(cfg),
        settings_from(MeshSettings, cfg.get("mesh")),
        settings_from(PointSettings, cfg.get("points")),
        fmt=str(cfg.get("format", "ply")),
        chunk=int(cfg.get("chunk", 65536)),
        seed=int(cfg.get("seed", 0)),
    )
    for key in ("mesh", "points"):
        if key in summary:
            print(f"wrote {summary[key]['path']}")
