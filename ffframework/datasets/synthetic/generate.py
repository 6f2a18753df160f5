"""Scene generation, the files it writes, and the cache of default scenes.

Output (the ``threedmatch`` layout plus ground truth)::

    camera-intrinsics.txt           3x3 K (calibration-file convention: cx = W/2 - 0.5)
    frame-XXXXXX.color.png          8-bit sRGB colour
    frame-XXXXXX.depth.png          16-bit depth in mm as a structured-light sensor sees it
                                    (exact when depth_noise is off)
    frame-XXXXXX.depth_gt.png       16-bit exact depth in mm
    frame-XXXXXX.pose.txt           4x4 camera-to-world (OpenCV axes)
    frame-XXXXXX.label.png          8-bit class id (classes.json), 255 = ignore (room)
    frame-XXXXXX.instance.png       16-bit instance id (instances.json), 0 = room
    frame-XXXXXX.part.png           8-bit part id (parts.json), 0 = not a part
    classes.json  parts.json  instances.json  clicks.json  clicks_parts.json  scene.json
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import logging
import os
import shutil
import uuid
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from ffframework.datasets.clicks import interior_pixel
from ffframework.datasets.configs import SYNTHETIC_CLASSES, GeneratorConfig

log = logging.getLogger(__name__)

#: Bump when the output of a given config changes (invalidates cached scenes).
GENERATOR_VERSION = 1
DEPTH_SCALE = 1000.0
_SCENE_FILES = (
    "classes.json",
    "parts.json",
    "instances.json",
    "clicks.json",
    "clicks_parts.json",
    "scene.json",
    "camera-intrinsics.txt",
)


# --------------------------------------------------------------------------- config


def as_generator_config(cfg: Any = None, **overrides: Any) -> GeneratorConfig:
    """A validated :class:`GeneratorConfig` from a dataclass, mapping or DictConfig, plus overrides.

    Raises:
        ValueError: Unknown keys or out-of-range values.
    """
    if cfg is None:
        data: dict[str, Any] = {}
    elif isinstance(cfg, GeneratorConfig):
        data = dataclasses.asdict(cfg)
    else:
        try:
            from omegaconf import DictConfig, OmegaConf

            if isinstance(cfg, DictConfig):
                cfg = OmegaConf.to_container(cfg, resolve=True)
        except ImportError:  # pragma: no cover
            pass
        if dataclasses.is_dataclass(cfg):
            cfg = dataclasses.asdict(cfg)
        if not isinstance(cfg, Mapping):
            raise ValueError(
                f"synthetic generator config must be a mapping, got {type(cfg).__name__}"
            )
        data = dict(cfg)
    data.update(overrides)
    known = {f.name for f in dataclasses.fields(GeneratorConfig)}
    unknown = sorted(set(data) - known)
    if unknown:
        raise ValueError(
            f"synthetic generator: unknown parameters {unknown}; parameters are {sorted(known)}"
        )
    if "classes" in data:
        data["classes"] = [str(c) for c in data["classes"]]
    if "table_size" in data:
        data["table_size"] = [float(v) for v in data["table_size"]]
    out = GeneratorConfig(**data)
    _validate(out)
    return out


def _validate(cfg: GeneratorConfig) -> None:
    problems = []
    if cfg.width < 32 or cfg.height < 24:
        problems.append(f"resolution {cfg.width}x{cfg.height} is below the 32x24 minimum")
    if cfg.frames < 1:
        problems.append(f"frames must be >= 1, got {cfg.frames}")
    if cfg.trajectory not in ("orbit", "explore"):
        problems.append(f"trajectory must be 'orbit' or 'explore', got {cfg.trajectory!r}")
    if cfg.instances < 1:
        problems.append(f"instances must be >= 1, got {cfg.instances}")
    if cfg.trajectory == "explore" and cfg.instances < 2:
        problems.append(
            "trajectory 'explore' needs instances >= 2 (it reveals instances unseen in frame 0)"
        )
    bad = [c for c in cfg.classes if c not in SYNTHETIC_CLASSES]
    if bad or not cfg.classes or len(set(cfg.classes)) != len(cfg.classes):
        problems.append(
            f"classes must be distinct names from {list(SYNTHETIC_CLASSES)}, got {cfg.classes}"
        )
    if cfg.lights not in (1, 2):
        problems.append(f"lights must be 1 or 2, got {cfg.lights}")
    if cfg.supersample < 1:
        problems.append(f"supersample must be >= 1, got {cfg.supersample}")
    if not 20.0 <= cfg.hfov_deg <= 120.0:
        problems.append(f"hfov_deg must be within 20-120, got {cfg.hfov_deg}")
    if cfg.colour_noise < 0:
        problems.append(f"colour_noise must be >= 0, got {cfg.colour_noise}")
    if len(cfg.table_size) != 2 or min(cfg.table_size) < 0.4:
        problems.append(
            f"table_size must be [length, depth] of at least 0.4 m, got {cfg.table_size}"
        )
    if problems:
        raise ValueError("synthetic generator: " + "; ".join(problems))


def scene_hash(cfg: GeneratorConfig) -> str:
    """16 hex digits identifying the scene ``cfg`` generates (includes the generator version)."""
    payload = json.dumps({"version": GENERATOR_VERSION, **dataclasses.asdict(cfg)}, sort_keys=True)
    return hashlib.sha256(payload.encode()).hexdigest()[:16]


def cache_root() -> Path:
    """``$FFUSION_CACHE/scenes`` when set, else ``~/.cache/ffframework/scenes``."""
    env = os.environ.get("FFUSION_CACHE")
    base = Path(env).expanduser() if env else Path.home() / ".cache" / "ffframework"
    return base / "scenes"


def default_scene_dir(cfg: Any = None) -> Path:
    """Cache folder of the scene of ``cfg`` (default parameters when None); may not exist yet."""
    return cache_root() / scene_hash(as_generator_config(cfg))


def ensure_scene(cfg: Any = None) -> Path:
    """The cached scene of ``cfg``, generated first if absent.

    Generation writes into a temporary sibling folder that is renamed into place,
    so a reader never sees a half-written scene and concurrent callers agree.
    """
    gcfg = as_generator_config(cfg)
    final = default_scene_dir(gcfg)
    if (final / "scene.json").is_file():
        return final
    final.parent.mkdir(parents=True, exist_ok=True)
    tmp = final.parent / f".tmp-{final.name}-{os.getpid()}-{uuid.uuid4().hex[:8]}"
    log.info(
        "generating synthetic scene %s (%dx%d, %d frames) into the cache",
        final.name,
        gcfg.width,
        gcfg.height,
        gcfg.frames,
    )
    try:
        generate_scene(tmp, gcfg)
        try:
            os.rename(tmp, final)
        except OSError:
            if not (final / "scene.json").is_file():
                raise
            # another process finished first: keep its scene
    finally:
        if tmp.exists():
            shutil.rmtree(tmp, ignore_errors=True)
    return final


# --------------------------------------------------------------------------- generation


def camera_intrinsics(cfg: GeneratorConfig):
    """The pinhole camera of the scene (ffframework convention: centre at ``(W/2, H/2)``)."""
    from ffframework.interfaces import Intrinsics

    f = (cfg.width / 2) / np.tan(np.radians(cfg.hfov_deg) / 2)
    return Intrinsics(float(f), float(f), cfg.width / 2, cfg.height / 2, cfg.width, cfg.height)


def _lights(cfg: GeneratorConfig, rng: np.random.Generator):
    from ffframework.datasets.synthetic.render import Light

    j = rng.uniform(-0.15, 0.15, size=(2, 3))
    if cfg.lights == 1:
        return [Light(np.array([-0.4, -0.5, 2.45]) + j[0], 0.12, 2.7)]
    return [
        Light(np.array([-0.7, -0.6, 2.45]) + j[0], 0.12, 1.75),
        Light(np.array([0.8, 0.5, 2.4]) + j[1], 0.12, 1.35),
    ]


def build_scene(cfg: GeneratorConfig, attempt: int = 0):
    """Objects, lights and camera poses of ``cfg`` (layout attempt ``attempt``)."""
    from ffframework.datasets.synthetic import layout, trajectory

    rng = np.random.default_rng([cfg.seed, attempt, 11])
    size = (float(cfg.table_size[0]), float(cfg.table_size[1]))
    objects = layout.room_objects(rng, size) + [layout.table_object(rng, size)]
    objects += layout.place_objects(
        rng, list(cfg.classes), cfg.instances, size, cfg.trajectory == "explore"
    )
    lights = _lights(cfg, rng)
    intr = camera_intrinsics(cfg)
    trng = np.random.default_rng([cfg.seed, 13])
    if cfg.trajectory == "orbit":
        poses = trajectory.orbit(cfg.frames, intr, size, cfg.orbit_degrees, trng)
    else:
        poses = trajectory.explore(cfg.frames, intr, size, trng)
    return objects, lights, poses, intr


#: Below this image width objects are too few pixels wide for interior clicks; clicks then
#: only need to fall on the object.
INTERIOR_CLICK_MIN_WIDTH = 128


def _class_clicks(
    class_map: dict[int, str], inst: np.ndarray, inst_class: dict[int, int]
) -> list[dict] | None:
    """One click per class on ``inst`` (frame 0), or None when a class has no interior pixel.

    The click is the pixel farthest from the instance's boundary over the instances of the
    class; it must be at least 2 pixels from it (all 8 neighbours on the same instance).
    """
    min_dist = 2.0 if inst.shape[1] >= INTERIOR_CLICK_MIN_WIDTH else 1.0
    clicks = []
    for cid, name in class_map.items():
        best = None
        for iid in sorted(i for i, c in inst_class.items() if c == cid):
            got = interior_pixel(inst == iid, min_dist)
            if got is not None and (best is None or got[2] > best[2]):
                best = got
        if best is None:
            return None
        clicks.append({"frame": 0, "u": best[0], "v": best[1], "class": name})
    return clicks


def _acceptable(cfg, renderer, poses, intr, inst_class, class_map) -> tuple[bool, str, list | None]:
    ids0 = renderer.ids_only(poses[0], intr)
    clicks = _class_clicks(class_map, ids0, inst_class)
    if clicks is None:
        return False, "a class has no clearly visible instance in frame 0", None
    if cfg.trajectory == "explore" and len(poses) > 1:
        seen0 = set(np.unique(ids0).tolist())
        later: set[int] = set()
        for pose in poses[1:]:
            ids, counts = np.unique(renderer.ids_only(pose, intr), return_counts=True)
            later |= {int(i) for i, c in zip(ids, counts, strict=True) if c >= 20}
        new = {i for i in later - seen0 if i in inst_class and inst_class[i] != 0}
        if not new:
            return False, "the explore path reveals no instance unseen in frame 0", None
    return True, "", clicks


def _check_out_dir(out: Path, overwrite: bool) -> None:
    out.mkdir(parents=True, exist_ok=True)
    existing = sorted(out.glob("frame-*")) + [out / n for n in _SCENE_FILES if (out / n).exists()]
    if existing and not overwrite:
        raise FileExistsError(
            f"synthetic generator: {out} already holds a scene ({existing[0].name}, ...); "
            "choose an empty folder or pass overwrite (ffusion synth overwrite=true)"
        )
    for p in existing:
        p.unlink()


def generate_scene(out_dir: str | Path, cfg: Any = None, overwrite: bool = False) -> Path:
    """Generate a scene into ``out_dir`` (created if needed) and return it.

    Args:
        out_dir: Target folder; it may exist (e.g. a Hydra run folder) but must not hold a scene
            unless ``overwrite``.
        cfg: :class:`GeneratorConfig`, a mapping of its fields, or None for the defaults.
        overwrite: Replace the scene files already in ``out_dir``.

    Raises:
        ValueError: Invalid parameters.
        RuntimeError: No layout satisfies the scene's guarantees (every class clearly visible in
            frame 0; for ``explore``, new instances revealed later) within 20 attempts.
    """
    from ffframework.datasets import io as dio
    from ffframework.datasets.synthetic.layout import LayoutError
    from ffframework.datasets.synthetic.objects import PART_NAMES
    from ffframework.datasets.synthetic.render import Renderer, develop
    from ffframework.datasets.synthetic.sensor import BASELINE, sensor_depth

    gcfg = as_generator_config(cfg)
    out = Path(out_dir)
    _check_out_dir(out, overwrite)
    class_map = {0: "table", **{i + 1: c for i, c in enumerate(gcfg.classes)}}
    reason = ""
    for attempt in range(20):
        try:
            objects, lights, poses, intr = build_scene(gcfg, attempt)
        except LayoutError as exc:
            reason = str(exc)
            log.info("layout attempt %d rejected: %s", attempt, reason)
            continue
        renderer = Renderer(objects, lights, gcfg.seed)
        inst_class = {o.instance_id: o.class_id for o in objects if o.instance_id > 0}
        ok, reason, clicks = _acceptable(gcfg, renderer, poses, intr, inst_class, class_map)
        if ok:
            break
        log.info("layout attempt %d rejected: %s", attempt, reason)
    else:
        raise RuntimeError(
            f"synthetic generator: no acceptable layout in 20 attempts ({reason}); "
            "try fewer instances, a larger table or another seed"
        )
    part_click = None
    handle_id = PART_NAMES["mug_handle"]
    for k, pose in enumerate(poses):
        gt = renderer.ground_truth(pose, intr)
        radiance = renderer.colour(pose, intr, gcfg.supersample, k)
        colour = develop(radiance, 1.0, gcfg.colour_noise, np.random.default_rng([gcfg.seed, k, 3]))
        if gcfg.depth_noise:
            proj = pose[:3, 3] + pose[:3, 0] * BASELINE
            hit_pts = gt.hit.reshape(-1, 3)

            def occluded(hit_pts=hit_pts, proj=proj, gt=gt):
                valid = gt.depth.reshape(-1) > 0
                occ = np.zeros(len(hit_pts), dtype=bool)
                occ[valid] = renderer.occluded_from(proj.astype(np.float32), hit_pts[valid])
                return occ.reshape(gt.depth.shape)

            lum = colour.astype(np.float32).mean(axis=2) / 255.0
            depth = sensor_depth(
                gt.depth,
                gt.cos_incidence,
                lum**2.2,
                occluded,
                np.random.default_rng([gcfg.seed, k, 5]),
            )
        else:
            depth = gt.depth
        stem = out / f"frame-{k:06d}"
        dio.write_image(Path(f"{stem}.color.png"), colour)
        dio.write_image(Path(f"{stem}.depth.png"), _mm(depth))
        dio.write_image(Path(f"{stem}.depth_gt.png"), _mm(gt.depth))
        dio.write_image(Path(f"{stem}.label.png"), gt.class_id)
        dio.write_image(Path(f"{stem}.instance.png"), gt.instance_id)
        dio.write_image(Path(f"{stem}.part.png"), gt.part_id)
        Path(f"{stem}.pose.txt").write_text(dio.format_matrix(pose))
        if "mug" in gcfg.classes and (part_click is None or part_click["dist"] < 2.0):
            # a handle click for the specialisation experiment: the first frame with an interior
            # handle pixel, else the handle pixel farthest from its edge over all frames
            got = interior_pixel(gt.part_id == handle_id, 1.0)
            if got is not None and (part_click is None or got[2] > part_click["dist"]):
                part_click = {
                    "frame": k,
                    "u": got[0],
                    "v": got[1],
                    "class": "mug_handle",
                    "dist": got[2],
                }
        if (k + 1) % 20 == 0:
            log.info("rendered %d/%d frames", k + 1, len(poses))
    _write_metadata(out, gcfg, intr, objects, class_map, clicks, part_click, attempt)
    return out


def _mm(depth: np.ndarray) -> np.ndarray:
    return np.clip(np.round(depth * DEPTH_SCALE), 0, 65535).astype(np.uint16)


def _write_metadata(out, gcfg, intr, objects, class_map, clicks, part_click, attempt) -> None:
    from ffframework.datasets import io as dio
    from ffframework.datasets.clicks import Click, save_clicks
    from ffframework.datasets.synthetic.objects import PART_NAMES

    k = np.array([[intr.fx, 0.0, intr.cx - 0.5], [0.0, intr.fy, intr.cy - 0.5], [0.0, 0.0, 1.0]])
    (out / "camera-intrinsics.txt").write_text(dio.format_matrix(k))
    _json(out / "classes.json", {str(i): n for i, n in class_map.items()})
    parts = {str(v): n for n, v in PART_NAMES.items()} if "mug" in gcfg.classes else {}
    _json(out / "parts.json", parts)
    inst = [
        {
            "id": o.instance_id,
            "class": o.cls,
            "class_id": o.class_id,
            "scale": round(o.scale, 6),
            "pose": np.round(o.transform / np.array([o.scale] * 3 + [1.0])[None, :], 6).tolist(),
            "parts": sorted({p.part for p in o.parts if p.part}),
            **{k_: v for k_, v in o.info.items()},
        }
        for o in objects
        if o.instance_id > 0
    ]
    _json(out / "instances.json", inst)
    save_clicks(
        out / "clicks.json", [Click(c["frame"], c["u"], c["v"], c["class"]) for c in clicks]
    )
    save_clicks(
        out / "clicks_parts.json",
        [Click(part_click["frame"], part_click["u"], part_click["v"], part_click["class"])]
        if part_click
        else [],
    )
    meta = {
        "generator": "ffframework synthetic tabletop",
        "version": GENERATOR_VERSION,
        "hash": scene_hash(gcfg),
        "params": dataclasses.asdict(gcfg),
        "layout_attempt": attempt,
        "frames": gcfg.frames,
        "depth_scale": DEPTH_SCALE,
        "ignore_label": 255,
        "intrinsics": {
            "fx": intr.fx,
            "fy": intr.fy,
            "cx": intr.cx,
            "cy": intr.cy,
            "width": intr.width,
            "height": intr.height,
            "convention": "pixel centres at +0.5",
        },
        "world": "metres, z up, floor at z=0, table top at z=0.75 centred on the origin",
    }
    # scene.json last: its presence marks a complete scene
    _json(out / "scene.json", meta)


def _json(path: Path, data: Any) -> None:
    path.write_text(json.dumps(data, indent=2, sort_keys=False) + "\n")
