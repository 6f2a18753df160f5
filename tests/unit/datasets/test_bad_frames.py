"""Bad frames of a real sequence: truncated colour/depth files and frames without valid depth.

A few frames of ``sun3d-office-a`` are copied into a temporary folder and damaged the
way a broken copy or download damages them. open3d decodes a truncated PNG or JPEG
into an image with black rows (only a warning on stderr); the readers must refuse
such a frame with a :class:`BadFrameError` that names the file, and ``ffusion check``
must list every bad frame.
"""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest

from ffframework.cli.check import main
from ffframework.datasets import io as dio
from ffframework.datasets.base import BadFrameError
from ffframework.datasets.check import scan_frames
from ffframework.datasets.threedmatch import ThreeDMatchDataset

pytestmark = pytest.mark.shared_data

FIRST = 935


def _truncate(path: Path, keep: float = 0.6) -> None:
    data = path.read_bytes()
    path.write_bytes(data[: int(len(data) * keep)])


def copy_frames(shared: Path, dst: Path, n: int) -> Path:
    """Frames ``FIRST .. FIRST + n - 1`` of sun3d-office-a, renumbered from 0, into ``dst``."""
    src = shared / "sun3d-office-a"
    dst.mkdir(parents=True)
    shutil.copyfile(src / "camera-intrinsics.txt", dst / "camera-intrinsics.txt")
    for k in range(n):
        for ext in ("color.png", "depth.png", "pose.txt"):
            shutil.copyfile(src / f"frame-{FIRST + k:06d}.{ext}", dst / f"frame-{k:06d}.{ext}")
    return dst


def to_jpeg(png: Path) -> Path:
    """Replace a colour PNG by a JPEG of the same image (the layout accepts either)."""
    from PIL import Image

    jpg = png.with_suffix(".jpg")
    with Image.open(png) as img:
        img.convert("RGB").save(jpg, quality=90)
    png.unlink()
    return jpg


@pytest.fixture
def damaged(shared_data, tmp_path) -> dict[str, Path]:
    """Five frames: 1 has a truncated JPEG, 2 a truncated colour PNG, 3 all-zero depth."""
    root = copy_frames(shared_data, tmp_path / "office", 5)
    jpg = to_jpeg(root / "frame-000001.color.png")
    _truncate(jpg)
    _truncate(root / "frame-000002.color.png")
    dio.write_image(root / "frame-000003.depth.png", np.zeros((480, 640), np.uint16))
    return {
        "root": root,
        "jpg": jpg,
        "png": root / "frame-000002.color.png",
        "zero": root / "frame-000003.depth.png",
    }


def test_truncated_images_are_detected_not_decoded_black(damaged):
    import open3d as o3d

    # what happened before: open3d "decodes" the truncated file without an error
    arr = np.asarray(o3d.io.read_image(str(damaged["png"])))
    assert arr.shape == (480, 640, 3) and arr[:100].max() > 0 and arr[-100:].max() == 0
    for path in (damaged["jpg"], damaged["png"]):
        assert dio.image_problem(path).startswith("truncated")
        with pytest.raises(dio.IncompleteImageError, match="does not decode completely"):
            dio.read_colour(path)
    complete = damaged["root"] / "frame-000000.color.png"
    assert dio.image_problem(complete) is None
    assert dio.image_problem(complete, thorough=True) is None
    # bytes after the end marker are not truncation (some encoders pad)
    padded = damaged["root"] / "padded.png"
    padded.write_bytes(complete.read_bytes() + b"\0" * 16 + b"junk")
    assert dio.image_problem(padded) is None


def test_truncated_depth_png_is_detected(shared_data, tmp_path):
    root = copy_frames(shared_data, tmp_path / "office", 2)
    _truncate(root / "frame-000001.depth.png", 0.8)
    ds = ThreeDMatchDataset(path=str(root))
    with pytest.raises(BadFrameError, match=r"frame-000001\.depth\.png: truncated") as info:
        ds[1]
    assert info.value.index == 1 and info.value.path.endswith("frame-000001.depth.png")


def test_skip_policy_builds_and_names_each_bad_file(damaged):
    ds = ThreeDMatchDataset(path=str(damaged["root"]), resize=[80, 60])
    assert ds.on_bad_frame == "skip" and len(ds) == 5
    expected = {
        1: (damaged["jpg"], "truncated"),
        2: (damaged["png"], "truncated"),
        3: (damaged["zero"], "no valid depth"),
    }
    for i, (path, reason) in expected.items():
        with pytest.raises(BadFrameError) as info:
            ds[i]
        assert info.value.path == str(path) and info.value.index == i
        assert reason in info.value.reason and str(path) in str(info.value)
    assert ds[4].depth.shape == (60, 80)


def test_bad_first_frame_with_each_policy(shared_data, tmp_path):
    root = copy_frames(shared_data, tmp_path / "office", 3)
    _truncate(root / "frame-000000.color.png")
    with pytest.raises(BadFrameError, match=r"frame-000000\.color\.png: truncated"):
        ThreeDMatchDataset(path=str(root), on_bad_frame="error")
    ds = ThreeDMatchDataset(path=str(root))  # skip: frame 1 decodes, so the dataset builds
    assert len(ds) == 3
    with pytest.raises(ValueError, match="on_bad_frame must be 'skip' or 'error'"):
        ThreeDMatchDataset(path=str(root), on_bad_frame="ignore")


def test_ffusion_check_lists_every_bad_frame(shared_data, damaged, capsys):
    ds = ThreeDMatchDataset(path=str(damaged["root"]), resize=[80, 60])
    bad = scan_frames(ds)
    assert [(b["frame"], b["file"]) for b in bad] == [
        (1, str(damaged["jpg"])),
        (2, str(damaged["png"])),
        (3, str(damaged["zero"])),
    ]
    from ffframework.cli.main import main as ffusion

    assert ffusion(["check", "threedmatch", str(damaged["root"]), "resize=[80,60]"]) == 1
    out = capsys.readouterr().out
    assert "bad_frames: 3 of 5" in out
    for path in (damaged["jpg"], damaged["png"], damaged["zero"]):
        assert str(path) in out
    assert "no valid depth" in out and "on_bad_frame=skip" in out
    # a clean copy passes
    clean = copy_frames(shared_data, damaged["root"].parent / "ok", 2)
    assert main(["threedmatch", str(clean), "resize=[80,60]"]) == 0
    assert "bad_frames: 0 of 2" in capsys.readouterr().out
