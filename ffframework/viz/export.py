"""``ffusion export map=PATH format=ply``: a saved map as a labelled mesh and point cloud.

Writes into the output directory (Hydra's, or ``out=DIR``):

* ``mesh.ply``: marching cubes on the density field (:func:`ffframework.viz.mesh.extract_mesh`;
  ``mesh.method=rendered_depth``: on a TSDF of the map's rendered depth instead),
  per-vertex colour and a per-vertex ``label`` property (class id from the semantic
  head at the vertex, ``-1`` = no class), triangles far from every measured keyframe
  depth point culled (``mesh.cull``);
* ``points.ply``: a labelled point cloud, the map's rendered depth of every keyframe
  back-projected (``points.source=views``, colours from the keyframe images) or the
  mesh vertices (``points.source=mesh``), with the same ``label`` property;
* ``classes.json``: class names, their colours and the PLY property names;
* ``export.json``: what was written (counts, box, iso-level).
"""

from __future__ import annotations

import json
import logging
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from ffframework.mapfile.saved import SavedMap
from ffframework.open3d_bridge import open3d_pinhole
from ffframework.viz.mesh import (
    COLOUR_MODES,
    LabelledGeometry,
    density_level,
    depth_points,
    extract_mesh,
    frustum_mask,
    grid_axes,
    label_points,
    near_points_mask,
    surface_density_level,
)
from ffframework.viz.palette import class_colour
from ffframework.viz.ply import write_ply

log = logging.getLogger(__name__)

FORMATS = ("ply",)
CULL_MODES = ("surface", "frustum", "none")
MESH_METHODS = ("density", "rendered_depth")


@dataclass
class MeshSettings:
    """How the mesh is extracted (``mesh.*`` in ``conf/export.yaml``).

    Attributes:
        enabled: Write ``mesh.ply``.
        method: ``density``: marching cubes on the density field; ``rendered_depth``: the
            map's rendered depth at the keyframes (and every ``view_stride``-th tracked
            frame) fused into a TSDF (open3d), meshed by marching cubes on the TSDF. The
            second is cleaner for blurry maps, whose density has no sharp surface; both
            are labelled by the semantic head at the vertices.
        resolution: Grid cells along the longest side of the box.
        level_from: How the density iso-level is chosen: ``surface`` (the
            ``surface_quantile`` of the density at the keyframes' measured-depth points,
            see :func:`ffframework.viz.mesh.surface_density_level`) or ``occupancy``
            (where ``1 - exp(-rho delta)`` equals ``iso``).
        surface_quantile: Quantile for ``level_from=surface``.
        iso: Occupancy at the surface for ``level_from=occupancy``.
        delta: Sample spacing of that occupancy, metres (null: the voxel size).
        level: Explicit density iso-level (overrides the above).
        bounds: ``[[xmin, ymin, zmin], [xmax, ymax, zmax]]`` or null (keyframe depth box).
        margin: Metres added around the automatic box.
        cull: Which triangles to drop: ``surface`` (a vertex farther than ``surface_band``
            from every measured keyframe depth point: floaters and unseen space),
            ``frustum`` (outside every keyframe's view frustum) or ``none``.
        surface_band: Metres for ``cull=surface`` (null: three voxels, at least 3 cm).
        view_stride: ``rendered_depth``: also fuse every n-th tracked frame (0: keyframes only).
        render_downscale: ``rendered_depth``: render the views at 1/n resolution.
        colour: ``auto``, ``labels``, ``field``, ``features`` or ``keyframes``.
    """

    enabled: bool = True
    method: str = "density"
    resolution: int = 128
    level_from: str = "surface"
    surface_quantile: float = 0.5
    iso: float = 0.5
    delta: float | None = None
    level: float | None = None
    bounds: list[list[float]] | None = None
    margin: float = 0.05
    cull: str = "surface"
    surface_band: float | None = None
    view_stride: int = 0
    render_downscale: int = 1
    colour: str = "auto"


@dataclass
class PointSettings:
    """How the labelled point cloud is made (``points.*``).

    Attributes:
        enabled: Write ``points.ply``.
        source: ``views`` (rendered keyframe depth, back-projected) or ``mesh`` (mesh vertices).
        downscale: Render the keyframes at ``1 / downscale`` resolution (``views``).
        min_acc: Keep pixels whose accumulated opacity is at least this (``views``).
        max_points: Subsample to at most this many points.
        colour: ``auto``, ``labels``, ``field``, ``features`` or ``keyframes``.
    """

    enabled: bool = True
    source: str = "views"
    downscale: int = 4
    min_acc: float = 0.5
    max_points: int = 200000
    colour: str = "auto"


def map_bounds(m: SavedMap, settings: MeshSettings) -> np.ndarray:
    """The export box: ``settings.bounds`` or the keyframe depth box grown by the margin."""
    if settings.bounds is not None:
        b = np.asarray(settings.bounds, dtype=np.float64)
        if b.shape != (2, 3):
            raise ValueError(
                f"mesh.bounds must be [[xmin,ymin,zmin],[xmax,ymax,zmax]], got {settings.bounds}"
            )
        return b
    return m.bounds(margin=settings.margin)


def resolve_level(
    m: SavedMap, settings: MeshSettings, voxel: float, chunk: int = 65536, seed: int = 0
) -> tuple[float, str]:
    """The density iso-level of the mesh and how it was chosen.

    Returns:
        ``(level, how)`` with ``how`` one of ``explicit``, ``surface``, ``occupancy``.
    """
    if settings.level is not None:
        return float(settings.level), "explicit"
    if settings.level_from not in ("surface", "occupancy"):
        raise ValueError(
            f"mesh.level_from must be 'surface' or 'occupancy', got {settings.level_from!r}"
        )
    if settings.level_from == "surface" and m.keyframes:
        views = m.keyframe_views()
        return surface_density_level(
            m.scene, views, settings.surface_quantile, seed=seed, chunk=chunk
        ), "surface"
    return density_level(settings.iso, settings.delta or voxel), "occupancy"


def mesh_from_map(
    m: SavedMap, settings: MeshSettings, chunk: int = 65536, seed: int = 0
) -> tuple[LabelledGeometry, dict[str, Any]]:
    """Marching-cubes mesh of a saved map with labels from its semantic head.

    Returns:
        The mesh and ``{"bounds", "voxel_size", "density_level", "level_from"}``.
    """
    if settings.colour not in COLOUR_MODES:
        raise ValueError(
            f"mesh.colour must be one of {', '.join(COLOUR_MODES)}, got {settings.colour!r}"
        )
    if settings.method not in MESH_METHODS:
        raise ValueError(
            f"mesh.method must be one of {', '.join(MESH_METHODS)}, got {settings.method!r}"
        )
    bounds = map_bounds(m, settings)
    _, voxel = grid_axes(bounds, settings.resolution)
    if settings.method == "rendered_depth":
        return _mesh_from_rendered_depth(m, settings, bounds, voxel, chunk, seed)
    level, how = resolve_level(m, settings, voxel, chunk, seed)
    keep = None
    if settings.cull not in CULL_MODES:
        raise ValueError(f"mesh.cull must be one of {', '.join(CULL_MODES)}, got {settings.cull!r}")
    band = settings.surface_band if settings.surface_band is not None else max(3 * voxel, 0.03)
    if settings.cull == "frustum" and m.keyframes:
        poses = np.stack([kf.pose.numpy() for kf in m.keyframes])
        intr = [kf.intrinsics for kf in m.keyframes]

        def keep(v: np.ndarray) -> np.ndarray:
            return frustum_mask(v, poses, intr, m.near, m.far)

    elif settings.cull == "surface" and m.keyframes:
        ref = depth_points(m.keyframe_views(), max_points=400000, seed=seed)

        def keep(v: np.ndarray) -> np.ndarray:
            return near_points_mask(v, ref, band)

    geom = extract_mesh(
        m.scene,
        bounds,
        resolution=settings.resolution,
        level=level,
        keep=keep,
        colour=settings.colour,
        keyframes=m.keyframe_views() if m.keyframes else None,
        class_names=m.class_names,
        chunk=chunk,
        seed=seed,
    )
    info = {
        "bounds": bounds.tolist(),
        "voxel_size": voxel,
        "density_level": level,
        "level_from": how,
        "cull": settings.cull,
        "method": "density",
    }
    if settings.cull == "surface":
        info["surface_band"] = band
    return geom, info


def fusion_views(m: SavedMap, view_stride: int) -> list[tuple[int, Any, torch.Tensor]]:
    """``(frame, intrinsics, pose)`` of the keyframes and every ``view_stride``-th tracked frame."""
    views = {kf.frame_index: (kf.intrinsics, kf.pose) for kf in m.keyframes}
    if view_stride > 0:
        for f in sorted(m.poses)[::view_stride]:
            views.setdefault(f, (m.intrinsics, m.poses[f]))
    return [(f, *views[f]) for f in sorted(views)]


@torch.no_grad()
def _mesh_from_rendered_depth(
    m: SavedMap, settings: MeshSettings, bounds: np.ndarray, voxel: float, chunk: int, seed: int
) -> tuple[LabelledGeometry, dict[str, Any]]:
    """TSDF fusion (open3d) of the map's rendered depth, then labels at the vertices."""
    import open3d as o3d
    from PIL import Image

    from ffframework.viz.mesh import keep_triangles
    from ffframework.viz.render import render_view

    if settings.render_downscale < 1:
        raise ValueError(f"mesh.render_downscale must be >= 1, got {settings.render_downscale}")
    views = fusion_views(m, settings.view_stride)
    if not views:
        raise ValueError(
            f"{m.path}: no keyframes or poses to render for mesh.method=rendered_depth"
        )
    # a cube over the box (open3d 0.20's ScalableTSDFVolume extracts nothing on this build)
    length = float((bounds[1] - bounds[0]).max())
    volume = o3d.pipelines.integration.UniformTSDFVolume(
        length=length,
        resolution=int(settings.resolution),
        sdf_trunc=3 * voxel,
        color_type=o3d.pipelines.integration.TSDFVolumeColorType.RGB8,
        origin=np.asarray(bounds[0], dtype=np.float64).reshape(3, 1),
    )
    for frame, K, pose in views:
        ds = settings.render_downscale
        small = K.scaled(max(1, K.width // ds), max(1, K.height // ds))
        out = render_view(m.scene, m.renderer, small, pose, m.near, m.far)
        depth = out["depth"].numpy().astype(np.float32)
        if "acc" in out:
            depth[out["acc"].numpy() < 0.5] = 0.0
        colour = np.zeros((small.height, small.width, 3), np.uint8)
        kf = m.keyframe_of(frame)
        if kf is not None:
            colour = np.asarray(Image.fromarray(kf.rgb.numpy()).resize((small.width, small.height)))
        # depth in metres as given, colour kept: pass both explicitly (open3d's defaults
        # scale depth by 1000, cut it at 3 m and turn colour grey)
        rgbd = o3d.geometry.RGBDImage.create_from_color_and_depth(
            o3d.geometry.Image(np.ascontiguousarray(colour)),
            o3d.geometry.Image(np.ascontiguousarray(depth)),
            depth_scale=1.0,
            depth_trunc=float(m.far),
            convert_rgb_to_intensity=False,
        )
        volume.integrate(
            rgbd, open3d_pinhole(small), np.linalg.inv(pose.numpy().astype(np.float64))
        )
    tm = volume.extract_triangle_mesh()
    tm.compute_vertex_normals()
    verts = np.asarray(tm.vertices, dtype=np.float32)
    tri = np.asarray(tm.triangles, dtype=np.int32)
    if len(tri) == 0:
        raise ValueError("TSDF fusion of the rendered depth produced no surface: is the map empty?")
    normals = np.asarray(tm.vertex_normals, dtype=np.float32)
    inside = np.all((verts >= bounds[0]) & (verts <= bounds[1]), axis=1)
    verts, tri, normals = keep_triangles(verts, tri, normals, inside)
    geom = label_points(
        m.scene,
        verts,
        triangles=tri,
        normals=normals,
        colour=settings.colour,
        keyframes=m.keyframe_views() if m.keyframes else None,
        class_names=m.class_names,
        chunk=chunk,
        seed=seed,
    )
    info = {
        "bounds": bounds.tolist(),
        "voxel_size": voxel,
        "method": "rendered_depth",
        "views": len(views),
        "sdf_trunc": 3 * voxel,
    }
    return geom, info


@torch.no_grad()
def points_from_views(
    m: SavedMap, settings: PointSettings, chunk: int = 65536, seed: int = 0
) -> LabelledGeometry:
    """Back-project the map's rendered depth at every keyframe, label the points.

    Colours come from the keyframe image at each pixel (``colour=auto`` without
    classes, or ``keyframes``); labels are the semantic head's argmax at the point.
    """
    from ffframework.viz.render import render_view

    if not m.keyframes:
        raise ValueError(
            f"{m.path}: the map has no keyframes to render points from; use points.source=mesh"
        )
    if settings.downscale < 1:
        raise ValueError(f"points.downscale must be >= 1, got {settings.downscale}")
    pts, rgbs = [], []
    for kf in m.keyframes:
        K = kf.intrinsics
        w, h = max(1, K.width // settings.downscale), max(1, K.height // settings.downscale)
        small = K.scaled(w, h)
        out = render_view(m.scene, m.renderer, small, kf.pose, m.near, m.far)
        depth = out["depth"].numpy()
        acc = out["acc"].numpy() if "acc" in out else np.ones_like(depth)
        keep = (acc >= settings.min_acc) & (depth > m.near) & (depth < m.far)
        rows, cols = np.nonzero(keep)
        z = depth[rows, cols].astype(np.float64)
        u, v = cols + 0.5, rows + 0.5
        pc = np.stack([(u - small.cx) / small.fx * z, (v - small.cy) / small.fy * z, z], axis=1)
        T = kf.pose.numpy().astype(np.float64)
        pts.append(pc @ T[:3, :3].T + T[:3, 3])
        # colour of the full-resolution pixel under each low-resolution pixel centre
        fr = np.clip((v * K.height / h).astype(int), 0, K.height - 1)
        fc = np.clip((u * K.width / w).astype(int), 0, K.width - 1)
        rgbs.append(kf.rgb.numpy()[fr, fc])
    allp = np.concatenate(pts) if pts else np.zeros((0, 3))
    allc = np.concatenate(rgbs) if rgbs else np.zeros((0, 3), np.uint8)
    if len(allp) > settings.max_points:
        keep = np.sort(
            np.random.default_rng(seed).choice(len(allp), settings.max_points, replace=False)
        )
        allp, allc = allp[keep], allc[keep]
    mode = settings.colour
    geom = label_points(
        m.scene,
        allp,
        colour="labels" if mode == "keyframes" else mode,
        class_names=m.class_names,
        chunk=chunk,
        seed=seed,
    )
    if mode == "keyframes" or (mode == "auto" and (len(geom.labels) == 0 or geom.labels.max() < 0)):
        geom.colours = allc.astype(np.uint8)
    return geom


def points_from_mesh(
    mesh: LabelledGeometry, settings: PointSettings, seed: int = 0
) -> LabelledGeometry:
    """The mesh's vertices as a labelled point cloud (subsampled to ``max_points``)."""
    idx = np.arange(len(mesh.vertices))
    if len(idx) > settings.max_points:
        idx = np.sort(
            np.random.default_rng(seed).choice(len(idx), settings.max_points, replace=False)
        )
    return LabelledGeometry(
        mesh.vertices[idx],
        mesh.colours[idx],
        mesh.labels[idx],
        None,
        None if mesh.normals is None else mesh.normals[idx],
        mesh.class_names,
    )


def classes_table(class_names: list[str]) -> dict[str, Any]:
    """What ``classes.json`` holds."""
    return {
        "label_property": "label",
        "no_class": -1,
        "classes": [
            {"id": i, "name": n, "colour": list(class_colour(i))} for i, n in enumerate(class_names)
        ],
    }


def export_map(
    m: SavedMap,
    out_dir: str | Path,
    mesh: MeshSettings | None = None,
    points: PointSettings | None = None,
    fmt: str = "ply",
    chunk: int = 65536,
    seed: int = 0,
) -> dict[str, Any]:
    """Write the labelled mesh, point cloud and class table of a map.

    Returns:
        The summary written to ``export.json`` (file paths, counts, box, level).
    """
    if fmt not in FORMATS:
        raise ValueError(f"unknown export format {fmt!r}; supported: {', '.join(FORMATS)}")
    mesh = mesh or MeshSettings()
    points = points or PointSettings()
    if points.source not in ("views", "mesh"):
        raise ValueError(f"points.source must be 'views' or 'mesh', got {points.source!r}")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    summary: dict[str, Any] = {
        "map": str(m.path),
        "format": fmt,
        "class_names": list(m.class_names),
    }
    geom = None
    if mesh.enabled or (points.enabled and points.source == "mesh"):
        geom, info = mesh_from_map(m, mesh, chunk, seed)
        summary["mesh_settings"] = asdict(mesh)
        summary.update(info)
    if mesh.enabled and geom is not None:
        path = write_ply(out / f"mesh.{fmt}", geom)
        summary["mesh"] = {
            "path": str(path),
            "vertices": len(geom.vertices),
            "triangles": int(len(geom.triangles)),
            "labelled_vertices": int((geom.labels >= 0).sum()),
        }
        log.info(
            "export: %s (%d vertices, %d triangles)", path, len(geom.vertices), len(geom.triangles)
        )
    if points.enabled:
        pc = (
            points_from_views(m, points, chunk, seed)
            if points.source == "views"
            else points_from_mesh(geom, points, seed)
        )
        path = write_ply(out / f"points.{fmt}", pc)
        summary["points"] = {"path": str(path), "points": len(pc.vertices), "source": points.source}
        summary["point_settings"] = asdict(points)
        log.info("export: %s (%d points)", path, len(pc.vertices))
    # UTF-8 whatever the locale: class names may be any Unicode text
    (out / "classes.json").write_text(
        json.dumps(classes_table(m.class_names), indent=2, ensure_ascii=False) + "\n",
        encoding="utf-8",
    )
    (out / "export.json").write_text(
        json.dumps(summary, indent=2, ensure_ascii=False) + "\n", encoding="utf-8"
    )
    return summary
