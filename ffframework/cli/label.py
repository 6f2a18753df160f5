"""``ffusion label map=PATH clicks=FILE``: relabel a saved map offline, without SLAM.

``ffusion label map=PATH ui=web`` serves the click-to-label web page on the map
instead (:class:`ffframework.ui.map_session.MapSession`, ``docs/ui.md``); with
``clicks=FILE`` as well, the file's clicks are trained in first. How a map is
relabelled (only the semantic head learns, paper Sec. IV) is described in
:mod:`ffframework.labels.offline`, which does the work.

Writes into the output directory: ``segmentations/`` (per requested frame:
``labels_<frame>.png`` class ids, 255 = no class; ``segmentation_<frame>.png``
class colours; ``overlay_<frame>.png`` over the keyframe image when the frame is a
keyframe), the labelled ``mesh.ply``/``points.ply`` (:mod:`ffframework.viz.export`),
the relabelled ``map.pt`` and ``label.json``.
"""

from __future__ import annotations

import json
from dataclasses import asdict
from pathlib import Path
from typing import Any

from ffframework.cli.export import output_dir
from ffframework.datasets.clicks import load_clicks
from ffframework.labels.offline import (
    RelabelSettings,
    relabel,
    reset_classes,
    segment_frames,
    write_segmentations,
)
from ffframework.mapfile.format import save_map
from ffframework.mapfile.saved import SavedMap, load_saved_map
from ffframework.plugins.settings import settings_from
from ffframework.ui.launch import check_ui_choice
from ffframework.viz.export import MeshSettings, PointSettings, export_map

__all__ = ["label_task"]


def label_task(cfg: Any) -> None:
    """Hydra task of ``ffusion label`` (primary config ``conf/label.yaml``)."""
    from omegaconf import OmegaConf

    ui = check_ui_choice(cfg.get("ui"))
    for key in ("map",) if ui == "web" else ("map", "clicks"):
        if OmegaConf.is_missing(cfg, key) or not cfg.get(key):
            raise SystemExit(
                f"ffusion label: give {key}=PATH, "
                "e.g. `ffusion label map=.../map.pt clicks=clicks.json` "
                "or `ffusion label map=.../map.pt ui=web`"
            )
    seed = int(cfg.get("seed", 0))
    m = load_saved_map(str(cfg.map), device=str(cfg.get("device", "cpu")))
    settings = settings_from(RelabelSettings, cfg.get("train"))
    out = output_dir(cfg)
    if ui == "web":
        clicks_file = None if OmegaConf.is_missing(cfg, "clicks") else cfg.get("clicks")
        _label_web(cfg, m, settings, out, seed, clicks_file)
        return
    clicks = load_clicks(str(cfg.clicks))
    result = relabel(m, clicks, settings, seed)
    out.mkdir(parents=True, exist_ok=True)
    frames = cfg.get("frames")
    frames = [kf.frame_index for kf in m.keyframes] if frames is None else [int(f) for f in frames]
    segs = segment_frames(m, frames, int(cfg.get("render_downscale", 2)))
    write_segmentations(out / "segmentations", segs, m)
    summary: dict[str, Any] = {
        "map": str(m.path),
        "clicks_file": str(cfg.clicks),
        "class_names": result["class_names"],
        "clicks": result["clicks"],
        "settings": asdict(settings),
        "loss_first": result["losses"][0] if result["losses"] else None,
        "loss_last": result["losses"][-1] if result["losses"] else None,
        "frames": {
            str(f): {name: int((s == i).sum()) for i, name in enumerate(m.class_names)}
            for f, s in segs.items()
        },
    }
    if cfg.get("save_map", True):
        summary["saved_map"] = str(save_map(out / "map.pt", m.updated_payload()))
    if cfg.get("export", True):
        summary["export"] = export_map(
            m,
            out,
            settings_from(MeshSettings, cfg.get("mesh")),
            settings_from(PointSettings, cfg.get("points")),
            chunk=int(cfg.get("chunk", 65536)),
            seed=seed,
        )
    (out / "label.json").write_text(json.dumps(summary, indent=2) + "\n")
    print(f"relabelled {len(clicks)} clicks into {len(m.class_names)} classes; wrote {out}")


def _label_web(
    cfg: Any, m: SavedMap, settings: RelabelSettings, out: Path, seed: int, clicks_file: Any
) -> None:
    """``ui=web``: train ``clicks_file``'s clicks (if given), then serve the labelling page."""
    from ffframework.ui.launch import LabelUI

    modified = False
    if clicks_file:
        clicks = load_clicks(str(clicks_file))
        print(f"ffusion label: training {len(clicks)} clicks from {clicks_file}", flush=True)
        relabel(m, clicks, settings, seed)
        modified = True
    elif settings.replace:
        reset_classes(m, seed)
        modified = True
    LabelUI(
        cfg,
        m,
        out,
        settings,
        settings_from(MeshSettings, cfg.get("mesh")),
        settings_from(PointSettings, cfg.get("points")),
        modified=modified,
    ).serve()
