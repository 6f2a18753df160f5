"""RealSense ``.bag`` recordings built without a camera (tests, the registry smoke test).

``pyrealsense2``'s software device stands in for the camera: one depth (``Z16``) and one
colour (``RGB8``) stream with the given intrinsics, identity extrinsics and the camera
info open3d's reader asks for, recorded by ``rs.recorder``. librealsense 2.56 and older
write ROS 1 ``.bag`` files (both back-ends read them); 2.57 and newer write ROS 2 ``.db3``.
"""

from __future__ import annotations

import time
import unittest
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np


def write_rs_bag(
    out: Path,
    rgb: Sequence[np.ndarray],
    depth: Sequence[np.ndarray],
    k: np.ndarray,
    depth_units: float = 0.001,
    fps: int = 30,
) -> Path:
    """Record frames through a software device.

    The first frame of a software-device recording is not written (the recorder opens
    its file on it), so a copy of frame 0 leads the stream and every given frame is kept.

    Args:
        out: Target file (``.bag``, or ``.db3`` with librealsense 2.57+).
        rgb: ``(H, W, 3)`` uint8 colour frames.
        depth: ``(H, W)`` uint16 depth frames (``depth_units`` metres per unit).
        k: ``(3, 3)`` camera matrix, OpenCV convention, of both streams.
        depth_units: Metres per depth unit.
        fps: Nominal frame rate.

    Returns:
        ``out``.
    """
    import pyrealsense2 as rs

    h, w = depth[0].shape
    dev = rs.software_device()
    sensors = (dev.add_sensor("Depth"), dev.add_sensor("Color"))
    intr = rs.intrinsics()
    intr.width, intr.height = w, h
    intr.fx, intr.fy, intr.ppx, intr.ppy = k[0, 0], k[1, 1], k[0, 2], k[1, 2]
    intr.model, intr.coeffs = rs.distortion.none, [0.0] * 5
    profiles = []
    for uid, (sensor, kind, bpp, fmt) in enumerate(
        zip(
            sensors,
            (rs.stream.depth, rs.stream.color),
            (2, 3),
            (rs.format.z16, rs.format.rgb8),
            strict=True,
        )
    ):
        vs = rs.video_stream()
        vs.type, vs.uid, vs.width, vs.height, vs.fps = kind, uid, w, h, fps
        vs.bpp, vs.fmt, vs.intrinsics, vs.index = bpp, fmt, intr, 0
        profiles.append(sensor.add_video_stream(vs))
    sensors[0].add_read_only_option(rs.option.depth_units, depth_units)
    ext = rs.extrinsics()
    ext.rotation, ext.translation = [1.0, 0, 0, 0, 1.0, 0, 0, 0, 1.0], [0.0, 0.0, 0.0]
    profiles[0].register_extrinsics_to(profiles[1], ext)
    for key, value in (
        (rs.camera_info.name, "Intel RealSense D435 (software device)"),
        (rs.camera_info.serial_number, "000000000000"),
        (rs.camera_info.product_line, "D400"),
        (rs.camera_info.firmware_version, "5.0.0.0"),
        (rs.camera_info.product_id, "0B07"),
        (rs.camera_info.usb_type_descriptor, "3.2"),
    ):
        dev.register_info(key, value)
    dev.create_matcher(rs.matchers.dlr_c)
    recorder = rs.recorder(str(out), dev)
    recorded = recorder.query_sensors()
    queue = rs.frame_queue(4)
    for s, p in zip(recorded, profiles, strict=True):
        s.open(p)
        s.start(queue)
    stream = [(rgb[0], depth[0]), *zip(rgb, depth, strict=True)]
    for n, (colour, d) in enumerate(stream):
        for sensor, profile, arr, bpp in (
            (sensors[0], profiles[0], np.ascontiguousarray(d, np.uint16), 2),
            (sensors[1], profiles[1], np.ascontiguousarray(colour, np.uint8), 3),
        ):
            f = rs.software_video_frame()
            f.pixels, f.stride, f.bpp = arr, w * bpp, bpp
            f.timestamp = 1000.0 * n / fps
            f.domain = rs.timestamp_domain.hardware_clock
            f.frame_number = n
            f.profile = profile.as_video_stream_profile()
            sensor.on_video_frame(f)
        while queue.poll_for_frame():
            pass
        time.sleep(0.005)
    for s in recorded:
        s.stop()
        s.close()
    del recorded, recorder  # the recorder closes the file when released
    return out


def _plane(frames: int, w: int = 64, h: int = 48) -> tuple[list, list, np.ndarray]:
    from ffframework.datasets.fixtures import look_down_pose, render_plane

    k = np.array([[50.0, 0, 31.5], [0, 50.0, 23.5], [0, 0, 1]])
    rgb, depth = [], []
    for i in range(frames):
        c, d = render_plane(look_down_pose(i), 50.0, 50.0, 31.5, 23.5, w, h)
        rgb.append(c)
        depth.append(np.round(d * 1000).astype(np.uint16))
    return rgb, depth, k


def smoke_rs_bag(tmp: Path) -> dict[str, Any]:
    """A 3-frame 64x48 RealSense ``.bag`` (``dataset=rs_bag`` smoke test)."""
    try:
        import pyrealsense2  # noqa: F401
    except ImportError as exc:
        raise unittest.SkipTest("rs_bag smoke test needs pyrealsense2 to write a .bag") from exc
    rgb, depth, k = _plane(3)
    return {"path": str(write_rs_bag(Path(tmp) / "smoke.bag", rgb, depth, k))}


def smoke_realsense(tmp: Path) -> dict[str, Any]:
    """``dataset=realsense`` needs a camera: skips the smoke test when none is connected."""
    del tmp
    from ffframework.datasets.realsense import list_devices

    if not list_devices():
        raise unittest.SkipTest("dataset=realsense needs a connected RealSense camera")
    return {"max_frames": 3}
