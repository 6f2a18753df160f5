"""The reference mesh of a labelled sequence: a TSDF fused with the reference poses.

Dense labels of RGB-D benchmarks are made on a reconstruction, not per image
(ScanNet, Replica): the sequence is fused into one TSDF with the reference poses
(motion capture, or a reconstruction's estimate), its surface extracted, its vertices
labelled once, and the labels ray-cast back into the frames. A moving person is mostly
carved out by the later frames that see the space behind it; what remains is not
labelled (see :mod:`.vertex_labels`).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from ffframework.interfaces import Intrinsics
from ffframework.open3d_bridge import cpu_voxel_block_grid, open3d_camera_matrix


def fuse_tsdf(
    depths: Sequence[np.ndarray],
    colours: Sequence[np.ndarray],
    poses: Sequence[np.ndarray],
    intrinsics: Intrinsics,
    *,
    voxel: float = 0.01,
    trunc: float = 0.04,
    depth_max: float = 4.0,
    min_weight: float = 3.0,
    block_count: int = 40000,
):
    """A triangle mesh of the TSDF fused from metric depth images at their poses.

    Args:
        depths: ``(H, W)`` float32 depths in metres (0 = invalid).
        colours: ``(H, W, 3)`` float32 colours in ``[0, 1]`` (the mesh's vertex colours).
        poses: ``(4, 4)`` camera-to-world poses (OpenCV camera axes).
        intrinsics: The camera of the images.
        voxel: TSDF voxel edge (m).
        trunc: Truncation distance (m).
        depth_max: Depths beyond this are not fused (m).
        min_weight: Voxels seen fewer times are not surface (open3d's default).
        block_count: Initial capacity of the voxel-block hash map (8^3-voxel blocks).

    Returns:
        An ``open3d.geometry.TriangleMesh`` with vertex colours and normals.

    Raises:
        ValueError: The lists differ in length, are empty, or an image has the wrong size.
    """
    import open3d as o3d
    import open3d.core as o3c

    if not (len(depths) == len(colours) == len(poses)) or not depths:
        raise ValueError(
            f"fuse_tsdf: need as many depths, colours and poses (got {len(depths)}, "
            f"{len(colours)}, {len(poses)}), at least one"
        )
    h, w = intrinsics.height, intrinsics.width
    k_mat = open3d_camera_matrix(intrinsics)
    # the tensor VoxelBlockGrid (open3d's legacy ScalableTSDFVolume extracts nothing in 0.20)
    grid = cpu_voxel_block_grid({"tsdf": 1, "weight": 1, "color": 3}, voxel, block_count)
    for k, (d, c, pose) in enumerate(zip(depths, colours, poses, strict=True)):
        if d.shape != (h, w) or c.shape[:2] != (h, w):
            raise ValueError(
                f"fuse_tsdf: image {k} is {d.shape[::-1]} / {c.shape[1::-1]}, the camera {w}x{h}"
            )
        depth = o3d.t.geometry.Image(
            o3c.Tensor(np.clip(np.round(d * 1000.0), 0, 65535).astype(np.uint16))
        )
        colour = o3d.t.geometry.Image(
            o3c.Tensor(np.ascontiguousarray((np.clip(c, 0, 1) * 255).astype(np.uint8)))
        )
        ext = o3c.Tensor(np.linalg.inv(np.asarray(pose, dtype=np.float64)))
        blocks = grid.compute_unique_block_coordinates(
            depth, k_mat, ext, 1000.0, float(depth_max), float(trunc) / float(voxel)
        )
        grid.integrate(
            blocks,
            depth,
            colour,
            k_mat,
            k_mat,
            ext,
            1000.0,
            float(depth_max),
            float(trunc) / float(voxel),
        )
    mesh = grid.extract_triangle_mesh(weight_threshold=float(min_weight)).to_legacy()
    return canonical_order(mesh)


def canonical_order(mesh):
    """``mesh`` with its vertices sorted by position and its triangles by their vertices.

    Open3D extracts the surface in parallel, so the order of vertices and triangles
    changes from run to run, and with it RANSAC's samples and the normals' sums: the
    labels differed on about 1 % of the pixels between two runs on one machine. In a
    fixed order they are the same every run.

    Args:
        mesh: An ``open3d.geometry.TriangleMesh`` (vertex colours kept when present).

    Returns:
        A new mesh with the same surface, canonical order and vertex normals.
    """
    import open3d as o3d

    v = np.asarray(mesh.vertices)
    t = np.asarray(mesh.triangles, dtype=np.int64)
    order = np.lexsort((v[:, 2], v[:, 1], v[:, 0]))
    rank = np.empty_like(order)
    rank[order] = np.arange(len(order))
    t = rank[t]
    # each triangle starts at its smallest vertex (the same orientation), then rows sorted
    shift = np.argmin(t, axis=1)
    t = np.take_along_axis(t, (shift[:, None] + np.arange(3)) % 3, axis=1)
    t = t[np.lexsort((t[:, 2], t[:, 1], t[:, 0]))]
    out = o3d.geometry.TriangleMesh(
        o3d.utility.Vector3dVector(v[order]), o3d.utility.Vector3iVector(t.astype(np.int32))
    )
    if mesh.has_vertex_colors():
        out.vertex_colors = o3d.utility.Vector3dVector(np.asarray(mesh.vertex_colors)[order])
    out.compute_vertex_normals()
    return out
