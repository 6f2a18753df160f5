"""Labelled geometry from the neural field: marching-cubes meshes and point clouds.

The surface is where the occupancy a ray sample would see crosses one half:
the renderer turns density into termination probability ``o = 1 - exp(-rho delta)``
(paper, Sec. "Scene Network"), so with the sample spacing ``delta`` used in
training the iso-level on density is ``rho* = -ln(1 - iso) / delta``. Marching
cubes is scikit-image's. Vertex class ids are the argmax of the scene's semantic
logits evaluated at the vertex (``-1`` while no class exists); vertex colours come
from the colour head, the class palette, the feature PCA or keyframe images.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
import torch
from torch import Tensor

from ffframework import geometry
from ffframework.interfaces import FieldOutput, Intrinsics, SceneNetwork, check_shape
from ffframework.viz.palette import colourise_labels
from ffframework.viz.pca import PCABasis, apply_pca, fit_pca

COLOUR_MODES = ("auto", "labels", "field", "features", "keyframes")
#: Colour of vertices no keyframe sees unoccluded (``colour=keyframes``).
UNSEEN_RGB = (160, 160, 160)


@dataclass
class LabelledGeometry:
    """A mesh (``triangles`` set) or point cloud with per-vertex colour and class id.

    Attributes:
        vertices: ``(V, 3)`` float32 world positions.
        colours: ``(V, 3)`` uint8.
        labels: ``(V,)`` int32 class ids, ``-1`` for none.
        triangles: ``(T, 3)`` int32 vertex indices, or None for a point cloud.
        normals: ``(V, 3)`` float32 unit normals, or None.
        class_names: Names of the class ids.
    """

    vertices: np.ndarray
    colours: np.ndarray
    labels: np.ndarray
    triangles: np.ndarray | None = None
    normals: np.ndarray | None = None
    class_names: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        n = len(self.vertices)
        for name in ("colours", "labels", "normals"):
            arr = getattr(self, name)
            if arr is not None and len(arr) != n:
                raise ValueError(f"labelled geometry: {name} has {len(arr)} rows for {n} vertices")

    @property
    def is_mesh(self) -> bool:
        """True when the geometry has triangles."""
        return self.triangles is not None


# --------------------------------------------------------------------------- field queries


def scene_device(scene: torch.nn.Module) -> torch.device:
    """Device of a module's first parameter (CPU for parameter-less modules)."""
    p = next(iter(scene.parameters()), None)
    return p.device if p is not None else torch.device("cpu")


@torch.no_grad()
def query_field(
    scene: SceneNetwork, points: Tensor | np.ndarray, chunk: int = 65536
) -> FieldOutput:
    """Evaluate the scene at ``(P, 3)`` points, in chunks, results on the CPU.

    Returns:
        A :class:`FieldOutput` of CPU float32 tensors (``density (P,)``, ``latent (P, F)``,
        ``semantics (P, C)``, ``colour (P, 3)``; absent outputs None).
    """
    pts = torch.as_tensor(np.asarray(points) if not isinstance(points, Tensor) else points)
    check_shape(pts, ("P", 3), "query_field: points")
    device = scene_device(scene)
    was_training = scene.training
    scene.eval()
    parts: dict[str, list[Tensor]] = {"density": [], "latent": [], "semantics": [], "colour": []}
    try:
        for start in range(0, pts.shape[0], chunk):
            out = scene(pts[start : start + chunk].to(device, torch.float32))
            for name in parts:
                val = getattr(out, name)
                if val is not None:
                    parts[name].append(val.detach().float().cpu())
    finally:
        scene.train(was_training)
    cat = {k: (torch.cat(v) if v else None) for k, v in parts.items()}
    if cat["density"] is None:
        cat["density"] = torch.zeros(0)
    return FieldOutput(**cat)


def semantic_labels(semantics: Tensor | None, n: int) -> np.ndarray:
    """``(n,)`` int32 argmax class ids of ``(n, C)`` logits; ``-1`` when ``C == 0`` or None."""
    if semantics is None or semantics.shape[-1] == 0:
        return np.full(n, -1, dtype=np.int32)
    return semantics.argmax(dim=-1).numpy().astype(np.int32)


def density_level(iso: float, delta: float) -> float:
    """Density at which occupancy ``1 - exp(-rho * delta)`` equals ``iso``."""
    if not 0.0 < iso < 1.0:
        raise ValueError(f"iso occupancy must lie in (0, 1), got {iso}")
    if not delta > 0:
        raise ValueError(f"sample spacing delta must be positive, got {delta}")
    return -math.log(1.0 - iso) / delta


def grid_axes(bounds: np.ndarray, resolution: int) -> tuple[list[np.ndarray], float]:
    """Sample positions along x, y, z for a grid of ``resolution`` cells on the longest side.

    Returns:
        Three 1-D arrays and the (isotropic) voxel size.
    """
    bounds = np.asarray(bounds, dtype=np.float64)
    if bounds.shape != (2, 3) or not np.all(np.isfinite(bounds)):
        raise ValueError(f"bounds must be a finite (2, 3) [min, max] box, got {bounds.tolist()}")
    size = bounds[1] - bounds[0]
    if np.any(size <= 0):
        raise ValueError(f"bounds are empty along some axis: min {bounds[0]}, max {bounds[1]}")
    if resolution < 2:
        raise ValueError(f"grid resolution must be at least 2, got {resolution}")
    voxel = float(size.max()) / resolution
    counts = np.maximum(np.ceil(size / voxel).astype(int) + 1, 2)
    axes = [bounds[0, i] + voxel * np.arange(counts[i]) for i in range(3)]
    return axes, voxel


def density_grid(
    scene: SceneNetwork, bounds: np.ndarray, resolution: int, chunk: int = 65536
) -> tuple[np.ndarray, np.ndarray, float]:
    """Density on a regular grid.

    Returns:
        ``(X, Y, Z)`` float32 densities, ``(3,)`` origin (the grid's first sample) and voxel size.
    """
    axes, voxel = grid_axes(bounds, resolution)
    xs, ys, zs = np.meshgrid(*axes, indexing="ij")
    pts = np.stack([xs, ys, zs], axis=-1).reshape(-1, 3).astype(np.float32)
    dens = query_field(scene, pts, chunk).density.numpy().reshape(xs.shape)
    return dens.astype(np.float32), np.array([a[0] for a in axes]), voxel


def depth_points(
    views: Sequence[tuple[np.ndarray, Intrinsics, np.ndarray | None, np.ndarray]],
    max_points: int = 20000,
    seed: int = 0,
    with_colours: bool = False,
) -> np.ndarray | tuple[np.ndarray, np.ndarray]:
    """World points of the measured depth of some views (valid pixels only), subsampled.

    Args:
        views: ``(pose (4, 4), intrinsics, rgb (H, W, 3) uint8 or None, depth (H, W))`` per view.
        max_points: Keep at most this many points (drawn with ``seed``).
        seed: Seed of the subsample.
        with_colours: Also return each point's colour (grey where a view has no rgb).

    Returns:
        ``(P, 3)`` float64 points, and ``(P, 3)`` uint8 colours when ``with_colours``.
    """
    pts, cols = [], []
    for pose, K, rgb, depth in views:
        d = np.asarray(depth, dtype=np.float64)
        rows, cc = np.nonzero(d > 0)
        z = d[rows, cc]
        pc = np.stack([(cc + 0.5 - K.cx) / K.fx * z, (rows + 0.5 - K.cy) / K.fy * z, z], axis=1)
        T = np.asarray(pose, dtype=np.float64)
        pts.append(pc @ T[:3, :3].T + T[:3, 3])
        if with_colours:
            cols.append(
                np.asarray(rgb)[rows, cc].astype(np.uint8)
                if rgb is not None
                else np.full((len(z), 3), UNSEEN_RGB, np.uint8)
            )
    allp = np.concatenate(pts) if pts else np.zeros((0, 3))
    allc = np.concatenate(cols) if cols else np.zeros((0, 3), np.uint8)
    if len(allp) > max_points:
        keep = np.sort(np.random.default_rng(seed).choice(len(allp), max_points, replace=False))
        allp = allp[keep]
        allc = allc[keep] if with_colours else allc
    return (allp, allc) if with_colours else allp


def surface_density_level(
    scene: SceneNetwork,
    views: Sequence[tuple[np.ndarray, Intrinsics, np.ndarray | None, np.ndarray]],
    quantile: float = 0.5,
    max_points: int = 20000,
    seed: int = 0,
    chunk: int = 65536,
) -> float:
    """The density the map gives the surfaces it observed: a quantile over measured-depth points.

    A neural field trained by volume rendering need not have a fixed density at
    surfaces (its scale depends on the sample spacing and training length), so the
    iso-level is read from the field itself: marching cubes at this level yields a
    surface through the observed ones (``quantile`` of them lie inside it).

    Raises:
        ValueError: No valid depth in the views, or a bad quantile.
    """
    if not 0.0 < quantile < 1.0:
        raise ValueError(f"surface quantile must lie in (0, 1), got {quantile}")
    pts = depth_points(views, max_points, seed)
    if len(pts) == 0:
        raise ValueError("no valid depth in the keyframes to read the surface density from")
    dens = query_field(scene, pts.astype(np.float32), chunk).density.numpy()
    return float(np.quantile(dens, quantile))


# --------------------------------------------------------------------------- observation masks


def frustum_mask(
    points: np.ndarray,
    poses: Sequence[np.ndarray] | np.ndarray,
    intrinsics: Intrinsics | Sequence[Intrinsics],
    near: float,
    far: float,
) -> np.ndarray:
    """``(P,)`` bool: points inside the viewing frustum of at least one camera.

    Args:
        points: ``(P, 3)`` world points.
        poses: ``(K, 4, 4)`` camera-to-world poses.
        intrinsics: One intrinsics for all cameras or one per camera.
        near: Minimum camera depth, metres.
        far: Maximum camera depth, metres.
    """
    pts = np.asarray(points, dtype=np.float64)
    poses = np.asarray(poses, dtype=np.float64).reshape(-1, 4, 4)
    intr = [intrinsics] * len(poses) if isinstance(intrinsics, Intrinsics) else list(intrinsics)
    if len(intr) != len(poses):
        raise ValueError(f"frustum_mask: {len(poses)} poses but {len(intr)} intrinsics")
    seen = np.zeros(len(pts), dtype=bool)
    for T, K in zip(poses, intr, strict=True):
        T_cw = np.linalg.inv(T)
        pc = pts @ T_cw[:3, :3].T + T_cw[:3, 3]
        z = pc[:, 2]
        ok = (z > near) & (z < far)
        zs = np.where(ok, z, 1.0)
        u = K.fx * pc[:, 0] / zs + K.cx
        v = K.fy * pc[:, 1] / zs + K.cy
        seen |= ok & (u >= 0) & (u <= K.width) & (v >= 0) & (v <= K.height)
    return seen


def near_points_mask(points: np.ndarray, reference: np.ndarray, band: float) -> np.ndarray:
    """``(P,)`` bool: points within ``band`` metres of some reference point (k-d tree)."""
    from scipy.spatial import cKDTree

    if len(reference) == 0:
        return np.zeros(len(points), dtype=bool)
    dist, _ = cKDTree(np.asarray(reference, dtype=np.float64)).query(
        np.asarray(points, dtype=np.float64), k=1, distance_upper_bound=band
    )
    return np.isfinite(dist)


def keep_triangles(
    vertices: np.ndarray, triangles: np.ndarray, normals: np.ndarray | None, keep: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    """Drop triangles with a vertex outside ``keep`` and the vertices no triangle uses."""
    tri = triangles[keep[triangles].all(axis=1)]
    used = np.unique(tri)
    remap = np.full(len(vertices), -1, dtype=np.int64)
    remap[used] = np.arange(len(used))
    return vertices[used], remap[tri].astype(np.int32), None if normals is None else normals[used]


# --------------------------------------------------------------------------- colours


def keyframe_colours(
    points: np.ndarray,
    keyframes: Sequence[tuple[np.ndarray, Intrinsics, np.ndarray, np.ndarray | None]],
    depth_tolerance: float = 0.05,
) -> tuple[np.ndarray, np.ndarray]:
    """Colour points from the keyframe images that see them (nearest camera wins).

    Args:
        points: ``(P, 3)`` world points.
        keyframes: ``(pose (4, 4), intrinsics, rgb (H, W, 3) uint8, depth (H, W) or None)``.
            With depth, a point is only coloured by views where it is not occluded
            (its depth is within ``depth_tolerance`` of the sensor depth, relative).
        depth_tolerance: Relative depth tolerance of the visibility test.

    Returns:
        ``(P, 3)`` uint8 colours and a ``(P,)`` bool mask of coloured points.
    """
    pts = np.asarray(points, dtype=np.float64)
    out = np.zeros((len(pts), 3), dtype=np.uint8)
    best = np.full(len(pts), np.inf)
    for pose, K, rgb, depth in keyframes:
        T_cw = np.linalg.inv(np.asarray(pose, dtype=np.float64))
        pc = pts @ T_cw[:3, :3].T + T_cw[:3, 3]
        z = pc[:, 2]
        zs = np.where(z > 1e-6, z, 1.0)
        u = K.fx * pc[:, 0] / zs + K.cx
        v = K.fy * pc[:, 1] / zs + K.cy
        col = geometry.pixel_index(u)
        row = geometry.pixel_index(v)
        ok = (z > 1e-6) & (col >= 0) & (col < K.width) & (row >= 0) & (row < K.height)
        if depth is not None:
            d = np.zeros(len(pts))
            d[ok] = np.asarray(depth)[row[ok], col[ok]]
            ok &= (d > 0) & (np.abs(d - z) <= depth_tolerance * np.maximum(d, 1e-6))
        better = ok & (z < best)
        out[better] = np.asarray(rgb)[row[better], col[better]]
        best[better] = z[better]
    return out, np.isfinite(best)


def vertex_colours(
    field: FieldOutput,
    labels: np.ndarray,
    mode: str = "auto",
    basis: PCABasis | None = None,
    keyframe_rgb: tuple[np.ndarray, np.ndarray] | None = None,
    seed: int = 0,
) -> np.ndarray:
    """Choose per-vertex colours.

    Args:
        field: The field at the vertices.
        labels: ``(V,)`` class ids.
        mode: ``labels`` (class palette), ``field`` (colour head), ``features`` (PCA of
            the latent), ``keyframes`` (``keyframe_rgb``), or ``auto``: labels when any
            class exists, else the colour head, else keyframe colours, else features.
        basis: PCA basis to reuse for ``features``.
        keyframe_rgb: ``(colours (V, 3) uint8, coloured (V,) bool)`` from :func:`keyframe_colours`.
        seed: Seed of the PCA subsample.

    Returns:
        ``(V, 3)`` uint8.
    """
    if mode not in COLOUR_MODES:
        raise ValueError(f"unknown colour mode {mode!r}; choose one of {', '.join(COLOUR_MODES)}")
    n = len(labels)
    if mode == "auto":
        if n and labels.max() >= 0:
            mode = "labels"
        elif field.colour is not None:
            mode = "field"
        elif keyframe_rgb is not None:
            mode = "keyframes"
        else:
            mode = "features"
    if mode == "labels":
        return colourise_labels(labels)
    if mode == "field":
        if field.colour is None:
            raise ValueError("colour mode 'field' needs a scene with a colour head (colour=true)")
        return (field.colour.clamp(0, 1).numpy() * 255 + 0.5).astype(np.uint8)
    if mode == "keyframes":
        if keyframe_rgb is None:
            raise ValueError("colour mode 'keyframes' needs keyframe images (the map has none)")
        colours, seen = keyframe_rgb
        colours = colours.copy()
        colours[~seen] = UNSEEN_RGB
        return colours
    if field.latent is None or field.latent.shape[-1] == 0:
        return np.full((n, 3), 180, dtype=np.uint8)
    if n == 0:
        return np.zeros((0, 3), dtype=np.uint8)
    basis = basis if basis is not None and basis.feature_dim == field.latent.shape[-1] else None
    basis = basis or fit_pca(field.latent, seed=seed)
    return (apply_pca(field.latent, basis).numpy() * 255 + 0.5).astype(np.uint8)


# --------------------------------------------------------------------------- extraction


def extract_mesh(
    scene: SceneNetwork,
    bounds: np.ndarray,
    *,
    resolution: int = 128,
    iso: float = 0.5,
    delta: float | None = None,
    level: float | None = None,
    keep: Callable[[np.ndarray], np.ndarray] | None = None,
    colour: str = "auto",
    keyframes: Sequence[tuple[np.ndarray, Intrinsics, np.ndarray, np.ndarray | None]] | None = None,
    class_names: Sequence[str] = (),
    chunk: int = 65536,
    seed: int = 0,
) -> LabelledGeometry:
    """Marching cubes on the density field, with labelled, coloured vertices.

    Args:
        scene: The scene network.
        bounds: ``(2, 3)`` world box ``[min, max]``.
        resolution: Grid cells along the longest side of the box.
        iso: Occupancy at the surface (see module doc).
        delta: Sample spacing the occupancy refers to; default: the voxel size.
        level: Explicit density iso-level (overrides ``iso``/``delta``).
        keep: ``(V, 3) vertices -> (V,) bool``; triangles with a vertex outside it are
            dropped (e.g. :func:`frustum_mask` or :func:`near_points_mask`: space the map
            never saw, floaters far from every measured surface).
        colour: Vertex colour mode, see :func:`vertex_colours`.
        keyframes: Keyframe views for ``colour="keyframes"``/``auto``
            (see :func:`keyframe_colours`).
        class_names: Names of the class ids.
        chunk: Points per network query.
        seed: Seed of the PCA subsample.

    Returns:
        The mesh.

    Raises:
        ValueError: The field never crosses the level inside ``bounds`` (empty map or
            wrong box), or bad arguments.
    """
    from skimage.measure import marching_cubes  # scikit-image: the reference marching cubes

    dens, origin, voxel = density_grid(scene, bounds, resolution, chunk)
    if not np.all(np.isfinite(dens)):
        raise ValueError("the density field has non-finite values in the export box")
    lev = float(level) if level is not None else density_level(iso, delta or voxel)
    if not dens.min() < lev < dens.max():
        raise ValueError(
            f"the density field never crosses the surface level {lev:.4g} inside the box "
            f"{np.asarray(bounds).tolist()} (density range {dens.min():.4g}..{dens.max():.4g}): "
            "the map is empty there; check the bounds or lower the iso level"
        )
    verts, faces, normals, _ = marching_cubes(dens, level=lev, spacing=(voxel, voxel, voxel))
    verts = (verts + origin).astype(np.float32)
    faces = faces.astype(np.int32)
    normals = normals.astype(np.float32)
    if keep is not None:
        verts, faces, normals = keep_triangles(
            verts, faces, normals, np.asarray(keep(verts), dtype=bool)
        )
    if len(faces) == 0:
        raise ValueError("no triangle of the surface is left after culling; loosen mesh.cull")
    return label_points(
        scene,
        verts,
        triangles=faces,
        normals=normals,
        colour=colour,
        keyframes=keyframes,
        class_names=class_names,
        chunk=chunk,
        seed=seed,
    )


def label_points(
    scene: SceneNetwork,
    points: np.ndarray,
    *,
    triangles: np.ndarray | None = None,
    normals: np.ndarray | None = None,
    colour: str = "auto",
    keyframes: Sequence[tuple[np.ndarray, Intrinsics, np.ndarray, np.ndarray | None]] | None = None,
    class_names: Sequence[str] = (),
    basis: PCABasis | None = None,
    chunk: int = 65536,
    seed: int = 0,
) -> LabelledGeometry:
    """Label and colour given points with the scene's semantic head (argmax logits)."""
    pts = np.asarray(points, dtype=np.float32).reshape(-1, 3)
    field = query_field(scene, pts, chunk)
    labels = semantic_labels(field.semantics, len(pts))
    kf_rgb = keyframe_colours(pts, keyframes) if keyframes else None
    colours = vertex_colours(field, labels, colour, basis=basis, keyframe_rgb=kf_rgb, seed=seed)
    return LabelledGeometry(pts, colours, labels, triangles, normals, tuple(class_names))


def sample_surface_points(
    mesh: LabelledGeometry, n: int, seed: int = 0
) -> tuple[np.ndarray, np.ndarray]:
    """Area-weighted random points on a mesh's triangles.

    Returns:
        ``(n, 3)`` float32 points and ``(n,)`` indices of the triangles they lie on.
    """
    if mesh.triangles is None or len(mesh.triangles) == 0:
        raise ValueError("sample_surface_points: the geometry has no triangles")
    tri = mesh.vertices[mesh.triangles].astype(np.float64)
    area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    rng = np.random.default_rng(seed)
    total = area.sum()
    prob = area / total if total > 0 else np.full(len(area), 1.0 / len(area))
    idx = rng.choice(len(tri), size=n, p=prob)
    r1, r2 = rng.random(n), rng.random(n)
    s = np.sqrt(r1)
    w = np.stack([1 - s, s * (1 - r2), s * r2], axis=1)
    pts = (tri[idx] * w[:, :, None]).sum(axis=1)
    return pts.astype(np.float32), idx
