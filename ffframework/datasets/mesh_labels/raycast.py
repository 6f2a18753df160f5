"""Ray casting a labelled mesh into camera views: per-pixel triangle, depth and labels.

Open3D's ``RaycastingScene`` finds the first triangle each pixel's ray hits; a
triangle's class is its vertices' class when all three agree (a triangle spanning
two classes lies on their boundary, which the ignore band drops anyway).
"""

from __future__ import annotations

import numpy as np
from scipy import ndimage

from ffframework.interfaces import Intrinsics

#: Triangle / pixel value of "no triangle hit" and "no class".
NO_HIT = -1


class MeshCaster:
    """Casts one mesh into any number of views.

    Args:
        vertices: ``(N, 3)`` float vertex positions (world).
        triangles: ``(M, 3)`` int vertex indices.
    """

    def __init__(self, vertices: np.ndarray, triangles: np.ndarray) -> None:
        import open3d as o3d
        import open3d.core as o3c

        self.vertices = np.asarray(vertices, dtype=np.float32)
        self.triangles = np.asarray(triangles, dtype=np.int64)
        if self.vertices.ndim != 2 or self.vertices.shape[1] != 3 or not len(self.triangles):
            raise ValueError(
                f"MeshCaster: need (N, 3) vertices and at least one triangle, got "
                f"{self.vertices.shape} and {self.triangles.shape}"
            )
        self._scene = o3d.t.geometry.RaycastingScene()
        self._scene.add_triangles(
            o3c.Tensor(self.vertices), o3c.Tensor(self.triangles.astype(np.uint32))
        )

    def cast(self, intrinsics: Intrinsics, pose: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The triangle hit and the depth of every pixel of one view.

        Args:
            intrinsics: The view's camera (ffframework pixel-centre convention).
            pose: ``(4, 4)`` camera-to-world pose (OpenCV axes).

        Returns:
            ``(H, W)`` int64 triangle ids (:data:`NO_HIT` where no triangle is hit) and
            ``(H, W)`` float32 z-depth in metres (0 where nothing is hit).
        """
        import open3d.core as o3c

        h, w = intrinsics.height, intrinsics.width
        u, v = np.meshgrid(np.arange(w) + 0.5, np.arange(h) + 0.5)
        dirs_cam = np.stack(
            [
                (u - intrinsics.cx) / intrinsics.fx,
                (v - intrinsics.cy) / intrinsics.fy,
                np.ones_like(u),
            ],
            axis=-1,
        )
        pose = np.asarray(pose, dtype=np.float64)
        dirs = dirs_cam @ pose[:3, :3].T  # unit z in the camera: t_hit is the z-depth
        origin = np.broadcast_to(pose[:3, 3], dirs.shape)
        rays = np.concatenate([origin, dirs], axis=-1).astype(np.float32)
        hit = self._scene.cast_rays(o3c.Tensor(rays))
        t = hit["t_hit"].numpy()
        ids = hit["primitive_ids"].numpy().astype(np.int64)
        ok = np.isfinite(t)
        ids = np.where(ok, ids, NO_HIT)
        depth = np.where(ok, t, 0.0).astype(np.float32)
        return ids, depth


def triangle_values(triangles: np.ndarray, vertex_values: np.ndarray) -> np.ndarray:
    """Each triangle's value: its vertices' value when all three agree, else :data:`NO_HIT`.

    Args:
        triangles: ``(M, 3)`` vertex indices.
        vertex_values: ``(N,)`` integer values (a class or instance id; negative = none).

    Returns:
        ``(M,)`` int64 values.
    """
    vals = np.asarray(vertex_values, dtype=np.int64)[np.asarray(triangles)]
    agree = (vals[:, 0] == vals[:, 1]) & (vals[:, 1] == vals[:, 2])
    return np.where(agree, vals[:, 0], NO_HIT)


def pixel_values(tri_ids: np.ndarray, tri_values: np.ndarray) -> np.ndarray:
    """``(H, W)`` values of the triangles hit (:data:`NO_HIT` where none is hit)."""
    lut = np.append(np.asarray(tri_values, dtype=np.int64), NO_HIT)
    return lut[np.where(tri_ids < 0, len(lut) - 1, tri_ids)]


def boundary_band(labels: np.ndarray, width: int) -> np.ndarray:
    """Pixels within ``width`` pixels (Chebyshev) of a change of value, on either side.

    Args:
        labels: ``(H, W)`` integer image (every value counts, "none" included).
        width: Band half-width in pixels (0: no band).

    Returns:
        ``(H, W)`` bool, True in the band.
    """
    if width < 0:
        raise ValueError(f"boundary_band: width must be >= 0, got {width}")
    if width == 0:
        return np.zeros(labels.shape, dtype=bool)
    edge = np.zeros(labels.shape, dtype=bool)
    dx = labels[:, 1:] != labels[:, :-1]
    dy = labels[1:, :] != labels[:-1, :]
    edge[:, 1:] |= dx
    edge[:, :-1] |= dx
    edge[1:, :] |= dy
    edge[:-1, :] |= dy
    # an edge pixel pair is 2 wide: dilating it by width - 1 makes a band `width` deep each side
    return (
        ndimage.binary_dilation(edge, structure=np.ones((3, 3), bool), iterations=width - 1)
        if width > 1
        else edge
    )


def frame_labels(
    class_px: np.ndarray,
    depth_rendered: np.ndarray,
    depth_measured: np.ndarray | None,
    *,
    band: int = 3,
    depth_tol: float = 0.05,
    ignore: int = 255,
) -> np.ndarray:
    """Label image of one view from the ray-cast classes.

    A pixel is ignored where no labelled triangle is hit, within ``band`` pixels of
    a class boundary, and where the measured depth is valid and more than
    ``depth_tol`` (relative to depth) in front of or behind the mesh: something is
    there that the mesh does not hold (the moving person) or the mesh is wrong there.

    Args:
        class_px: ``(H, W)`` class ids (negative: none).
        depth_rendered: ``(H, W)`` mesh depth (0: no hit).
        depth_measured: ``(H, W)`` sensor depth (0: invalid), or None to skip the check.
        band: Ignore-band half-width in pixels.
        depth_tol: Largest relative depth disagreement still labelled.
        ignore: The ignore value.

    Returns:
        ``(H, W)`` uint8 labels.
    """
    if depth_measured is not None and depth_measured.shape != class_px.shape:
        raise ValueError(
            f"frame_labels: depth {depth_measured.shape} and labels {class_px.shape} differ"
        )
    out = np.where(class_px >= 0, class_px, ignore).astype(np.int64)
    if (out[out != ignore] >= ignore).any():
        raise ValueError(f"frame_labels: class ids must be below the ignore value {ignore}")
    bad = boundary_band(np.where(class_px >= 0, class_px, -1), band)
    if depth_measured is not None:
        valid = (depth_measured > 0) & (depth_rendered > 0)
        off = np.abs(depth_measured - depth_rendered) > depth_tol * np.maximum(depth_rendered, 1e-6)
        disagree = valid & off
        # the disagreement's own boundary is a boundary too
        bad |= ndimage.binary_dilation(disagree, iterations=band) if band > 0 else disagree
    out[bad] = ignore
    return out.astype(np.uint8)
