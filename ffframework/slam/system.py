"""The online system: every component built from one config, and the per-frame logic.

Components are built in dependency order through
``ffframework.plugins.registry.build(group, cfg[group], **kwargs)`` (steps 2-4 by
:func:`ffframework.assembly.build_map`):

1. ``frontend`` (skipped with ``features=false``): fixes ``k = frontend.feature_dim``;
2. ``renderer(feature_dim=k, latent_dim=h)`` with ``h = cfg.latent_dim`` or the scene's
   ``latent_dim`` / ``hidden_dim`` (the paper renders an h-dimensional latent and decodes
   it with G);
3. ``encoder`` (none for a scene with its own encoding, e.g. ``scene=grid``);
4. ``scene([encoder=...,] feature_dim=renderer.scene_feature_dim)``;
5. ``tracker`` and ``keyframe``.

:class:`OnlineSystem` owns the :class:`~ffframework.slam.state.SlamState`, the
:class:`~ffframework.slam.mapper.Mapper` and the hooks. The loops that feed it frames
(lockstep and real-time) live in :mod:`ffframework.slam.loop`; its parts in modules of
their own: the click queue and class limit in :mod:`ffframework.slam.clicks`, the
relocalisation search in :mod:`ffframework.slam.relocalise`, what hooks receive in
:mod:`ffframework.slam.hooks` and the run's report (trajectory, ATE, ``metrics.json``)
in :mod:`ffframework.slam.report`. Extension points for
labelling and visualisation: :meth:`OnlineSystem.add_click`
(thread-safe, also while a run is live), :attr:`OnlineSystem.hooks` and
:attr:`OnlineSystem.visualizers` (called after every processed frame with an
``items`` dict), :attr:`Mapper.loss_hooks` (extra loss terms).

Failure handling in the per-frame step, the same for every tracker option:

* a frame the dataset cannot decode (:class:`~ffframework.datasets.base.BadFrameError`)
  is skipped by the loop (:meth:`OnlineSystem.skip_frame`, counted as ``frames_skipped``);
* a frame the tracker rejects has no pose: it is neither mapped nor keyframed, left out
  of ``trajectory.txt`` and of the ATE, and listed in ``lost.txt``;
* after ``tracker.lost_after`` consecutive rejections the system is *lost*
  (:attr:`OnlineSystem.lost`): it stops mapping and, each frame, tracks from the last
  good pose and from the poses of the ``tracker.relocalise_keyframes`` keyframes nearest
  it (the tracker's own acceptance tests decide, then the map: at least
  ``relocalise_min_explained`` of the frame's pixels must fit it at that pose), and
  resumes at the first pose found.
"""

from __future__ import annotations

import math
import time
import warnings
from collections.abc import Callable
from pathlib import Path
from typing import Any

import torch
from torch import Tensor

from ffframework.assembly import build_map
from ffframework.interfaces import Frame, TrackResult, Visualizer
from ffframework.plugins import registry
from ffframework.plugins.settings import config_value, plain
from ffframework.slam import hooks as frame_hooks
from ffframework.slam import report
from ffframework.slam.clicks import ClassLimitError, ClickQueue, PendingClick
from ffframework.slam.hooks import FrameHook
from ffframework.slam.keyframes import good_fraction
from ffframework.slam.mapper import Mapper, MapperConfig
from ffframework.slam.relocalise import relocalisation_priors, relocalise
from ffframework.slam.state import ClickRecord, Keyframe, SlamState, sanitise_frame
from ffframework.slam.system_config import SYSTEM_DEFAULTS as D
from ffframework.trackers.specs import FrozenMapTrackerConfig as TRACKER_DEFAULTS

#: Pixels drawn to test a relocalised pose against the map.
RELOCALISE_PIXELS = 400

__all__ = ["OnlineSystem", "FrameHook", "config_value", "ClassLimitError", "build_system"]


class OnlineSystem:
    """The SLAM + feature-fusion system of one run.

    Args:
        cfg: The composed run config (``conf/run.yaml``): groups ``frontend``,
            ``encoder``, ``scene``, ``renderer``, ``tracker``, ``keyframe`` and the keys
            ``device``, ``seed``, ``features``, ``near``, ``far``, ``latent_dim``,
            ``init_pose``, ``map_every``, ``features_every``, ``mapper``.
        device: Overrides ``cfg.device``.

    Example:
        >>> system = OnlineSystem(cfg)                      # doctest: +SKIP
        >>> for frame in dataset:                           # doctest: +SKIP
        ...     system.process_frame(frame)
        >>> system.metrics()["keyframes"]                   # doctest: +SKIP
    """

    def __init__(self, cfg: Any, device: str | torch.device | None = None) -> None:
        self.cfg = cfg
        self.device = torch.device(device or config_value(cfg, "device", D.device))
        self.seed = int(config_value(cfg, "seed", D.seed))
        self.features_enabled = (
            bool(config_value(cfg, "features", D.features))
            and config_value(cfg, "frontend") is not None
        )

        self.frontend = None
        k = 0
        if self.features_enabled:
            self.frontend = registry.build("frontend", cfg["frontend"]).to(self.device).eval()
            k = int(self.frontend.feature_dim)
        modules = build_map(cfg, k)
        self.renderer, self.encoder, self.scene = modules.renderer, modules.encoder, modules.scene
        self.scene.to(self.device)
        self.renderer.to(self.device)
        self.tracker = registry.build("tracker", cfg["tracker"])
        self.keyframe_policy = registry.build("keyframe", cfg["keyframe"])

        near = float(config_value(cfg, "near", D.near))
        far = float(config_value(cfg, "far", D.far))
        self.state = SlamState(self.scene, self.renderer, near, far, self.seed, self.device)
        mapper_cfg = plain(config_value(cfg, "mapper", {})) or {}
        self.mapper = Mapper(
            self.state,
            self.keyframe_policy,
            MapperConfig(**mapper_cfg),
            ignore_border=tuple(getattr(self.frontend, "ignore_border", (0, 0)))
            if self.frontend
            else (0, 0),
        )
        self.init_pose = str(config_value(cfg, "init_pose", D.init_pose))
        if self.init_pose not in ("identity", "gt"):
            raise ValueError(f"init_pose must be 'identity' or 'gt', got {self.init_pose!r}")
        self.map_every = int(config_value(cfg, "map_every", D.map_every))
        if self.map_every < 1:
            raise ValueError(f"map_every must be >= 1, got {self.map_every}")
        #: Frame index of the newest lockstep mapping round (the bootstrap counts).
        self._last_round_frame: int | None = None
        #: Non-keyframe current frames get front-end features every n-th frame index.
        self.features_every = int(config_value(cfg, "features_every", D.features_every))
        if self.features_every < 1:
            raise ValueError(f"features_every must be >= 1, got {self.features_every}")
        #: Consecutive tracking failures that make the system lost (``tracker.lost_after``).
        self.lost_after = int(config_value(cfg, "tracker.lost_after", TRACKER_DEFAULTS.lost_after))
        #: Keyframes tried per frame while lost (``tracker.relocalise_keyframes``).
        self.relocalise_keyframes = int(
            config_value(cfg, "tracker.relocalise_keyframes", TRACKER_DEFAULTS.relocalise_keyframes)
        )
        if self.lost_after < 1 or self.relocalise_keyframes < -1:
            raise ValueError(
                "tracker.lost_after must be >= 1 and tracker.relocalise_keyframes >= 0 "
                "(-1: every keyframe), got "
                f"{self.lost_after} and {self.relocalise_keyframes}"
            )
        #: Share of a relocalised frame's pixels the map must explain at its pose.
        self.relocalise_min_explained = float(
            config_value(cfg, "relocalise_min_explained", D.relocalise_min_explained)
        )
        if not 0 <= self.relocalise_min_explained <= 1:
            raise ValueError(
                "relocalise_min_explained must lie in [0, 1] (0 = no check), got "
                f"{self.relocalise_min_explained}"
            )
        #: True while tracking is lost: no mapping, relocalisation against the keyframes.
        self.lost = False
        self._failure_streak = 0
        #: ``{frame: reason}`` of every frame whose tracking failed.
        self.lost_reasons: dict[int, str] = {}
        #: ``{"frame", "file", "reason"}`` of every frame skipped as undecodable.
        self.skipped_frames: list[dict[str, Any]] = []

        self.hooks: list[FrameHook] = []
        self.visualizers: list[Visualizer] = []
        #: Seconds per call: ``track``, ``map`` (rounds), ``bootstrap``, ``features``,
        #: ``frame``, ``final`` (:meth:`finish`).
        self.timings: dict[str, list[float]] = {
            "track": [],
            "map": [],
            "bootstrap": [],
            "features": [],
            "frame": [],
            "final": [],
        }
        self.gt_poses: dict[int, Tensor] = {}
        self.next_frame = 0
        self.wall_s = 0.0
        self.mode = str(config_value(cfg, "mode", D.mode))
        self.last_loss = math.nan
        #: Clicks waiting for frames still to come, and the scene's class limit.
        self.click_queue = ClickQueue(self.state, self.scene)
        self._hook_errors: set[int] = set()
        #: ``{group: option name}`` of the components (Hydra's choices), recorded in maps.
        self.option_names: dict[str, str] = {}

    # ------------------------------------------------------------------ features

    def features_for(self, rgb: Tensor) -> Tensor | None:
        """``(k, H', W')`` feature map of an ``(H, W, 3)`` image (float in [0, 1] or uint8)."""
        if self.frontend is None:
            return None
        t0 = time.perf_counter()
        x = rgb.to(self.device)
        x = x.float() / 255 if x.dtype == torch.uint8 else x.float()
        with torch.no_grad():
            out = self.frontend(x.permute(2, 0, 1)[None])[0]
        if out.dim() != 3 or out.shape[0] != self.frontend.feature_dim:
            raise ValueError(
                f"front-end returned shape {tuple(out.shape)}; "
                f"expected ({self.frontend.feature_dim}, H', W')"
            )
        self.timings["features"].append(time.perf_counter() - t0)
        return out

    def fill_keyframe_features(self) -> int:
        """Compute the feature maps of keyframes that have none yet; returns how many."""
        if self.frontend is None:
            return 0
        n = 0
        for kf in self.state.keyframe_list():
            if kf.features is None:
                kf.features = self.features_for(kf.rgb).to(torch.float16)
                n += 1
        return n

    # ------------------------------------------------------------------ clicks

    def add_click(self, frame: int, u: float, v: float, cls: str) -> ClickRecord | None:
        """Add a click ``(frame, u, v, class)``; thread-safe, also during a live run.

        A click on a keyframe takes effect at the next mapping step (a new class name
        grows the semantic head). A click on a frame that has not arrived yet is kept
        and that frame is made a keyframe when it arrives.

        Returns:
            The recorded click, or None when it was deferred to a future frame.

        Raises:
            ValueError: The frame was processed but is not a keyframe, or the pixel
                lies outside the image, or the class name is empty.
        """
        if not isinstance(cls, str) or not cls.strip():
            raise ValueError(
                f"click on frame {frame}: class name must be a non-empty string, got {cls!r}"
            )
        with self.click_queue.lock:
            self.check_class_limit([cls], f"click on frame {frame}", pending=True)
            kf = self.state.keyframe_of_frame(int(frame))
            if kf is not None:
                _check_pixel(int(frame), u, v, kf.hw, kf.depth)
                return self.state.add_click(int(frame), u, v, cls)
            if int(frame) >= self.next_frame:
                self.click_queue.defer(frame, u, v, cls)
                return None
            kf_frames = sorted(k.frame_index for k in self.state.keyframe_list())
            raise ValueError(
                f"click on frame {frame}: that frame is not a keyframe; click on a keyframe "
                f"(frames {kf_frames}) or on a frame still to come"
            )

    def add_keyframe_click(self, keyframe_id: int, u: float, v: float, cls: str) -> ClickRecord:
        """Add a click on keyframe ``keyframe_id`` (as the web UI addresses images).

        Raises:
            ValueError: Unknown keyframe, pixel outside the image, empty class name.
        """
        kf = self.state.keyframes.get(int(keyframe_id))
        if kf is None:
            raise ValueError(
                f"click: unknown keyframe {keyframe_id}; "
                f"keyframes are {sorted(self.state.keyframes)}"
            )
        rec = self.add_click(kf.frame_index, u, v, cls)
        assert rec is not None
        return rec

    def undo_click(self) -> ClickRecord:
        """Remove the newest click (a still-pending one first); thread-safe.

        Raises:
            IndexError: There is no click.
        """
        return self.click_queue.undo()

    def pending_clicks(self) -> list[PendingClick]:
        """Clicks ``(frame, u, v, class)`` waiting for frames still to come; thread-safe."""
        return self.click_queue.pending()

    def set_pending_clicks(self, clicks: list[PendingClick]) -> None:
        """Replace the queue of clicks waiting for their frame (a resumed run's queue)."""
        self.click_queue.replace(clicks)

    def class_capacity(self) -> int | None:
        """Classes the scene's semantic head can hold (``scene.max_classes``), or None."""
        return self.click_queue.capacity()

    def check_class_limit(self, names: Any, source: str, *, pending: bool = True) -> None:
        """Refuse class names that would overflow the semantic head (before anything runs).

        See :meth:`ffframework.slam.clicks.ClickQueue.check_class_limit`.

        Raises:
            ClassLimitError: The known classes plus the new ones exceed ``scene.max_classes``.
        """
        self.click_queue.check_class_limit(names, source, pending=pending)

    def _apply_clicks(self, frame: Frame) -> None:
        """Record the queued clicks of a frame that just became a keyframe."""
        for f, u, v, cls in self.click_queue.take(frame.index):
            try:
                self.add_click(f, u, v, cls)
            except ValueError as exc:
                warnings.warn(str(exc), RuntimeWarning, stacklevel=2)
                self.state.record_event("click_rejected", f, message=str(exc))

    # ------------------------------------------------------------------ per-frame steps

    def skip_frame(self, index: int, reason: str, path: str | None = None) -> None:
        """Record that frame ``index`` was skipped (it could not be used) and warn naming the file.

        Args:
            index: Dataset position of the frame.
            reason: What is wrong with it (the dataset's message).
            path: The offending file, when known.
        """
        self.state.count("frames_skipped")
        self.state.record_event("frame_skipped", int(index), file=path, message=reason)
        with self.state.lock:
            self.skipped_frames.append({"frame": int(index), "file": path, "reason": reason})
        self.next_frame = max(self.next_frame, int(index) + 1)
        self.click_queue.reject(int(index), "was skipped (it could not be used)")
        warnings.warn(f"frame {index} skipped: {reason}", RuntimeWarning, stacklevel=2)

    def prepare(self, frame: Frame) -> Frame:
        """Sanitise a frame (non-finite depth and depth outside ``[near, far]`` -> invalid)."""
        clean, n_bad, n_out = sanitise_frame(frame, self.state.near, self.state.far)
        if n_bad:
            self.state.count("depth_values_invalidated", n_bad)
            self.state.record_event("invalid_depth", frame.index, values=n_bad)
        if n_out:
            self.state.count("depth_values_out_of_range", n_out)
        if frame.pose_gt is not None:
            self.gt_poses[frame.index] = frame.pose_gt.detach().to(torch.float64).cpu()
        self.next_frame = max(self.next_frame, frame.index + 1)
        return clean

    def initial_pose(self, frame: Frame) -> Tensor:
        """Pose of the first frame: identity, or the ground truth with ``init_pose=gt``."""
        if self.init_pose == "gt":
            if frame.pose_gt is None:
                raise ValueError(f"init_pose=gt but frame {frame.index} has no ground-truth pose")
            return frame.pose_gt.to(torch.float32)
        return torch.eye(4)

    def bootstrap(self, frame: Frame) -> TrackResult:
        """Make the first frame keyframe 0 and map it alone (``mapper.bootstrap_iterations``)."""
        pose = self.initial_pose(frame)
        self.state.count("frames")
        self.state.set_pose(frame.index, pose, frame.timestamp, good=True)
        self.state.add_keyframe(frame, pose, None)
        self.fill_keyframe_features()
        self._apply_clicks(frame)
        t0 = time.perf_counter()
        stats = self.mapper.bootstrap()
        self._last_round_frame = frame.index
        self.timings["bootstrap"].append(time.perf_counter() - t0)
        self.last_loss = stats.get("loss", math.nan)
        return TrackResult(pose.clone(), self.last_loss, 0)

    def track(self, frame: Frame) -> tuple[TrackResult, bool]:
        """Track a (prepared) frame and decide whether it becomes a keyframe.

        Returns:
            The track result and True when the frame was added as a keyframe (without
            features yet; :meth:`fill_keyframe_features` computes them).
        """
        t0 = time.perf_counter()
        tr = self.relocalise(frame) if self.lost else self.tracker.track(frame, self.state)
        self.timings["track"].append(time.perf_counter() - t0)
        self.state.count("frames")
        self.state.set_pose(frame.index, tr.pose, frame.timestamp, good=not tr.diverged)
        if tr.diverged:
            self.state.count("tracking_failures")
            self.state.record_event("tracking_failure", frame.index, message=tr.message)
            self._tracking_failed(frame, tr)
            return tr, False
        if self.lost:
            self.lost = False
            self.state.count("relocalisations")
            self.state.record_event("relocalised", frame.index, failed_frames=self._failure_streak)
            warnings.warn(
                f"tracking found again at frame {frame.index} after {self._failure_streak} "
                "frames without a pose; mapping resumes",
                RuntimeWarning,
                stacklevel=2,
            )
        self._failure_streak = 0
        add = self.click_queue.has(frame.index) or bool(
            self.keyframe_policy.should_add(frame, tr, self.state)
        )
        if add:
            self.state.add_keyframe(frame, tr.pose, None)
            self._evict()
            self._apply_clicks(frame)
        return tr, add

    def _tracking_failed(self, frame: Frame, tr: TrackResult) -> None:
        """Bookkeeping of a frame without a pose; enters the lost state after ``lost_after``."""
        self._failure_streak += 1
        with self.state.lock:
            self.lost_reasons[frame.index] = tr.message or "tracking failed"
        self.click_queue.reject(frame.index, "has no pose (tracking failed)")
        if self.lost or self._failure_streak < self.lost_after:
            return
        self.lost = True
        self.state.count("tracking_lost_episodes")
        self.state.record_event(
            "tracking_lost", frame.index, failures=self._failure_streak, message=tr.message
        )
        warnings.warn(
            f"tracking lost at frame {frame.index} after {self._failure_streak} consecutive "
            f"failures ({tr.message}); mapping stops until a pose is found against the keyframes",
            RuntimeWarning,
            stacklevel=3,
        )

    def relocalisation_priors(self) -> list[tuple[int, float, Tensor]]:
        """Poses to track from while lost: the last good pose, then the nearest keyframes.

        Returns:
            ``(frame, time, (4, 4) pose)`` of the last good pose and of the
            ``relocalise_keyframes`` keyframes closest to it (mapper-optimised poses).
        """
        return relocalisation_priors(self.state, self.relocalise_keyframes)

    def relocalise(self, frame: Frame) -> TrackResult:
        """Track ``frame`` from each of :meth:`relocalisation_priors`; the best accepted pose.

        The tracker's own acceptance tests decide (its divergence checks), then the map
        (:meth:`unexplained_by_map`); among the poses both accept the one with the
        lowest loss wins (:func:`ffframework.slam.relocalise.relocalise`).

        Returns:
            The accepted result, or a diverged result (the last good pose) naming the priors.
        """
        return relocalise(
            self.tracker,
            self.state,
            frame,
            self.relocalisation_priors(),
            verify=lambda tr: self.unexplained_by_map(frame, tr),
        )

    def unexplained_by_map(self, frame: Frame, tr: TrackResult) -> str | None:
        """Why the map rejects ``tr.pose`` for ``frame``, or None when it fits.

        A relocalised pose is accepted only where the map agrees: a frame-to-keyframe
        odometry started far off can converge on a wrong pose that still passes its own
        inlier test, and tracking, keyframes and mapping would all continue from there.
        The test is iMAP's keyframe statistic (Sec. 3.4): the share of the frame's pixels
        whose rendered depth is within the normalised error of the keyframe rule
        (``keyframe.depth_threshold``, else 0.1); the tracker's own value when it has one.
        """
        need = self.relocalise_min_explained
        if need <= 0:
            return None
        explained = tr.good_fraction
        if explained is None:
            threshold = float(getattr(self.keyframe_policy, "depth_threshold", 0.1))
            explained = good_fraction(
                self.state,
                frame,
                tr.pose,
                RELOCALISE_PIXELS,
                threshold,
                self.state.generator("relocalise"),
            )
        if explained >= need:
            return None
        return (
            f"the map explains {100 * explained:.0f} % of its pixels at that pose "
            f"(relocalise_min_explained={need})"
        )

    def _evict(self) -> None:
        to_evict = getattr(self.keyframe_policy, "to_evict", None)
        if to_evict is None:
            return
        for kf_id in to_evict(self.state):
            kf = self.state.remove_keyframe(kf_id)
            self.state.record_event("keyframe_evicted", kf.frame_index, keyframe=kf_id)

    def map_round(
        self, current: Keyframe | None, iterations: int | None = None
    ) -> dict[str, float]:
        """Fill missing keyframe features, then one mapping round on a window with ``current``."""
        return self._timed_mapping("map", lambda: self.mapper.run(current, iterations))

    def _timed_mapping(
        self, timing: str, steps: Callable[[], dict[str, float]]
    ) -> dict[str, float]:
        """Fill missing keyframe features, run ``steps`` timed under ``timing``; keep its loss."""
        self.fill_keyframe_features()
        t0 = time.perf_counter()
        stats = steps()
        self.timings[timing].append(time.perf_counter() - t0)
        if "loss" in stats and math.isfinite(stats["loss"]):
            self.last_loss = stats["loss"]
        return stats

    def finish(self) -> dict[str, float]:
        """The sequence has ended: the mapper's final pass on uniform keyframe windows.

        Called once by whoever ran the loop (``ffusion run``, ``ffusion eval``, ``bench slam``)
        when the stream ended normally, before the map is saved or read out. Nothing runs
        without keyframes or while tracking is lost (the newest poses are unknown then).

        Returns:
            The pass's mean loss terms, ``steps`` and ``skipped`` (empty when nothing ran).
        """
        if self.state.num_keyframes == 0 or self.lost or self.mapper.final_steps() == 0:
            return {}
        return self._timed_mapping("final", self.mapper.final_pass)

    def current_window_frame(self, frame: Frame, pose: Tensor) -> Keyframe:
        """A non-keyframe frame as the (fixed-pose) current frame of a mapping window.

        It carries front-end features when its index is a multiple of ``features_every``
        (else the round supervises its depth only; the window's keyframes keep theirs).
        """
        feats = self.features_for(frame.rgb) if frame.index % self.features_every == 0 else None
        return Keyframe.from_frame(-1, frame, pose, feats, self.device, fixed=True)

    def can_bootstrap(self, frame: Frame) -> bool:
        """True when a (prepared) frame can start the map; else it is skipped with a warning."""
        if bool((frame.depth > 0).any()):
            return True
        self.skip_frame(
            frame.index,
            f"no valid depth within [near, far] = [{self.state.near:g}, {self.state.far:g}] m: "
            "the map cannot start from it",
            frame.extras.get("depth_path") if frame.extras else None,
        )
        return False

    def mapping_due(self, frame: Frame) -> bool:
        """Lockstep: True when ``frame`` gets a mapping round (every ``map_every``-th frame).

        Mapping runs at its own rate, one round per ``map_every`` frames since the last
        round, whatever the frame: a new keyframe waits for the next round (it is the
        newest keyframe, which every window contains), so keyframes do not add rounds and
        the cost per frame stays constant. ``map_every=1``: a round after every frame.
        """
        last = self._last_round_frame
        return last is None or frame.index - last >= self.map_every

    def process_frame(self, frame: Frame) -> dict[str, Any] | None:
        """Lockstep: bootstrap or track, keyframe decision, a mapping round when due; then hooks.

        While :attr:`lost` nothing is mapped. A first frame without valid depth is skipped.
        A round is due every ``map_every`` frames (:meth:`mapping_due`); the front-end runs
        on the keyframes and on the current frames of those rounds (``features_every``).

        Returns:
            The ``items`` dict given to hooks and visualisers (None for a skipped frame).
        """
        t0 = time.perf_counter()
        frame = self.prepare(frame)
        stats: dict[str, float] = {}
        if self.state.num_keyframes == 0:
            if not self.can_bootstrap(frame):
                return None
            tr = self.bootstrap(frame)
            added = True
        else:
            tr, added = self.track(frame)
            # mapping stops while lost: a map built on unknown poses would be corrupt
            if not self.lost and self.mapping_due(frame):
                self._last_round_frame = frame.index
                current = None
                if not (tr.diverged or added):  # a new keyframe is the window's newest anyway
                    current = self.current_window_frame(frame, tr.pose)
                stats = self.map_round(current)
        self.timings["frame"].append(time.perf_counter() - t0)
        items = self.frame_items(frame, tr, added, stats)
        self.emit(frame.index, items)
        return items

    def frame_items(
        self, frame: Frame, tr: TrackResult, added: bool, stats: dict[str, float]
    ) -> dict[str, Any]:
        """What hooks and visualisers receive for one frame (keys of :mod:`ffframework.viz.items`).

        See :func:`ffframework.slam.hooks.frame_items`.
        """
        return frame_hooks.frame_items(self, frame, tr, added, stats)

    def emit(self, frame_index: int, items: dict[str, Any]) -> None:
        """Call every hook and visualiser; an error in one is recorded and warned about once."""
        calls = [*self.hooks, *(v.log_frame for v in self.visualizers)]
        frame_hooks.emit(calls, self.state, frame_index, items, self._hook_errors)

    # ------------------------------------------------------------------ results

    def params_bytes(self) -> int:
        """Bytes of the map's parameters (scene network + renderer, e.g. G)."""
        return report.params_bytes(self.scene, self.renderer)

    def tracked_trajectory(self) -> tuple[list[int], list[float], Tensor]:
        """Frame indices, timestamps and ``(N, 4, 4)`` poses of the frames with a pose.

        Frames the tracker rejected (their recorded pose is only the last good one) are
        left out; :meth:`lost_frames` lists them.
        """
        return report.tracked_trajectory(self.state)

    def lost_frames(self) -> list[tuple[int, float, str]]:
        """``(frame, time, reason)`` of every processed frame without a pose, in order."""
        return report.lost_frames(self.state, self.lost_reasons)

    def write_trajectory(self, out_dir: str | Path) -> tuple[Path, Path]:
        """Write ``trajectory.txt`` (TUM, frames with a pose) and ``lost.txt`` (frames without).

        Returns:
            The two paths.
        """
        _, ts, poses = self.tracked_trajectory()
        return report.write_trajectory(out_dir, ts, poses, self.lost_frames())

    def ate(self) -> dict[str, Any] | None:
        """ATE of the tracked frames against their ground truth (None without any).

        Frames without a pose (tracking failed or lost) are left out: their recorded
        pose is only the last good one.
        """
        idx, _, poses = self.tracked_trajectory()
        return report.trajectory_ate(idx, poses, self.gt_poses)

    def keyframe_depth_error(self, max_keyframes: int = 8, target_rays: int = 1200) -> float:
        """Mean absolute rendered-depth error (m) over up to ``max_keyframes`` keyframes."""
        return report.keyframe_depth_error(self.state, max_keyframes, target_rays)

    def metrics(self) -> dict[str, Any]:
        """The run's numbers (``metrics.json``); see :func:`ffframework.slam.report.run_metrics`."""
        return report.run_metrics(self)


def _check_pixel(frame: int, u: float, v: float, hw: tuple[int, int], depth: Tensor | None) -> None:
    from ffframework.datasets.clicks import NO_DEPTH, NOT_FINITE, check_pixel

    problem = check_pixel(u, v, hw, depth)
    if problem is None:
        return
    if problem.kind == NOT_FINITE:
        raise ValueError(f"click on frame {frame}: coordinates must be finite, got ({u}, {v})")
    h, w = hw
    if problem.kind != NO_DEPTH:
        raise ValueError(f"click on frame {frame}: pixel ({u}, {v}) lies outside the {w}x{h} image")
    warnings.warn(
        f"click on frame {frame} at ({u}, {v}) has no valid depth; its ray is still supervised",
        RuntimeWarning,
        stacklevel=3,
    )


def build_system(cfg: Any) -> OnlineSystem:
    """Seed, set the torch thread count (``threads``) and build the system of ``cfg``."""
    from ffframework.io.job import seed_everything

    seed_everything(int(config_value(cfg, "seed", D.seed)))
    threads = config_value(cfg, "threads")
    if threads:
        torch.set_num_threads(int(threads))
    return OnlineSystem(cfg)
