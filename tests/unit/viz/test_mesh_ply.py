import numpy as np
import pytest
import torch
from torch import nn

from ffframework.interfaces import FieldOutput, Intrinsics, SceneNetwork
from ffframework.viz.mesh import (
    LabelledGeometry,
    density_level,
    extract_mesh,
    frustum_mask,
    grid_axes,
    keyframe_colours,
    query_field,
    surface_density_level,
)
from ffframework.viz.ply import read_ply, write_ply

RADIUS = 0.5


class SphereScene(SceneNetwork):
    """Density 20 inside a sphere of radius 0.5 (smooth edge), logits [x, -x, 0]."""

    def __init__(self) -> None:
        super().__init__()
        self.latent_dim = 4
        self.num_classes = 3
        self.scale = nn.Parameter(torch.tensor(1.0))

    def forward(self, points):
        r = points.norm(dim=-1)
        density = 20 * torch.sigmoid((RADIUS - r) * 40) * self.scale
        x = points[..., 0]
        sem = torch.stack([x, -x, torch.zeros_like(x)], dim=-1)
        latent = torch.cat([points, r[..., None]], dim=-1)
        return FieldOutput(density=density, latent=latent, semantics=sem, colour=None)

    def add_class(self):
        self.num_classes += 1
        return self.num_classes - 1


BOX = np.array([[-1.0, -1.0, -1.0], [1.0, 1.0, 1.0]])


def test_marching_cubes_finds_the_sphere_and_labels_vertices():
    scene = SphereScene()
    mesh = extract_mesh(scene, BOX, resolution=48, level=10.0, class_names=("pos", "neg", "zero"))
    r = np.linalg.norm(mesh.vertices, axis=1)
    assert mesh.is_mesh and len(mesh.triangles) > 500
    assert np.abs(r - RADIUS).max() < 0.03  # density 10 is the sigmoid's midpoint: r = 0.5
    x = mesh.vertices[:, 0]
    far_from_plane = np.abs(x) > 0.05
    expected = np.where(x > 0, 0, 1)
    assert np.array_equal(mesh.labels[far_from_plane], expected[far_from_plane])
    assert mesh.class_names == ("pos", "neg", "zero")
    # auto colour with classes = class palette
    from ffframework.viz.palette import colourise_labels

    assert np.array_equal(mesh.colours, colourise_labels(mesh.labels))


def test_marching_cubes_errors_when_the_level_is_never_crossed():
    with pytest.raises(ValueError, match="never crosses"):
        extract_mesh(SphereScene(), BOX, resolution=8, level=1000.0)
    with pytest.raises(ValueError, match="empty"):
        grid_axes(np.array([[0, 0, 0], [1, 0, 1.0]]), 8)
    with pytest.raises(ValueError, match=r"\(2, 3\)"):
        grid_axes(np.zeros(3), 8)
    with pytest.raises(ValueError, match="iso"):
        density_level(1.5, 0.1)
    assert density_level(0.5, 0.1) == pytest.approx(np.log(2) / 0.1)


def _camera_looking_at_origin(distance: float = 2.0) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = np.array([[1.0, 0, 0], [0, -1.0, 0], [0, 0, -1.0]])  # looks down -z (OpenCV z)
    T[2, 3] = distance
    return T


def test_surface_level_from_depth_views_and_frustum_culling():
    scene = SphereScene()
    K = Intrinsics(40.0, 40.0, 16.0, 12.0, 32, 24)
    T = _camera_looking_at_origin()
    # depth of the sphere seen from the camera (ray-sphere intersection per pixel)
    u, v = np.meshgrid(np.arange(32) + 0.5, np.arange(24) + 0.5)
    d = np.stack([(u - K.cx) / K.fx, (v - K.cy) / K.fy, np.ones_like(u)], -1) @ T[:3, :3].T
    o = T[:3, 3]
    a = (d * d).sum(-1)
    b = 2 * (d * o).sum(-1)
    c = (o * o).sum() - RADIUS**2
    disc = b * b - 4 * a * c
    t = np.where(disc > 0, (-b - np.sqrt(np.maximum(disc, 0))) / (2 * a), 0.0)
    level = surface_density_level(scene, [(T, K, None, t.astype(np.float32))], quantile=0.5)
    assert 8.0 < level < 12.0  # the density at the true surface is the sigmoid midpoint, 10
    in_view = extract_mesh(
        scene, BOX, resolution=32, level=level, keep=lambda v: frustum_mask(v, T[None], K, 0.1, 5.0)
    )
    assert len(in_view.vertices) > 0 and frustum_mask(in_view.vertices, T[None], K, 0.1, 5.0).all()
    behind = frustum_mask(np.array([[0.0, 0.0, 3.0]]), T[None], K, 0.1, 5.0)
    assert not behind.any()
    # culling to the measured surface keeps the cap the camera saw, not the far side
    from ffframework.viz.mesh import depth_points, near_points_mask

    ref = depth_points([(T, K, None, t.astype(np.float32))])
    assert np.allclose(np.linalg.norm(ref, axis=1), RADIUS, atol=1e-4) and ref[:, 2].min() > 0
    mesh = extract_mesh(
        scene, BOX, resolution=32, level=level, keep=lambda v: near_points_mask(v, ref, 0.05)
    )
    assert mesh.vertices[:, 2].min() > 0.05  # the visible cap only (tangent at z = R^2 / 2 m)
    full = extract_mesh(scene, BOX, resolution=32, level=level)
    assert len(mesh.triangles) < 0.5 * len(full.triangles)
    assert mesh.triangles.max() < len(mesh.vertices)
    with pytest.raises(ValueError, match="culling"):
        extract_mesh(scene, BOX, resolution=16, level=level, keep=lambda v: np.zeros(len(v), bool))
    # colours from the view: red image, every front vertex coloured
    rgb = np.zeros((24, 32, 3), np.uint8)
    rgb[..., 0] = 200
    front = mesh.vertices[mesh.vertices[:, 2] > 0.3]
    cols, ok = keyframe_colours(front, [(T, K, rgb, None)])
    assert ok.all() and (cols[:, 0] == 200).all()


def test_query_field_chunks_match_one_pass():
    scene = SphereScene()
    pts = torch.rand(1000, 3) * 2 - 1
    a = query_field(scene, pts, chunk=64)
    b = query_field(scene, pts, chunk=100000)
    # other chunk sizes are other matrix shapes: equal up to float32 rounding
    torch.testing.assert_close(a.density, b.density, rtol=1e-5, atol=1e-5)
    torch.testing.assert_close(a.semantics, b.semantics, rtol=1e-5, atol=1e-5)
    with pytest.raises(ValueError, match=r"\(P, 3\)"):
        query_field(scene, torch.zeros(5, 2))


def test_ply_roundtrip_and_open3d_reads_the_label_property(tmp_path):
    import open3d as o3d

    rng = np.random.default_rng(0)
    verts = rng.random((10, 3)).astype(np.float32)
    tris = np.array([[0, 1, 2], [2, 3, 4], [5, 6, 7]], np.int32)
    labels = np.array([0, 1, 2, -1, 0, 1, 2, 3, 4, -1], np.int32)
    colours = rng.integers(0, 255, (10, 3)).astype(np.uint8)
    geom = LabelledGeometry(verts, colours, labels, tris, None, ("a", "b c"))
    path = write_ply(tmp_path / "m.ply", geom)
    back = read_ply(path)
    assert np.array_equal(back.vertices, verts) and np.array_equal(back.triangles, tris)
    assert np.array_equal(back.labels, labels) and np.array_equal(back.colours, colours)
    assert back.class_names == ("a", "b c")
    # an independent reader: open3d keeps custom vertex properties in the tensor API
    pc = o3d.t.io.read_point_cloud(str(path))
    assert np.array_equal(pc.point["label"].numpy().ravel(), labels)
    mesh = o3d.io.read_triangle_mesh(str(path))
    assert np.array_equal(np.asarray(mesh.triangles), tris)
    assert np.allclose(np.asarray(mesh.vertex_colors), colours / 255.0, atol=1e-6)
    with pytest.raises(ValueError, match="out of range"):
        write_ply(
            tmp_path / "bad.ply", LabelledGeometry(verts, colours, labels, np.array([[0, 1, 99]]))
        )
    with pytest.raises(ValueError, match="rows"):
        LabelledGeometry(verts, colours[:3], labels)
    assert not list(tmp_path.glob(".*.tmp"))  # atomic writes leave no temporary files
