"""Our cameras and TSDF grids in Open3D's terms, in one place.

Open3D puts pixel centres at integer coordinates, ffframework at ``+0.5``
(``docs/architecture.md``, "Conventions"), so Open3D's principal point is ours minus half
a pixel. Every use of Open3D's cameras (odometry, TSDF fusion, mesh export) goes through
these functions, so the shift is written once. Open3D is imported when one is called.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from ffframework.interfaces import Intrinsics

__all__ = ["open3d_camera_matrix", "open3d_pinhole", "cpu_voxel_block_grid"]


def open3d_camera_matrix(intrinsics: Intrinsics) -> Any:
    """The ``(3, 3)`` float64 ``open3d.core.Tensor`` camera matrix of ``intrinsics``."""
    import open3d.core as o3c

    k = intrinsics.K
    k[0, 2] -= 0.5
    k[1, 2] -= 0.5
    return o3c.Tensor(k)


def open3d_pinhole(intrinsics: Intrinsics) -> Any:
    """``intrinsics`` as the legacy ``open3d.camera.PinholeCameraIntrinsic``."""
    import open3d as o3d

    return o3d.camera.PinholeCameraIntrinsic(
        intrinsics.width,
        intrinsics.height,
        intrinsics.fx,
        intrinsics.fy,
        intrinsics.cx - 0.5,
        intrinsics.cy - 0.5,
    )


def cpu_voxel_block_grid(
    channels: Mapping[str, int], voxel: float, block_count: int, block_resolution: int = 8
) -> Any:
    """An ``open3d.t.geometry.VoxelBlockGrid`` on the CPU with float32 attributes.

    Args:
        channels: Attribute name -> channel count, e.g. ``{"tsdf": 1, "weight": 1}``.
        voxel: Voxel size (m).
        block_count: Initial capacity of the block hash map (it grows as needed).
        block_resolution: Voxels along a block's side.
    """
    import open3d as o3d
    import open3d.core as o3c

    return o3d.t.geometry.VoxelBlockGrid(
        attr_names=tuple(channels),
        attr_dtypes=tuple(o3c.float32 for _ in channels),
        attr_channels=tuple(int(c) for c in channels.values()),
        voxel_size=float(voxel),
        block_resolution=int(block_resolution),
        block_count=int(block_count),
        device=o3c.Device("CPU:0"),
    )
