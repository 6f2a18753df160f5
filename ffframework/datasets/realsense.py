"""Intel RealSense input: ``.bag`` recordings (``rs_bag``) and a live camera (``realsense``).

Two back-ends, both optional at import time:

* open3d's ``t.io.RSBagReader`` / ``t.io.RealSenseSensor`` (in the PyPI open3d wheel; its
  bundled librealsense reads ROS 1 ``.bag`` recordings and aligns depth to colour);
* ``pyrealsense2`` (extra ``live``): playback and streaming through ``rs.pipeline`` with
  ``rs.align`` to colour; librealsense 2.57 and newer record ROS 2 ``.db3`` files, which
  only this back-end reads.

Frames are decoded in order; going back re-opens the recording, so sequential reading
(every run mode) costs one pass. Intrinsics and the depth scale come from the
recording or the device.
"""

from __future__ import annotations

import contextlib
import math
import sys
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ffframework.datasets import cameras, decoded
from ffframework.datasets.base import check_common_options
from ffframework.interfaces import Frame, Intrinsics, RGBDDataset

BACKENDS = ("auto", "open3d", "pyrealsense2")


class NoDeviceError(RuntimeError):
    """No (matching) RealSense camera is connected."""


@dataclass
class StreamInfo:
    """What a recording or device says about its streams.

    Attributes:
        width: Image width (depth aligned to colour).
        height: Image height.
        k: ``(3, 3)`` colour camera matrix, OpenCV convention (top-left pixel centre at 0).
        depth_scale: Metres per raw depth unit.
    """

    width: int
    height: int
    k: np.ndarray
    depth_scale: float


def _has_pyrealsense2() -> bool:
    import importlib.util

    return importlib.util.find_spec("pyrealsense2") is not None


@contextlib.contextmanager
def _quiet_open3d() -> Iterator[Any]:
    """open3d with its warnings silenced (it prints one when it finds no device)."""
    import open3d as o3d

    level = o3d.utility.get_verbosity_level()
    o3d.utility.set_verbosity_level(o3d.utility.VerbosityLevel.Error)
    try:
        yield o3d
    finally:
        o3d.utility.set_verbosity_level(level)


def _backend(backend: str, what: str) -> str:
    if backend not in BACKENDS:
        raise ValueError(f"{what}: dataset.backend must be one of {', '.join(BACKENDS)}")
    if backend == "pyrealsense2" and not _has_pyrealsense2():
        raise ImportError(
            f"{what}: backend=pyrealsense2 needs pyrealsense2: pip install 'ffframework[live]'"
        )
    return backend


def list_devices(backend: str = "auto") -> list[tuple[str, str]]:
    """``(name, serial)`` of every connected RealSense camera."""
    use_rs = backend == "pyrealsense2" or (backend == "auto" and _has_pyrealsense2())
    if use_rs:
        import pyrealsense2 as rs

        out = []
        for dev in rs.context().query_devices():
            out.append(
                (dev.get_info(rs.camera_info.name), dev.get_info(rs.camera_info.serial_number))
            )
        return out
    with _quiet_open3d() as o3d:
        return [(d.name, d.serial) for d in o3d.t.io.RealSenseSensor.enumerate_devices()]


def find_device(serial: str | None, backend: str = "auto") -> tuple[str, str]:
    """The camera to open: the one with ``serial``, else the first.

    Raises:
        NoDeviceError: None connected (or none with that serial); the message lists them.
    """
    devices = list_devices(backend)
    connected = ", ".join(f"{n} (serial {s})" for n, s in devices) or "none"
    if serial is None and devices:
        return devices[0]
    for dev in devices:
        if dev[1] == str(serial):
            return dev
    which = "" if serial is None else f" with serial {serial}"
    raise NoDeviceError(f"no RealSense device{which} found; connected devices: {connected}")


def preflight(overrides: Sequence[str]) -> None:
    """Check before a run starts (and writes anything) that the selected camera is there.

    Args:
        overrides: The command line's overrides (``dataset.serial=...`` and
            ``dataset.backend=...`` are read from them).

    Raises:
        NoDeviceError: See :func:`find_device`.
    """
    opts = dict(o.split("=", 1) for o in overrides if o.startswith("dataset.") and "=" in o)
    serial = opts.get("dataset.serial")
    serial = None if serial in (None, "null", "") else serial
    find_device(serial, opts.get("dataset.backend", "auto"))


# --------------------------------------------------------------------------- back-ends


def _open3d_bag(path: Path) -> tuple[StreamInfo, Iterator[tuple[float, np.ndarray, np.ndarray]]]:
    with _quiet_open3d() as o3d:
        reader = o3d.t.io.RSBagReader()
        if not reader.open(str(path)):
            raise ValueError(
                f"rs_bag: open3d's RSBagReader cannot open {path}: not a RealSense recording "
                "with one RGB8/BGR8 colour and one Z16 depth stream, or written by "
                "librealsense 2.57+ (try dataset.backend=pyrealsense2)"
            )
    md = reader.metadata
    info = StreamInfo(
        int(md.width),
        int(md.height),
        np.asarray(md.intrinsics.intrinsic_matrix, dtype=np.float64),
        1.0 / float(md.depth_scale),
    )

    def frames() -> Iterator[tuple[float, np.ndarray, np.ndarray]]:
        try:
            with _quiet_open3d():
                while not reader.is_eof():
                    im = reader.next_frame()
                    colour, depth = np.asarray(im.color), np.asarray(im.depth)
                    if colour.size == 0:
                        break
                    yield reader.get_timestamp() * 1e-6, colour, depth.reshape(depth.shape[:2])
        finally:
            reader.close()

    return info, frames()


def _rs_info(profile: Any) -> StreamInfo:
    import pyrealsense2 as rs

    colour = profile.get_stream(rs.stream.color).as_video_stream_profile()
    i = colour.get_intrinsics()
    k = np.array([[i.fx, 0.0, i.ppx], [0.0, i.fy, i.ppy], [0.0, 0.0, 1.0]])
    scale = profile.get_device().first_depth_sensor().get_depth_scale()
    return StreamInfo(int(i.width), int(i.height), k, float(scale))


def _rs_arrays(frames: Any, align: Any) -> tuple[float, np.ndarray, np.ndarray] | None:
    import pyrealsense2 as rs

    frames = align.process(frames)
    colour, depth = frames.get_color_frame(), frames.get_depth_frame()
    if not colour or not depth:
        return None
    rgb = np.asanyarray(colour.get_data()).copy()
    if colour.get_profile().format() == rs.format.bgr8:
        rgb = rgb[..., ::-1]
    return frames.get_timestamp() * 1e-3, rgb, np.asanyarray(depth.get_data()).copy()


def _rs_bag(path: Path) -> tuple[StreamInfo, Iterator[tuple[float, np.ndarray, np.ndarray]]]:
    import pyrealsense2 as rs

    pipe, cfg = rs.pipeline(), rs.config()
    cfg.enable_device_from_file(str(path), repeat_playback=False)
    try:
        profile = pipe.start(cfg)
    except RuntimeError as exc:
        raise ValueError(f"rs_bag: pyrealsense2 cannot play {path}: {exc}") from exc
    profile.get_device().as_playback().set_real_time(False)
    info, align = _rs_info(profile), rs.align(rs.stream.color)

    def frames() -> Iterator[tuple[float, np.ndarray, np.ndarray]]:
        last = None
        try:
            while True:
                ok, fs = pipe.try_wait_for_frames(1000)
                if not ok:
                    break
                got = _rs_arrays(fs, align)
                if got is None:
                    continue
                key = (got[0], fs.get_color_frame().get_frame_number())
                if key != last:  # playback repeats a frameset when only one stream advanced
                    last = key
                    yield got
        finally:
            pipe.stop()

    return info, frames()


# --------------------------------------------------------------------------- datasets


#: Passes over a recording :meth:`RSBagDataset.load_frame` makes to find one frame.
_SEEK_PASSES = 3


class RSBagDataset(RGBDDataset):
    """A RealSense ``.bag`` recording, depth aligned to colour.

    Args:
        path: The recording.
        backend: ``auto`` (``pyrealsense2`` when installed, else open3d), ``open3d`` or
            ``pyrealsense2``.
        max_frames: Keep at most this many frames.
        stride: Keep every ``stride``-th frame.
        first_frame: First position used (0-based).
        last_frame: Last position used (inclusive).
        depth_trunc: Metres beyond which depth is dropped.
        depth_min: Metres below which depth is dropped.
        resize: ``[W, H]`` output size.
        intrinsics: ``[fx, fy, cx, cy]`` override (calibration-file convention).
    """

    name = "rs_bag"

    def __init__(
        self,
        path: str | None = None,
        backend: str = "auto",
        max_frames: int | None = None,
        stride: int = 1,
        first_frame: int = 0,
        last_frame: int | None = None,
        depth_trunc: float | None = None,
        depth_min: float = 0.0,
        resize: Sequence[int] | None = None,
        intrinsics: Sequence[float] | None = None,
    ) -> None:
        check_common_options(self.name, stride, first_frame, last_frame, max_frames, 1.0, resize)
        if path is None or str(path) == "":
            raise ValueError("rs_bag: dataset.path is not set; give dataset.path=FILE.bag")
        self.path = Path(path).expanduser()
        if not self.path.is_file():
            raise FileNotFoundError(f"rs_bag: recording {self.path} does not exist")
        backend = _backend(backend, self.name)
        if backend == "auto":  # open3d's reader drops frames it cannot pair in one pass
            backend = "pyrealsense2" if _has_pyrealsense2() else "open3d"
        self.backend = backend
        self.depth_trunc = None if depth_trunc is None else float(depth_trunc)
        self.depth_min = float(depth_min)
        info = self._open()
        stamps = [t for t, _, _ in self._stream]
        self._recorded = stamps  # every position's timestamp: frames are found by it
        self._last_t = math.inf  # consumed: the next read re-opens
        if not stamps:
            raise ValueError(f"rs_bag: {self.path} holds no colour-depth frame pair")
        self.info = info
        self._positions = decoded.select(len(stamps), first_frame, last_frame, stride, max_frames)
        if not self._positions:
            raise ValueError(
                f"rs_bag: dataset.first_frame={first_frame} but {self.path} has "
                f"{len(stamps)} frames"
            )
        self._stamps = [stamps[p] for p in self._positions]
        k = info.k
        native = cameras.to_intrinsics(
            k[0, 0], k[1, 1], k[0, 2], k[1, 2], info.width, info.height, f"rs_bag: {self.path}"
        )
        self.native_intrinsics, self.intrinsics = decoded.output_intrinsics(
            native, intrinsics, resize
        )
        self.load_frame(0)

    def _open(self) -> StreamInfo:
        opener = _rs_bag if self.backend == "pyrealsense2" else _open3d_bag
        info, self._stream = opener(self.path)
        self._last_t: float | None = None  # timestamp of the last frame read from it
        self._cursor = -1  # position of the last frame read from it
        return info

    def _seek(self, position: int) -> tuple[float, np.ndarray, np.ndarray]:
        if self.backend != "pyrealsense2":
            # open3d's reader pairs the frames anew on each pass (its timestamps differ
            # between passes): by count
            if position <= self._cursor or self._last_t == math.inf:
                self._stream.close()
                self._open()
            for item in self._stream:
                self._cursor += 1
                if self._cursor == position:
                    return item
            raise ValueError(f"rs_bag: {self.path} ended before frame {position}")
        # by timestamp, not by count: a playback that starts in real time can drop a
        # first frameset when its reader is late, and counting would then hand out the
        # next frame as this one
        want = self._recorded[position]
        for _ in range(_SEEK_PASSES):
            if self._last_t is not None and want <= self._last_t:  # behind us: re-open
                self._stream.close()
                self._open()
            for item in self._stream:
                self._last_t = item[0]
                if item[0] == want:
                    return item
                if item[0] > want:  # dropped by this pass
                    break
            else:
                self._last_t = math.inf  # ended
        raise ValueError(
            f"rs_bag: {self.path}: frame {position} (t = {want:.3f} s) was not delivered "
            f"in {_SEEK_PASSES} passes over the recording"
        )

    def __len__(self) -> int:
        return len(self._positions)

    def timestamps(self) -> list[float]:
        """Frame timestamps of the recording (seconds)."""
        return list(self._stamps)

    def load_frame(self, index: int) -> Frame:
        """Decode frame ``index`` (re-opening the recording when going back)."""
        t, rgb, raw = self._seek(self._positions[index])
        return _frame(self, index, t, rgb, raw)

    def __repr__(self) -> str:
        return f"RSBagDataset({self.path}, {len(self)} frames, {self.backend})"


def _frame(ds: Any, index: int, t: float, rgb: np.ndarray, raw: np.ndarray) -> Frame:
    nat: Intrinsics = ds.native_intrinsics
    if raw.shape[:2] != (nat.height, nat.width) or rgb.shape[:2] != raw.shape[:2]:
        raise ValueError(
            f"{ds.name}: frame {index} has colour {rgb.shape[1]}x{rgb.shape[0]} and depth "
            f"{raw.shape[1]}x{raw.shape[0]}; expected {nat.width}x{nat.height} (depth aligned)"
        )
    depth = decoded.depth_metres(
        raw.astype(np.uint16), 1.0 / ds.info.depth_scale, (), ds.depth_trunc, ds.depth_min
    )
    colour = rgb[..., :3].astype(np.float32) / np.float32(255.0)
    return decoded.make_frame(index, t, colour, depth, ds.intrinsics, None, {"id": index})


class RealSenseDataset(RGBDDataset):
    """A live RealSense camera (see module doc); frames are taken as the camera delivers them.

    The stream has no end: the dataset's length is ``max_frames`` (or
    :attr:`UNBOUNDED`), and ``dataset[i]`` returns the camera's next frame whatever
    ``i`` is, so it is meant for ``mode=realtime`` (frames the system is too busy for
    are skipped and counted as dropped).

    Args:
        serial: Camera serial number (None: the first found).
        width: Stream width.
        height: Stream height.
        fps: Stream frame rate.
        backend: ``auto``, ``pyrealsense2`` or ``open3d``.
        record: Also record to this ``.bag`` file.
        max_frames: Number of frames, or None (unbounded).
        depth_trunc: Metres beyond which depth is dropped.
        depth_min: Metres below which depth is dropped.
        resize: ``[W, H]`` output size.
        timeout_s: Seconds to wait for a frame.

    Raises:
        NoDeviceError: No camera connected (or none with ``serial``).
    """

    name = "realsense"
    #: A live source: Ctrl-C is how its stream ends, so it finishes the run normally.
    live = True
    #: Length of an unbounded stream (about 9 hours at 30 fps).
    UNBOUNDED = 1_000_000

    def __init__(
        self,
        serial: str | None = None,
        width: int = 640,
        height: int = 480,
        fps: int = 30,
        backend: str = "auto",
        record: str | None = None,
        max_frames: int | None = None,
        depth_trunc: float | None = None,
        depth_min: float = 0.0,
        resize: Sequence[int] | None = None,
        timeout_s: float = 5.0,
    ) -> None:
        check_common_options(self.name, 1, 0, None, max_frames, 1.0, resize)
        backend = _backend(backend, self.name)
        if backend == "auto":
            backend = "pyrealsense2" if _has_pyrealsense2() else "open3d"
        self.backend, self.fps, self.timeout_s = backend, int(fps), float(timeout_s)
        self.depth_trunc = None if depth_trunc is None else float(depth_trunc)
        self.depth_min = float(depth_min)
        self.length = self.UNBOUNDED if max_frames is None else int(max_frames)
        self.device = find_device(serial, backend)
        self.info = self._start(self.device[1], int(width), int(height), record)
        k = self.info.k
        native = cameras.to_intrinsics(
            k[0, 0], k[1, 1], k[0, 2], k[1, 2], self.info.width, self.info.height, "realsense"
        )
        self.native_intrinsics, self.intrinsics = decoded.output_intrinsics(native, None, resize)

    def _start(self, serial: str, width: int, height: int, record: str | None) -> StreamInfo:
        if self.backend == "pyrealsense2":
            import pyrealsense2 as rs

            self._pipe, cfg = rs.pipeline(), rs.config()
            cfg.enable_device(serial)
            cfg.enable_stream(rs.stream.depth, width, height, rs.format.z16, self.fps)
            cfg.enable_stream(rs.stream.color, width, height, rs.format.rgb8, self.fps)
            if record:
                cfg.enable_record_to_file(str(record))
            self._align = rs.align(rs.stream.color)
            return _rs_info(self._pipe.start(cfg))
        with _quiet_open3d() as o3d:
            cfg = o3d.t.io.RealSenseSensorConfig(
                {
                    "serial": serial,
                    "color_format": "RS2_FORMAT_RGB8",
                    "color_resolution": f"{width},{height}",
                    "depth_format": "RS2_FORMAT_Z16",
                    "depth_resolution": f"{width},{height}",
                    "fps": str(self.fps),
                }
            )
            self._sensor = o3d.t.io.RealSenseSensor()
            self._sensor.init_sensor(cfg, 0, str(record or ""))
            self._sensor.start_capture(bool(record))
            md = self._sensor.get_metadata()
        return StreamInfo(
            int(md.width),
            int(md.height),
            np.asarray(md.intrinsics.intrinsic_matrix, dtype=np.float64),
            1.0 / float(md.depth_scale),
        )

    def __len__(self) -> int:
        return self.length

    def timestamps(self) -> list[float]:
        """Nominal arrival times ``i / fps`` (device stamps are in ``Frame.timestamp``)."""
        return [i / self.fps for i in range(self.length)]

    def load_frame(self, index: int) -> Frame:
        """The camera's next frame, numbered ``index``."""
        if self.backend == "pyrealsense2":
            got = None
            while got is None:
                got = _rs_arrays(
                    self._pipe.wait_for_frames(int(self.timeout_s * 1000)), self._align
                )
            t, rgb, raw = got
        else:
            im = self._sensor.capture_frame(True, True)
            t = self._sensor.get_timestamp() * 1e-6
            rgb, raw = np.asarray(im.color), np.asarray(im.depth)
            raw = raw.reshape(raw.shape[:2])
        return _frame(self, index, t, rgb, raw)

    def close(self) -> None:
        """Stop streaming (and recording)."""
        if getattr(self, "_pipe", None) is not None:
            self._pipe.stop()
            self._pipe = None
        if getattr(self, "_sensor", None) is not None:
            self._sensor.stop_capture()
            self._sensor = None


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m ffframework.datasets.realsense``: list the connected cameras."""
    del argv
    devices = list_devices()
    for name, serial in devices:
        print(f"{name}  serial {serial}")
    if not devices:
        print("no RealSense device found; connected devices: none", file=sys.stderr)
    return 0 if devices else 1


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
