"""The generator's guarantees, read back through the `synthetic` and `threedmatch` readers."""

import json

import numpy as np
import pytest
import torch

from ffframework.datasets.synthetic import (
    as_generator_config,
    default_scene_dir,
    ensure_scene,
    generate_scene,
    scene_hash,
)
from ffframework.datasets.synthetic_dataset import SyntheticDataset
from ffframework.datasets.threedmatch import ThreeDMatchDataset
from ffframework.geometry import backproject, invert_pose, is_rigid, transform_points


def _read(scene):
    return SyntheticDataset(path=str(scene))


def test_layout_and_tables(orbit_scene):
    ds = _read(orbit_scene)
    assert len(ds) == 20 and ds.intrinsics.width == 160 and ds.intrinsics.height == 120
    assert ds.class_names == {
        0: "table",
        1: "mug",
        2: "book",
        3: "bowl",
        4: "ball",
        5: "box",
        6: "keyboard",
    }
    assert ds.part_names == {1: "mug_body", 2: "mug_handle"}
    counts = {}
    for inst in ds.instances:
        counts[inst["class"]] = counts.get(inst["class"], 0) + 1
    assert counts == {
        "table": 1,
        **{c: 3 for c in ("mug", "book", "bowl", "ball", "box", "keyboard")},
    }
    f = ds[0]
    assert f.labels.dtype == torch.int64 and f.extras["instance"].shape == (120, 160)
    assert f.extras["depth_gt"].dtype == torch.float32


def test_labels_consistent_with_depth_and_every_class_visible(orbit_scene):
    ds = _read(orbit_scene)
    inst_class = {i["id"]: i["class_id"] for i in ds.instances}
    seen: set[int] = set()
    for i in range(len(ds)):
        f = ds[i]
        lab, inst, part, gt = f.labels, f.extras["instance"], f.extras["part"], f.extras["depth_gt"]
        labelled = lab != f.ignore_label
        assert bool((gt[labelled] > 0).all()), f"frame {i}: labelled pixels without depth"
        assert bool(((inst > 0) == labelled).all())
        # instance and class images agree pixel by pixel
        lut = torch.full((int(inst.max()) + 1,), 255, dtype=torch.int64)
        for iid, cid in inst_class.items():
            if iid < len(lut):
                lut[iid] = cid
        assert torch.equal(lut[inst][labelled], lab[labelled])
        # parts lie inside mug instances only
        mug_pixels = lab == 1
        assert bool(mug_pixels[part > 0].all()) and bool((part[mug_pixels] > 0).all())
        seen |= set(lab[labelled].unique().tolist())
        # the sensor depth has holes and noise but stays close to the truth where valid
        d = f.depth
        both = (d > 0) & (gt > 0)
        assert 0.5 < float(both.float().mean()) < 0.99
        assert float((d[both] - gt[both]).abs().median()) < 0.01
    assert seen == set(ds.class_names)
    handles = sum(int((ds[i].extras["part"] == 2).sum()) for i in range(0, len(ds), 5))
    assert handles > 0


def test_poses_rigid_and_geometry_consistent(orbit_scene):
    ds = _read(orbit_scene)
    traj = ds.gt_trajectory()
    assert all(is_rigid(p) for p in traj)
    # every camera looks at the table (z axis towards the table centre, below the camera)
    for p in traj:
        to_table = torch.tensor([0.0, 0.0, 0.75], dtype=p.dtype) - p[:3, 3]
        assert float(p[:3, 2] @ to_table) / float(to_table.norm()) > 0.95
    # exact depth back-projected and moved by the pose lands on the scene's surfaces (mm-quantised)
    import open3d as o3d

    from ffframework.datasets.synthetic.generate import build_scene
    from ffframework.datasets.synthetic.render import Renderer

    meta = json.loads((orbit_scene / "scene.json").read_text())
    objects, lights, _, _ = build_scene(as_generator_config(meta["params"]), meta["layout_attempt"])
    scene = Renderer(objects, lights, 0).scene
    for i in (0, 10, 19):
        f = ds[i]
        d = f.extras["depth_gt"].double()
        cam = backproject(d, f.intrinsics)[d > 0]
        for pose, ok in ((f.pose_gt, True), (invert_pose(f.pose_gt), False)):
            pts = transform_points(pose, cam).float().numpy()
            dist = scene.compute_distance(o3d.core.Tensor(pts)).numpy()
            if ok:
                assert float(np.percentile(dist, 99)) < 0.002, f"frame {i}: points off the surfaces"
            else:
                assert float(np.median(dist)) > 0.05


def test_orbit_frame_zero_shows_the_whole_table(orbit_scene):
    ds = _read(orbit_scene)
    f = ds[0]
    corners = torch.tensor(
        [[sx * 0.8, sy * 0.45, 0.75] for sx in (-1, 1) for sy in (-1, 1)], dtype=torch.float64
    )
    pc = transform_points(invert_pose(f.pose_gt), corners)
    u = pc[:, 0] / pc[:, 2] * ds.intrinsics.fx + ds.intrinsics.cx
    v = pc[:, 1] / pc[:, 2] * ds.intrinsics.fy + ds.intrinsics.cy
    assert bool(((u > 0) & (u < 160) & (v > 0) & (v < 120) & (pc[:, 2] > 0)).all())
    objects = {i["id"] for i in ds.instances} - {1}
    in_frame0 = {int(i) for i in f.extras["instance"].unique()} & objects
    assert len(in_frame0) >= 0.8 * len(objects)  # a few may hide behind others


def test_clicks_are_interior_pixels_of_their_class(orbit_scene):
    ds = _read(orbit_scene)
    clicks = ds.clicks()
    assert [c.cls for c in clicks] == list(ds.class_names.values())
    f = ds[0]
    names = {v: k for k, v in ds.class_names.items()}
    for c in clicks:
        assert c.frame == 0
        r, col = c.pixel
        assert int(f.labels[r, col]) == names[c.cls]
        iid = int(f.extras["instance"][r, col])
        patch = f.extras["instance"][r - 1 : r + 2, col - 1 : col + 2]
        assert patch.shape == (3, 3) and bool((patch == iid).all()), f"{c.cls} click on an edge"


def test_handle_click_lies_on_a_handle(orbit_scene):
    ds = _read(orbit_scene)
    (click,) = ds.clicks(parts=True)
    assert click.cls == "mug_handle"
    r, c = click.pixel
    assert int(ds[click.frame].extras["part"][r, c]) == 2


def test_explore_reveals_unseen_instances(explore_scene):
    ds = _read(explore_scene)
    f0 = ds[0]
    first = {int(i) for i in f0.extras["instance"].unique()} - {0}
    assert set(f0.labels.unique().tolist()) - {255} == set(
        ds.class_names
    )  # every class clickable at frame 0
    later: set[int] = set()
    for i in range(1, len(ds)):
        ids, counts = ds[i].extras["instance"].unique(return_counts=True)
        later |= {int(k) for k, n in zip(ids, counts, strict=True) if n >= 20}
    assert len(later - first - {0}) >= 3
    assert len(first - {1}) < len(ds.instances) - 1  # frame 0 does not show everything


def test_same_seed_same_files_other_seed_other_scene(tmp_path):
    cfg = {
        "width": 96,
        "height": 72,
        "frames": 2,
        "instances": 2,
        "seed": 5,
        "trajectory": "explore",
    }
    a = generate_scene(tmp_path / "a", cfg)
    b = generate_scene(tmp_path / "b", cfg)
    files = sorted(p.name for p in a.iterdir())
    assert files == sorted(p.name for p in b.iterdir()) and len(files) == 2 * 7 + 7
    for name in files:
        assert (a / name).read_bytes() == (b / name).read_bytes(), name
    c = generate_scene(tmp_path / "c", {**cfg, "seed": 6})
    assert (a / "frame-000000.color.png").read_bytes() != (
        c / "frame-000000.color.png"
    ).read_bytes()
    assert json.loads((a / "instances.json").read_text()) != json.loads(
        (c / "instances.json").read_text()
    )


def test_noise_free_depth_is_exact(tmp_path):
    cfg = {
        "width": 96,
        "height": 72,
        "frames": 1,
        "instances": 1,
        "depth_noise": False,
        "supersample": 1,
    }
    ds = _read(generate_scene(tmp_path / "exact", cfg))
    f = ds[0]
    assert torch.equal(f.depth, f.extras["depth_gt"])
    assert bool((f.depth[f.labels != 255] > 0).all())


def test_threedmatch_reader_reads_the_same_scene(orbit_scene):
    syn = _read(orbit_scene)
    tdm = ThreeDMatchDataset(path=str(orbit_scene), stride=5)
    assert len(tdm) == 4 and tdm.intrinsics == syn.intrinsics
    for i, k in enumerate(range(0, 20, 5)):
        a, b = tdm[i], syn[k]
        assert (
            torch.equal(a.rgb, b.rgb)
            and torch.equal(a.depth, b.depth)
            and torch.equal(a.pose_gt, b.pose_gt)
        )
        assert a.labels is None


def test_resized_synthetic_scales_clicks_and_ids(orbit_scene):
    ds = SyntheticDataset(path=str(orbit_scene), resize=[80, 60])
    f = ds[0]
    assert f.labels.shape == (60, 80) and f.extras["part"].shape == (60, 80)
    full = _read(orbit_scene).clicks()
    half = ds.clicks()
    assert [(c.u, c.v) for c in half] == [(c.u / 2, c.v / 2) for c in full]


def test_cache_generates_once_atomically(tmp_path, monkeypatch):
    monkeypatch.setenv("FFUSION_CACHE", str(tmp_path / "cache"))
    gen = {
        "width": 64,
        "height": 48,
        "frames": 1,
        "instances": 1,
        "supersample": 1,
        "classes": ["mug", "ball"],
    }
    first = SyntheticDataset(path=None, generator=gen)
    where = default_scene_dir(gen)
    assert (
        first.root == where == tmp_path / "cache" / "scenes" / scene_hash(as_generator_config(gen))
    )
    assert sorted(p.name for p in where.parent.iterdir()) == [
        where.name
    ]  # no temporary folders left
    stamp = (where / "scene.json").stat().st_mtime_ns

    def boom(*a, **k):
        raise AssertionError("the cached scene was regenerated")

    monkeypatch.setattr("ffframework.datasets.synthetic.generate.generate_scene", boom)
    again = SyntheticDataset(path=None, generator=gen)
    assert again.root == where and (where / "scene.json").stat().st_mtime_ns == stamp
    assert ensure_scene(gen) == where
    assert default_scene_dir({**gen, "seed": 1}) != where


@pytest.mark.parametrize(
    ("params", "match"),
    [
        ({"trajectory": "spiral"}, "orbit' or 'explore"),
        ({"classes": ["mug", "sofa"]}, "classes"),
        ({"frames": 0}, "frames"),
        ({"lights": 3}, "lights"),
        ({"colour": 1}, "unknown parameters"),
    ],
)
def test_bad_generator_parameters(params, match):
    with pytest.raises(ValueError, match=match):
        as_generator_config(params)


def test_out_dir_with_a_scene_is_not_overwritten_silently(tmp_path):
    cfg = {"width": 64, "height": 48, "frames": 1, "instances": 1, "supersample": 1}
    generate_scene(tmp_path / "s", cfg)
    with pytest.raises(FileExistsError, match="already holds a scene"):
        generate_scene(tmp_path / "s", cfg)
    generate_scene(tmp_path / "s", {**cfg, "seed": 3}, overwrite=True)
    assert json.loads((tmp_path / "s" / "scene.json").read_text())["params"]["seed"] == 3


def test_not_a_scene(tmp_path):
    with pytest.raises(FileNotFoundError, match="scene.json"):
        SyntheticDataset(path=str(tmp_path))


def test_explore_params_used(explore_scene):
    meta = json.loads((explore_scene / "scene.json").read_text())
    assert meta["params"]["trajectory"] == "explore" and meta["params"]["seed"] == 1


def test_preview_images(orbit_scene, explore_scene, tmp_path):
    from ffframework.datasets import io as dio
    from ffframework.datasets.synthetic.preview import preview

    paths = preview(orbit_scene, explore_scene, tmp_path)
    assert [p.name for p in paths] == [
        f"synthetic_{n}.png" for n in ("colour", "depth", "labels", "parts")
    ]
    assert dio.image_size(paths[0]) == (3 * 160, 2 * 120)
    assert dio.image_size(paths[1]) == (3 * 160, 120)
