"""dataset=rs_bag replays a RealSense .bag built with pyrealsense2's software device;
dataset=realsense fails cleanly without a camera; the new options list without torch."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest
from run_helpers import ffusion

from ffframework.datasets import io as dio
from ffframework.datasets.threedmatch import ThreeDMatchDataset


@pytest.fixture(scope="module")
def office_bag(shared_data, tmp_path_factory):
    pytest.importorskip("pyrealsense2")
    from ffframework.datasets.realsense_fixtures import write_rs_bag

    path = shared_data / "sun3d-office-a"
    if not path.is_dir():
        pytest.skip(f"{path} is absent")
    folder = ThreeDMatchDataset(path=str(path), max_frames=3, invalid_depth=[])
    rgb = [(dio.read_colour(r.colour) * 255).round().astype(np.uint8) for r in folder.records]
    depth = [dio.read_depth_raw(r.depth) for r in folder.records]
    k = dio.read_matrix(path / "camera-intrinsics.txt", (3, 3))
    bag = write_rs_bag(tmp_path_factory.mktemp("rs") / "office.bag", rgb, depth, k)
    return folder, bag


@pytest.mark.shared_data
def test_rs_bag_replays_the_recorded_frames(office_bag):
    from ffframework.datasets.realsense import RSBagDataset

    folder, bag = office_bag
    ds = RSBagDataset(path=str(bag))  # auto: pyrealsense2 playback
    assert len(ds) == 3 and ds.backend == "pyrealsense2"
    a, b = folder.intrinsics, ds.intrinsics
    assert [b.fx, b.fy, b.cx, b.cy, b.width] == pytest.approx([a.fx, a.fy, a.cx, a.cy, 640])
    stamps = ds.timestamps()
    assert stamps == sorted(stamps) and stamps[-1] > stamps[0]
    for i in (2, 0, 1):  # going back re-opens the recording
        _same_frame(folder[i], ds[i])


@pytest.mark.shared_data
def test_rs_bag_open3d_reader_reads_the_same_pixels(office_bag):
    from ffframework.datasets.realsense import RSBagDataset

    folder, bag = office_bag
    ds = RSBagDataset(path=str(bag), backend="open3d")
    assert 1 <= len(ds) <= 3  # open3d's reader skips frames it cannot pair in its pass
    assert ds.intrinsics.fx == pytest.approx(folder.intrinsics.fx)
    f = ds[0]
    errs = [float((f.rgb - folder[i].rgb).abs().max()) for i in range(3)]
    _same_frame(folder[int(np.argmin(errs))], f)


def _same_frame(fa, fb):
    assert np.abs(fb.rgb.numpy() - fa.rgb.numpy()).max() < 1e-6
    # depth is aligned to colour (identity extrinsics here); depth units are float32
    both = (fa.depth > 0) & (fb.depth > 0)
    assert float(both.float().mean()) > 0.95 * float((fa.depth > 0).float().mean())
    assert float((fb.depth - fa.depth)[both].abs().max()) < 2e-3


def test_rs_bag_bad_input(tmp_path):
    from ffframework.datasets.realsense import RSBagDataset

    with pytest.raises(FileNotFoundError, match="does not exist"):
        RSBagDataset(path=str(tmp_path / "none.bag"))
    junk = tmp_path / "junk.bag"
    junk.write_bytes(b"not a bag")
    with pytest.raises(ValueError, match="cannot open .*junk.bag"):
        RSBagDataset(path=str(junk), backend="open3d")
    with pytest.raises(ValueError, match="dataset.backend must be one of"):
        RSBagDataset(path=str(junk), backend="librealsense")


def _ffusion(*args, cwd):
    return ffusion(*args, cwd=cwd, timeout=300)


def test_live_realsense_without_a_camera_fails_in_one_line_and_writes_nothing(tmp_path):
    from ffframework.datasets.realsense import list_devices

    if list_devices():
        pytest.skip("a RealSense camera is connected")
    r = _ffusion("run", "dataset=realsense", "mode=realtime", cwd=tmp_path)
    assert r.returncode != 0
    lines = [x for x in (r.stdout + r.stderr).splitlines() if x.strip()]
    assert lines == ["ffusion run: no RealSense device found; connected devices: none"], lines
    assert list(tmp_path.iterdir()) == []
    r = _ffusion("run", "dataset=realsense", "dataset.serial=123", cwd=tmp_path)
    assert r.returncode != 0 and "no RealSense device with serial 123 found" in r.stderr
    assert list(tmp_path.iterdir()) == []
    # built directly (a config composed elsewhere), it raises the same error
    from ffframework.datasets.realsense import NoDeviceError, RealSenseDataset

    with pytest.raises(NoDeviceError, match="connected devices: none"):
        RealSenseDataset()


def test_list_shows_the_new_options_and_imports_no_torch(tmp_path):
    r = _ffusion("list", "dataset", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    rows = {line.split()[0]: line for line in r.stdout.splitlines()[1:] if line.strip()}
    for name, word in (("rosbag", "ROS 1"), ("rs_bag", "RealSense .bag"), ("realsense", "live")):
        assert word in rows[name], rows.get(name)
    code = (
        "import sys, ffframework.datasets.specs; "
        "bad = [m for m in ('torch', 'open3d', 'rosbags', 'pyrealsense2') if m in sys.modules]; "
        "print(bad); sys.exit(1 if bad else 0)"
    )
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stdout + r.stderr
