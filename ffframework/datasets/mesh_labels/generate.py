"""Generating the dense labels of a real sequence into the cache, at first use.

Steps (each in its own module): fuse a TSDF mesh of the whole sequence with its
reference poses (:mod:`.mesh`), label its vertices from a committed class file
(:mod:`.vertex_labels`), ray-cast the labelled mesh into every ``label_every``-th
frame and drop the ignore band, the pixels the mesh does not explain (a moving
person) and the unlabelled ones (:mod:`.raycast`).

A labelled sequence is a :class:`LabelledSequence`: its name, its class file and
the reader of its frames at the native resolution with the reference poses
(``tum_desk``: TUM fr1/xyz; ``office_a``: SUN3D office-a).

The cache folder (``$FFUSION_CACHE/labels/<name>-<hash>`` or
``~/.cache/ffframework/labels/...``) is named by a hash of the class file, the
generation settings and the sequence, so an edit of the class file makes new labels.
It holds ``frame-XXXXXX.label.png`` (class ids, 255 = ignore),
``frame-XXXXXX.instance.png`` (instance ids, 0 = none, without the band),
``classes.json``, ``instances.json`` and ``labels.json`` (settings and facts).
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import logging
import os
import shutil
import uuid
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

log = logging.getLogger(__name__)

#: Bumped when the generation changes what it writes (2: the mesh in canonical order).
GENERATOR_VERSION = 2
#: Ignore value of the label images.
IGNORE = 255


@dataclass(frozen=True)
class LabelSettings:
    """How the labels are made.

    Attributes:
        voxel: TSDF voxel edge (m).
        trunc: TSDF truncation (m).
        depth_max: Depth fused (m).
        fuse_stride: Every n-th frame is fused.
        label_every: Every n-th frame (by the sequence's frame id) gets a label image.
        band: Ignore band at class boundaries (pixels at the native 640x480).
        depth_tol: Relative sensor-mesh depth disagreement beyond which a pixel is ignored.
        seed: RANSAC seed.
    """

    voxel: float = 0.01
    trunc: float = 0.04
    depth_max: float = 4.0
    fuse_stride: int = 2
    label_every: int = 20
    band: int = 3
    depth_tol: float = 0.05
    seed: int = 0


@dataclass(frozen=True)
class LabelledSequence:
    """A sequence whose labels are made from a class file.

    Attributes:
        name: The labels' name (cache folder prefix, messages).
        class_file: The committed class file.
        reader: Builds the reader of the sequence folder: native resolution, every
            frame, the reference poses as ``pose_gt``.
    """

    name: str
    class_file: Path
    reader: Callable[[str], Any]


def cache_root() -> Path:
    """``$FFUSION_CACHE/labels`` when set, else ``~/.cache/ffframework/labels``."""
    env = os.environ.get("FFUSION_CACHE")
    base = Path(env).expanduser() if env else Path.home() / ".cache" / "ffframework"
    return base / "labels"


def load_class_file(path: str | Path):
    """The parsed class file (:class:`~.vertex_labels.ClassFile`) and its raw text."""
    import yaml

    from ffframework.datasets.mesh_labels.vertex_labels import parse_class_file

    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"labels: class file {path} not found")
    text = path.read_text()
    return parse_class_file(yaml.safe_load(text)), text


def labels_hash(sequence: Path, settings: LabelSettings, class_text: str) -> str:
    """16 hex digits naming the labels of ``sequence`` made with ``settings`` and the class file."""
    payload = json.dumps(
        {
            "version": GENERATOR_VERSION,
            "sequence": str(Path(sequence).resolve()),
            "settings": dataclasses.asdict(settings),
            "classes": class_text,
        },
        sort_keys=True,
    )
    return hashlib.sha256(payload.encode()).hexdigest()[:16]


def ensure_labels(
    spec: LabelledSequence,
    sequence: str | Path,
    settings: LabelSettings | None = None,
    root: Path | None = None,
) -> Path:
    """The labels folder of ``sequence``, generated into the cache first if absent.

    Generation writes into a temporary sibling folder renamed into place, so a reader
    never sees half-written labels and concurrent callers agree.

    Args:
        spec: What is labelled and how it is read.
        sequence: The sequence folder (``tum-fr1-xyz``, ``sun3d-office-a``).
        settings: Generation settings (defaults: :class:`LabelSettings`).
        root: Cache root (default :func:`cache_root`).
    """
    settings = settings or LabelSettings()
    cf, text = load_class_file(spec.class_file)
    sequence = Path(sequence)
    final = (root or cache_root()) / f"{spec.name}-{labels_hash(sequence, settings, text)}"
    if (final / "labels.json").is_file():
        return final
    final.parent.mkdir(parents=True, exist_ok=True)
    tmp = final.parent / f".tmp-{final.name}-{os.getpid()}-{uuid.uuid4().hex[:8]}"
    log.info("generating %s labels of %s into %s (about a minute)", spec.name, sequence, final)
    try:
        generate_labels(spec, sequence, tmp, settings, cf)
        try:
            os.rename(tmp, final)
        except OSError:
            if not (final / "labels.json").is_file():
                raise
    finally:
        if tmp.exists():
            shutil.rmtree(tmp, ignore_errors=True)
    return final


def reference_mesh(dataset: Any, settings: LabelSettings):
    """The TSDF mesh of every ``fuse_stride``-th frame of ``dataset`` at its reference pose."""
    from ffframework.datasets.mesh_labels.mesh import fuse_tsdf

    depths, colours, poses = [], [], []
    for i in range(0, len(dataset), int(settings.fuse_stride)):
        f = dataset.load_frame(i)
        depths.append(f.depth.numpy())
        colours.append(f.rgb.numpy())
        poses.append(f.pose_gt.numpy())
    return fuse_tsdf(
        depths,
        colours,
        poses,
        dataset.intrinsics,
        voxel=settings.voxel,
        trunc=settings.trunc,
        depth_max=settings.depth_max,
    )


def generate_labels(
    spec: LabelledSequence,
    sequence: str | Path,
    out: str | Path,
    settings: LabelSettings | None = None,
    class_file: Any = None,
    frames: list[int] | None = None,
) -> Path:
    """Write the label, instance and class files of ``sequence`` into ``out``.

    Args:
        spec: What is labelled and how it is read.
        sequence: The sequence folder.
        out: Output folder (created).
        settings: Generation settings.
        class_file: A parsed class file (default: ``spec``'s).
        frames: Frame ids to label (default: every ``label_every``-th).

    Returns:
        ``out``.
    """
    from ffframework.datasets.mesh_labels.raycast import (
        MeshCaster,
        frame_labels,
        pixel_values,
        triangle_values,
    )
    from ffframework.datasets.mesh_labels.vertex_labels import label_vertices

    settings = settings or LabelSettings()
    cf = class_file if class_file is not None else load_class_file(spec.class_file)[0]
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    ds = spec.reader(str(sequence))
    mesh = reference_mesh(ds, settings)
    vertices = np.asarray(mesh.vertices)
    triangles = np.asarray(mesh.triangles)
    cls, inst, facts = label_vertices(
        vertices, np.asarray(mesh.vertex_normals), triangles, cf, seed=settings.seed
    )
    caster = MeshCaster(vertices, triangles)
    tri_cls, tri_inst = triangle_values(triangles, cls), triangle_values(triangles, inst)
    ids = [r.id for r in ds.records]
    wanted = (
        [i for i in ids if i % int(settings.label_every) == 0] if frames is None else list(frames)
    )
    position = {fid: k for k, fid in enumerate(ids)}
    from ffframework.datasets import io as dio

    per_frame = {}
    for fid in wanted:
        if fid not in position:
            raise ValueError(f"{spec.name}: frame id {fid} is not in {sequence}")
        f = ds.load_frame(position[fid])
        tri, depth = caster.cast(ds.intrinsics, f.pose_gt.numpy())
        labels = frame_labels(
            pixel_values(tri, tri_cls),
            depth,
            f.depth.numpy(),
            band=settings.band,
            depth_tol=settings.depth_tol,
            ignore=IGNORE,
        )
        instance = np.maximum(pixel_values(tri, tri_inst), 0).astype(np.uint16)
        dio.write_image(out / f"frame-{fid:06d}.label.png", labels)
        dio.write_image(out / f"frame-{fid:06d}.instance.png", instance)
        per_frame[fid] = round(float((labels != IGNORE).mean()), 4)
    (out / "classes.json").write_text(json.dumps({str(k): v for k, v in cf.classes.items()}))
    (out / "instances.json").write_text(json.dumps(cf.instances(), indent=1))
    (out / "labels.json").write_text(
        json.dumps(
            {
                "version": GENERATOR_VERSION,
                "sequence": str(sequence),
                "settings": dataclasses.asdict(settings),
                "mesh": {"vertices": len(vertices), "triangles": len(triangles)},
                "components": facts["components"],
                "vertices_per_instance": facts["vertices_per_instance"],
                "labelled_share": per_frame,
            },
            indent=1,
        )
    )
    return out
