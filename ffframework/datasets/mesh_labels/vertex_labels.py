"""Labelling the vertices of a reference mesh from a small hand-made class file.

The class file (``classes.yaml`` of each labelled dataset: ``tum_desk``, ``office_a``) names

* ``classes``: label id -> class name (0 is never a class: unlabelled);
* ``planes``: the large planar surfaces (desk top, floor, walls), each as a hand
  estimate ``normal . x + offset = 0`` and a box ``region``; a seeded RANSAC
  (``hypotheses`` planes, 256 unless set) refines each on the vertices near the estimate,
  and the vertices within ``tol`` of the refined plane whose normal agrees take its class;
  the non-plane vertices less than ``clear`` above it (papers, cables) stay unlabelled and
  are cut out of the components;
* ``objects``: connected components of the remaining surface, each named by one
  ``seed`` point (world coordinates) on it, chosen by hand from rendered views
  (component numbers change when the mesh does; a point on the object does not); an
  object in several pieces (a sofa's arm and seat) lists a point on each as ``seed``;
* ``boxes``: hand-placed boxes whose non-plane vertices take a class, for objects
  that merge with others into one component (a keyboard touching a monitor foot);
  they override the components;
* ``fill_below`` (optional, default 0 = off): unlabelled patches of fewer vertices than
  this whose labelled neighbours are all one instance take that instance (the speckle
  that sensor noise leaves in a plane's or a box's surface).

Every vertex that none of these names is unlabelled, and is ignored when scored.
Each plane, object and box is one instance (its position in the file, from 1).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

#: Vertex value of "no class" / "no instance".
UNLABELLED = -1


@dataclass(frozen=True)
class Plane:
    """A hand estimate of one planar surface (``normal . x + offset = 0``)."""

    cls: str
    normal: tuple[float, float, float]
    offset: float
    region_min: tuple[float, float, float]
    region_max: tuple[float, float, float]
    tol: float = 0.015
    search: float = 0.05
    max_angle_deg: float = 30.0
    clear: float = 0.0
    hypotheses: int = 256


@dataclass(frozen=True)
class Seeded:
    """An object: the connected components through its seed points (one or more)."""

    name: str
    cls: str
    seeds: tuple[tuple[float, float, float], ...]


@dataclass(frozen=True)
class Box:
    """An axis-aligned world box whose non-plane vertices take ``cls``."""

    name: str
    cls: str
    lo: tuple[float, float, float]
    hi: tuple[float, float, float]


@dataclass
class ClassFile:
    """The parsed class file (see module doc)."""

    classes: dict[int, str]
    planes: list[Plane] = field(default_factory=list)
    objects: list[Seeded] = field(default_factory=list)
    boxes: list[Box] = field(default_factory=list)
    seed_tol: float = 0.03
    min_component: int = 50
    fill_below: int = 0

    def class_id(self, name: str) -> int:
        """The label id of class ``name``."""
        for k, v in self.classes.items():
            if v == name:
                return k
        raise ValueError(
            f"class file: {name!r} is not one of the classes {sorted(self.classes.values())}"
        )

    def instances(self) -> list[dict[str, Any]]:
        """``[{id, name, class}]`` of every plane, object and box, ids from 1 in file order."""
        out = []
        for item in [*self.planes, *self.objects, *self.boxes]:
            name = getattr(item, "name", item.cls)
            out.append({"id": len(out) + 1, "name": name, "class": item.cls})
        return out


def _vec(value: Any, what: str) -> tuple[float, float, float]:
    arr = np.asarray(value, dtype=np.float64)
    if arr.shape != (3,) or not np.isfinite(arr).all():
        raise ValueError(f"class file: {what} must be 3 finite numbers, got {value!r}")
    return tuple(float(x) for x in arr)


def parse_class_file(raw: Mapping[str, Any]) -> ClassFile:
    """A :class:`ClassFile` from the loaded YAML mapping, every entry checked.

    Raises:
        ValueError: A missing key, an unknown class, a malformed vector or box.
    """
    if not isinstance(raw, Mapping) or "classes" not in raw:
        raise ValueError("class file: expected a mapping with a 'classes' table")
    classes = {int(k): str(v) for k, v in dict(raw["classes"]).items()}
    if 0 in classes or any(not 0 < k < 255 for k in classes):
        raise ValueError(f"class file: class ids must be in 1..254, got {sorted(classes)}")
    cf = ClassFile(
        classes,
        seed_tol=float(raw.get("seed_tol", 0.03)),
        min_component=int(raw.get("min_component", 50)),
        fill_below=int(raw.get("fill_below", 0)),
    )
    if cf.fill_below < 0:
        raise ValueError(f"class file: fill_below must be >= 0, got {cf.fill_below}")
    for k, p in enumerate(raw.get("planes") or []):
        where = f"planes[{k}]"
        try:
            n = np.asarray(_vec(p["normal"], f"{where}.normal"))
            if np.linalg.norm(n) < 1e-6:
                raise ValueError(f"class file: {where}.normal is zero")
            lo, hi = (
                _vec(p["region"][0], f"{where}.region[0]"),
                _vec(p["region"][1], f"{where}.region[1]"),
            )
            plane = Plane(
                str(p["class"]),
                tuple(float(x) for x in n / np.linalg.norm(n)),
                float(p["offset"]) / float(np.linalg.norm(n)),
                lo,
                hi,
                float(p.get("tol", 0.015)),
                float(p.get("search", 0.05)),
                float(p.get("max_angle_deg", 30.0)),
                float(p.get("clear", 0.0)),
                int(p.get("hypotheses", 256)),
            )
        except (KeyError, TypeError, IndexError) as exc:
            raise ValueError(
                f"class file: {where} needs class, normal, offset, region: {exc}"
            ) from exc
        if plane.hypotheses < 1:
            raise ValueError(f"class file: {where}.hypotheses must be >= 1, got {plane.hypotheses}")
        cf.planes.append(plane)
    for k, o in enumerate(raw.get("objects") or []):
        try:
            points = o["seed"]
            # one point, or a list of points (an object in several pieces)
            nested = isinstance(points, list | tuple) and bool(points)
            nested = nested and isinstance(points[0], list | tuple)
            seeds = tuple(
                _vec(p, f"objects[{k}].seed[{j}]")
                for j, p in enumerate(points if nested else [points])
            )
            cf.objects.append(Seeded(str(o["name"]), str(o["class"]), seeds))
        except (KeyError, TypeError) as exc:
            raise ValueError(f"class file: objects[{k}] needs name, class, seed: {exc}") from exc
    for k, b in enumerate(raw.get("boxes") or []):
        try:
            lo, hi = _vec(b["min"], f"boxes[{k}].min"), _vec(b["max"], f"boxes[{k}].max")
            cf.boxes.append(Box(str(b["name"]), str(b["class"]), lo, hi))
        except (KeyError, TypeError) as exc:
            raise ValueError(f"class file: boxes[{k}] needs name, class, min, max: {exc}") from exc
        if not all(a < c for a, c in zip(lo, hi, strict=True)):
            raise ValueError(f"class file: boxes[{k}] min {lo} must be below max {hi}")
    for item in [*cf.planes, *cf.objects, *cf.boxes]:
        cf.class_id(item.cls)  # raises on an unknown class
    return cf


def _in_box(v: np.ndarray, lo: Sequence[float], hi: Sequence[float]) -> np.ndarray:
    return np.all((v >= np.asarray(lo)) & (v <= np.asarray(hi)), axis=1)


def ransac_plane(
    points: np.ndarray,
    tol: float,
    prefer: np.ndarray,
    *,
    hypotheses: int = 256,
    sample: int = 20000,
    seed: int = 0,
) -> tuple[np.ndarray, float]:
    """The plane ``n . x + d = 0`` with the most points within ``tol`` (RANSAC), refined.

    A seeded numpy RANSAC (open3d's ``segment_plane`` is multi-threaded and not
    reproducible run to run): ``hypotheses`` planes through random point triples of a
    random subsample, the best by inlier count, then a least-squares fit to its inliers.

    Args:
        points: ``(N, 3)`` points, ``N >= 3``.
        tol: Inlier distance (m).
        prefer: The normal is oriented to agree with this direction.
        hypotheses: Number of random triples.
        sample: Points scored per hypothesis (a random subset when there are more).
        seed: Random seed.

    Returns:
        The unit normal ``(3,)`` and the offset ``d``.
    """
    rng = np.random.default_rng(int(seed))
    pts = np.asarray(points, dtype=np.float64)
    sub = pts if len(pts) <= sample else pts[rng.choice(len(pts), sample, replace=False)]
    tri = sub[rng.integers(0, len(sub), size=(int(hypotheses), 3))]
    normals = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    norm = np.linalg.norm(normals, axis=1)
    ok = norm > 1e-9
    if not ok.any():
        raise ValueError("ransac_plane: the points are collinear")
    normals, tri = normals[ok] / norm[ok, None], tri[ok]
    offsets = -np.einsum("hk,hk->h", normals, tri[:, 0])
    counts = (np.abs(sub @ normals.T + offsets) < tol).sum(axis=0)
    best = int(np.argmax(counts))
    inl = pts[np.abs(pts @ normals[best] + offsets[best]) < tol]
    centre = inl.mean(axis=0)
    fit_n = np.linalg.svd(inl - centre, full_matrices=False)[2][-1]
    if fit_n @ np.asarray(prefer) < 0:
        fit_n = -fit_n
    return fit_n, float(-fit_n @ centre)


def plane_vertices(
    vertices: np.ndarray, normals: np.ndarray, plane: Plane, seed: int = 0
) -> np.ndarray:
    """``(N,)`` bool: the vertices on ``plane`` after a RANSAC refinement of the hand estimate.

    Args:
        vertices: ``(N, 3)`` positions.
        normals: ``(N, 3)`` unit vertex normals.
        plane: The hand estimate.
        seed: RANSAC seed.

    Raises:
        ValueError: Fewer than 3 vertices lie near the estimate inside its region.
    """
    n = np.asarray(plane.normal)
    near = _in_box(vertices, plane.region_min, plane.region_max) & (
        np.abs(vertices @ n + plane.offset) < plane.search
    )
    idx = np.flatnonzero(near)
    if len(idx) < 3:
        raise ValueError(
            f"class file: plane {plane.cls!r} has {len(idx)} vertices within {plane.search} m of "
            "its estimate inside its region; check normal/offset/region"
        )
    fit_n, fit_d = ransac_plane(vertices[idx], plane.tol, n, hypotheses=plane.hypotheses, seed=seed)
    cos = np.cos(np.radians(plane.max_angle_deg))
    on = (
        _in_box(vertices, plane.region_min, plane.region_max)
        & (np.abs(vertices @ fit_n + fit_d) < plane.tol)
        & (np.abs(normals @ fit_n) > cos)
    )
    return on


def cut_mask(vertices: np.ndarray, cls: np.ndarray, cf: ClassFile) -> np.ndarray:
    """``(N,)`` bool: the plane vertices and the thin layer on each plane (below its ``clear``).

    The layer (papers, cables) stays unlabelled and is cut out of the components, so
    that the objects standing on a plane do not join into one component through it.
    """
    out = np.asarray(cls) != UNLABELLED
    for plane in cf.planes:
        if plane.clear > 0:
            height = vertices @ np.asarray(plane.normal) + plane.offset
            low = _in_box(vertices, plane.region_min, plane.region_max) & (height > -plane.tol)
            out |= low & (height < plane.clear)
    return out


def label_vertices(
    vertices: np.ndarray,
    normals: np.ndarray,
    triangles: np.ndarray,
    cf: ClassFile,
    seed: int = 0,
) -> tuple[np.ndarray, np.ndarray, dict[str, Any]]:
    """Class and instance id of every vertex (see module doc for the rules).

    Args:
        vertices: ``(N, 3)`` positions.
        normals: ``(N, 3)`` unit vertex normals.
        triangles: ``(M, 3)`` vertex indices.
        cf: The class file.
        seed: RANSAC seed.

    Returns:
        ``(N,)`` int64 class ids and ``(N,)`` int64 instance ids (both
        :data:`UNLABELLED` where none), and facts (vertices per instance, component count).

    Raises:
        ValueError: An object's seed lies farther than ``seed_tol`` from every non-plane vertex.
    """
    vertices = np.asarray(vertices, dtype=np.float64)
    normals = np.asarray(normals, dtype=np.float64)
    triangles = np.asarray(triangles, dtype=np.int64)
    n = len(vertices)
    cls = np.full(n, UNLABELLED, dtype=np.int64)
    inst = np.full(n, UNLABELLED, dtype=np.int64)
    next_inst = 1
    for plane in cf.planes:
        on = plane_vertices(vertices, normals, plane, seed) & (cls == UNLABELLED)
        cls[on], inst[on] = cf.class_id(plane.cls), next_inst
        next_inst += 1
    planar = cut_mask(vertices, cls, cf)
    # components of the surface left once the planes are cut out
    comp, count = _clusters(vertices, triangles, planar)
    free = np.flatnonzero((comp >= 0) & ~planar)
    facts: dict[str, Any] = {"components": count}
    claimed: dict[int, str] = {}
    for obj in cf.objects:
        if not len(free):
            raise ValueError(f"class file: object {obj.name!r}: the mesh has no non-plane surface")
        members = np.zeros(n, dtype=bool)
        for seed in obj.seeds:
            dist = np.linalg.norm(vertices[free] - np.asarray(seed), axis=1)
            j = int(np.argmin(dist))
            if dist[j] > cf.seed_tol:
                raise ValueError(
                    f"class file: object {obj.name!r}: seed {list(seed)} is {dist[j]:.3f} m from "
                    f"the nearest non-plane vertex (seed_tol {cf.seed_tol}); move it onto the "
                    "object"
                )
            c = int(comp[free[j]])
            if claimed.get(c, obj.name) != obj.name:
                raise ValueError(
                    f"class file: objects {claimed[c]!r} and {obj.name!r} are one connected "
                    "component; separate them with a box"
                )
            claimed[c] = obj.name
            members |= (comp == c) & ~planar
        cls[members], inst[members] = cf.class_id(obj.cls), next_inst
        next_inst += 1
    for box in cf.boxes:
        inside = _in_box(vertices, box.lo, box.hi) & ~planar
        cls[inside], inst[inside] = cf.class_id(box.cls), next_inst
        next_inst += 1
    if cf.fill_below > 0:
        facts["filled"] = fill_patches(cls, inst, triangles, cf.fill_below)
    facts["vertices_per_instance"] = {
        int(i): int(c) for i, c in zip(*np.unique(inst[inst > 0], return_counts=True), strict=True)
    }
    return cls, inst, facts


def fill_patches(cls: np.ndarray, inst: np.ndarray, triangles: np.ndarray, below: int) -> int:
    """Give small unlabelled patches the instance around them, in place.

    A patch is a connected set of unlabelled vertices (mesh edges between unlabelled
    vertices); one of fewer than ``below`` vertices whose labelled edge neighbours all
    carry one instance takes that instance and its class. A patch that touches two
    instances (a gap between objects) or none stays unlabelled.

    Args:
        cls: ``(N,)`` class ids (:data:`UNLABELLED` where none), updated.
        inst: ``(N,)`` instance ids, updated alongside.
        triangles: ``(M, 3)`` vertex indices.
        below: Largest patch filled, exclusive.

    Returns:
        The number of vertices filled.
    """
    from scipy import sparse
    from scipy.sparse.csgraph import connected_components

    tri = np.asarray(triangles, dtype=np.int64)
    edges = np.concatenate([tri[:, [0, 1]], tri[:, [1, 2]], tri[:, [2, 0]]])
    edges = np.concatenate([edges, edges[:, ::-1]])
    n = len(cls)
    free = cls == UNLABELLED
    inner = edges[free[edges[:, 0]] & free[edges[:, 1]]]
    graph = sparse.coo_matrix((np.ones(len(inner)), (inner[:, 0], inner[:, 1])), shape=(n, n))
    _, patch = connected_components(graph, directed=False)
    size = np.bincount(patch[free], minlength=patch.max() + 1)
    # the labelled neighbours of every patch: the smallest and largest instance id
    border = edges[free[edges[:, 0]] & ~free[edges[:, 1]]]
    p, other = patch[border[:, 0]], inst[border[:, 1]]
    lo = np.full(len(size), np.iinfo(np.int64).max)
    hi = np.full(len(size), -1)
    np.minimum.at(lo, p, other)
    np.maximum.at(hi, p, other)
    fill = (size < below) & (size > 0) & (hi >= 0) & (lo == hi)
    take = free & fill[patch]
    if not take.any():
        return 0
    # the class of the single instance each filled patch touches
    cls_of_inst = np.full(int(inst.max()) + 1, UNLABELLED)
    cls_of_inst[inst[inst > 0]] = cls[inst > 0]
    inst[take] = hi[patch[take]]
    cls[take] = cls_of_inst[inst[take]]
    return int(take.sum())


def _clusters(
    vertices: np.ndarray, triangles: np.ndarray, exclude: np.ndarray
) -> tuple[np.ndarray, int]:
    """Connected components of the triangles without excluded vertices.

    Returns:
        ``(N,)`` component id of each vertex (:data:`UNLABELLED` where none) and the
        number of components.
    """
    import open3d as o3d

    triangles = np.asarray(triangles, dtype=np.int64)
    keep = ~np.asarray(exclude, bool)[triangles].any(axis=1)
    sub = o3d.geometry.TriangleMesh(
        o3d.utility.Vector3dVector(np.asarray(vertices, dtype=np.float64)),
        o3d.utility.Vector3iVector(triangles[keep]),
    )
    tri_comp = np.asarray(sub.cluster_connected_triangles()[0], dtype=np.int64)
    comp = np.full(len(vertices), UNLABELLED, dtype=np.int64)
    comp[triangles[keep].ravel()] = np.repeat(tri_comp, 3)
    return comp, int(tri_comp.max() + 1) if len(tri_comp) else 0


def components(vertices: np.ndarray, triangles: np.ndarray, exclude: np.ndarray) -> np.ndarray:
    """``(N,)`` connected-component id of each vertex of the triangles without excluded vertices.

    For choosing seeds by hand (rendered views of the components); ``-1`` elsewhere.
    """
    return _clusters(vertices, triangles, exclude)[0]
