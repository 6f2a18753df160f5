"""dataset=rosbag: ROS 1 and ROS 2 bags written with rosbags read back like their folder."""

from __future__ import annotations

import numpy as np
import pytest

from ffframework.datasets import io as dio
from ffframework.datasets.bag_fixtures import TOPICS, BagFrame, smoke_rosbag, write_rosbag
from ffframework.datasets.rosbag import RosbagDataset
from ffframework.datasets.threedmatch import ThreeDMatchDataset

FRAMES = 4


def pack_folder(folder, out, frames=FRAMES, **kw):
    """The first ``frames`` frames of a threedmatch folder as a bag (raw pixels, 30 fps stamps)."""
    ds = ThreeDMatchDataset(path=str(folder), max_frames=frames)
    k = dio.read_matrix(folder / "camera-intrinsics.txt", (3, 3))
    items = [
        BagFrame(
            1000.0 + i / 30.0,
            (dio.read_colour(r.colour) * 255).round().astype(np.uint8),
            dio.read_depth_raw(r.depth),
            r.pose,
        )
        for i, r in enumerate(ds.records)
    ]
    return ds, write_rosbag(out, items, k, **kw)


@pytest.fixture(scope="module")
def office(shared_data):
    path = shared_data / "sun3d-office-a"
    if not path.is_dir():
        pytest.skip(f"{path} is absent")
    return path


@pytest.mark.shared_data
@pytest.mark.parametrize(
    ("kind", "kw"),
    [
        ("ros1.bag", {}),
        ("ros2_sqlite", {"ros2": True}),
        ("ros2_mcap", {"ros2": True, "storage": "mcap"}),
    ],
)
def test_bag_matches_the_folder_it_came_from(office, tmp_path, kind, kw):
    folder, bag = pack_folder(office, tmp_path / kind, **kw)
    path = bag if kind.endswith(".bag") else next(bag.glob("*.db3"), None) or bag
    ds = RosbagDataset(path=str(path), **TOPICS)
    assert len(ds) == FRAMES and ds.is_ros2 == ("ros2" in kind)
    a, b = folder.intrinsics, ds.intrinsics
    assert (b.width, b.height) == (a.width, a.height) == (640, 480)
    assert [b.fx, b.fy, b.cx, b.cy] == pytest.approx([a.fx, a.fy, a.cx, a.cy], abs=1e-9)
    assert b.cx == pytest.approx(320.5)  # CameraInfo is OpenCV-centred, like the folder's file
    assert ds.timestamps() == pytest.approx([1000.0 + i / 30 for i in range(FRAMES)], abs=1e-6)
    for i in (0, FRAMES - 1):
        fa, fb = folder[i], ds[i]
        assert np.abs(fb.rgb.numpy() - fa.rgb.numpy()).max() < 1e-6
        assert np.abs(fb.depth.numpy() - fa.depth.numpy()).max() < 1e-6
        assert np.abs(fb.pose_gt.numpy() - fa.pose_gt.numpy()).max() < 1e-9
    assert ds.gt_trajectory().shape == (FRAMES, 4, 4)
    ds.close()


def _plane_frames(n=3, float_depth=False):
    from ffframework.datasets.fixtures import look_down_pose, render_plane

    out = []
    for i in range(n):
        rgb, d = render_plane(look_down_pose(i), 50.0, 50.0, 31.5, 23.5, 64, 48)
        depth = d.astype(np.float32) if float_depth else np.round(d * 1000).astype(np.uint16)
        out.append(BagFrame(5.0 + i / 10, rgb, depth, look_down_pose(i)))
    return out, np.array([[50.0, 0, 31.5], [0, 50.0, 23.5], [0, 0, 1]])


def test_bgr8_and_float_depth_decode_like_rgb8_and_millimetres(tmp_path):
    frames, k = _plane_frames()
    ref = RosbagDataset(path=str(write_rosbag(tmp_path / "a.bag", frames, k)))
    f32, k = _plane_frames(float_depth=True)
    other = RosbagDataset(
        path=str(write_rosbag(tmp_path / "b.bag", f32, k, colour_encoding="bgr8")),
        resize=[32, 24],
    )
    assert other.intrinsics.width == 32 and other.intrinsics.fx == pytest.approx(25.0)
    ref_small = RosbagDataset(path=str(tmp_path / "a.bag"), resize=[32, 24])
    for i in range(3):
        assert np.allclose(other[i].rgb.numpy(), ref_small[i].rgb.numpy(), atol=1e-6)
        assert np.abs(other[i].depth.numpy() - ref_small[i].depth.numpy()).max() < 6e-4
    assert ref[0].rgb.shape == (48, 64, 3) and ref.gt_trajectory() is None  # no pose_topic
    ref.close(), other.close(), ref_small.close()


def test_stride_selection_and_depth_trunc(tmp_path):
    frames, k = _plane_frames(5)
    bag = write_rosbag(tmp_path / "a.bag", frames, k)
    ds = RosbagDataset(path=str(bag), stride=2, first_frame=1, depth_trunc=1.6)
    assert ds.timestamps() == pytest.approx([5.1, 5.3])
    d = ds[0].depth
    assert float(d.max()) <= 1.6 and bool((d == 0).any())


def test_depth_pairing_uses_the_tolerance(tmp_path):
    frames, k = _plane_frames(3)
    bag = write_rosbag(tmp_path / "a.bag", frames, k)
    assert len(RosbagDataset(path=str(bag), max_dt=0.001)) == 3
    # colour and depth written 0.1 s apart: nothing pairs at the default tolerance
    from rosbags.rosbag1 import Writer

    from ffframework.datasets.bag_fixtures import _Messages

    m = _Messages(False)
    out = tmp_path / "skew.bag"
    with Writer(out) as w:
        conns = {
            key: w.add_connection(TOPICS[key], t, typestore=m.store)
            for key, t in (
                ("rgb_topic", "sensor_msgs/msg/Image"),
                ("depth_topic", "sensor_msgs/msg/Image"),
                ("info_topic", "sensor_msgs/msg/CameraInfo"),
            )
        }
        f = frames[0]
        for key, msg, t in (
            ("rgb_topic", m.image(f.rgb, "rgb8", m.header(1.0, "c", 0)), 1.0),
            ("depth_topic", m.image(f.depth, "16UC1", m.header(1.1, "c", 0)), 1.1),
            ("info_topic", m.info(k, 64, 48, m.header(1.0, "c", 0)), 1.0),
        ):
            w.write(conns[key], int(t * 1e9), m.serialize(msg))
    with pytest.raises(ValueError, match="within max_dt=0.02 s"):
        RosbagDataset(path=str(out))
    assert len(RosbagDataset(path=str(out), max_dt=0.2)) == 1


def test_tf_pose_topic_picks_the_named_frame(tmp_path):
    from rosbags.rosbag2 import Writer

    from ffframework.datasets.bag_fixtures import _Messages

    frames, k = _plane_frames(2)
    m = _Messages(True)
    t = m.t
    out = tmp_path / "tf"
    with Writer(out, version=9) as w:
        types = {
            "rgb_topic": "sensor_msgs/msg/Image",
            "depth_topic": "sensor_msgs/msg/Image",
            "info_topic": "sensor_msgs/msg/CameraInfo",
        }
        conns = {
            key: w.add_connection(TOPICS[key], ty, typestore=m.store) for key, ty in types.items()
        }
        tf = w.add_connection("/tf", "tf2_msgs/msg/TFMessage", typestore=m.store)
        for i, f in enumerate(frames):
            ns = int(f.stamp * 1e9)
            h = m.header(f.stamp, "c", i)
            for key, msg in (
                ("rgb_topic", m.image(f.rgb, "rgb8", h)),
                ("depth_topic", m.image(f.depth, "16UC1", h)),
                ("info_topic", m.info(k, 64, 48, h)),
            ):
                w.write(conns[key], ns, m.serialize(msg))
            trs = []
            for child, pose in (("base_link", np.eye(4)), ("camera_optical", f.pose)):
                p = m.pose(pose, m.header(f.stamp, "map", i)).pose
                trs.append(
                    t["geometry_msgs/msg/TransformStamped"](
                        header=m.header(f.stamp, "map", i),
                        child_frame_id=child,
                        transform=t["geometry_msgs/msg/Transform"](
                            translation=t["geometry_msgs/msg/Vector3"](
                                x=p.position.x, y=p.position.y, z=p.position.z
                            ),
                            rotation=p.orientation,
                        ),
                    )
                )
            w.write(tf, ns, m.serialize(t["tf2_msgs/msg/TFMessage"](transforms=trs)))
    with pytest.raises(ValueError, match="dataset.pose_frame"):
        RosbagDataset(path=str(out), pose_topic="/tf")
    ds = RosbagDataset(
        path=str(out), pose_topic="/tf", pose_frame="camera_optical", world_frame="map"
    )
    assert np.abs(ds.gt_trajectory().numpy() - np.stack([f.pose for f in frames])).max() < 1e-9
    with pytest.raises(ValueError, match="no pose of frame 'nope'"):
        RosbagDataset(path=str(out), pose_topic="/tf", pose_frame="nope")


def test_bad_input_names_the_topic(tmp_path):
    bag = smoke_rosbag(tmp_path)["path"]
    with pytest.raises(
        ValueError,
        match=r"no topic '/camera/rgb'.*its topics are: .*/camera/color/image_raw "
        r"\(sensor_msgs/msg/Image\)",
    ):
        RosbagDataset(path=bag, rgb_topic="/camera/rgb")
    with pytest.raises(
        ValueError, match=r"topic /camera/color/image_raw has encoding 'rgb8', not a depth"
    ):
        RosbagDataset(path=bag, rgb_topic=TOPICS["rgb_topic"], depth_topic=TOPICS["rgb_topic"])
    with pytest.raises(
        ValueError, match=r"topic /camera/pose \(dataset.info_topic\) has type geometry_msgs"
    ):
        RosbagDataset(path=bag, info_topic=TOPICS["pose_topic"])
    frames, k = _plane_frames(2)
    wrong = write_rosbag(tmp_path / "wrong_info.bag", frames, k * [[2], [2], [1]])
    with pytest.raises(
        ValueError, match="topic /camera/color/camera_info: intrinsics .* do not fit"
    ):
        RosbagDataset(path=str(wrong))
    small = [BagFrame(f.stamp, f.rgb, f.depth[::2, ::2], None) for f in frames]
    unaligned = write_rosbag(tmp_path / "unaligned.bag", small, k / [[2], [2], [1]])
    with pytest.raises(
        ValueError, match=r"topic /camera/color/image_raw: colour image .* is 64x48 .* registered"
    ):
        RosbagDataset(path=str(unaligned))
    (tmp_path / "bare").mkdir()
    (tmp_path / "bare" / "x.db3").write_bytes(b"")
    with pytest.raises(ValueError, match="no metadata.yaml"):
        RosbagDataset(path=str(tmp_path / "bare" / "x.db3"))
    with pytest.raises(FileNotFoundError, match="does not exist"):
        RosbagDataset(path=str(tmp_path / "missing.bag"))
