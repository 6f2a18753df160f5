"""Rerun visualisation: options ``rerun_spawn``, ``rerun_serve`` and ``rerun_save``.

Everything is logged on the sequence timeline ``frame`` (the dataset frame index)
under one entity tree (see ``docs/usage.md``):

.. code-block:: text

    world                                   AnnotationContext (class names, colours),
                                            ViewCoordinates (static) when world_up is set
    world/camera                            Transform3D: estimated pose (camera-to-world)
    world/camera/image                      Pinhole at input resolution, OpenCV axes (RDF)
    world/camera/image/rgb                  Image: input colour
    world/camera/image/depth                DepthImage: input depth, metres
    world/camera/image/clicks               Points2D: clicks made on this frame, labelled
    world/camera/render                     Pinhole at render resolution (RDF)
    world/camera/render/depth               DepthImage: rendered depth
    world/camera/render/features_pca        Image: PCA of rendered features (basis refitted
                                            on the 1st, 2nd, 4th, 8th... render)
    world/camera/render/segmentation        SegmentationImage: argmax of rendered semantics
    world/trajectory/estimated              LineStrips3D: estimated camera centres so far
    world/trajectory/ground_truth           LineStrips3D: reference camera centres so far
    world/keyframes                         Points3D: keyframe centres, labelled "kf <frame>"
    world/clicks                            Points3D: clicks in 3D, class ids + labels
    world/map/points                        Points3D: labelled map points
    world/map/mesh                          Mesh3D: labelled map mesh (map_kind=mesh)
    metrics/<name>                          Scalars

Class ids in the recording are ``class id + 1`` (``0`` = unlabelled), see
:mod:`ffframework.viz.palette`. Heavy items are throttled: renders every
``render_every_n_frames`` frames at ``1 / render_downscale`` resolution, the map
every ``map_every_n_frames`` frames (and once more on :meth:`close`), and by default
made in a worker thread on a snapshot of the map (``background``) so the loop
never waits for them.
The items the loop passes are described in :mod:`ffframework.viz.items`.
A saved recording is read back with :mod:`ffframework.viz.rrd_reader`.
"""

from __future__ import annotations

import logging
import os
import time
import uuid
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import Tensor

from ffframework import geometry
from ffframework.interfaces import Intrinsics, Visualizer
from ffframework.io.job import hydra_job_label, hydra_output_dir
from ffframework.viz.items import normalise_items
from ffframework.viz.palette import annotation_infos
from ffframework.viz.pca import PCABasis, pca_image

log = logging.getLogger(__name__)

#: Entity paths (the tree above); tests and docs refer to these names.
ENTITIES: dict[str, str] = {
    "world": "world",
    "camera": "world/camera",
    "image": "world/camera/image",
    "rgb": "world/camera/image/rgb",
    "depth": "world/camera/image/depth",
    "image_clicks": "world/camera/image/clicks",
    "render": "world/camera/render",
    "render_depth": "world/camera/render/depth",
    "features_pca": "world/camera/render/features_pca",
    "segmentation": "world/camera/render/segmentation",
    "trajectory_est": "world/trajectory/estimated",
    "trajectory_gt": "world/trajectory/ground_truth",
    "keyframes": "world/keyframes",
    "clicks": "world/clicks",
    "map_points": "world/map/points",
    "map_mesh": "world/map/mesh",
    "metrics": "metrics",
}

TIMELINE = "frame"
MODES = ("save", "spawn", "serve")


# --------------------------------------------------------------------------- helpers


def _np(x: Any, dtype: Any = None) -> np.ndarray:
    if isinstance(x, Tensor):
        x = x.detach().cpu().numpy()
    arr = np.asarray(x)
    return arr.astype(dtype, copy=False) if dtype is not None else arr


def _rgb_u8(rgb: Any) -> np.ndarray:
    """``(H, W, 3)`` uint8 colour from float in [0, 1] (tensor or array) or uint8.

    numpy, not torch: single-threaded elementwise work is cheaper than waking torch's
    thread pool while the loop's own threads are busy.
    """
    arr = _np(rgb)
    if arr.dtype == np.uint8:
        return arr
    arr = np.asarray(arr, dtype=np.float32)
    if not np.isfinite(arr).all():
        arr = np.nan_to_num(arr, nan=0.0, posinf=1.0, neginf=0.0)
    out = np.clip(arr, 0.0, 1.0)
    out *= 255.0
    out += 0.5
    return out.astype(np.uint8)


def _depth_f32(depth: Any) -> np.ndarray:
    """``(H, W)`` float32 metres with non-finite values set to 0 (invalid)."""
    arr = np.asarray(_np(depth), dtype=np.float32)
    if not np.isfinite(arr).all():
        arr = np.nan_to_num(arr, nan=0.0, posinf=0.0, neginf=0.0)
    return arr


def _field(obj: Any, name: str) -> Any:
    if isinstance(obj, Mapping):
        return obj.get(name, obj.get("class" if name == "cls" else name))
    return getattr(obj, name)


def _downscale(img: np.ndarray, factor: int) -> np.ndarray:
    return img if factor <= 1 else img[factor // 2 :: factor, factor // 2 :: factor]


def _check_settings(
    mode: str,
    *,
    every_n_frames: int,
    render_every_n_frames: int,
    map_every_n_frames: int,
    render_downscale: int,
    image_downscale: int,
    jpeg_quality: int | None,
    map_kind: str,
    align_ground_truth: str,
) -> None:
    """Refuse settings of :class:`RerunVisualizer` it cannot honour.

    Raises:
        ValueError: An unknown mode, map kind or alignment, a period or downscale below 1,
            a negative map period or a JPEG quality outside 1..100 (named).
    """
    if mode not in MODES:
        raise ValueError(
            f"rerun visualiser: unknown mode {mode!r}; choose one of {', '.join(MODES)}"
        )
    for name, val in (
        ("every_n_frames", every_n_frames),
        ("render_every_n_frames", render_every_n_frames),
        ("render_downscale", render_downscale),
        ("image_downscale", image_downscale),
    ):
        if int(val) < 1:
            raise ValueError(f"rerun visualiser: {name} must be >= 1, got {val}")
    if map_every_n_frames < 0:
        raise ValueError(
            f"rerun visualiser: map_every_n_frames must be >= 0, got {map_every_n_frames}"
        )
    if map_kind not in ("points", "mesh"):
        raise ValueError(f"rerun visualiser: map_kind must be 'points' or 'mesh', got {map_kind!r}")
    if align_ground_truth not in ("first", "none"):
        raise ValueError(
            "rerun visualiser: align_ground_truth must be 'first' or 'none', "
            f"got {align_ground_truth!r}"
        )
    if jpeg_quality is not None and not 1 <= jpeg_quality <= 100:
        raise ValueError(f"rerun visualiser: jpeg_quality must be in 1..100, got {jpeg_quality}")


# --------------------------------------------------------------------------- visualiser


class RerunVisualizer(Visualizer):
    """Logs the online loop to rerun (a viewer it spawns, a web viewer it serves, or a file).

    The recording is opened on the first :meth:`log_frame` (building the option is free),
    with a fresh recording id per instance unless one is given, so every multirun job
    gets its own recording.

    Args:
        mode: ``save`` (``.rrd`` file), ``spawn`` (native viewer) or ``serve`` (web viewer).
        path: File for ``save``; relative paths are resolved against Hydra's output
            directory (the working directory outside Hydra).
        application_id: Rerun application id.
        recording_id: Recording id; None gives a new random id per instance.
        recording_name: Shown in the viewer; None uses the Hydra job name and number.
        every_n_frames: Log the light items (images, pose, trajectory) every n frames.
        render_every_n_frames: Log rendered depth / feature PCA / segmentation every n frames.
        map_every_n_frames: Log the labelled map every n frames (0 = only on close).
        render_downscale: Render at ``1 / render_downscale`` of the input resolution.
        image_downscale: Log the input images at ``1 / image_downscale`` resolution.
        jpeg_quality: JPEG-compress logged colour images at this quality (None = raw).
        map_kind: ``points`` or ``mesh`` for maps extracted from the scene.
        map_resolution: Marching-cubes grid cells along the longest side of the box.
        map_max_points: Subsample logged map points to at most this many.
        log_ground_truth: Log the reference trajectory when frames carry ``pose_gt``.
        align_ground_truth: ``first`` moves the reference trajectory so its first pose
            equals the first estimated pose; ``none`` logs it as is.
        world_up: Rerun view-coordinates name of the world frame (``RIGHT_HAND_Z_UP``, ``RDF``, ...)
            or None to leave it to the viewer.
        grpc_port: Port of the gRPC server (``serve``) or viewer (``spawn``).
        web_port: Port of the web viewer (``serve``).
        open_browser: Open a browser on the web viewer (``serve``).
        memory_limit: Server / viewer memory limit (``serve``, ``spawn``).
        background: Render and extract the map in a worker thread, so the loop only pays
            for the light items; a heavy job arriving while the worker is busy is dropped
            (counted in :attr:`heavy_skipped`). False: everything inline (deterministic).
        seed: Seed of the PCA subsample.
    """

    def __init__(
        self,
        mode: str = "save",
        path: str = "recording.rrd",
        application_id: str = "ffframework",
        recording_id: str | None = None,
        recording_name: str | None = None,
        every_n_frames: int = 1,
        render_every_n_frames: int = 10,
        map_every_n_frames: int = 25,
        render_downscale: int = 4,
        image_downscale: int = 1,
        jpeg_quality: int | None = None,
        map_kind: str = "points",
        map_resolution: int = 64,
        map_max_points: int = 20000,
        log_ground_truth: bool = True,
        align_ground_truth: str = "first",
        world_up: str | None = None,
        grpc_port: int = 9876,
        web_port: int = 9090,
        open_browser: bool = False,
        memory_limit: str = "1GiB",
        background: bool = True,
        seed: int = 0,
    ) -> None:
        _check_settings(
            mode,
            every_n_frames=every_n_frames,
            render_every_n_frames=render_every_n_frames,
            map_every_n_frames=map_every_n_frames,
            render_downscale=render_downscale,
            image_downscale=image_downscale,
            jpeg_quality=jpeg_quality,
            map_kind=map_kind,
            align_ground_truth=align_ground_truth,
        )
        self.mode = mode
        self.path = path
        self.application_id = application_id
        self.recording_id = recording_id
        self.recording_name = recording_name
        self.every_n_frames = int(every_n_frames)
        self.render_every_n_frames = int(render_every_n_frames)
        self.map_every_n_frames = int(map_every_n_frames)
        self.render_downscale = int(render_downscale)
        self.image_downscale = int(image_downscale)
        self.jpeg_quality = jpeg_quality
        self.map_kind = map_kind
        self.map_resolution = int(map_resolution)
        self.map_max_points = int(map_max_points)
        self.log_ground_truth = bool(log_ground_truth)
        self.align_ground_truth = align_ground_truth
        self.world_up = world_up
        self.grpc_port = int(grpc_port)
        self.web_port = int(web_port)
        self.open_browser = bool(open_browser)
        self.memory_limit = memory_limit
        self.background = bool(background)
        self.seed = int(seed)
        self._init_recording_state()

    def _init_recording_state(self) -> None:
        """The state of a recording not opened yet: no stream, nothing logged, no timings."""
        self.rec: Any = None
        self.output_path: Path | None = None
        self.server_uri: str | None = None
        self.frames_logged = 0
        #: Seconds spent in log_frame, per kind of work (``light``, ``render``, ``map``).
        self.timings: dict[str, float] = {"open": 0.0, "light": 0.0, "render": 0.0, "map": 0.0}
        #: Render / map jobs dropped because the worker was still busy (``background``).
        self.heavy_skipped = 0
        self._executor: Any = None
        self._future: Any = None
        self._traj_est: list[np.ndarray] = []
        self._traj_gt: list[np.ndarray] = []
        self._gt_align: np.ndarray | None = None
        self._class_names: tuple[str, ...] | None = None
        self._click_points: dict[tuple[int, float, float, str], np.ndarray] = {}
        self._basis: PCABasis | None = None
        self._pca_renders = 0
        self._bounds: np.ndarray | None = None
        self._snapshot: tuple[Any, Any] | None = None
        self._snapshot_version: int | None = None
        self._last_items: dict[str, Any] | None = None
        self._last_frame: int | None = None
        self._last_map_frame: int | None = None
        self._keyframes_logged = False

    # ------------------------------------------------------------------ connection

    def _open(self) -> None:
        import rerun as rr

        rid = self.recording_id or uuid.uuid4().hex
        self.recording_id = rid
        rec = rr.RecordingStream(self.application_id, recording_id=rid)
        if self.mode == "save":
            path = Path(os.path.expanduser(self.path))
            if not path.is_absolute():
                path = (hydra_output_dir() or Path.cwd()) / path
            path.parent.mkdir(parents=True, exist_ok=True)
            rec.save(str(path))
            self.output_path = path
            log.info("rerun: recording %s to %s", rid, path)
        elif self.mode == "spawn":
            rec.spawn(port=self.grpc_port, memory_limit=self.memory_limit)
        else:
            # rerun 0.47 renamed serve_grpc to serve_relay (the old name warns); the
            # returned address names the server's path (/proxy before, /relay since).
            serve = getattr(rec, "serve_relay", None) or rec.serve_grpc
            self.server_uri = serve(grpc_port=self.grpc_port, server_memory_limit=self.memory_limit)
            rr.serve_web_viewer(
                web_port=self.web_port, open_browser=self.open_browser, connect_to=self.server_uri
            )
            log.warning(
                "rerun: web viewer on http://localhost:%d (data at %s)",
                self.web_port,
                self.server_uri,
            )
        name = self.recording_name or hydra_job_label()
        if name:
            rec.send_recording_name(name)
        if self.world_up:
            try:
                coords = getattr(rr.ViewCoordinates, self.world_up)
            except AttributeError as exc:
                raise ValueError(f"rerun visualiser: unknown world_up {self.world_up!r}") from exc
            rec.log(ENTITIES["world"], coords, static=True)
        self.rec = rec

    def close(self) -> None:
        """Finish background work, log the final map (unless logged at the last frame), close."""
        if self.rec is None:
            return
        try:
            self._wait_background()
        finally:
            if self._executor is not None:
                self._executor.shutdown(wait=True)
                self._executor = None
        if (
            self._last_items is not None
            and self._last_frame is not None
            and self._last_map_frame != self._last_frame
            and self._has_map_source(self._last_items)
        ):
            self.rec.set_time(TIMELINE, sequence=self._last_frame)
            self._log_map(self._last_items)
        self.rec.flush()
        self.rec.disconnect()
        self.rec = None
        self._last_items = None
        self._snapshot = None

    def __del__(self) -> None:  # pragma: no cover - best effort on interpreter exit
        try:
            if self.rec is not None:
                self.rec.flush()
        except Exception:  # noqa: BLE001
            pass

    # ------------------------------------------------------------------ main entry

    def log_frame(self, frame_index: int, items: dict[str, Any]) -> None:
        """Log one frame's items (see :mod:`ffframework.viz.items`), throttled by config."""
        frame_index = int(frame_index)
        t0 = time.perf_counter()
        items = normalise_items(items)
        frame = items.get("frame")
        pose = items.get("pose")
        pose_np = None if pose is None else _np(pose, np.float64).reshape(4, 4)
        pose_gt = items.get("pose_gt", getattr(frame, "pose_gt", None))
        pose_gt_np = None if pose_gt is None else _np(pose_gt, np.float64).reshape(4, 4)
        if pose_np is not None:
            self._traj_est.append(pose_np[:3, 3].copy())
        if pose_gt_np is not None and self.log_ground_truth:
            if self._gt_align is None:
                self._gt_align = (
                    pose_np @ np.linalg.inv(pose_gt_np)
                    if self.align_ground_truth == "first" and pose_np is not None
                    else np.eye(4)
                )
            self._traj_gt.append((self._gt_align @ pose_gt_np)[:3, 3].copy())
        self._last_items, self._last_frame = items, frame_index

        light = frame_index % self.every_n_frames == 0
        render = frame_index % self.render_every_n_frames == 0
        heavy_map = self.map_every_n_frames > 0 and frame_index % self.map_every_n_frames == 0
        if not (light or render or heavy_map):
            return
        if self.rec is None:
            self._open()
            t_open = time.perf_counter()
            self.timings["open"] += t_open - t0
            t0 = t_open
        self._raise_background_error()
        rec = self.rec
        rec.set_time(TIMELINE, sequence=frame_index)
        intr: Intrinsics | None = items.get("intrinsics", getattr(frame, "intrinsics", None))
        self._log_classes(items)
        if light:
            self._log_light(frame_index, items, frame, intr, pose_np)
        if light and (render or items.get("is_keyframe") or not self._keyframes_logged):
            self._log_keyframes(items)
        self.timings["light"] += time.perf_counter() - t0
        render = render and intr is not None and pose_np is not None
        if render or heavy_map:
            job = (frame_index, items, intr, pose_np, render, heavy_map)
            if not self.background:
                self._heavy(*job)
            elif self._future is not None and not self._future.done():
                self.heavy_skipped += 1  # the worker is still busy: drop, never queue up
            else:
                if self._executor is None:
                    from concurrent.futures import ThreadPoolExecutor

                    self._executor = ThreadPoolExecutor(1, thread_name_prefix="ffusion-viz")
                self._future = self._executor.submit(self._heavy, *job)
        self.frames_logged += 1

    def _heavy(
        self,
        frame_index: int,
        items: Mapping[str, Any],
        intr: Intrinsics | None,
        pose: np.ndarray | None,
        render: bool,
        heavy_map: bool,
    ) -> None:
        """Renders and map of one frame (in the worker thread when ``background``)."""
        self.rec.set_time(TIMELINE, sequence=frame_index)  # rerun's time is per thread
        t1 = time.perf_counter()
        if render:
            self._log_render(items, intr, pose)
        t2 = time.perf_counter()
        self.timings["render"] += t2 - t1
        if heavy_map:
            self._log_map(items)
            self._last_map_frame = frame_index
        self.timings["map"] += time.perf_counter() - t2

    def _wait_background(self) -> None:
        if self._future is not None:
            try:
                self._future.result()
            finally:
                self._future = None

    def _raise_background_error(self) -> None:
        """Re-raise (once) what failed in the worker, so the loop's hook errors record it."""
        fut = self._future
        if fut is not None and fut.done() and fut.exception() is not None:
            self._future = None
            raise RuntimeError(
                f"rerun visualiser: background rendering failed: {fut.exception()}"
            ) from (fut.exception())

    # ------------------------------------------------------------------ pieces

    def _state_attr(self, items: Mapping[str, Any], name: str, default: Any = None) -> Any:
        if name in items:
            return items[name]
        state = items.get("state")
        return getattr(state, name, default) if state is not None else default

    def _log_classes(self, items: Mapping[str, Any]) -> None:
        import rerun as rr

        names = self._state_attr(items, "class_names")
        if names is None:
            return
        names = tuple(str(n) for n in names)
        if names != self._class_names:
            self.rec.log(ENTITIES["world"], rr.AnnotationContext(annotation_infos(names)))
            self._class_names = names

    def _log_light(
        self,
        frame_index: int,
        items: Mapping[str, Any],
        frame: Any,
        intr: Intrinsics | None,
        pose: np.ndarray | None,
    ) -> None:
        import rerun as rr

        rec = self.rec
        if pose is not None:
            rec.log(
                ENTITIES["camera"], rr.Transform3D(translation=pose[:3, 3], mat3x3=pose[:3, :3])
            )
        rgb = items.get("rgb", getattr(frame, "rgb", None))
        depth = items.get("depth", getattr(frame, "depth", None))
        if intr is not None:
            rec.log(
                ENTITIES["image"],
                rr.Pinhole(
                    image_from_camera=intr.K,
                    resolution=[intr.width, intr.height],
                    camera_xyz=rr.ViewCoordinates.RDF,
                ),
            )
        if rgb is not None:
            img = _downscale(_rgb_u8(rgb), self.image_downscale)
            archetype = rr.Image(img)
            if self.jpeg_quality is not None:
                archetype = archetype.compress(jpeg_quality=self.jpeg_quality)
            rec.log(ENTITIES["rgb"], archetype)
        depth_np = None
        if depth is not None:
            depth_np = _depth_f32(depth)
            rec.log(
                ENTITIES["depth"],
                rr.DepthImage(_downscale(depth_np, self.image_downscale), meter=1.0),
            )
            if intr is not None and pose is not None:
                self._grow_bounds(depth_np, intr, pose)
        if len(self._traj_est) >= 2:
            rec.log(
                ENTITIES["trajectory_est"],
                rr.LineStrips3D([np.asarray(self._traj_est)], colors=[[255, 140, 0]]),
            )
        if len(self._traj_gt) >= 2:
            rec.log(
                ENTITIES["trajectory_gt"],
                rr.LineStrips3D([np.asarray(self._traj_gt)], colors=[[40, 200, 40]]),
            )
        self._log_clicks(items, frame_index, intr, pose, depth_np)
        metrics = items.get("metrics") or {}
        for name, value in metrics.items():
            if value is not None and np.isfinite(float(value)):
                rec.log(f"{ENTITIES['metrics']}/{name}", rr.Scalars(float(value)))

    def _log_keyframes(self, items: Mapping[str, Any]) -> None:
        import rerun as rr

        kf_poses = items.get("keyframe_poses")
        state = items.get("state")
        if kf_poses is None and state is not None and hasattr(state, "keyframe_list"):
            kf_poses = {kf.frame_index: kf.pose() for kf in state.keyframe_list()}
        if not kf_poses:
            return
        self._keyframes_logged = True
        idx = sorted(kf_poses)
        centres = np.stack([_np(kf_poses[i], np.float64).reshape(4, 4)[:3, 3] for i in idx])
        self.rec.log(
            ENTITIES["keyframes"],
            rr.Points3D(
                centres, labels=[f"kf {i}" for i in idx], colors=[[60, 140, 255]], radii=0.02
            ),
        )

    def _log_clicks(
        self,
        items: Mapping[str, Any],
        frame_index: int,
        intr: Intrinsics | None,
        pose: np.ndarray | None,
        depth: np.ndarray | None,
    ) -> None:
        import rerun as rr

        clicks = self._state_attr(items, "clicks")
        if not clicks:
            return
        names = list(self._class_names or ())
        explicit = items.get("click_points")
        explicit = None if explicit is None else _np(explicit, np.float64).reshape(-1, 3)
        state = items.get("state")
        on_frame_uv, on_frame_cls, pts, cls_ids, labels = [], [], [], [], []
        for j, c in enumerate(clicks):
            f, u, v, name = (
                int(_field(c, "frame")),
                float(_field(c, "u")),
                float(_field(c, "v")),
                str(_field(c, "cls")),
            )
            if name not in names:
                names.append(name)
            cid = names.index(name) + 1
            key = (f, u, v, name)
            if f == frame_index:
                on_frame_uv.append([u, v])
                on_frame_cls.append(cid)
            if explicit is not None and j < len(explicit):
                self._click_points[key] = explicit[j]
            elif key not in self._click_points:
                xyz = None
                if f == frame_index and depth is not None and intr is not None and pose is not None:
                    xyz = _backproject_click(u, v, depth, intr, pose)
                elif state is not None and hasattr(state, "keyframe_of_frame"):
                    kf = state.keyframe_of_frame(f)
                    if kf is not None:
                        xyz = _backproject_click(
                            u,
                            v,
                            _np(kf.depth, np.float32),
                            kf.intrinsics,
                            _np(kf.pose(), np.float64),
                        )
                if xyz is not None:
                    self._click_points[key] = xyz
            if key in self._click_points:
                pts.append(self._click_points[key])
                cls_ids.append(cid)
                labels.append(name)
        if on_frame_uv:
            self.rec.log(
                ENTITIES["image_clicks"],
                rr.Points2D(np.asarray(on_frame_uv), class_ids=on_frame_cls, radii=4.0),
            )
        if pts:
            self.rec.log(
                ENTITIES["clicks"],
                rr.Points3D(np.asarray(pts), class_ids=cls_ids, labels=labels, radii=0.025),
            )

    def _grow_bounds(self, depth: np.ndarray, intr: Intrinsics, pose: np.ndarray) -> None:
        step = max(1, min(depth.shape) // 16)
        d = depth[step // 2 :: step, step // 2 :: step]
        rows, cols = np.nonzero(d > 0)
        if len(rows) == 0:
            return
        z = d[rows, cols]
        u = cols * step + step // 2 + 0.5
        v = rows * step + step // 2 + 0.5
        pc = np.stack([(u - intr.cx) / intr.fx * z, (v - intr.cy) / intr.fy * z, z], axis=1)
        pw = pc @ pose[:3, :3].T + pose[:3, 3]
        lo, hi = np.percentile(pw, 1, axis=0), np.percentile(pw, 99, axis=0)
        box = np.stack([lo, hi])
        if self._bounds is None:
            self._bounds = box
        else:
            self._bounds = np.stack(
                [np.minimum(self._bounds[0], lo), np.maximum(self._bounds[1], hi)]
            )

    # ------------------------------------------------------------------ renders

    def _map_modules(self, items: Mapping[str, Any]) -> tuple[Any, Any]:
        scene, renderer = items.get("scene"), items.get("renderer")
        state = items.get("state")
        if scene is None and state is not None:
            if hasattr(state, "snapshot_map"):
                version = getattr(state, "map_version", None)
                if self._snapshot is None or version is None or version != self._snapshot_version:
                    s, r, v = state.snapshot_map(into=self._snapshot)
                    self._snapshot, self._snapshot_version = (s, r), v
                scene, renderer = self._snapshot
            else:
                scene, renderer = getattr(state, "scene", None), getattr(state, "renderer", None)
        return scene, renderer

    def _render(
        self, items: Mapping[str, Any], intr: Intrinsics, pose: np.ndarray
    ) -> dict[str, Any] | None:
        if items.get("render") is not None:
            return dict(items["render"])
        w = max(1, intr.width // self.render_downscale)
        h = max(1, intr.height // self.render_downscale)
        small = intr.scaled(w, h)
        pose_t = torch.as_tensor(pose, dtype=torch.float32)
        if items.get("render_fn") is not None:
            return dict(items["render_fn"](small, pose_t))
        scene, renderer = self._map_modules(items)
        if scene is None or renderer is None:
            return None
        near = self._state_attr(items, "near")
        far = self._state_attr(items, "far")
        if near is None or far is None:
            return None
        from ffframework.viz.render import render_view

        return render_view(scene, renderer, small, pose_t, float(near), float(far))

    def _log_render(self, items: Mapping[str, Any], intr: Intrinsics, pose: np.ndarray) -> None:
        import rerun as rr

        out = self._render(items, intr, pose)
        if not out:
            return
        shapes = [
            tuple(_np(v).shape[:2])
            for k, v in out.items()
            if k in ("depth", "feature", "semantics", "segmentation") and v is not None
        ]
        if not shapes:
            return
        h, w = shapes[0]
        small = intr.scaled(w, h)
        self.rec.log(
            ENTITIES["render"],
            rr.Pinhole(
                image_from_camera=small.K, resolution=[w, h], camera_xyz=rr.ViewCoordinates.RDF
            ),
        )
        if out.get("depth") is not None:
            self.rec.log(
                ENTITIES["render_depth"], rr.DepthImage(_depth_f32(out["depth"]), meter=1.0)
            )
        feat = out.get("feature")
        if feat is not None and _np(feat).ndim == 3 and _np(feat).shape[-1] > 0:
            # refit on the 1st, 2nd, 4th, 8th, ... render: early maps are poor, and colours
            # settle as the fits get rarer
            self._pca_renders += 1
            if self._pca_renders & (self._pca_renders - 1) == 0:
                self._basis = None
            img, self._basis = pca_image(_np(feat, np.float32), self._basis, seed=self.seed)
            self.rec.log(ENTITIES["features_pca"], rr.Image(img))
        seg = out.get("segmentation")
        if seg is None and out.get("semantics") is not None:
            sem = _np(out["semantics"], np.float32)
            if sem.ndim == 3 and sem.shape[-1] > 0:
                seg = sem.argmax(axis=-1)
        if seg is not None:
            seg = _np(seg).astype(np.int64)
            self.rec.log(
                ENTITIES["segmentation"],
                rr.SegmentationImage((np.clip(seg, -1, None) + 1).astype(np.uint16)),
            )

    # ------------------------------------------------------------------ map

    def _has_map_source(self, items: Mapping[str, Any]) -> bool:
        if items.get("map") is not None or items.get("map_fn") is not None:
            return True
        return (
            items.get("scene") is not None or getattr(items.get("state"), "scene", None) is not None
        )

    def _map_geometry(self, items: Mapping[str, Any]) -> dict[str, Any] | None:
        """The map to log: given, computed by ``map_fn``, or read from the scene.

        ``map_kind=points``: the keyframes' measured depth (subsampled to
        ``map_max_points``) labelled by the semantic head at each point: one network
        pass, cheap enough to log while the loop runs. ``map_kind=mesh``: marching cubes
        on a ``map_resolution`` grid (``map_resolution ** 3`` network queries).
        """
        if items.get("map") is not None:
            return dict(items["map"])
        if items.get("map_fn") is not None:
            return dict(items["map_fn"]())
        scene, _ = self._map_modules(items)
        if scene is None:
            return None
        from ffframework.viz.mesh import (
            depth_points,
            extract_mesh,
            label_points,
            surface_density_level,
        )

        state = items.get("state")
        views = []
        if state is not None and hasattr(state, "keyframe_list"):
            views = [
                (_np(kf.pose(), np.float64), kf.intrinsics, _np(kf.rgb), _np(kf.depth, np.float32))
                for kf in state.keyframe_list()
            ]
        names = self._class_names or ()
        if self.map_kind == "points":
            if not views:
                return None
            pts, rgb = depth_points(views, self.map_max_points, self.seed, with_colours=True)
            geom = label_points(scene, pts, colour="labels", class_names=names)
            labelled = geom.labels >= 0
            colours = np.where(labelled[:, None], geom.colours, rgb)
            return {"points": geom.vertices, "colours": colours, "labels": geom.labels}
        bounds = items.get("bounds", self._bounds)
        if bounds is None:
            return None
        try:
            level = surface_density_level(scene, views, seed=self.seed) if views else None
            geom = extract_mesh(
                scene,
                _np(bounds, np.float64).reshape(2, 3),
                resolution=self.map_resolution,
                level=level,
                colour="auto",
                class_names=names,
                seed=self.seed,
            )
        except ValueError as exc:  # empty map early in a run: nothing to show yet
            log.debug("rerun: no map surface yet: %s", exc)
            return None
        return {
            "points": geom.vertices,
            "colours": geom.colours,
            "labels": geom.labels,
            "triangles": geom.triangles,
            "normals": geom.normals,
        }

    def _log_map(self, items: Mapping[str, Any]) -> None:
        import rerun as rr

        geom = self._map_geometry(items)
        if not geom or geom.get("points") is None or len(geom["points"]) == 0:
            return
        pts = _np(geom["points"], np.float32).reshape(-1, 3)
        colours = geom.get("colours")
        labels = geom.get("labels")
        class_ids = (
            None
            if labels is None
            else (np.clip(_np(labels).astype(np.int64), -1, None) + 1).astype(np.uint16)
        )
        colours = None if colours is None else _np(colours).astype(np.uint8)
        tri = geom.get("triangles")
        if tri is not None:
            self.rec.log(
                ENTITIES["map_mesh"],
                rr.Mesh3D(
                    vertex_positions=pts,
                    triangle_indices=_np(tri).astype(np.uint32),
                    vertex_normals=None
                    if geom.get("normals") is None
                    else _np(geom["normals"], np.float32),
                    vertex_colors=colours,
                    class_ids=class_ids,
                ),
            )
            return
        if len(pts) > self.map_max_points:
            keep = np.random.default_rng(self.seed).choice(
                len(pts), self.map_max_points, replace=False
            )
            keep.sort()
            pts = pts[keep]
            colours = None if colours is None else colours[keep]
            class_ids = None if class_ids is None else class_ids[keep]
        self.rec.log(
            ENTITIES["map_points"],
            rr.Points3D(pts, colors=colours, class_ids=class_ids, radii=0.005),
        )


def _backproject_click(
    u: float, v: float, depth: np.ndarray, intr: Intrinsics, pose: np.ndarray
) -> np.ndarray | None:
    col, row = geometry.pixel_index(u), geometry.pixel_index(v)
    if not (0 <= row < depth.shape[0] and 0 <= col < depth.shape[1]):
        return None
    z = float(depth[row, col])
    if not z > 0:
        return None
    pc = np.array([(u - intr.cx) / intr.fx * z, (v - intr.cy) / intr.fy * z, z])
    return pose[:3, :3] @ pc + pose[:3, 3]
