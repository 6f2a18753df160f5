"""The online system: every component built from one config, and the per-frame logic.

Components are built in dependency order through
``ffframework.plugins.registry.build(group, cfg[group], **kwargs)``:

1. ``frontend`` (skipped with ``features=false``): fixes ``k = frontend.feature_dim``;
2. ``renderer(feature_dim=k, latent_dim=h)`` with ``h = cfg.latent_dim`` or the scene's
   ``hidden_dim`` (the paper renders an h-dimensional latent and decodes it with G);
3. ``encoder``;
4. ``scene(encoder=..., feature_dim=renderer.scene_feature_dim)``;
5. ``tracker`` and ``keyframe``.

:class:`OnlineSystem` owns the :class:`~ffframework.slam.state.SlamState`, the
:class:`~ffframework.slam.mapper.Mapper` and the hooks. The loops that feed it frames
(lockstep and real-time) live in :mod:`ffframework.slam.loop`. Extension points for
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
  it (the tracker's own acceptance tests decide), and resumes at the first pose found.
"""

from __future__ import annotations

import math
import threading
import time
import warnings
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import torch
from torch import Tensor

from ffframework import geometry
from ffframework.interfaces import Frame, TrackResult, Visualizer
from ffframework.plugins import registry
from ffframework.slam.mapper import Mapper, MapperConfig
from ffframework.slam.state import ClickRecord, Keyframe, SlamState, sanitise_frame

__all__ = ["OnlineSystem", "FrameHook", "config_value", "ClassLimitError"]

#: ``hook(frame_index, items)`` called after every processed frame.
FrameHook = Callable[[int, dict[str, Any]], None]


def config_value(cfg: Any, key: str, default: Any = None) -> Any:
    """``cfg.key`` (dotted) or ``default`` when missing/None, for DictConfig and plain mappings."""
    node = cfg
    for part in key.split("."):
        if node is None:
            return default
        try:
            node = (
                node.get(part)
                if isinstance(node, Mapping) or hasattr(node, "get")
                else getattr(node, part)
            )
        except Exception:  # noqa: BLE001 - missing keys of structured configs
            return default
    return default if node is None else node


class ClassLimitError(ValueError):
    """A click names more classes than the scene's semantic head can hold."""


class _PriorView:
    """The SLAM state as a tracker sees it, with one given pose as its only prior.

    Trackers start from ``state.recent_good_poses()`` / ``state.last_good_pose``; this
    view answers both with ``prior`` and passes everything else to the real state, so
    relocalisation works for any tracker that follows that contract.
    """

    def __init__(self, state: SlamState, prior: tuple[int, float, Tensor]) -> None:
        self._state = state
        self._prior = prior

    def __getattr__(self, name: str) -> Any:
        return getattr(self._state, name)

    @property
    def last_good_pose(self) -> Tensor:
        """``(4, 4)`` the prior pose."""
        return self._prior[2].clone()

    def recent_good_poses(self, n: int = 2) -> list[tuple[int, float, Tensor]]:
        """The prior alone (so a constant-velocity prediction is the prior itself)."""
        del n
        return [(self._prior[0], self._prior[1], self._prior[2].clone())]


def _pose_distance(a: Tensor, b: Tensor) -> float:
    """Translation (m) plus 0.3 m per radian of rotation between two ``(4, 4)`` poses."""
    translation, angle = geometry.pose_difference(a, b)
    return translation + 0.3 * angle


def _plain(cfg: Any) -> Any:
    from omegaconf import DictConfig, ListConfig, OmegaConf

    if isinstance(cfg, DictConfig | ListConfig):
        return OmegaConf.to_container(cfg, resolve=True)
    return cfg


class OnlineSystem:
    """The SLAM + feature-fusion system of one run.

    Args:
        cfg: The composed run config (``conf/run.yaml``): groups ``frontend``,
            ``encoder``, ``scene``, ``renderer``, ``tracker``, ``keyframe`` and the keys
            ``device``, ``seed``, ``features``, ``near``, ``far``, ``latent_dim``,
            ``init_pose``, ``map_every``, ``mapper``.
        device: Overrides ``cfg.device``.

    Example:
        >>> system = OnlineSystem(cfg)                      # doctest: +SKIP
        >>> for frame in dataset:                           # doctest: +SKIP
        ...     system.process_frame(frame)
        >>> system.metrics()["keyframes"]                   # doctest: +SKIP
    """

    def __init__(self, cfg: Any, device: str | torch.device | None = None) -> None:
        self.cfg = cfg
        self.device = torch.device(device or config_value(cfg, "device", "cpu"))
        self.seed = int(config_value(cfg, "seed", 0))
        self.features_enabled = (
            bool(config_value(cfg, "features", True)) and config_value(cfg, "frontend") is not None
        )

        self.frontend = None
        k = 0
        if self.features_enabled:
            self.frontend = registry.build("frontend", cfg["frontend"]).to(self.device).eval()
            k = int(self.frontend.feature_dim)
        latent_dim = config_value(cfg, "latent_dim") or config_value(cfg, "scene.hidden_dim", 256)
        self.renderer = registry.build(
            "renderer", cfg["renderer"], feature_dim=k, latent_dim=int(latent_dim)
        )
        self.encoder = registry.build("encoder", cfg["encoder"])
        self.scene = registry.build(
            "scene",
            cfg["scene"],
            encoder=self.encoder,
            feature_dim=int(self.renderer.scene_feature_dim),
        )
        self.scene.to(self.device)
        self.renderer.to(self.device)
        self.tracker = registry.build("tracker", cfg["tracker"])
        self.keyframe_policy = registry.build("keyframe", cfg["keyframe"])

        near = float(config_value(cfg, "near", 0.1))
        far = float(config_value(cfg, "far", 6.0))
        self.state = SlamState(self.scene, self.renderer, near, far, self.seed, self.device)
        mapper_cfg = _plain(config_value(cfg, "mapper", {})) or {}
        self.mapper = Mapper(
            self.state,
            self.keyframe_policy,
            MapperConfig(**mapper_cfg),
            ignore_border=tuple(getattr(self.frontend, "ignore_border", (0, 0)))
            if self.frontend
            else (0, 0),
        )
        self.init_pose = str(config_value(cfg, "init_pose", "identity"))
        if self.init_pose not in ("identity", "gt"):
            raise ValueError(f"init_pose must be 'identity' or 'gt', got {self.init_pose!r}")
        self.map_every = int(config_value(cfg, "map_every", 1))
        if self.map_every < 1:
            raise ValueError(f"map_every must be >= 1, got {self.map_every}")
        #: Consecutive tracking failures that make the system lost (``tracker.lost_after``).
        self.lost_after = int(config_value(cfg, "tracker.lost_after", 3))
        #: Keyframes tried per frame while lost (``tracker.relocalise_keyframes``).
        self.relocalise_keyframes = int(config_value(cfg, "tracker.relocalise_keyframes", 3))
        if self.lost_after < 1 or self.relocalise_keyframes < 0:
            raise ValueError(
                "tracker.lost_after must be >= 1 and tracker.relocalise_keyframes >= 0, got "
                f"{self.lost_after} and {self.relocalise_keyframes}"
            )
        #: True while tracking is lost: no mapping, relocalisation against the keyframes.
        self.lost = False
        self._failure_streak = 0
        self._lost_reasons: dict[int, str] = {}
        #: ``{"frame", "file", "reason"}`` of every frame skipped as undecodable.
        self.skipped_frames: list[dict[str, Any]] = []

        self.hooks: list[FrameHook] = []
        self.visualizers: list[Visualizer] = []
        #: Seconds per call: ``track``, ``map`` (rounds), ``bootstrap``, ``features``, ``frame``.
        self.timings: dict[str, list[float]] = {
            "track": [],
            "map": [],
            "bootstrap": [],
            "features": [],
            "frame": [],
        }
        self.gt_poses: dict[int, Tensor] = {}
        self.next_frame = 0
        self.wall_s = 0.0
        self.mode = str(config_value(cfg, "mode", "lockstep"))
        self.last_loss = math.nan
        self._pending_clicks: list[tuple[int, float, float, str]] = []
        self._click_lock = threading.Lock()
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
        with self._click_lock:
            self.check_class_limit([cls], f"click on frame {frame}", pending=True)
            kf = self.state.keyframe_of_frame(int(frame))
            if kf is not None:
                _check_pixel(int(frame), u, v, kf.hw, kf.depth)
                return self.state.add_click(int(frame), u, v, cls)
            if int(frame) >= self.next_frame:
                self._pending_clicks.append((int(frame), float(u), float(v), cls))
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
        with self._click_lock:
            if self._pending_clicks:
                f, u, v, cls = self._pending_clicks.pop()
                return ClickRecord(f, u, v, cls, -1)
            return self.state.remove_last_click()

    def pending_clicks(self) -> list[tuple[int, float, float, str]]:
        """Clicks ``(frame, u, v, class)`` waiting for frames still to come; thread-safe."""
        with self._click_lock:
            return list(self._pending_clicks)

    def class_capacity(self) -> int | None:
        """Classes the scene's semantic head can hold (``scene.max_classes``), or None."""
        limit = getattr(self.scene, "max_classes", None)
        return None if limit is None else int(limit)

    def check_class_limit(self, names: Any, source: str, *, pending: bool = True) -> None:
        """Refuse class names that would overflow the semantic head (before anything runs).

        Args:
            names: Class names about to be clicked, in order.
            source: What the names come from (for the message), e.g. a click file.
            pending: Also count the classes of clicks still waiting for their frame.

        Raises:
            ClassLimitError: The known classes plus the new ones exceed ``scene.max_classes``.
        """
        limit = self.class_capacity()
        if limit is None:
            return
        known = list(self.state.class_names)
        if pending:
            known += [c for _, _, _, c in self._pending_clicks if c not in known]
        new = [n for n in dict.fromkeys(names) if n not in known]
        if len(known) + len(new) <= limit:
            return
        shown = ", ".join(repr(n) for n in [*known, *new][:12])
        raise ClassLimitError(
            f"{source}: {len(known) + len(new)} classes ({shown}"
            f"{', ...' if len(known) + len(new) > 12 else ''}) but the scene's semantic head "
            f"holds scene.max_classes={limit}; use at most {limit} class names or raise "
            "scene.max_classes"
        )

    def _take_pending_clicks(self, frame_index: int) -> list[tuple[int, float, float, str]]:
        with self._click_lock:
            mine = [c for c in self._pending_clicks if c[0] == frame_index]
            self._pending_clicks = [c for c in self._pending_clicks if c[0] != frame_index]
            return mine

    def _has_pending_click(self, frame_index: int) -> bool:
        with self._click_lock:
            return any(c[0] == frame_index for c in self._pending_clicks)

    def _apply_clicks(self, frame: Frame) -> None:
        for f, u, v, cls in self._take_pending_clicks(frame.index):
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
        self._reject_pending_clicks(int(index), "was skipped (it could not be used)")
        warnings.warn(f"frame {index} skipped: {reason}", RuntimeWarning, stacklevel=2)

    def _reject_pending_clicks(self, frame_index: int, why: str) -> None:
        for f, _, _, cls in self._take_pending_clicks(frame_index):
            msg = f"click {cls!r} on frame {f} dropped: the frame {why}"
            warnings.warn(msg, RuntimeWarning, stacklevel=3)
            self.state.record_event("click_rejected", f, message=msg)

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
        add = self._has_pending_click(frame.index) or bool(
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
            self._lost_reasons[frame.index] = tr.message or "tracking failed"
        self._reject_pending_clicks(frame.index, "has no pose (tracking failed)")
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
        recent = self.state.recent_good_poses(1)
        if not recent:
            return []
        anchor = recent[-1][2]
        kfs = [kf for kf in self.state.keyframe_list() if kf.frame_index != recent[-1][0]]
        kfs.sort(key=lambda kf: _pose_distance(anchor, kf.pose().cpu()))
        picked = kfs[: self.relocalise_keyframes]
        return [*recent, *((kf.frame_index, kf.timestamp, kf.pose().cpu()) for kf in picked)]

    def relocalise(self, frame: Frame) -> TrackResult:
        """Track ``frame`` from each of :meth:`relocalisation_priors`; the best accepted pose.

        The tracker's own acceptance tests decide (its divergence checks); among the
        accepted poses the one with the lowest loss wins. Works for any tracker that takes
        its initial pose from ``state.recent_good_poses()`` / ``state.last_good_pose``.

        Returns:
            The accepted result, or a diverged result (the last good pose) naming the priors.
        """
        priors = self.relocalisation_priors()
        best: TrackResult | None = None
        last = ""
        for prior in priors:
            tr = self.tracker.track(frame, _PriorView(self.state, prior))
            if tr.diverged:
                last = tr.message
            elif best is None or tr.loss < best.loss:
                best = tr
        if best is not None:
            return best
        fallback = self.state.last_good_pose
        frames = [p[0] for p in priors]
        return TrackResult(
            (fallback if fallback is not None else torch.eye(4)).clone(),
            math.nan,
            0,
            diverged=True,
            message=f"lost: no pose found from the poses of frames {frames} ({last})",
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
        self.fill_keyframe_features()
        t0 = time.perf_counter()
        stats = self.mapper.run(current, iterations)
        self.timings["map"].append(time.perf_counter() - t0)
        if "loss" in stats and math.isfinite(stats["loss"]):
            self.last_loss = stats["loss"]
        return stats

    def current_window_frame(self, frame: Frame, pose: Tensor) -> Keyframe:
        """A non-keyframe frame as the (fixed-pose) current frame of a mapping window."""
        return Keyframe.from_frame(
            -1, frame, pose, self.features_for(frame.rgb), self.device, fixed=True
        )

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

    def process_frame(self, frame: Frame) -> dict[str, Any] | None:
        """Lockstep: bootstrap or track, keyframe decision, one mapping round; then hooks.

        While :attr:`lost` nothing is mapped. A first frame without valid depth is skipped.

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
            if self.lost:
                pass  # mapping stops while lost: a map built on unknown poses would be corrupt
            elif tr.diverged:
                stats = self.map_round(None)
            elif added:
                stats = self.map_round(None)
            elif frame.index % self.map_every == 0:
                stats = self.map_round(self.current_window_frame(frame, tr.pose))
        self.timings["frame"].append(time.perf_counter() - t0)
        items = self.frame_items(frame, tr, added, stats)
        self.emit(frame.index, items)
        return items

    def frame_items(
        self, frame: Frame, tr: TrackResult, added: bool, stats: dict[str, float]
    ) -> dict[str, Any]:
        """What hooks and visualisers receive for one frame (keys of :mod:`ffframework.viz.items`).

        Cheap to build: the map itself is passed as ``state`` (visualisers snapshot it
        with ``state.snapshot_map()`` when they render), never rendered here.
        """
        tt, mt = self.timings["track"][-20:], self.timings["map"][-5:]
        metrics = {
            "tracking_loss": float(tr.loss),
            "mapping_loss": float(self.last_loss),
            "tracking_hz": len(tt) / sum(tt) if tt and sum(tt) > 0 else 0.0,
            "mapping_hz": len(mt) / sum(mt) if mt and sum(mt) > 0 else 0.0,
            "keyframes": float(self.state.num_keyframes),
            "lost": float(self.lost),
        }
        kfs = self.state.keyframe_list()
        return {
            "frame": frame,
            "pose": tr.pose,
            "pose_gt": frame.pose_gt,
            "is_keyframe": added,
            "keyframe_poses": {kf.frame_index: kf.pose() for kf in kfs},
            "class_names": list(self.state.class_names),
            "clicks": list(self.state.clicks),
            "metrics": metrics,
            "state": self.state,
            "near": self.state.near,
            "far": self.state.far,
            # SLAM-specific extras (ignored by visualisers)
            "track": tr,
            "mapping": stats,
            "keyframe_ids": [kf.id for kf in kfs],
            "system": self,
        }

    def emit(self, frame_index: int, items: dict[str, Any]) -> None:
        """Call every hook and visualiser; an error in one is recorded and warned about once."""
        for fn in [*self.hooks, *(v.log_frame for v in self.visualizers)]:
            try:
                fn(frame_index, items)
            except Exception as exc:  # noqa: BLE001 - a viewer must not stop the SLAM loop
                key = id(fn)
                self.state.record_event(
                    "hook_error", frame_index, message=f"{type(exc).__name__}: {exc}"
                )
                if key not in self._hook_errors:
                    self._hook_errors.add(key)
                    warnings.warn(f"frame hook {fn!r} failed: {exc}", RuntimeWarning, stacklevel=2)

    # ------------------------------------------------------------------ results

    def params_bytes(self) -> int:
        """Bytes of the map's parameters (scene network + renderer, e.g. G)."""
        scene_bytes = (
            int(self.scene.param_bytes())
            if hasattr(self.scene, "param_bytes")
            else sum(p.numel() * p.element_size() for p in self.scene.parameters())
        )
        return scene_bytes + sum(p.numel() * p.element_size() for p in self.renderer.parameters())

    def tracked_trajectory(self) -> tuple[list[int], list[float], Tensor]:
        """Frame indices, timestamps and ``(N, 4, 4)`` poses of the frames with a pose.

        Frames the tracker rejected (their recorded pose is only the last good one) are
        left out; :meth:`lost_frames` lists them.
        """
        idx, ts, poses = self.state.trajectory()
        with self.state.lock:
            keep = [k for k, i in enumerate(idx) if self.state.good.get(i, False)]
        return [idx[k] for k in keep], [ts[k] for k in keep], poses[keep]

    def lost_frames(self) -> list[tuple[int, float, str]]:
        """``(frame, time, reason)`` of every processed frame without a pose, in order."""
        with self.state.lock:
            return [
                (i, self.state.timestamps[i], self._lost_reasons.get(i, "tracking failed"))
                for i in sorted(self.state.poses)
                if not self.state.good.get(i, False)
            ]

    def write_trajectory(self, out_dir: str | Path) -> tuple[Path, Path]:
        """Write ``trajectory.txt`` (TUM, frames with a pose) and ``lost.txt`` (frames without).

        Returns:
            The two paths.
        """
        from ffframework.slam.metrics import write_lost, write_tum

        out = Path(out_dir)
        _, ts, poses = self.tracked_trajectory()
        return write_tum(out / "trajectory.txt", ts, poses), write_lost(
            out / "lost.txt", self.lost_frames()
        )

    def ate(self) -> dict[str, Any] | None:
        """ATE of the tracked frames against their ground truth (None without any).

        Frames without a pose (tracking failed or lost) are left out: their recorded
        pose is only the last good one.
        """
        from ffframework.slam.metrics import ate

        idx, _, poses = self.tracked_trajectory()
        if not idx or not any(i in self.gt_poses for i in idx):
            return None
        ref = torch.stack(
            [
                self.gt_poses.get(i, torch.full((4, 4), float("nan"), dtype=torch.float64))
                for i in idx
            ]
        )
        return ate(poses.to(torch.float64), ref)

    def keyframe_depth_error(self, max_keyframes: int = 8, target_rays: int = 1200) -> float:
        """Mean absolute rendered-depth error (m) over up to ``max_keyframes`` keyframes."""
        from ffframework.slam.measure import depth_error

        kfs = self.state.keyframe_list()
        if not kfs:
            return math.nan
        pick = [
            kfs[round(i)]
            for i in torch.linspace(0, len(kfs) - 1, min(max_keyframes, len(kfs))).tolist()
        ]
        scene, renderer, _ = self.state.snapshot_map()
        errs = []
        for kf in pick:
            h, w = kf.hw
            step = max(1, int(math.sqrt(h * w / target_rays)))
            e = depth_error(
                scene,
                renderer,
                kf.intrinsics,
                kf.pose(),
                kf.depth,
                self.state.near,
                self.state.far,
                step,
            )
            if math.isfinite(e):
                errs.append(e)
        return float(sum(errs) / len(errs)) if errs else math.nan

    def metrics(self) -> dict[str, Any]:
        """The run's numbers (``metrics.json``); rates are 1 / mean time per call."""
        c = dict(self.state.counters)
        tt, mt = self.timings["track"], self.timings["map"]
        out: dict[str, Any] = {
            "mode": self.mode,
            "frames": c["frames"],
            "frames_dropped": c["frames_dropped"],
            "keyframes": self.state.num_keyframes,
            "tracking_hz": (len(tt) / sum(tt)) if tt and sum(tt) > 0 else None,
            "mapping_hz": (len(mt) / sum(mt)) if mt and sum(mt) > 0 else None,
            "features_ms": (1000 * sum(self.timings["features"]) / len(self.timings["features"]))
            if self.timings["features"]
            else None,
            "bootstrap_s": sum(self.timings["bootstrap"]) if self.timings["bootstrap"] else None,
            "wall_s": self.wall_s,
            "params_bytes": self.params_bytes(),
            "keyframe_bytes": self.state.keyframe_bytes(),
            "tracking_failures": c["tracking_failures"],
            "mapping_rounds": c["mapping_rounds"],
            "mapping_steps": c["mapping_steps"],
            "mapping_steps_skipped": c["mapping_steps_skipped"],
            "keyframes_evicted": c["keyframes_evicted"],
            "depth_values_invalidated": c["depth_values_invalidated"],
            "depth_values_out_of_range": c.get("depth_values_out_of_range", 0),
            "frames_skipped": c.get("frames_skipped", 0),
            "skipped_frames": list(self.skipped_frames[:1000]),
            "tracked_frames": len(self.tracked_trajectory()[0]),
            "tracking_lost_frames": len(self.lost_frames()),
            "tracking_lost_episodes": c.get("tracking_lost_episodes", 0),
            "relocalisations": c.get("relocalisations", 0),
            "lost_at_end": self.lost,
            "tracking_mostly_lost": len(self.lost_frames()) * 2 > c["frames"],
            "feature_dim": int(self.renderer.feature_dim),
            "classes": list(self.state.class_names),
            "clicks": len(self.state.clicks),
            "last_loss": self.last_loss if math.isfinite(self.last_loss) else None,
            "seed": self.seed,
            "device": str(self.device),
        }
        a = self.ate()
        if a is not None and a.get("n", 0) > 0:
            out["ate_rmse_m"] = a["rmse"]
            out["ate"] = a
            out["ate_frames"] = a["n"]  # tracked frames only: lost frames have no pose
        with self.state.lock:
            out["events"] = list(self.state.events[-200:])
        return out

    # ------------------------------------------------------------------ persistence

    def map_payload(self) -> dict[str, Any]:
        """Everything needed to continue: weights, keyframes, trajectory, clicks, config."""
        from omegaconf import OmegaConf

        from ffframework.slam.persistence import (
            components_payload,
            keyframes_payload,
            strip_secrets,
        )

        idx, ts, poses = self.state.trajectory()
        plain = _plain(self.cfg)
        plain = strip_secrets(plain) if isinstance(plain, Mapping) else {}
        cfg_yaml = OmegaConf.to_yaml(OmegaConf.create(plain))
        components = components_payload(plain, self.option_names)
        with self.state.map_lock:
            scene_sd = {k: v.detach().cpu().clone() for k, v in self.scene.state_dict().items()}
            renderer_sd = {
                k: v.detach().cpu().clone() for k, v in self.renderer.state_dict().items()
            }
        # taken before state.lock: add_click takes the click lock, then state.lock
        pending = self.pending_clicks()
        with self.state.lock:
            return {
                "config": cfg_yaml,
                "components": components,
                "scene": scene_sd,
                "renderer": renderer_sd,
                "feature_dim": int(self.renderer.feature_dim),
                "scene_feature_dim": int(self.renderer.scene_feature_dim),
                "num_classes": int(getattr(self.scene, "num_classes", 0)),
                "class_names": list(self.state.class_names),
                "clicks": [
                    {"frame": c.frame, "u": c.u, "v": c.v, "class": c.cls}
                    for c in self.state.clicks
                ],
                "keyframes": keyframes_payload(self.state),
                "trajectory": {
                    "frames": idx,
                    "timestamps": ts,
                    "poses": poses,
                    "good": [bool(self.state.good[i]) for i in idx],
                },
                "gt_poses": {int(k): v for k, v in self.gt_poses.items()},
                "next_frame": int(self.next_frame),
                "counters": dict(self.state.counters),
                "pending_clicks": [
                    {"frame": f, "u": u, "v": v, "class": c} for f, u, v, c in pending
                ],
                # so that a resumed run reports the same lost.txt and skipped frames
                "lost_reasons": {int(k): str(v) for k, v in self._lost_reasons.items()},
                "skipped_frames": [dict(s) for s in self.skipped_frames],
            }

    def save_map(self, path: str | Path) -> Path:
        """Write the map atomically (:func:`ffframework.slam.persistence.save_map`)."""
        from ffframework.slam.persistence import save_map

        return save_map(path, self.map_payload())

    def load_map(self, path: str | Path) -> dict[str, Any]:
        """Restore a saved map into this system (built from a compatible config) to continue.

        Raises:
            MapFormatError: Incompatible file, or a map whose network does not fit this config.
        """
        from ffframework.slam.persistence import MapFormatError, keyframes_from_payload, load_map

        data = load_map(path)
        if int(data["feature_dim"]) != int(self.renderer.feature_dim) or int(
            data["scene_feature_dim"]
        ) != int(self.renderer.scene_feature_dim):
            raise MapFormatError(
                f"{path}: the map decodes {data['feature_dim']}-dim features from a "
                f"{data['scene_feature_dim']}-dim latent, but this config gives "
                f"{self.renderer.feature_dim} and {self.renderer.scene_feature_dim}; "
                "resume with the "
                f"front-end and renderer settings the map was made with"
            )
        with self.state.map_lock:
            while getattr(self.scene, "num_classes", 0) < int(data["num_classes"]):
                self.scene.add_class()
            try:
                self.scene.load_state_dict(data["scene"])
                self.renderer.load_state_dict(data["renderer"])
            except RuntimeError as exc:
                raise MapFormatError(
                    f"{path}: the saved network does not fit the configured one "
                    "(scene/encoder/renderer "
                    f"settings differ from those the map was made with): {exc}"
                ) from exc
            self.scene.to(self.device)
            self.renderer.to(self.device)
            self.state.map_version += 1
        st = self.state
        with st.lock:
            st.keyframes.clear()
            for kf in keyframes_from_payload(data["keyframes"], self.device):
                st.insert_keyframe(kf)
            traj = data["trajectory"]
            for i, t, p, g in zip(
                traj["frames"], traj["timestamps"], traj["poses"], traj["good"], strict=True
            ):
                st.set_pose(int(i), p, float(t), good=bool(g))
            st.class_names = list(data["class_names"])
            st.clicks = []
            for c in data["clicks"]:
                st.add_click(int(c["frame"]), float(c["u"]), float(c["v"]), str(c["class"]))
            st.counters.update({k: int(v) for k, v in data["counters"].items()})
        self.gt_poses.update({int(k): v for k, v in data.get("gt_poses", {}).items()})
        self.next_frame = int(data["next_frame"])
        self._lost_reasons = {int(k): str(v) for k, v in data.get("lost_reasons", {}).items()}
        self.skipped_frames = [dict(s) for s in data.get("skipped_frames", [])]
        with self._click_lock:
            self._pending_clicks = [
                (int(c["frame"]), float(c["u"]), float(c["v"]), str(c["class"]))
                for c in data.get("pending_clicks", [])
            ]
        self.mapper.optimizer = None  # rebuilt on the next step
        return data


def _check_pixel(frame: int, u: float, v: float, hw: tuple[int, int], depth: Tensor | None) -> None:
    h, w = hw
    if not (math.isfinite(float(u)) and math.isfinite(float(v))):
        raise ValueError(f"click on frame {frame}: coordinates must be finite, got ({u}, {v})")
    if not (0 <= u < w and 0 <= v < h):
        raise ValueError(f"click on frame {frame}: pixel ({u}, {v}) lies outside the {w}x{h} image")
    if depth is not None and float(depth[int(v), int(u)]) <= 0:
        warnings.warn(
            f"click on frame {frame} at ({u}, {v}) has no valid depth; its ray is still supervised",
            RuntimeWarning,
            stacklevel=3,
        )
