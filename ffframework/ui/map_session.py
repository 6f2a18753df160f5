"""A :class:`~ffframework.ui.session.LiveSession` over a saved map (``ffusion label ... ui=web``).

No SLAM runs: the map's keyframes (their stored images and optimised poses) are the
strip, and the "newest frame" is the keyframe clicked last (the first keyframe
before any click). Clicks are trained into the map exactly as offline relabelling
does (:func:`ffframework.labels.offline.add_clicks`, then
:func:`~ffframework.labels.offline.train_semantic_head`: ``train.steps`` Adam steps
on the semantic head only), one click after the other in a background worker
thread, so requests stay responsive. Each click is trained on a copy of the
network; the result is *published* when it finishes, and overlays are rendered
from published networks only (the semantic head, i.e. ``argmax`` of the rendered
logits, at the keyframe's pose and depth, ``overlay_width`` pixels wide).

Every published state is kept, so *Undo* restores the state from before the newest
click exactly (no retraining); a click still waiting or in training is simply
dropped. Clicks that came with the map (or from ``clicks=FILE``) are not undone.
"""

from __future__ import annotations

import copy
import dataclasses
import logging
import threading
from pathlib import Path
from typing import Any

import numpy as np

from ffframework.datasets.clicks import Click
from ffframework.labels.offline import (
    RelabelSettings,
    TrainingCancelled,
    add_clicks,
    train_semantic_head,
)
from ffframework.mapfile.saved import MapKeyframe, SavedMap
from ffframework.ui.session import LiveSession, SessionError, SessionState, validate_click
from ffframework.ui.system_session import (
    OVERLAY_ALPHA,
    OVERLAY_UNLABELLED,
    _png,
    _uint8,
    render_overlay_labels,
)
from ffframework.viz.palette import blend_overlay

log = logging.getLogger(__name__)

__all__ = ["MapSession"]


@dataclasses.dataclass(frozen=True, eq=False)
class _Published:
    """One trained state of the map; never changed once made (``eq=False``: compared by id).

    Attributes:
        scene: The scene network (its semantic head trained on ``clicks``).
        class_names: Class names in id order.
        clicks: ``{frame, u, v, class}`` clicks, oldest first.
        losses: Losses of the training that made this state (empty for the loaded map).
    """

    scene: Any
    class_names: tuple[str, ...]
    clicks: tuple[dict[str, Any], ...]
    losses: tuple[float, ...] = ()


class MapSession(LiveSession):
    """The web UI's view of a saved map, relabelled click by click.

    Args:
        saved_map: The map (from :func:`ffframework.mapfile.saved.load_saved_map`); its
            networks are never changed in place (training works on copies).
        settings: Training of the semantic head per click (``train`` of
            ``conf/label.yaml``; ``replace`` is not used here).
        map_path: Where "Save map" writes; when it is the input map's own file,
            ``<stem>_relabelled.pt`` next to it is written instead.
        export_dir: Where "Export mesh" writes (``mesh.ply``, ``points.ply``, ``classes.json``).
        overlay_width: Width of rendered overlays in pixels (height keeps the aspect).
        seed: Seed of the training's ray samples (and of the export).
        mesh: Mesh settings of the export (:class:`ffframework.viz.export.MeshSettings`).
        points: Point settings of the export (:class:`ffframework.viz.export.PointSettings`).
        chunk: Points per network query of the export.
        wait_s: Save and export first wait this long for training in progress to finish.
        modified: The map was changed before the session (e.g. clicks from a file), so
            it counts as unsaved from the start.
        max_pending: Clicks that may wait for training at once; more are refused (429).
        max_history: Trained states kept for *Undo* (each a copy of the network); older
            clicks can no longer be undone.
        text: Text-query settings (:class:`ffframework.labels.text.TextQuerySettings`:
            threshold, CLIP folder, templates) of :meth:`set_text_query`; None: defaults.

    Raises:
        ValueError: The map has no keyframes.
    """

    def __init__(
        self,
        saved_map: SavedMap,
        settings: RelabelSettings | None = None,
        map_path: str | Path = "map.pt",
        export_dir: str | Path = "export",
        overlay_width: int = 160,
        seed: int = 0,
        mesh: Any = None,
        points: Any = None,
        chunk: int = 65536,
        wait_s: float = 300.0,
        modified: bool = False,
        max_pending: int = 16,
        max_history: int = 16,
        text: Any = None,
    ) -> None:
        if not saved_map.keyframes:
            raise ValueError(f"{saved_map.path}: the map has no keyframes to label")
        self.map = saved_map
        self.settings = settings or RelabelSettings()
        if self.settings.steps < 0:
            raise ValueError(f"train.steps must be >= 0, got {self.settings.steps}")
        path = Path(map_path)
        if path.resolve() == Path(saved_map.path).resolve():
            path = path.with_name(f"{path.stem}_relabelled{path.suffix}")
        self.map_path = path
        self.export_dir = Path(export_dir)
        self.overlay_width = int(overlay_width)
        self.seed = int(seed)
        self.mesh = mesh
        self.points = points
        self.chunk = int(chunk)
        self.wait_s = float(wait_s)
        self.max_pending = max(1, int(max_pending))
        self.max_history = max(1, int(max_history))
        self._keyframes: dict[int, MapKeyframe] = {
            int(kf.frame_index): kf for kf in saved_map.keyframes
        }
        self._view = int(saved_map.keyframes[0].frame_index)
        self._cond = threading.Condition(threading.RLock())
        self._render_lock = threading.Lock()
        self._export_lock = threading.Lock()
        self._history: list[_Published] = [
            _Published(
                saved_map.scene,
                tuple(saved_map.class_names),
                tuple(dict(c) for c in saved_map.clicks),
            )
        ]
        self._queue: list[Click] = []  # accepted, not trained yet; [0] is in training
        self._saved: _Published | None = None if modified else self._history[0]
        self._version = 0
        self._messages: list[str] = []
        self._overlays: dict[int, tuple[_Published, Any, np.ndarray]] = {}
        self._text_settings = text
        self._text_encoder: Any = None
        self._text: Any = None  # TextQueries of the text box, or None
        self._closed = False
        self._worker = threading.Thread(target=self._work, name="ffusion-relabel", daemon=True)
        self._worker.start()

    # ------------------------------------------------------------------ training

    def _work(self) -> None:
        """Worker thread: train the oldest waiting click into the newest published state."""
        while True:
            with self._cond:
                while not self._closed and not self._queue:
                    self._cond.wait()
                if self._closed:
                    return
                click, base = self._queue[0], self._history[-1]
            try:
                trained, error = self._train(base, click), None
            except TrainingCancelled:
                return  # closing: the half-trained copy is dropped
            except Exception as exc:  # reported on the page; the click is dropped
                log.exception("training click %s failed", click)
                trained, error = None, exc
            with self._cond:
                if self._queue and self._queue[0] is click:  # not undone meanwhile
                    self._queue.pop(0)
                    if trained is not None:
                        self._history.append(trained)
                        # bounded: the oldest states go (their clicks stay, undo stops there)
                        del self._history[: max(0, len(self._history) - 1 - self.max_history)]
                    else:
                        self._messages.append(
                            f"click {click.cls!r} on keyframe {click.frame} dropped: {error}"
                        )
                self._version += 1
                self._cond.notify_all()

    def _train(self, base: _Published, click: Click) -> _Published:
        """``base`` plus ``click``, trained like offline relabelling (on copies of the networks)."""
        work = dataclasses.replace(
            self.map,
            scene=copy.deepcopy(base.scene),
            renderer=copy.deepcopy(self.map.renderer),  # its train/eval mode is toggled
            class_names=list(base.class_names),
            clicks=[dict(c) for c in base.clicks],
        )
        add_clicks(work, [click])
        losses = train_semantic_head(work, self.settings, self.seed, lambda: self._closed)
        return _Published(
            work.scene, tuple(work.class_names), tuple(dict(c) for c in work.clicks), tuple(losses)
        )

    @property
    def training(self) -> bool:
        """True while clicks wait for or are in training."""
        with self._cond:
            return bool(self._queue)

    def wait_idle(self, timeout: float | None = None) -> bool:
        """Wait until every accepted click is trained; False on timeout."""
        with self._cond:
            return self._cond.wait_for(lambda: not self._queue or self._closed, timeout)

    @property
    def unsaved(self) -> bool:
        """True when the map differs from the input file or the last "Save map"."""
        with self._cond:
            return bool(self._queue) or self._history[-1] is not self._saved

    def close(self, timeout: float = 10.0) -> None:
        """Stop the worker promptly: the training in progress stops at its next step.

        A render in progress is not waited for beyond ``timeout`` seconds: it works on a
        published state that nothing changes any more, and its thread does not keep the
        process alive.
        """
        with self._cond:
            self._closed = True
            self._cond.notify_all()
        self._worker.join(timeout)
        if self._render_lock.acquire(timeout=timeout):
            self._render_lock.release()

    # ------------------------------------------------------------------ helpers

    def _keyframe(self, keyframe: int | None) -> MapKeyframe:
        if keyframe is None:
            with self._cond:
                keyframe = self._view
        kf = self._keyframes.get(int(keyframe))
        if kf is None:
            raise SessionError(
                f"unknown keyframe {keyframe}; keyframes are {sorted(self._keyframes)}", status=404
            )
        return kf

    def _pending_names(self, published: tuple[str, ...]) -> list[str]:
        names = list(published)
        for c in self._queue:
            if c.cls not in names:
                names.append(c.cls)
        return names

    def _as_map(self, pub: _Published) -> SavedMap:
        """The saved map with the networks, classes and clicks of ``pub`` (for save / export)."""
        return dataclasses.replace(
            self.map,
            scene=pub.scene,
            class_names=list(pub.class_names),
            clicks=[dict(c) for c in pub.clicks],
        )

    def _idle_published(self, what: str) -> _Published:
        if not self.wait_idle(self.wait_s):
            raise SessionError(f"still training the last clicks; {what} again later", status=409)
        with self._cond:
            return self._history[-1]

    def _overlay(self, kf: MapKeyframe) -> tuple[_Published, np.ndarray | None]:
        """``(published state, (h, w) class ids or None while there is no class)``."""
        with self._cond:
            pub, text = self._history[-1], self._text
        if not pub.class_names and text is None:
            return pub, None
        key = int(kf.frame_index)
        with self._render_lock:
            cached = self._overlays.get(key)
            if cached is not None and cached[0] is pub and cached[1] is text:
                return pub, cached[2]
            if self._closed:
                return pub, None if cached is None else cached[2]
            if text is not None:
                labels = self._text_overlay(kf, pub, text)
                self._overlays[key] = (pub, text, labels)
                return pub, labels
            from ffframework.plugins import registry

            head = registry.build_by_name(
                "label_head",
                "semantic_mlp",
                feature_dim=int(getattr(self.map.renderer, "feature_dim", 0)),
            )
            head.sync_classes(list(pub.class_names))
            labels = render_overlay_labels(
                head,
                pub.scene,
                self.map.renderer,
                kf.intrinsics,
                kf.pose,
                self.map.near,
                self.map.far,
                kf.depth,
                self.overlay_width,
            )
            self._overlays[key] = (pub, None, labels)
        return pub, labels

    def _text_overlay(self, kf: MapKeyframe, pub: _Published, text: Any) -> np.ndarray:
        """Class ids of the text box's phrases (and the clicks elsewhere) at overlay size."""
        from ffframework.viz.render import render_view

        w = max(8, min(self.overlay_width, kf.intrinsics.width))
        h = max(6, round(kf.intrinsics.height * w / kf.intrinsics.width))
        r = render_view(
            pub.scene,
            self.map.renderer,
            kf.intrinsics.scaled(w, h),
            kf.pose,
            self.map.near,
            self.map.far,
        )
        feature = r.get("feature")
        if feature is None:
            raise SessionError("the map renders no decoded features: text cannot query it")
        sem = r.get("semantics")
        c = len(pub.class_names)
        clicks = None
        if c and pub.clicks and sem is not None and sem.shape[-1] > 0:
            clicks = sem[..., :c].argmax(dim=-1).numpy().astype(np.int64)
        return text.label_view(feature, list(pub.class_names), clicks)

    def set_text_query(self, text: str, threshold: float | None = None) -> dict[str, Any]:
        """Query the map by comma-separated phrases (empty text clears the query).

        The phrases become classes after the clicked ones; the overlay shows, per pixel,
        the best phrase whose cosine reaches the threshold and the clicks' class elsewhere
        (:mod:`ffframework.labels.text`). Text classes are shown, not trained into the map:
        *Save map* and *Export mesh* keep the clicked classes only.

        Raises:
            SessionError: Bad phrases or threshold (400), a map not fused with
                ``frontend=clip`` or a checkpoint that cannot be read (400).
        """
        from ffframework.frontends.clip import parse_phrases
        from ffframework.labels.text import TextQueries, TextQuerySettings, text_encoder_for_map

        settings = self._text_settings or TextQuerySettings()
        if not str(text).strip():
            with self._cond:
                self._text = None
                self._version += 1
            return {"phrases": [], "threshold": None}
        try:
            phrases = parse_phrases(str(text))
            thr = float(settings.threshold if threshold is None else threshold)
            TextQuerySettings(threshold=thr)
            with self._render_lock:
                if self._text_encoder is None:
                    self._text_encoder = text_encoder_for_map(
                        self.map.data, settings.weights, settings.templates
                    )
                queries = TextQueries.encode(self._text_encoder, phrases, thr)
        except (ValueError, FileNotFoundError, ImportError) as exc:
            raise SessionError(str(exc)) from exc
        with self._cond:
            self._text = queries
            self._version += 1
        return {"phrases": list(queries.phrases), "threshold": queries.threshold}

    # ------------------------------------------------------------------ LiveSession

    def state(self) -> SessionState:
        """Snapshot for the page: classes and clicks include those still in training."""
        from ffframework.viz.palette import class_colour

        with self._cond:
            pub = self._history[-1]
            names = self._pending_names(pub.class_names)
            if self._text is not None:
                names += [p for p in self._text.phrases if p not in names]
            clicks = [dict(c) for c in pub.clicks]
            clicks += [{"frame": c.frame, "u": c.u, "v": c.v, "class": c.cls} for c in self._queue]
            return SessionState(
                frame=self._view,
                frames_total=None,
                tracking_hz=0.0,
                mapping_hz=0.0,
                classes=names,
                colours=[list(class_colour(i)) for i in range(len(names))],
                keyframes=sorted(self._keyframes),
                clicks=clicks,
                version=self._version,
                running=False,
                messages=list(self._messages[-3:]),
                training=bool(self._queue),
                source="map",
                text=[] if self._text is None else list(self._text.phrases),
            )

    def image_size(self, keyframe: int) -> tuple[int, int]:
        """``(width, height)`` of a keyframe."""
        K = self._keyframe(keyframe).intrinsics
        return int(K.width), int(K.height)

    def image_png(self, which: str, keyframe: int | None = None) -> bytes:
        """PNG of a keyframe's stored image or of its segmentation overlay."""
        kf = self._keyframe(keyframe)
        image = _uint8(kf.rgb)
        if which == "rgb":
            return _png(image)
        _, labels = self._overlay(kf)
        if labels is None:
            return _png(image)
        return _png(blend_overlay(image, labels, OVERLAY_ALPHA, unlabelled=OVERLAY_UNLABELLED))

    def segmentation_counts(self, keyframe: int | None = None) -> dict[str, int]:
        """Pixels per class in the overlay segmentation of a keyframe (published state)."""
        pub, labels = self._overlay(self._keyframe(keyframe))
        if labels is None:
            return {}
        with self._cond:
            text = self._text
        names = pub.class_names if text is None else text.class_names(pub.class_names)
        ids, counts = np.unique(labels[labels >= 0], return_counts=True)
        return {names[i]: int(c) for i, c in zip(ids, counts, strict=True) if i < len(names)}

    def add_click(self, keyframe: int, u: float, v: float, cls: str) -> dict[str, Any]:
        """Accept a click; it is trained in the background (see :attr:`training`).

        Raises:
            SessionError: Empty name, unknown keyframe, pixel outside the image (4xx), a
                full semantic head or a closed session (409), too many clicks waiting for
                training (429); nothing changes.
        """
        name = validate_click(self, keyframe, u, v, cls)
        click = Click(int(keyframe), float(u), float(v), name)
        with self._cond:
            if self._closed:
                raise SessionError("the session is closed", status=409)
            if len(self._queue) >= self.max_pending:
                raise SessionError(
                    f"{len(self._queue)} clicks are still waiting for training; "
                    "click again when they are trained",
                    status=429,
                )
            names = self._pending_names(self._history[-1].class_names)
            limit = self.map.scene.max_classes
            if name not in names and limit is not None and len(names) >= int(limit):
                raise SessionError(
                    f"the map's semantic head is full ({limit} classes); "
                    f"click an existing class ({', '.join(names)})",
                    status=409,
                )
            self._queue.append(click)
            self._view = click.frame
            self._version += 1
            self._cond.notify_all()
        return {
            "frame": click.frame,
            "u": click.u,
            "v": click.v,
            "class": click.cls,
            "keyframe": click.frame,
        }

    def undo_click(self) -> dict[str, Any]:
        """Remove the newest click made in this session; the state before it comes back exactly."""
        with self._cond:
            if self._queue:
                c = self._queue.pop()  # the one in training is discarded when it finishes
                rec = {"frame": c.frame, "u": c.u, "v": c.v, "class": c.cls}
            elif len(self._history) > 1:
                rec = dict(self._history.pop().clicks[-1])
            else:
                raise SessionError(
                    "there is no click to undo (the map's own clicks are kept, and only the "
                    f"last {self.max_history} clicks of the page can be undone)",
                    status=409,
                )
            self._version += 1
            self._cond.notify_all()
        return rec

    def save_map(self) -> str:
        """Save the relabelled map atomically to :attr:`map_path` (after training finishes)."""
        from ffframework.mapfile.format import save_map

        pub = self._idle_published("save")
        path = save_map(self.map_path, self._as_map(pub).updated_payload())
        with self._cond:
            self._saved = pub
        return str(path)

    def export_mesh(self) -> str:
        """Write the labelled mesh and point cloud into :attr:`export_dir`, as ``ffusion label``."""
        from ffframework.viz.export import export_map

        pub = self._idle_published("export")
        with self._export_lock:
            summary = export_map(
                self._as_map(pub),
                self.export_dir,
                self.mesh,
                self.points,
                chunk=self.chunk,
                seed=self.seed,
            )
        mesh = summary.get("mesh") or summary.get("points") or {}
        return str(mesh.get("path", self.export_dir))
