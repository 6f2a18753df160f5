"""A :class:`~ffframework.ui.session.LiveSession` over a running :class:`OnlineSystem`.

The session registers a frame hook on the system (``system.hooks``) to learn the
newest frame, its pose and the loop's rates; clicks go to
``OnlineSystem.add_keyframe_click`` — the same API as scripted clicks — and take
effect at the next mapping step. Segmentation overlays are rendered from a
frozen snapshot of the map (``SlamState.snapshot_map``), never from the
parameters the mapper is updating, at a reduced resolution and at most every
``overlay_interval_s`` seconds per view, so the page cannot slow the loop down much.
"""

from __future__ import annotations

import io
import threading
import time
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import numpy as np
import torch
from PIL import Image

from ffframework.interfaces import Frame, Intrinsics
from ffframework.mapfile.system import save_system
from ffframework.ui.session import LiveSession, SessionError, SessionState
from ffframework.viz.palette import blend_overlay

__all__ = [
    "OVERLAY_ALPHA",
    "OVERLAY_READOUT",
    "OVERLAY_UNLABELLED",
    "SystemSession",
    "render_overlay_labels",
]

#: How overlays are read out of the map (:func:`ffframework.labels.segment.classify_view`).
OVERLAY_READOUT = {"readout": "fast", "band_samples": 1}

#: Opacity of the class colours in the page's overlays.
OVERLAY_ALPHA = 0.55
#: Brightness kept by overlay pixels without a class (they are dimmed).
OVERLAY_UNLABELLED = 0.6


def _png(rgb: np.ndarray) -> bytes:
    buf = io.BytesIO()
    Image.fromarray(rgb).save(buf, format="PNG", compress_level=1)
    return buf.getvalue()


def _uint8(rgb: torch.Tensor) -> np.ndarray:
    x = rgb.detach().cpu()
    if x.dtype != torch.uint8:
        x = (x.float().clamp(0, 1) * 255 + 0.5).to(torch.uint8)
    return x.numpy()


@torch.no_grad()
def render_overlay_labels(
    head: Any,
    scene: Any,
    renderer: Any,
    intrinsics: Intrinsics,
    pose: torch.Tensor,
    near: float,
    far: float,
    depth: torch.Tensor | None,
    width: int,
) -> np.ndarray:
    """Class ids of a view rendered at a reduced width, for an overlay.

    Args:
        head: A label head whose classes are set (and refitted, where it needs it).
        scene: The scene network.
        renderer: The renderer.
        intrinsics: Intrinsics of the full-resolution view.
        pose: ``(4, 4)`` camera-to-world pose.
        near: Near bound, metres.
        far: Far bound, metres.
        depth: ``(H, W)`` measured depth for depth-guided sampling (nearest-downsampled), or None.
        width: Overlay width in pixels (at least 8, at most the view's; the height keeps the
            aspect ratio).

    Returns:
        ``(h, w)`` int64 class ids, ``-1`` = no class.
    """
    from ffframework.labels.segment import segment_view

    w = max(8, min(int(width), intrinsics.width))
    h = max(6, round(intrinsics.height * w / intrinsics.width))
    small = intrinsics.scaled(w, h)
    d_small = None
    if depth is not None:
        rows = (torch.arange(h) * depth.shape[0] // h).clamp_max(depth.shape[0] - 1)
        cols = (torch.arange(w) * depth.shape[1] // w).clamp_max(depth.shape[1] - 1)
        d_small = depth[rows][:, cols]
    # the cheap readout (one sample at the measured surface, coarse holes) keeps a click's
    # answer interactive; the overlay is shown, not scored
    pred = segment_view(
        head, scene, renderer, small, pose, near, far, depth=d_small, **OVERLAY_READOUT
    )
    return pred.numpy().astype(np.int64)


class SystemSession(LiveSession):
    """The web UI's view of a live run.

    Args:
        system: The running system.
        head: Label head option used for the overlays (``feature_nn``, ``semantic_mlp``, ...).
        frames_total: Frames in the sequence (None for a live sensor).
        map_path: Where "Save map" writes.
        export_dir: Where "Export mesh" writes (``mesh.ply``, ``points.ply``, ``classes.json``).
        overlay_width: Width of rendered overlays in pixels (height keeps the aspect).
        overlay_interval_s: A view's overlay is re-rendered at most this often.
        max_clicks: Clicks the page may add in this session (more are refused with 429).
    """

    def __init__(
        self,
        system: Any,
        head: str = "feature_nn",
        frames_total: int | None = None,
        map_path: str | Path = "map.pt",
        export_dir: str | Path = "export",
        overlay_width: int = 160,
        overlay_interval_s: float = 0.5,
        max_clicks: int = 1000,
    ) -> None:
        self.system = system
        self.max_clicks = int(max_clicks)
        self._clicks_added = 0
        self._click_lock = threading.Lock()
        self.head_name = head
        self.frames_total = frames_total
        self.map_path = Path(map_path)
        self.export_dir = Path(export_dir)
        self.overlay_width = int(overlay_width)
        self.overlay_interval_s = float(overlay_interval_s)
        self.running = True
        self._lock = threading.RLock()
        self._render_lock = threading.Lock()
        self._frame: Frame | None = None
        self._pose: torch.Tensor | None = None
        self._rates = (0.0, 0.0)
        self._version = 0
        self._messages: list[str] = []
        self._overlays: dict[Any, tuple[float, tuple[Any, ...], np.ndarray]] = {}
        self._closed = False
        system.hooks.append(self.on_frame)

    # ------------------------------------------------------------------ loop side

    def on_frame(self, frame_index: int, items: dict[str, Any]) -> None:
        """Frame hook: remember the newest frame, its pose and the rates."""
        metrics = items.get("metrics", {})
        with self._lock:
            self._frame = items["frame"]
            self._pose = items["pose"].detach().cpu()
            self._rates = (
                float(metrics.get("tracking_hz", 0.0)),
                float(metrics.get("mapping_hz", 0.0)),
            )
            self._version += 1

    def finish(self) -> None:
        """Mark the run as finished (the page says so; clicking still works on the final map)."""
        with self._lock:
            self.running = False
            self._version += 1

    def close(self, timeout: float = 10.0) -> None:
        """Stop rendering overlays: later requests get the last one.

        Called before the server stops, so that no torch work is left running in a
        request thread when the process exits; a render in progress (one small
        overlay) is waited for, at most ``timeout`` seconds, so Ctrl-C stays prompt.
        """
        self._closed = True
        if self._render_lock.acquire(timeout=timeout):
            self._render_lock.release()

    # ------------------------------------------------------------------ LiveSession

    def state(self) -> SessionState:
        """Snapshot for the page."""
        from ffframework.viz.palette import class_colour

        st = self.system.state
        with self._lock:
            names = list(st.class_names)
            clicks = [
                {"frame": c.frame, "u": c.u, "v": c.v, "class": c.cls} for c in list(st.clicks)
            ]
            return SessionState(
                frame=-1 if self._frame is None else int(self._frame.index),
                frames_total=self.frames_total,
                tracking_hz=self._rates[0],
                mapping_hz=self._rates[1],
                classes=names,
                colours=[list(class_colour(i)) for i in range(len(names))],
                keyframes=sorted(int(k) for k in st.keyframes),
                clicks=clicks,
                version=self._version + 1000 * len(clicks) + int(st.map_version),
                running=self.running,
                messages=list(self._messages[-3:]),
            )

    def _keyframe(self, keyframe: int) -> Any:
        kf = self.system.state.keyframes.get(int(keyframe))
        if kf is None:
            known = sorted(self.system.state.keyframes)
            raise SessionError(f"unknown keyframe {keyframe}; keyframes are {known}", status=404)
        return kf

    def image_size(self, keyframe: int) -> tuple[int, int]:
        """``(width, height)`` of a keyframe."""
        h, w = self._keyframe(keyframe).hw
        return int(w), int(h)

    def _view(self, keyframe: int | None) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, Any]:
        """``(rgb, depth, pose, intrinsics)`` of a keyframe or the newest frame."""
        if keyframe is not None:
            kf = self._keyframe(keyframe)
            return kf.rgb, kf.depth, kf.pose().detach().cpu(), kf.intrinsics
        with self._lock:
            if self._frame is None or self._pose is None:
                raise SessionError("no frame has been processed yet", status=404)
            return self._frame.rgb, self._frame.depth, self._pose, self._frame.intrinsics

    def image_png(self, which: str, keyframe: int | None = None) -> bytes:
        """PNG of the colour image or of the segmentation overlay of a view."""
        rgb, depth, pose, intr = self._view(keyframe)
        image = _uint8(rgb)
        if which == "rgb":
            return _png(image)
        labels = self._overlay_labels(keyframe, depth, pose, intr)
        if labels is None:
            return _png(image)
        return _png(blend_overlay(image, labels, OVERLAY_ALPHA, unlabelled=OVERLAY_UNLABELLED))

    def _overlay_labels(
        self, key: Any, depth: torch.Tensor, pose: torch.Tensor, intr: Any
    ) -> np.ndarray | None:
        st = self.system.state
        if not st.class_names or not st.clicks:
            return None
        stamp = (
            int(st.map_version),
            len(st.clicks),
            tuple(st.class_names),
            tuple(pose.flatten().tolist()),
        )
        now = time.monotonic()
        cached = self._overlays.get(key)
        if cached is not None and (cached[1] == stamp or now - cached[0] < self.overlay_interval_s):
            return cached[2]
        # One render at a time; while one runs, other requests get the last overlay
        # of their view at once instead of queueing behind it.
        if self._closed or not self._render_lock.acquire(blocking=cached is None):
            return cached[2] if cached is not None else None
        try:
            if self._closed:
                return cached[2] if cached is not None else None
            labels = self._render_labels(depth, pose, intr)
        finally:
            self._render_lock.release()
        self._overlays[key] = (time.monotonic(), stamp, labels)
        return labels

    @torch.no_grad()
    def _render_labels(self, depth: torch.Tensor, pose: torch.Tensor, intr: Any) -> np.ndarray:
        from ffframework.labels.segment import refit_head
        from ffframework.plugins import registry

        st = self.system.state
        scene, renderer, _ = st.snapshot_map()
        view = SimpleNamespace(
            scene=scene,
            renderer=renderer,
            near=st.near,
            far=st.far,
            class_names=list(st.class_names),
            active_clicks=st.active_clicks,
            keyframe_list=st.keyframe_list,
        )
        head = registry.build_by_name(
            "label_head", self.head_name, feature_dim=int(self.system.renderer.feature_dim)
        )
        refit_head(head, view)
        return render_overlay_labels(
            head, scene, renderer, intr, pose, st.near, st.far, depth, self.overlay_width
        )

    def segmentation_counts(self, keyframe: int | None = None) -> dict[str, int]:
        """Pixels per class in the overlay segmentation of a view."""
        _, depth, pose, intr = self._view(keyframe)
        labels = self._overlay_labels(keyframe, depth, pose, intr)
        names = list(self.system.state.class_names)
        if labels is None:
            return {}
        ids, counts = np.unique(labels[labels >= 0], return_counts=True)
        return {names[i]: int(c) for i, c in zip(ids, counts, strict=True) if i < len(names)}

    def _class_limit(self) -> int | None:
        limit = self.system.scene.max_classes
        return None if limit is None else int(limit)

    def add_click(self, keyframe: int, u: float, v: float, cls: str) -> dict[str, Any]:
        """Route the click to the system (same API as scripted clicks).

        Raises:
            SessionError: Unknown keyframe (404); a new class while the scene's semantic
                head already holds ``max_classes`` classes (409: the run goes on); more
                than ``max_clicks`` clicks (429); a click the system refuses (400).
        """
        self._keyframe(keyframe)
        with self._click_lock:  # one click at a time: the class-limit check and the add agree
            if self._clicks_added >= self.max_clicks:
                raise SessionError(
                    f"this session already added {self.max_clicks} clicks; no more are taken",
                    status=429,
                )
            names = list(self.system.state.class_names)
            pending = self.system.pending_clicks() if hasattr(self.system, "pending_clicks") else []
            names += [c[3] for c in pending if c[3] not in names]
            limit = self._class_limit()
            if cls not in names and limit is not None and len(names) >= limit:
                raise SessionError(
                    f"the scene's semantic head is full ({limit} classes, scene.max_classes); "
                    f"click an existing class ({', '.join(names)}) or run with a larger "
                    "scene.max_classes",
                    status=409,
                )
            try:
                rec = self.system.add_keyframe_click(int(keyframe), float(u), float(v), cls)
            except ValueError as exc:
                # the system's own class-limit check (ClassLimitError) is a conflict too
                full = type(exc).__name__ == "ClassLimitError"
                raise SessionError(str(exc), status=409 if full else 400) from exc
            self._clicks_added += 1
        with self._lock:
            self._version += 1
        return {
            "frame": rec.frame,
            "u": rec.u,
            "v": rec.v,
            "class": rec.cls,
            "keyframe": int(keyframe),
        }

    def undo_click(self) -> dict[str, Any]:
        """Remove the newest click."""
        try:
            rec = self.system.undo_click()
        except IndexError as exc:
            raise SessionError("there is no click to undo", status=409) from exc
        with self._click_lock:
            self._clicks_added = max(0, self._clicks_added - 1)
        with self._lock:
            self._version += 1
        return {"frame": rec.frame, "u": rec.u, "v": rec.v, "class": rec.cls}

    def save_map(self) -> str:
        """Save the map atomically to :attr:`map_path`."""
        return str(save_system(self.system, self.map_path))

    def export_mesh(self) -> str:
        """Save the map, then export the labelled mesh and point cloud into :attr:`export_dir`."""
        from ffframework.mapfile.saved import load_saved_map
        from ffframework.viz.export import export_map

        map_path = save_system(self.system, self.map_path)
        summary = export_map(load_saved_map(map_path, "cpu"), self.export_dir)
        mesh = summary.get("mesh") or summary.get("points") or {}
        return str(mesh.get("path", self.export_dir))
