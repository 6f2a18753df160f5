r"""PLY writing with a per-vertex ``label`` property.

Written here with numpy because open3d's triangle-mesh writer (legacy and tensor
API, 0.18-0.20) silently drops custom vertex attributes, and its point-cloud
writer stores colours as floats, which most viewers do not read. The files are
standard binary PLY: ``x y z`` float, optional ``nx ny nz`` float, ``red green
blue`` uchar, ``label`` int (``-1`` = no class), and ``vertex_indices`` faces for
meshes; class names are stored as ``comment class <id> <name>`` header lines (a
name that is not plain printable ASCII, e.g. ``Stuhl-ä`` or one with a newline,
is written as a JSON string, ``comment class 0 "Stuhl-\u00e4"``, so the header
stays ASCII and one line per comment; ``classes.json`` of an export holds the
names as they are).
Any PLY reader (open3d, MeshLab, plyfile, trimesh) reads them; custom
properties come through readers that keep them (``open3d.t.io.read_point_cloud``).
"""

from __future__ import annotations

import json
import os
import re
import tempfile
from pathlib import Path

import numpy as np

from ffframework.viz.mesh import LabelledGeometry

_PLAIN_NAME = re.compile(r"[!-~]+( [!-~]+)*")


def encode_class_comment(name: str) -> str:
    r"""The ``<name>`` part of a ``comment class`` header line: ASCII, one line.

    Plain printable ASCII names (single spaces inside) are written as they are;
    anything else as a JSON string with ``\uXXXX`` escapes.
    """
    if _PLAIN_NAME.fullmatch(name) and not name.startswith('"'):
        return name
    return json.dumps(name, ensure_ascii=True)


def decode_class_comment(text: str) -> str:
    """Inverse of :func:`encode_class_comment` (also reads files of earlier versions)."""
    text = text.strip()
    if text.startswith('"'):
        try:
            name = json.loads(text)
        except ValueError:
            name = None
        if isinstance(name, str):
            return name
    return " ".join(text.split())


def write_ply(path: str | os.PathLike[str], geom: LabelledGeometry) -> Path:
    """Write ``geom`` as binary little-endian PLY (atomically: temporary file, then rename).

    Args:
        path: Output file.
        geom: Mesh (with ``triangles``) or point cloud.

    Returns:
        The path written.
    """
    path = Path(path)
    n = len(geom.vertices)
    fields = [("x", "<f4"), ("y", "<f4"), ("z", "<f4")]
    if geom.normals is not None:
        fields += [("nx", "<f4"), ("ny", "<f4"), ("nz", "<f4")]
    fields += [("red", "u1"), ("green", "u1"), ("blue", "u1"), ("label", "<i4")]
    vert = np.empty(n, dtype=fields)
    v = np.asarray(geom.vertices, dtype=np.float32)
    vert["x"], vert["y"], vert["z"] = v[:, 0], v[:, 1], v[:, 2]
    if geom.normals is not None:
        nrm = np.asarray(geom.normals, dtype=np.float32)
        vert["nx"], vert["ny"], vert["nz"] = nrm[:, 0], nrm[:, 1], nrm[:, 2]
    c = np.asarray(geom.colours, dtype=np.uint8)
    vert["red"], vert["green"], vert["blue"] = c[:, 0], c[:, 1], c[:, 2]
    vert["label"] = np.asarray(geom.labels, dtype=np.int32)

    ply_type = {"<f4": "float", "u1": "uchar", "<i4": "int"}
    header = ["ply", "format binary_little_endian 1.0", "comment written by ffframework"]
    header += [
        f"comment class {i} {encode_class_comment(name)}" for i, name in enumerate(geom.class_names)
    ]
    header.append(f"element vertex {n}")
    header += [f"property {ply_type[t]} {name}" for name, t in fields]
    faces = None
    if geom.triangles is not None:
        tri = np.asarray(geom.triangles, dtype=np.int32).reshape(-1, 3)
        if tri.size and (tri.min() < 0 or tri.max() >= n):
            raise ValueError(f"write_ply: triangle indices out of range for {n} vertices")
        faces = np.empty(len(tri), dtype=[("n", "u1"), ("idx", "<i4", (3,))])
        faces["n"] = 3
        faces["idx"] = tri
        header += [f"element face {len(tri)}", "property list uchar int vertex_indices"]
    header.append("end_header")

    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(("\n".join(header) + "\n").encode("ascii"))
            fh.write(vert.tobytes())
            if faces is not None:
                fh.write(faces.tobytes())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


def read_ply(path: str | os.PathLike[str]) -> LabelledGeometry:
    """Read a PLY written by :func:`write_ply` (binary little-endian, this module's layout).

    Raises:
        ValueError: The file is not such a PLY.
    """
    path = Path(path)
    data = path.read_bytes()
    end = data.find(b"\nend_header\n") + 1  # a line of its own (a class may be named so)
    if not data.startswith(b"ply\n") or end <= 0:
        raise ValueError(f"{path}: not a PLY file")
    header = data[:end].decode("ascii").splitlines()
    if "format binary_little_endian 1.0" not in header:
        raise ValueError(
            f"{path}: only binary little-endian PLY written by ffframework is supported"
        )
    names: dict[int, str] = {}
    n_vert, n_face, fields = 0, 0, []
    to_np = {"float": "<f4", "uchar": "u1", "int": "<i4"}
    element = None
    for line in header:
        parts = line.split()
        if parts[:2] == ["comment", "class"] and len(parts) >= 4:
            names[int(parts[2])] = decode_class_comment(line.split(None, 3)[3])
        elif parts[:1] == ["element"]:
            element = parts[1]
            if element == "vertex":
                n_vert = int(parts[2])
            elif element == "face":
                n_face = int(parts[2])
        elif parts[:1] == ["property"] and element == "vertex":
            if parts[1] not in to_np:
                raise ValueError(f"{path}: unsupported vertex property type {parts[1]!r}")
            fields.append((parts[2], to_np[parts[1]]))
    body = data[end + len(b"end_header\n") :]
    vert = np.frombuffer(body, dtype=fields, count=n_vert)
    off = vert.nbytes
    tri = None
    if n_face:
        faces = np.frombuffer(
            body, dtype=[("n", "u1"), ("idx", "<i4", (3,))], count=n_face, offset=off
        )
        if np.any(faces["n"] != 3):
            raise ValueError(f"{path}: only triangle faces are supported")
        tri = faces["idx"].astype(np.int32)
    verts = np.stack([vert["x"], vert["y"], vert["z"]], axis=1).astype(np.float32)
    normals = None
    if "nx" in vert.dtype.names:
        normals = np.stack([vert["nx"], vert["ny"], vert["nz"]], axis=1).astype(np.float32)
    colours = np.stack([vert["red"], vert["green"], vert["blue"]], axis=1).astype(np.uint8)
    labels = vert["label"].astype(np.int32) if "label" in vert.dtype.names else np.full(n_vert, -1)
    class_names = tuple(names[i] for i in sorted(names))
    return LabelledGeometry(verts, colours, labels, tri, normals, class_names)
