"""Offline labelling of a saved map (relabel, segment) and its export (mesh, points)."""

import json

import numpy as np
import pytest
import torch
from floats import assert_labels_agree
from scene_fixture import object_click

from ffframework.labels.offline import (
    RelabelSettings,
    add_clicks,
    relabel,
    segment_frames,
    semantic_parameters,
)
from ffframework.mapfile.format import MapFormatError, save_map
from ffframework.mapfile.saved import load_saved_map
from ffframework.viz.export import MeshSettings, PointSettings, export_map, mesh_from_map
from ffframework.viz.mesh import query_field

pytestmark = pytest.mark.usefixtures("one_torch_thread")

STEPS = 200


def _box_distance(p: np.ndarray) -> np.ndarray:
    """Unsigned distance to the scene's surfaces (floor top z=0 and the two boxes)."""
    boxes = [((-0.45, -0.15, 0.0), (-0.15, 0.15, 0.3)), ((0.2, -0.1, 0.0), (0.45, 0.15, 0.4))]
    d = np.abs(p[:, 2])
    for lo, hi in boxes:
        lo, hi = np.array(lo), np.array(hi)
        c, h = (lo + hi) / 2, (hi - lo) / 2
        q = np.abs(p - c) - h
        outside = np.linalg.norm(np.maximum(q, 0), axis=1)
        inside = np.minimum(q.max(axis=1), 0)
        d = np.minimum(d, np.abs(outside + inside))
    return d


@pytest.fixture(scope="module")
def labelled_map(fitted, frames, tmp_path_factory):
    """The fitted map relabelled offline with one click per object, saved again."""
    _, path = fitted
    torch.set_num_threads(1)
    m = load_saved_map(path)
    clicks = [
        object_click(frames[0], 1, "red"),
        object_click(frames[0], 2, "blue"),
        object_click(frames[0], 0, "floor"),
    ]
    result = relabel(m, clicks, RelabelSettings(steps=STEPS))
    out = tmp_path_factory.mktemp("labelled") / "map.pt"
    save_map(out, m.updated_payload())
    return out, result


def test_saved_map_loads_without_the_front_end(fitted, frames):
    system, path = fitted
    m = load_saved_map(path)
    assert [kf.frame_index for kf in m.keyframes] == [0, 2, 4]
    assert sorted(m.poses) == [f.index for f in frames]
    assert torch.allclose(m.pose_of(3), frames[3].pose_gt.float(), atol=1e-6)
    with pytest.raises(KeyError, match="no pose for frame 99"):
        m.pose_of(99)
    # same network: identical field values as the system that saved it
    pts = torch.rand(64, 3)
    a = query_field(m.scene, pts)
    b = query_field(system.scene, pts)
    assert torch.allclose(a.density, b.density) and torch.allclose(a.latent, b.latent)


def test_loading_rejects_non_maps(tmp_path):
    bad = tmp_path / "bad.pt"
    torch.save({"hello": 1}, bad)
    with pytest.raises(MapFormatError):
        load_saved_map(bad)
    with pytest.raises(FileNotFoundError):
        load_saved_map(tmp_path / "missing.pt")


@pytest.mark.score
def test_relabel_trains_only_the_semantic_head(labelled_map, fitted, score):
    path, result = labelled_map
    assert result["class_names"] == ["red", "blue", "floor"]
    # measured over seeds 0-2 x threads 1, 2: 0.172 .. 0.187
    assert score("loss_ratio", result["losses"][-1] / result["losses"][0]) < 0.5
    before = load_saved_map(fitted[1])
    after = load_saved_map(path)
    assert after.class_names == ["red", "blue", "floor"] and len(after.clicks) == 3
    sem = {id(p) for p in semantic_parameters(after.scene)}
    sd_b, sd_a = before.scene.state_dict(), after.scene.state_dict()
    changed = [k for k in sd_a if not torch.equal(sd_a[k], sd_b[k])]
    assert changed and all(k.split(".")[-1].startswith("sem") for k in changed)
    assert sem  # the head exists
    assert all(
        torch.equal(a, b)
        for a, b in zip(
            before.renderer.state_dict().values(), after.renderer.state_dict().values(), strict=True
        )
    )


def test_offline_relabel_changes_segmentation_as_clicks_say(fitted, frames):
    _, path = fitted
    gt = frames[4].labels.numpy()
    blue_pixels = gt == 2
    # two clicks: the blue box cannot be "blue"
    m2 = load_saved_map(path)
    relabel(
        m2,
        [object_click(frames[0], 1, "red"), object_click(frames[0], 0, "floor")],
        RelabelSettings(steps=STEPS),
    )
    seg2 = segment_frames(m2, [4], downscale=1)[4]
    assert "blue" not in m2.class_names
    # adding a click on the blue box to the same map makes a new class that takes it over
    relabel(m2, [object_click(frames[0], 2, "blue")], RelabelSettings(steps=STEPS))
    assert m2.class_names == ["red", "floor", "blue"]
    seg3 = segment_frames(m2, [4], downscale=1)[4]
    blue = m2.class_names.index("blue")
    assert (seg2[blue_pixels] == blue).mean() == 0.0
    assert (seg3[blue_pixels] == blue).mean() > 0.5
    # the other objects keep their classes (evaluated on frame 4, never clicked)
    red, floor = m2.class_names.index("red"), m2.class_names.index("floor")
    assert (seg3[gt == 1] == red).mean() > 0.4
    assert (seg3[gt == 0] == floor).mean() > 0.5
    # replace=true forgets the old classes
    relabel(m2, [object_click(frames[0], 0, "table")], RelabelSettings(steps=20, replace=True))
    assert m2.class_names == ["table"] and (segment_frames(m2, [4], 2)[4] == 0).all()


def test_add_clicks_rejects_clicks_the_map_cannot_place(fitted):
    from ffframework.datasets.clicks import Click

    m = load_saved_map(fitted[1])
    with pytest.raises(ValueError, match="no pose for frame 42"):
        add_clicks(m, [Click(42, 1.5, 1.5, "x")])
    with pytest.raises(ValueError, match="outside the 40x30 image"):
        add_clicks(m, [Click(0, 40.5, 1.5, "x")])


@pytest.mark.score
def test_export_writes_a_mesh_labelled_by_the_semantic_head(labelled_map, tmp_path, score):
    import open3d as o3d

    path, _ = labelled_map
    m = load_saved_map(path)
    summary = export_map(m, tmp_path, MeshSettings(resolution=48), PointSettings(downscale=2))
    mesh_path = tmp_path / "mesh.ply"
    # read back with open3d, independently of our writer
    pc = o3d.t.io.read_point_cloud(str(mesh_path))
    verts = pc.point.positions.numpy()
    labels = pc.point["label"].numpy().ravel()
    tri = np.asarray(o3d.io.read_triangle_mesh(str(mesh_path)).triangles)
    assert (
        len(verts) == summary["mesh"]["vertices"] > 100 and len(tri) == summary["mesh"]["triangles"]
    )
    field = query_field(m.scene, torch.from_numpy(verts.astype(np.float32)))
    expected = field.semantics.argmax(-1).numpy()
    assert_labels_agree(labels, expected)  # other batch shapes: near ties may flip
    assert set(np.unique(labels)) <= {0, 1, 2} and len(np.unique(labels)) >= 2
    # the surface lies where the scene's surfaces are (a blurry, 150-step map: a few cm)
    surface_m = float(np.median(_box_distance(verts.astype(np.float64))))
    # measured over seeds 0-2 x threads 1, 2: 3.0 .. 3.8 cm (both mesh methods)
    assert score("mesh_median_distance_m", surface_m) < 0.06
    assert summary["level_from"] == "surface"
    pts = o3d.t.io.read_point_cloud(str(tmp_path / "points.ply"))
    assert len(pts.point.positions) == summary["points"]["points"] > 100
    plabels = pts.point["label"].numpy().ravel()
    pfield = query_field(m.scene, torch.from_numpy(pts.point.positions.numpy().astype(np.float32)))
    assert_labels_agree(plabels, pfield.semantics.argmax(-1).numpy())
    classes = json.loads((tmp_path / "classes.json").read_text())
    assert [c["name"] for c in classes["classes"]] == ["red", "blue", "floor"]


@pytest.mark.score
def test_rendered_depth_mesh_lies_on_the_scene_and_is_labelled(labelled_map, score):
    path, _ = labelled_map
    m = load_saved_map(path)
    settings = MeshSettings(resolution=48, method="rendered_depth", view_stride=1)
    geom, info = mesh_from_map(m, settings)
    assert info["method"] == "rendered_depth" and info["views"] == 6  # 3 keyframes + 3 frames
    assert len(geom.triangles) > 100
    surface_m = float(np.median(_box_distance(geom.vertices.astype(np.float64))))
    # measured over seeds 0-2 x threads 1, 2: 3.0 .. 3.8 cm (both mesh methods)
    assert score("mesh_median_distance_m", surface_m) < 0.06
    expected = query_field(m.scene, torch.from_numpy(geom.vertices)).semantics.argmax(-1).numpy()
    assert_labels_agree(geom.labels, expected)
    with pytest.raises(ValueError, match="mesh.method"):
        mesh_from_map(m, MeshSettings(method="poisson"))


def test_export_and_label_commands_run_through_hydra(labelled_map, fitted, frames, tmp_path):
    from ffframework.cli.main import main
    from ffframework.datasets.clicks import save_clicks

    path, _ = labelled_map
    out = tmp_path / "exp"
    rc = main(
        [
            "export",
            f"map={path}",
            f"out={out}",
            "mesh.resolution=32",
            "points.source=mesh",
            f"hydra.run.dir={tmp_path / 'h1'}",
        ]
    )
    assert rc == 0 and (out / "mesh.ply").is_file() and (out / "points.ply").is_file()
    assert json.loads((out / "export.json").read_text())["points"]["source"] == "mesh"
    clicks = tmp_path / "clicks.json"
    save_clicks(clicks, [object_click(frames[0], 2, "blue_box")])
    lab = tmp_path / "lab"
    rc = main(
        [
            "label",
            f"map={fitted[1]}",
            f"clicks={clicks}",
            f"out={lab}",
            "frames=[1,4]",
            "train.steps=30",
            "mesh.resolution=24",
            "points.downscale=4",
            f"hydra.run.dir={tmp_path / 'h2'}",
        ]
    )
    assert rc == 0
    for name in (
        "labels_000001.png",
        "segmentation_000001.png",
        "labels_000004.png",
        "overlay_000004.png",
    ):
        assert (lab / "segmentations" / name).is_file(), name
    assert not (lab / "segmentations" / "overlay_000001.png").exists()  # frame 1 is no keyframe
    summary = json.loads((lab / "label.json").read_text())
    assert summary["class_names"] == ["blue_box"]
    assert (lab / "mesh.ply").is_file()
    assert load_saved_map(lab / "map.pt").class_names == ["blue_box"]
    from PIL import Image

    ids = np.asarray(Image.open(lab / "segmentations" / "labels_000004.png"))
    assert ids.shape == (15, 20) and set(np.unique(ids)) <= {0, 255}
