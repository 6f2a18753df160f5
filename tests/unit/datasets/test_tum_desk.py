"""tum_desk label generation: each step on tiny synthetic meshes and views; the real labels."""

from pathlib import Path

import numpy as np
import pytest

from ffframework.datasets.tum_desk.raycast import (
    NO_HIT,
    MeshCaster,
    boundary_band,
    frame_labels,
    pixel_values,
    triangle_values,
)
from ffframework.datasets.tum_desk.vertex_labels import (
    UNLABELLED,
    label_vertices,
    parse_class_file,
    ransac_plane,
)
from ffframework.interfaces import Intrinsics


def _scene_mesh():
    """A 2 x 2 m floor (z = 0) and two 0.2 m boxes on it; the second touches a thin plate."""
    import open3d as o3d

    floor = o3d.geometry.TriangleMesh.create_box(2.0, 2.0, 0.001).translate((-1.0, -1.0, -0.001))
    floor = floor.subdivide_midpoint(6)
    parts = [floor]
    for origin in ((-0.5, -0.1, 0.0), (0.3, -0.1, 0.0), (0.5, -0.1, 0.0)):
        parts.append(
            o3d.geometry.TriangleMesh.create_box(0.2, 0.2, 0.2)
            .translate(origin)
            .subdivide_midpoint(2)
        )
    mesh = parts[0]
    for p in parts[1:]:
        mesh += p
    mesh.merge_close_vertices(1e-6)
    mesh.compute_vertex_normals()
    return mesh


CLASS_FILE = {
    "classes": {1: "floor", 2: "box", 3: "other"},
    "planes": [
        {
            "class": "floor",
            "normal": [0, 0, 1],
            "offset": 0.01,
            "region": [[-2, -2, -0.1], [2, 2, 0.1]],
        }
    ],
    "objects": [
        {"name": "left", "class": "box", "seed": [-0.4, -0.1, 0.1]},
        {"name": "pair", "class": "box", "seed": [0.4, -0.1, 0.1]},
    ],
    # the pair's right half is another object, split off by hand
    "boxes": [
        {"name": "right", "class": "other", "min": [0.55, -0.2, 0.005], "max": [0.8, 0.2, 0.3]}
    ],
}


def test_ransac_refines_a_plane_among_outliers():
    rng = np.random.default_rng(3)
    pts = np.c_[rng.uniform(-1, 1, (2000, 2)), 0.5 + rng.normal(0, 0.002, 2000)]
    pts = np.r_[pts, rng.uniform(-1, 1, (500, 3))]
    n, d = ransac_plane(pts, 0.01, np.array([0, 0, 1.0]), seed=0)
    assert abs(n[2]) > 0.999 and n[2] > 0
    assert abs(d + 0.5) < 0.005
    # seeded: the same answer twice
    n2, d2 = ransac_plane(pts, 0.01, np.array([0, 0, 1.0]), seed=0)
    assert np.allclose(n, n2) and d == pytest.approx(d2)


def test_vertices_get_plane_component_and_box_classes():
    mesh = _scene_mesh()
    v, t = np.asarray(mesh.vertices), np.asarray(mesh.triangles)
    cf = parse_class_file(CLASS_FILE)
    cls, inst, facts = label_vertices(v, np.asarray(mesh.vertex_normals), t, cf)
    # the floor slab's top face, away from its rim and from the boxes' feet
    on_floor = (np.abs(v[:, 2]) < 1e-4) & (np.abs(v[:, :2]) < 0.95).all(axis=1)
    away = (np.abs(v[:, 0] + 0.4) > 0.2) & (np.abs(v[:, 0] - 0.5) > 0.3)
    assert (cls[on_floor & away] == 1).all()
    tops = v[:, 2] > 0.19
    left = tops & (v[:, 0] < 0)
    assert (cls[left] == 2).all() and len(set(inst[left])) == 1
    pair = tops & (v[:, 0] > 0.31) & (v[:, 0] < 0.54)
    right = tops & (v[:, 0] > 0.56)
    assert (cls[pair] == 2).all() and (cls[right] == 3).all()
    assert len({int(inst[left][0]), int(inst[pair][0]), int(inst[right][0])}) == 3
    assert facts["components"] >= 2
    assert cf.instances()[0] == {"id": 1, "name": "floor", "class": "floor"}


def test_class_file_problems_are_named():
    mesh = _scene_mesh()
    v, t, n = np.asarray(mesh.vertices), np.asarray(mesh.triangles), np.asarray(mesh.vertex_normals)
    with pytest.raises(ValueError, match="not one of the classes"):
        parse_class_file(
            {**CLASS_FILE, "objects": [{"name": "x", "class": "mug", "seed": [0, 0, 0]}]}
        )
    with pytest.raises(ValueError, match="min"):
        parse_class_file(
            {
                **CLASS_FILE,
                "boxes": [{"name": "b", "class": "box", "min": [1, 0, 0], "max": [0, 1, 1]}],
            }
        )
    with pytest.raises(ValueError, match="3 finite numbers"):
        parse_class_file({**CLASS_FILE, "objects": [{"name": "x", "class": "box", "seed": [0, 0]}]})
    far = parse_class_file(
        {**CLASS_FILE, "objects": [{"name": "ghost", "class": "box", "seed": [0, 0, 1.0]}]}
    )
    with pytest.raises(ValueError, match="ghost"):
        label_vertices(v, n, t, far)
    twice = parse_class_file(
        {
            **CLASS_FILE,
            "objects": [CLASS_FILE["objects"][1], {**CLASS_FILE["objects"][1], "name": "again"}],
        }
    )
    with pytest.raises(ValueError, match="one connected component"):
        label_vertices(v, n, t, twice)


def test_ray_cast_depth_and_classes_of_a_view():
    mesh = _scene_mesh()
    v, t = np.asarray(mesh.vertices), np.asarray(mesh.triangles)
    intr = Intrinsics(40.0, 40.0, 24.0, 16.0, 48, 32)
    pose = np.eye(4)
    pose[:3, :3] = np.diag([1.0, -1.0, -1.0])  # looking straight down
    pose[:3, 3] = (0.0, 0.0, 2.0)
    tri, depth = MeshCaster(v, t).cast(intr, pose)
    centre = depth[16, 24]
    assert centre == pytest.approx(2.0, abs=1e-3)  # the floor under the camera
    cls, _, _ = label_vertices(v, np.asarray(mesh.vertex_normals), t, parse_class_file(CLASS_FILE))
    px = pixel_values(tri, triangle_values(t, cls))
    assert px[16, 24] == 1
    # most box pixels are its top, 0.2 m closer (the rest its sides, seen at an angle)
    box_px = px == 2
    assert box_px.any() and np.isclose(depth[box_px], 1.8, atol=1e-3).mean() > 0.6
    assert (depth[box_px] < 2.0 - 1e-3).all()
    sky = Intrinsics(40.0, 40.0, 24.0, 16.0, 48, 32)
    up = np.eye(4)
    up[:3, 3] = (0, 0, 3.0)  # looking up at nothing
    tri_up, depth_up = MeshCaster(v, t).cast(sky, up)
    assert (tri_up == NO_HIT).all() and (depth_up == 0).all()


def test_band_and_depth_check_ignore_the_right_pixels():
    lab = np.zeros((20, 20), np.int64)
    lab[:, 10:] = 1
    band = boundary_band(lab, 3)
    assert band[:, 7:13].all() and not band[:, :7].any() and not band[:, 13:].any()
    assert not boundary_band(lab, 0).any()
    rendered = np.full((20, 20), 1.0, np.float32)
    measured = rendered.copy()
    measured[0:4, 0:4] = 0.5  # something in front of the mesh: the person
    measured[15:, 0:3] = 0.0  # no measurement: kept
    out = frame_labels(lab, rendered, measured, band=1, depth_tol=0.05)
    assert (out[0:4, 0:4] == 255).all() and (out[4, 0:4] == 255).all()  # its rim too
    assert (out[16:, 0:3] == 0).all()
    assert (out[:, 9:11] == 255).all() and (out[10, 12:] == 1).all()
    unl = lab.copy()
    unl[10, 0] = UNLABELLED
    assert frame_labels(unl, rendered, None, band=0)[10, 0] == 255
    with pytest.raises(ValueError, match="differ"):
        frame_labels(lab, rendered, measured[:-1])


@pytest.mark.shared_data
def test_real_labels_of_a_few_frames_are_sane(shared_data, tmp_path):
    from ffframework.datasets import io as dio
    from ffframework.datasets.tum_desk.generate import (
        IGNORE,
        LabelSettings,
        generate_labels,
        load_class_file,
    )

    seq = shared_data / "tum-fr1-xyz"
    if not seq.is_dir():
        pytest.skip(f"{seq} is absent")
    out = generate_labels(seq, tmp_path / "labels", LabelSettings(fuse_stride=8), frames=[0, 400])
    cf, _ = load_class_file()
    ids = {v: k for k, v in cf.classes.items()}
    for fid in (0, 400):
        lab = dio.read_label(Path(out) / f"frame-{fid:06d}.label.png")
        inst = dio.read_label(Path(out) / f"frame-{fid:06d}.instance.png")
        share = (lab != IGNORE).mean()
        # measured 0.47 / 0.50 with every 2nd frame fused (the cached labels); passes with every 8th
        assert 0.4 < share < 0.85, share
        present = set(np.unique(lab).tolist())
        assert {ids["desk"], ids["monitor"], ids["keyboard"], ids["book"]} <= present
        # the front monitor fills the top middle; the keyboard sits below-right of it
        assert lab[200, 440] == ids["monitor"]
        assert (inst[lab != IGNORE] > 0).all()
    lab0 = dio.read_label(Path(out) / "frame-000000.label.png")
    assert lab0[50, 290] == IGNORE  # the person behind the monitors is not labelled
