"""Helpers for writing a class file and a labelled experiment's clicks.

A class file (:mod:`.vertex_labels`) is made by looking: render the mesh's classes and
its still-unlabelled connected components over a few frames (:func:`component_views`),
read the world point under a pixel of an object to seed it (:func:`mesh_point`), edit,
render again. Once the labels exist, :func:`class_clicks` picks the one-click-per-class
protocol's clicks the documented way. ``scripts/mesh_labels.py`` runs them from the
command line.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from ffframework.interfaces import Intrinsics


def class_clicks(
    labels: np.ndarray,
    depth: np.ndarray,
    names: Mapping[int, str],
    frame: int = 0,
    ignore: int = 255,
) -> list[dict[str, Any]]:
    """One click per class present: its pixel with valid depth farthest from its boundary.

    The distance is the Euclidean distance to the nearest pixel of another value (ignored
    pixels and the image border included), so a click sits as deep inside its class as the
    frame allows, away from the label band and the mixed feature cells at its edge.

    Args:
        labels: ``(H, W)`` class ids of the clicked frame, at the run's resolution.
        depth: ``(H, W)`` metric depth of that frame (0 = invalid).
        names: Class id -> name; classes absent from the frame get no click.
        frame: The frame index written into the clicks.
        ignore: The ignore value.

    Returns:
        ``[{frame, u, v, class, distance}]`` in class-id order; ``u``, ``v`` are pixel
        centres (``+0.5``), ``distance`` is in pixels.

    Raises:
        ValueError: The images' shapes differ.
    """
    from ffframework.datasets.clicks import interior_pixel

    labels, depth = np.asarray(labels), np.asarray(depth)
    if labels.shape != depth.shape or labels.ndim != 2:
        raise ValueError(
            f"class_clicks: labels {labels.shape} and depth {depth.shape} must be one (H, W)"
        )
    out = []
    for cid, name in sorted(names.items()):
        if cid == ignore:
            continue
        got = interior_pixel(labels == cid, valid=depth > 0)
        if got is None:
            continue
        u, v, dist = got
        out.append(
            {"frame": int(frame), "u": u, "v": v, "class": str(name), "distance": round(dist, 1)}
        )
    return out


def mesh_point(
    caster: Any, intrinsics: Intrinsics, pose: np.ndarray, u: float, v: float
) -> np.ndarray:
    """The world point of the mesh under pixel ``(u, v)`` of a view (a seed for the class file).

    Args:
        caster: A :class:`~.raycast.MeshCaster` of the mesh.
        intrinsics: The view's camera.
        pose: ``(4, 4)`` camera-to-world pose.
        u: Column (pixel centres at ``+0.5``).
        v: Row.

    Returns:
        ``(3,)`` world coordinates.

    Raises:
        ValueError: The pixel is outside the image, or its ray hits no triangle.
    """
    col, row = int(np.floor(u)), int(np.floor(v))
    if not (0 <= col < intrinsics.width and 0 <= row < intrinsics.height):
        raise ValueError(
            f"mesh_point: pixel ({u}, {v}) is outside the {intrinsics.width}x"
            f"{intrinsics.height} image"
        )
    _, depth = caster.cast(intrinsics, pose)
    d = float(depth[row, col])
    if d <= 0:
        raise ValueError(f"mesh_point: the ray of pixel ({u}, {v}) hits no triangle")
    x = np.array(
        [
            (col + 0.5 - intrinsics.cx) / intrinsics.fx * d,
            (row + 0.5 - intrinsics.cy) / intrinsics.fy * d,
            d,
            1.0,
        ]
    )
    return (np.asarray(pose, dtype=np.float64) @ x)[:3]


def component_views(
    caster: Any,
    triangles: np.ndarray,
    classes: np.ndarray,
    comps: np.ndarray,
    intrinsics: Intrinsics,
    pose: np.ndarray,
    rgb: np.ndarray,
    *,
    label_min_pixels: int = 300,
) -> tuple[np.ndarray, np.ndarray, list[tuple[int, int, int]]]:
    """Two images of one view: the classes over the image, and the unlabelled components.

    Args:
        caster: A :class:`~.raycast.MeshCaster` of the mesh.
        triangles: ``(M, 3)`` vertex indices of the mesh.
        classes: ``(N,)`` vertex class ids (negative: none).
        comps: ``(N,)`` vertex component ids of the unlabelled surface (negative: none).
        intrinsics: The view's camera.
        pose: ``(4, 4)`` camera-to-world pose.
        rgb: ``(H, W, 3)`` float colours in ``[0, 1]``.
        label_min_pixels: Components with at least this many pixels get their id written.

    Returns:
        ``(H, W, 3)`` uint8 class overlay, ``(H, W, 3)`` uint8 component image (the
        labelled pixels dimmed), and ``[(component, u, v)]``: where each large component's
        id belongs (its pixels' mean), for writing onto the image.
    """
    from ffframework.datasets.mesh_labels.raycast import pixel_values, triangle_values

    tri, _ = caster.cast(intrinsics, pose)
    cls_px = pixel_values(tri, triangle_values(triangles, classes))
    comp_px = pixel_values(tri, triangle_values(triangles, comps))
    palette = np.random.default_rng(1).integers(40, 256, size=(4096, 3)).astype(np.float64)
    base = np.clip(np.asarray(rgb, dtype=np.float64), 0, 1) * 255.0
    over = base.copy()
    hit = cls_px >= 0
    over[hit] = 0.45 * base[hit] + 0.55 * palette[cls_px[hit] * 7 % len(palette)]
    comp_img = base * 0.3
    hit = comp_px >= 0
    comp_img[hit] = palette[comp_px[hit] % len(palette)]
    marks = []
    ids, counts = np.unique(comp_px[comp_px >= 0], return_counts=True)
    for cid in ids[counts >= int(label_min_pixels)]:
        rows, cols = np.nonzero(comp_px == cid)
        marks.append((int(cid), int(cols.mean()), int(rows.mean())))
    return over.astype(np.uint8), comp_img.astype(np.uint8), marks


def summarise_components(
    vertices: np.ndarray, comps: np.ndarray, top: int = 30
) -> list[dict[str, Any]]:
    """The ``top`` largest components: id, vertex count and bounding box (for boxes and seeds).

    Args:
        vertices: ``(N, 3)`` positions.
        comps: ``(N,)`` component ids (negative: none).
        top: How many.

    Returns:
        ``[{component, vertices, min, max}]``, largest first.
    """
    ids, counts = np.unique(comps[comps >= 0], return_counts=True)
    order = np.argsort(-counts, kind="stable")[: int(top)]
    out = []
    for k in order:
        sel = comps == ids[k]
        out.append(
            {
                "component": int(ids[k]),
                "vertices": int(counts[k]),
                "min": np.round(vertices[sel].min(axis=0), 3).tolist(),
                "max": np.round(vertices[sel].max(axis=0), 3).tolist(),
            }
        )
    return out


def overlay_labels(
    rgb: np.ndarray, labels: np.ndarray, palette: Sequence[Sequence[int]], ignore: int = 255
) -> np.ndarray:
    """``(H, W, 3)`` uint8: the labels 65 % opaque over the image, ignored pixels dimmed.

    Args:
        rgb: ``(H, W, 3)`` float colours in ``[0, 1]``.
        labels: ``(H, W)`` class ids.
        palette: Colour of class id ``k`` at ``palette[k - 1]`` (ids from 1).
        ignore: The ignore value.
    """
    base = np.clip(np.asarray(rgb, dtype=np.float64), 0, 1) * 255.0
    pal = np.asarray(palette, dtype=np.float64)
    out = base * 0.35
    m = (labels != ignore) & (labels >= 1) & (labels <= len(pal))
    out[m] = 0.35 * base[m] + 0.65 * pal[labels[m] - 1]
    return out.astype(np.uint8)
