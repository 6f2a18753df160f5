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
from ffframework.labels.text import TextQuerySettings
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
    text = cfg.get("text")
    if text is not None and ui != "web":
        return _label_text(cfg, text)
    for key in ("map",) if ui == "web" else ("map", "clicks"):
        if OmegaConf.is_missing(cfg, key) or not cfg.get(key):
            raise SystemExit(
                f"ffusion label: give {key}=PATH, "
                "e.g. `ffusion label map=.../map.pt clicks=clicks.json` "
                "or `ffusion label map=.../map.pt text=mug,chair` "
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
    label_ui = LabelUI(
        cfg,
        m,
        out,
        settings,
        settings_from(MeshSettings, cfg.get("mesh")),
        settings_from(PointSettings, cfg.get("points")),
        modified=modified,
        text=_text_settings(cfg),
    )
    text = cfg.get("text")
    if text is not None:  # the page opens with this text query
        from omegaconf import OmegaConf

        from ffframework.frontends.clip import parse_phrases

        phrases = OmegaConf.to_container(text) if OmegaConf.is_config(text) else text
        try:
            label_ui.session.set_text_query(", ".join(parse_phrases(phrases)))
        except ValueError as exc:  # a SessionError too: the map cannot answer text
            label_ui.session.close()
            label_ui.ui.stop()
            raise SystemExit(f"ffusion label: {exc}") from exc
    label_ui.serve()


def _text_settings(cfg: Any) -> TextQuerySettings:
    templates = cfg.get("text_templates")
    return TextQuerySettings(
        threshold=float(cfg.get("text_threshold", 0.2)),
        weights=cfg.get("text_weights"),
        templates=None if templates is None else [str(t) for t in templates],
    )


def _label_text(cfg: Any, text: Any) -> None:
    """``text=PHRASES`` (with or without ``clicks=FILE``): segment the map's views by text."""
    from omegaconf import OmegaConf

    from ffframework.frontends.clip import parse_phrases
    from ffframework.labels.text import TextQueries, segment_frames_with_text, text_encoder_for_map

    if OmegaConf.is_missing(cfg, "map") or not cfg.get("map"):
        raise SystemExit(
            "ffusion label: give map=PATH, e.g. `ffusion label map=.../map.pt text=mug`"
        )
    phrases_in = OmegaConf.to_container(text) if OmegaConf.is_config(text) else text
    try:
        phrases = parse_phrases(phrases_in)
        qs = _text_settings(cfg)
    except ValueError as exc:
        raise SystemExit(f"ffusion label: {exc}") from exc
    seed = int(cfg.get("seed", 0))
    m = load_saved_map(str(cfg.map), device=str(cfg.get("device", "cpu")))
    try:
        encoder = text_encoder_for_map(m.data, qs.weights, qs.templates)
    except (ValueError, FileNotFoundError, ImportError) as exc:
        raise SystemExit(f"ffusion label: {exc}") from exc
    queries = TextQueries.encode(encoder, phrases, qs.threshold)
    settings = settings_from(RelabelSettings, cfg.get("train"))
    result: dict[str, Any] = {"class_names": list(m.class_names), "clicks": [], "losses": []}
    clicks_file = cfg.get("clicks")
    if clicks_file:
        result = relabel(m, load_clicks(str(clicks_file)), settings, seed)
    out = output_dir(cfg)
    out.mkdir(parents=True, exist_ok=True)
    frames = cfg.get("frames")
    frames = [kf.frame_index for kf in m.keyframes] if frames is None else [int(f) for f in frames]
    segs = segment_frames_with_text(m, frames, queries, int(cfg.get("render_downscale", 2)))
    names = queries.class_names(m.class_names)
    write_segmentations(out / "segmentations", segs, m, names)
    summary: dict[str, Any] = {
        "map": str(m.path),
        "text": {
            "phrases": phrases,
            "threshold": qs.threshold,
            "templates": list(encoder.templates),
        },
        "clicks_file": str(clicks_file) if clicks_file else None,
        "class_names": names,
        "clicks": result["clicks"],
        "frames": {
            str(f): {
                **{name: int((s == i).sum()) for i, name in enumerate(names)},
                "unlabelled": int((s < 0).sum()),
            }
            for f, s in segs.items()
        },
    }
    if clicks_file and cfg.get("save_map", True):
        summary["saved_map"] = str(save_map(out / "map.pt", m.updated_payload()))
    (out / "label.json").write_text(json.dumps(summary, indent=2) + "\n")
    print(
        f"segmented {len(frames)} views by {len(phrases)} phrases"
        + (f" and {len(result['clicks'])} clicks" if clicks_file else "")
        + f"; wrote {out}"
    )
