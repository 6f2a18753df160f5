"""Keyframe policies: which frames join the keyframe set, revisits and evictions.

A policy decides when a frame joins the keyframe set, which keyframes the mapper
revisits, and which are evicted beyond the caps.

``imap`` follows iMAP (Sec. 3.4) and the paper (Sec. III-A): a frame becomes a
keyframe when the fraction of its pixels whose normalised depth error
``|D - D^| / D`` is under 0.1 falls below 0.65, i.e. the map does not explain it
yet. ``max_interval`` (our addition; 0 = the paper's rule alone) also adds a frame
when that many frames passed without a keyframe: a CPU-sized map extrapolates
smoothly (a table plane explains most of a new view to within 10%), so on the
default 80-frame orbit the rule alone kept a single keyframe and mapping never
revisited the views it had passed. ``every_n`` adds one every ``n`` frames. Both
choose the mapping window by iMAP's loss-guided keyframe sampling: the newest
keyframe always, the others drawn without replacement with probability proportional
to their latest mapping loss.
"""

from __future__ import annotations

import math

import torch
from torch import Tensor

from ffframework.interfaces import Frame, KeyframePolicy, TrackResult
from ffframework.renderers.pixels import pixel_centres, render_pixels, sample_valid_pixels
from ffframework.slam.specs import ImapKeyframeConfig
from ffframework.slam.state import SlamState

#: The defaults of :class:`ImapKeyframePolicy`: its config's (``keyframe=imap``).
_IMAP = ImapKeyframeConfig()

__all__ = [
    "CappedKeyframePolicy",
    "ImapKeyframePolicy",
    "EveryNKeyframePolicy",
    "good_fraction",
]

_SELECTIONS = ("loss", "uniform", "recent")


def good_fraction(
    state: SlamState,
    frame: Frame,
    pose: Tensor,
    n: int,
    threshold: float,
    generator: torch.Generator | None = None,
) -> float:
    """Fraction of ``n`` random valid pixels whose normalised depth error is under ``threshold``.

    iMAP's keyframe statistic (Sec. 3.4), for a tracker that did not compute it
    (:attr:`TrackResult.good_fraction` is None).

    Renders on a frozen snapshot of the map (safe while the mapper runs), in eval mode
    and without a depth hint: the statistic measures what the map alone predicts.
    """
    from ffframework.renderers.losses import normalised_depth_error

    scene, renderer, _ = state.snapshot_map()
    renderer.eval()
    scene.eval()
    depth = frame.depth.to(state.device)
    rows, cols = sample_valid_pixels(depth, n, generator)
    if rows.numel() == 0:
        return 0.0
    d = depth[rows, cols]
    with torch.no_grad():
        out = render_pixels(
            scene,
            renderer,
            frame.intrinsics,
            pose.to(state.device),
            pixel_centres(rows, cols),
            state.near,
            state.far,
        )
        err = normalised_depth_error(out, d)
    return float((err < threshold).float().mean())


class CappedKeyframePolicy(KeyframePolicy):
    """Shared window selection and eviction of the built-in policies.

    Args:
        max_keyframes: Cap on the number of keyframes.
        max_memory_mb: Cap on the memory of keyframe images and feature maps.
        selection: ``loss`` (iMAP), ``uniform`` or ``recent``.
    """

    def __init__(
        self, max_keyframes: int = 100, max_memory_mb: float = 1024.0, selection: str = "loss"
    ):
        if max_keyframes < 2:
            raise ValueError(
                f"keyframe policy: max_keyframes must be at least 2, got {max_keyframes}"
            )
        if not max_memory_mb > 0:
            raise ValueError(
                f"keyframe policy: max_memory_mb must be positive, got {max_memory_mb}"
            )
        if selection not in _SELECTIONS:
            raise ValueError(
                f"keyframe policy: selection must be one of {_SELECTIONS}, got {selection!r}"
            )
        self.max_keyframes = int(max_keyframes)
        self.max_memory_bytes = float(max_memory_mb) * 2**20
        self.selection = selection

    def select(self, state: SlamState, n: int) -> list[int]:
        """The newest keyframe plus up to ``n - 1`` others (see module doc)."""
        kfs = state.keyframe_list()
        if not kfs or n <= 0:
            return []
        newest, rest = kfs[-1], kfs[:-1]
        m = min(n - 1, len(rest))
        chosen = [newest.id]
        if m <= 0:
            return chosen
        if self.selection == "recent":
            return chosen + [k.id for k in rest[-m:]]
        gen = state.generator("keyframes", "cpu")
        if self.selection == "uniform":
            weights = torch.ones(len(rest))
        else:
            weights = _loss_weights([k.loss for k in rest])
        pick = torch.multinomial(weights, m, replacement=False, generator=gen)
        return chosen + [rest[int(i)].id for i in pick]

    def to_evict(self, state: SlamState) -> list[int]:
        """Keyframes to drop so that both caps hold.

        Never the first (fixed, it anchors the map) or the newest keyframe, nor one that
        carries clicks; among the others the lowest-loss one (best explained by the map)
        goes first.
        """
        kfs = state.keyframe_list()
        clicked = {c.frame for c in getattr(state, "clicks", [])}
        total = sum(k.nbytes for k in kfs)
        out: list[int] = []
        candidates = sorted(
            (k for k in kfs[1:-1] if k.frame_index not in clicked), key=lambda k: (k.loss, k.id)
        )
        count = len(kfs)
        for k in candidates:
            if count <= self.max_keyframes and total <= self.max_memory_bytes:
                break
            out.append(k.id)
            count -= 1
            total -= k.nbytes
        return out

    def _can_add(self, frame: Frame, track_result: TrackResult, state: SlamState) -> bool | None:
        """Common checks: True (first frame), False (diverged), None (policy decides)."""
        if track_result.diverged:
            return False
        if state.num_keyframes == 0:
            return True
        return None


class ImapKeyframePolicy(CappedKeyframePolicy):
    """iMAP's information-gain keyframe rule (see module doc).

    The defaults are :class:`~ffframework.slam.specs.ImapKeyframeConfig`'s.

    Args:
        depth_threshold: Normalised depth error under which a pixel is well explained.
        min_good_fraction: Add a keyframe when the well-explained fraction is below this.
        n_pixels: Pixels rendered when the tracker did not provide the statistic.
        min_interval: Minimum frame-index distance to the newest keyframe.
        max_keyframes: See :class:`CappedKeyframePolicy`.
        max_memory_mb: See :class:`CappedKeyframePolicy`.
        selection: See :class:`CappedKeyframePolicy`.
        max_interval: Also add a (well-tracked) frame this many frames after the newest
            keyframe, however well the map explains it (0 = off, the paper's rule alone).
    """

    def __init__(
        self,
        depth_threshold: float = _IMAP.depth_threshold,
        min_good_fraction: float = _IMAP.min_good_fraction,
        n_pixels: int = _IMAP.n_pixels,
        min_interval: int = _IMAP.min_interval,
        max_keyframes: int = _IMAP.max_keyframes,
        max_memory_mb: float = _IMAP.max_memory_mb,
        selection: str = _IMAP.selection,
        max_interval: int = _IMAP.max_interval,
    ) -> None:
        super().__init__(max_keyframes, max_memory_mb, selection)
        if not 0 < depth_threshold:
            raise ValueError(
                f"imap keyframes: depth_threshold must be positive, got {depth_threshold}"
            )
        if not 0 <= min_good_fraction <= 1:
            raise ValueError(
                f"imap keyframes: min_good_fraction must be in [0, 1], got {min_good_fraction}"
            )
        self.depth_threshold = float(depth_threshold)
        self.min_good_fraction = float(min_good_fraction)
        self.n_pixels = int(n_pixels)
        self.min_interval = int(min_interval)
        if int(max_interval) < 0:
            raise ValueError(f"imap keyframes: max_interval must be >= 0, got {max_interval}")
        self.max_interval = int(max_interval)

    def should_add(self, frame: Frame, track_result: TrackResult, state: SlamState) -> bool:
        """True when too few pixels are explained by the map (and the frame tracked well)."""
        decided = self._can_add(frame, track_result, state)
        if decided is not None:
            return decided
        newest = state.latest_keyframe()
        if newest is not None and frame.index - newest.frame_index < self.min_interval:
            return False
        if (
            self.max_interval > 0
            and newest is not None
            and frame.index - newest.frame_index >= self.max_interval
        ):
            return True
        good = track_result.good_fraction
        if good is None:
            good = good_fraction(
                state,
                frame,
                track_result.pose,
                self.n_pixels,
                self.depth_threshold,
                state.generator("keyframes"),
            )
        return good < self.min_good_fraction


class EveryNKeyframePolicy(CappedKeyframePolicy):
    """A keyframe every ``n`` frames.

    Args:
        n: Frame-index distance between keyframes.
        max_keyframes: See :class:`CappedKeyframePolicy`.
        max_memory_mb: See :class:`CappedKeyframePolicy`.
        selection: See :class:`CappedKeyframePolicy`.
    """

    def __init__(
        self,
        n: int = 10,
        max_keyframes: int = 100,
        max_memory_mb: float = 1024.0,
        selection: str = "loss",
    ) -> None:
        super().__init__(max_keyframes, max_memory_mb, selection)
        if n < 1:
            raise ValueError(f"every_n keyframes: n must be at least 1, got {n}")
        self.n = int(n)

    def should_add(self, frame: Frame, track_result: TrackResult, state: SlamState) -> bool:
        """True every ``n`` frames after the newest keyframe."""
        decided = self._can_add(frame, track_result, state)
        if decided is not None:
            return decided
        newest = state.latest_keyframe()
        return newest is None or frame.index - newest.frame_index >= self.n


def _loss_weights(losses: list[float]) -> torch.Tensor:
    """Selection weights from keyframe losses.

    Never-visited keyframes (``inf``) each get twice the total finite weight, so they are
    visited soon; non-finite or non-positive losses get a small floor.
    """
    finite = [x for x in losses if math.isfinite(x) and x > 0]
    top = max(finite) if finite else 1.0
    floor = 1e-3 * top
    unvisited = 2 * max(sum(finite), top)
    w = [
        unvisited if x == math.inf else (x if math.isfinite(x) and x > 0 else floor) for x in losses
    ]
    return torch.tensor(w, dtype=torch.float64).clamp_min(floor)
