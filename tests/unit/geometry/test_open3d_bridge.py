import numpy as np

from ffframework.interfaces import Intrinsics
from ffframework.open3d_bridge import cpu_voxel_block_grid, open3d_camera_matrix, open3d_pinhole

INTR = Intrinsics(fx=500.0, fy=510.0, cx=320.0, cy=240.0, width=640, height=480)


def test_the_principal_point_moves_half_a_pixel_and_nothing_else():
    k = open3d_camera_matrix(INTR).numpy()
    assert k.dtype == np.float64 and k.shape == (3, 3)
    np.testing.assert_allclose(
        k, [[500.0, 0, 319.5], [0, 510.0, 239.5], [0, 0, 1]], rtol=0, atol=1e-9
    )


def test_the_legacy_camera_is_the_same_camera():
    cam = open3d_pinhole(INTR)
    assert (cam.width, cam.height) == (640, 480)
    np.testing.assert_allclose(
        cam.intrinsic_matrix, open3d_camera_matrix(INTR).numpy(), rtol=0, atol=1e-9
    )


def test_the_grid_has_the_named_float_attributes_on_the_cpu():
    import open3d.core as o3c

    grid = cpu_voxel_block_grid({"tsdf": 1, "weight": 1, "color": 3}, 0.02, 100, 4)
    for name, channels in (("tsdf", 1), ("weight", 1), ("color", 3)):
        attr = grid.attribute(name)
        assert attr.dtype == o3c.float32 and attr.device == o3c.Device("CPU:0")
        assert attr.shape[-1] == channels and tuple(attr.shape[1:4]) == (4, 4, 4)
