"""Mesh-made dense labels: each step on tiny synthetic meshes and views; tum_desk and office_a."""

from pathlib import Path

import numpy as np
import pytest

from ffframework.datasets.mesh_labels.raycast import (
    NO_HIT,
    MeshCaster,
    boundary_band,
    frame_labels,
    pixel_values,
    triangle_values,
)
from ffframework.datasets.mesh_labels.vertex_labels import (
    UNLABELLED,
    fill_patches,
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


def test_an_object_in_pieces_is_one_instance():
    mesh = _scene_mesh()
    v, t, n = np.asarray(mesh.vertices), np.asarray(mesh.triangles), np.asarray(mesh.vertex_normals)
    both = parse_class_file(
        {
            **CLASS_FILE,
            "objects": [
                {"name": "both", "class": "box", "seed": [[-0.4, -0.1, 0.1], [0.4, -0.1, 0.1]]}
            ],
            "boxes": [],
        }
    )
    assert len(both.objects[0].seeds) == 2
    cls, inst, _ = label_vertices(v, n, t, both)
    tops = v[:, 2] > 0.19
    assert (cls[tops] == 2).all() and len(set(inst[tops].tolist())) == 1
    # a piece's seed on another object's component is an error naming both
    clash = parse_class_file(
        {
            **CLASS_FILE,
            "objects": [
                CLASS_FILE["objects"][1],
                {"name": "greedy", "class": "box", "seed": [[-0.4, -0.1, 0.1], [0.4, -0.1, 0.1]]},
            ],
        }
    )
    with pytest.raises(ValueError, match="'pair' and 'greedy'"):
        label_vertices(v, n, t, clash)


def test_small_patches_take_the_one_instance_around_them():
    import open3d as o3d

    grid = o3d.geometry.TriangleMesh.create_box(1.0, 1.0, 0.001).subdivide_midpoint(5)
    grid.merge_close_vertices(1e-6)
    v, t = np.asarray(grid.vertices), np.asarray(grid.triangles)
    top = v[:, 2] > 0.0005
    cls = np.where(top, 1, 2).astype(np.int64)  # top face instance 1, the rest instance 2
    inst = cls.copy()
    hole = top & (np.linalg.norm(v[:, :2] - 0.5, axis=1) < 0.08)  # inside the top face
    rim = top & (np.abs(v[:, 0] - 0.0) < 1e-6)  # on the edge the two instances share
    cls[hole | rim], inst[hole | rim] = UNLABELLED, UNLABELLED
    before = cls.copy()
    filled = fill_patches(cls, inst, t, below=int(hole.sum()) + 1)
    assert (cls[hole] == 1).all() and (inst[hole] == 1).all()
    assert filled == int(hole.sum())
    # the rim touches both instances: it stays unlabelled
    assert (cls[rim] == UNLABELLED).all()
    # a patch as large as the limit is not filled
    cls2, inst2 = before.copy(), before.copy()
    inst2[cls2 == UNLABELLED] = UNLABELLED
    assert fill_patches(cls2, inst2, t, below=int(hole.sum())) == 0
    with pytest.raises(ValueError, match="fill_below"):
        parse_class_file({**CLASS_FILE, "fill_below": -1})
    # the RANSAC effort of a plane is the class file's (256 unless set)
    assert parse_class_file(CLASS_FILE).planes[0].hypotheses == 256
    more = {**CLASS_FILE["planes"][0], "hypotheses": 1024}
    assert parse_class_file({**CLASS_FILE, "planes": [more]}).planes[0].hypotheses == 1024
    with pytest.raises(ValueError, match="hypotheses"):
        parse_class_file({**CLASS_FILE, "planes": [{**more, "hypotheses": 0}]})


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
    from ffframework.datasets.mesh_labels.generate import (
        IGNORE,
        LabelSettings,
        generate_labels,
        load_class_file,
    )
    from ffframework.datasets.tum_desk.dataset import TUM_DESK

    seq = shared_data / "tum-fr1-xyz"
    if not seq.is_dir():
        pytest.skip(f"{seq} is absent")
    out = generate_labels(
        TUM_DESK, seq, tmp_path / "labels", LabelSettings(fuse_stride=8), frames=[0, 400]
    )
    cf, _ = load_class_file(TUM_DESK.class_file)
    ids = {v: k for k, v in cf.classes.items()}
    for fid in (0, 400):
        lab = dio.read_label(Path(out) / f"frame-{fid:06d}.label.png")
        inst = dio.read_label(Path(out) / f"frame-{fid:06d}.instance.png")
        share = (lab != IGNORE).mean()
        # measured 0.56 / 0.66 with every 2nd frame fused (the cached labels), 0.54 / 0.66 every 8th
        assert 0.4 < share < 0.85, share
        present = set(np.unique(lab).tolist())
        assert {ids["desk"], ids["monitor"], ids["keyboard"], ids["book"]} <= present
        # the front monitor fills the top middle; the keyboard sits below-right of it
        assert lab[200, 440] == ids["monitor"]
        assert (inst[lab != IGNORE] > 0).all()
    lab0 = dio.read_label(Path(out) / "frame-000000.label.png")
    assert lab0[50, 290] == IGNORE  # the person behind the monitors is not labelled


@pytest.mark.shared_data
def test_office_a_labels_reader_and_clicks(shared_data, tmp_path):
    from ffframework.config.compose import compose_config
    from ffframework.datasets import io as dio
    from ffframework.datasets.mesh_labels.generate import IGNORE, generate_labels, load_class_file
    from ffframework.datasets.office_a.dataset import OFFICE_A, OfficeADataset
    from ffframework.eval.clicks import resolve_clicks

    seq = shared_data / "sun3d-office-a"
    if not seq.is_dir():
        pytest.skip(f"{seq} is absent")
    settings = OfficeADataset.label_defaults  # as the cache makes them (about 15 s)
    out = generate_labels(OFFICE_A, seq, tmp_path / "labels", settings, frames=[935, 965])
    cf, _ = load_class_file(OFFICE_A.class_file)
    ids = {v: k for k, v in cf.classes.items()}
    for fid in (935, 965):
        lab = dio.read_label(Path(out) / f"frame-{fid:06d}.label.png")
        share = (lab != IGNORE).mean()
        assert 0.5 < share < 0.9, share  # measured 0.63 / 0.75
        present = set(np.unique(lab).tolist())
        assert {ids[c] for c in ("floor", "desk", "partition", "wall", "chair", "sofa")} <= present
        assert lab[440, 400] == ids["floor"]  # the carpet, bottom right of the middle
    lab0 = dio.read_label(Path(out) / "frame-000935.label.png")
    assert lab0[230, 480] == ids["bin"]  # the recycling bin right of the cubicles
    assert lab0[120, 300] == ids["partition"]  # the back panel of the right cubicle
    # the reader: labels and instance ids at the run's resolution; the three chairs of frame
    # 965 in the cubicles are three instances of one class
    ds = OfficeADataset(path=str(seq), labels=str(out), resize=[320, 240])
    frame = ds.load_frame(30)
    labels, inst = frame.labels.numpy(), frame.extras["instance"].numpy()
    assert labels.shape == inst.shape == (240, 320)
    chairs = set(np.unique(inst[labels == ids["chair"]]).tolist()) - {0}
    assert len(chairs) >= 3, chairs
    # the experiment's clicks: one per class, each on a pixel of its class in frame 0
    cfg = compose_config("eval", ["experiment=office_a"])
    clicks, where = resolve_clicks(cfg.clicks, ds)
    assert where == "inline"
    assert sorted(c.cls for c in clicks) == sorted(cf.classes.values())
    first = ds.load_frame(0).labels.numpy()
    for c in clicks:
        assert c.frame == 0 and first[c.pixel] == ids[c.cls], c
    with pytest.raises(ValueError, match="label_every"):
        OfficeADataset(path=str(seq), label_every=0)


def test_class_clicks_sit_deepest_inside_their_class():
    from ffframework.datasets.mesh_labels.authoring import class_clicks

    lab = np.full((40, 60), 255, np.uint8)
    lab[5:35, 5:25] = 1  # a 30 x 20 block: its centre is 10 px from every side
    lab[10:20, 40:58] = 2
    depth = np.ones((40, 60), np.float32)
    depth[20, 15] = 0.0  # no depth at the block's best pixel: the click moves off it
    clicks = class_clicks(lab, depth, {1: "desk", 2: "book", 3: "absent"}, frame=4)
    assert [c["class"] for c in clicks] == ["desk", "book"]
    desk = clicks[0]
    assert desk["frame"] == 4 and desk["distance"] == pytest.approx(10.0)
    assert 5 < desk["u"] < 25 and 5 < desk["v"] < 35 and (desk["u"], desk["v"]) != (15.5, 20.5)
    assert lab[int(desk["v"]), int(desk["u"])] == 1
    book = clicks[1]
    assert 10 < book["v"] < 20 and book["distance"] == pytest.approx(5.0)
    with pytest.raises(ValueError, match="must be one"):
        class_clicks(lab, depth[:-1], {1: "desk"})


def test_mesh_point_and_component_views_of_a_view():
    from ffframework.datasets.mesh_labels.authoring import (
        component_views,
        mesh_point,
        overlay_labels,
        summarise_components,
    )

    mesh = _scene_mesh()
    v, t = np.asarray(mesh.vertices), np.asarray(mesh.triangles)
    intr = Intrinsics(40.0, 40.0, 24.0, 16.0, 48, 32)
    pose = np.eye(4)
    pose[:3, :3] = np.diag([1.0, -1.0, -1.0])  # looking straight down from 2 m
    pose[:3, 3] = (0.0, 0.0, 2.0)
    caster = MeshCaster(v, t)
    # pixel (24, 16): its centre is half a pixel (2.5 cm on the floor) from the principal point
    p = mesh_point(caster, intr, pose, 24.2, 16.7)
    assert np.allclose(p, [0.025, -0.025, 0.0], atol=1e-4)
    with pytest.raises(ValueError, match="outside"):
        mesh_point(caster, intr, pose, 48.5, 3.0)
    # only the floor labelled: the boxes are the unlabelled components
    cf = parse_class_file({**CLASS_FILE, "objects": [], "boxes": []})
    cls, _, _ = label_vertices(v, np.asarray(mesh.vertex_normals), t, cf)
    from ffframework.datasets.mesh_labels.vertex_labels import components, cut_mask

    comps = components(v, t, cut_mask(v, cls, cf) | (cls >= 0))
    rgb = np.full((32, 48, 3), 0.5, np.float32)
    over, comp_img, marks = component_views(
        caster, t, cls, comps, intr, pose, rgb, label_min_pixels=5
    )
    assert over.shape == comp_img.shape == (32, 48, 3) and over.dtype == np.uint8
    assert marks and all(0 <= u < 48 and 0 <= row < 32 for _, u, row in marks)
    table = summarise_components(v, comps, top=5)
    counts = [c["vertices"] for c in table]
    assert counts == sorted(counts, reverse=True)
    # the boxes stand on the floor, 0.2 m high (the floor slab's underside is the other)
    boxes = [c for c in table if c["max"][2] == pytest.approx(0.2, abs=1e-3)]
    assert boxes and all(c["min"][2] == pytest.approx(0.0, abs=2e-3) for c in boxes)
    lab = np.full((32, 48), 255, np.uint8)
    lab[:, :10] = 1
    img = overlay_labels(rgb, lab, [(255, 0, 0)])
    assert img[0, 0, 0] > img[0, 0, 1] and img[0, 20, 0] == img[0, 20, 1] < 64
