"""The online loops that feed frames to an :class:`~ffframework.slam.system.OnlineSystem`.

``lockstep``: every frame is tracked, keyframed and mapped with fixed iteration
counts, one after the other; deterministic for a seed (tests, evaluation).

``realtime``: frames arrive at the sensor rate (dataset time stamps, or a configured
``fps``) whatever the system does, as on a robot. Three threads:

* a *sensor* thread loads each frame when it arrives into a one-frame slot; a frame
  still unconsumed when the next one arrives is replaced and counted as dropped (so
  are frames the loader itself could not keep up with);
* the *tracking* thread (the caller's) always takes the newest frame, tracks it,
  decides whether it becomes a keyframe and hands it to the mapper;
* the *mapping* thread runs mapping rounds back to back on the newest tracked frame
  and the keyframes (computing feature maps as it goes, at the mapping rate, like the
  paper's front-end).

torch's intra-op thread pool is per thread (OpenMP), so the cores are split by
``torch.set_num_threads`` inside each worker (``tracking_threads``,
``mapping_threads``). The first frame is bootstrapped before the clock starts.

Both loops load frames through :func:`load_frame`: a frame the dataset cannot use
(:class:`~ffframework.datasets.base.BadFrameError`: an image that does not decode
completely, no valid depth) is skipped with a warning naming the file and counted
(``frames_skipped``), unless the dataset's ``on_bad_frame`` is ``error``. While the
system is lost (:attr:`OnlineSystem.lost`) the mapping thread idles.
"""

from __future__ import annotations

import bisect
import math
import threading
import time
from collections.abc import Callable, Sequence
from typing import Any

import torch

from ffframework.interfaces import Frame

__all__ = [
    "run_lockstep",
    "run_realtime",
    "bootstrap_first",
    "ProgressBar",
    "LatestSlot",
    "load_frame",
]


class ProgressBar:
    """A rich progress bar with frames, tracking and mapping rates and the loss (or nothing)."""

    def __init__(self, total: int, enabled: bool = True, description: str = "ffusion run") -> None:
        self.enabled = enabled and total > 0
        self._progress = None
        self._task = None
        self.total = total
        self.description = description

    def __enter__(self) -> ProgressBar:
        if self.enabled:
            from rich.progress import (
                BarColumn,
                MofNCompleteColumn,
                Progress,
                TextColumn,
                TimeElapsedColumn,
            )

            self._progress = Progress(
                TextColumn("[bold]{task.description}"),
                BarColumn(),
                MofNCompleteColumn(),
                TextColumn("track {task.fields[track]} Hz  map {task.fields[map]} Hz"),
                TextColumn(
                    "kf {task.fields[kf]}  drop {task.fields[drop]}  loss {task.fields[loss]}"
                ),
                TimeElapsedColumn(),
                transient=False,
            )
            self._progress.__enter__()
            self._task = self._progress.add_task(
                self.description, total=self.total, track="-", map="-", kf=0, drop=0, loss="-"
            )
        return self

    def update(self, completed: int, system: Any) -> None:
        """Show ``completed`` frames and the system's current rates."""
        if self._progress is None:
            return
        tt, mt = system.timings["track"][-20:], system.timings["map"][-5:]
        c = system.state.counters
        self._progress.update(
            self._task,
            completed=completed,
            track=f"{len(tt) / sum(tt):.1f}" if tt and sum(tt) > 0 else "-",
            map=f"{len(mt) / sum(mt):.2f}" if mt and sum(mt) > 0 else "-",
            kf=system.state.num_keyframes,
            drop=c["frames_dropped"],
            loss=f"{system.last_loss:.4f}" if math.isfinite(system.last_loss) else "-",
        )

    def __exit__(self, *exc: Any) -> None:
        if self._progress is not None:
            self._progress.__exit__(*exc)


def load_frame(system: Any, dataset: Sequence[Frame], index: int) -> Frame | None:
    """``dataset[index]``, or None when it is a bad frame and the policy is to skip it.

    Raises:
        BadFrameError: The frame is bad and ``dataset.on_bad_frame`` is ``error``.
    """
    from ffframework.datasets.base import BadFrameError

    try:
        return dataset[index]
    except BadFrameError as exc:
        if getattr(dataset, "on_bad_frame", "skip") == "error":
            raise
        system.skip_frame(index, str(exc), exc.path)
        return None


def _range(dataset: Sequence[Frame], start: int, stop: int | None) -> tuple[int, int]:
    n = len(dataset)
    stop = n if stop is None else min(int(stop), n)
    start = max(int(start), 0)
    return start, stop


#: Called before frame ``i`` is loaded (clicks due, snapshots of the map ...).
BeforeFrame = Callable[[int], None]
#: Called after frame ``i`` with the ``items`` of :meth:`OnlineSystem.process_frame`
#: (None for a skipped frame).
AfterFrame = Callable[[int, "dict[str, Any] | None"], None]


def run_lockstep(
    system: Any,
    dataset: Sequence[Frame],
    start: int = 0,
    stop: int | None = None,
    progress: bool = True,
    *,
    description: str = "ffusion run (lockstep)",
    before_frame: BeforeFrame | None = None,
    after_frame: AfterFrame | None = None,
) -> None:
    """Process frames ``start .. stop-1`` one by one (see module doc).

    Args:
        system: The online system.
        dataset: Frame source.
        start: First frame.
        stop: One past the last frame (None: all).
        progress: Show the progress bar.
        description: What the progress bar says is running.
        before_frame: Called with each frame's position before it is loaded (e.g. to
            give the clicks a user makes at that point of the run).
        after_frame: Called with the position and the processed frame's items.
    """
    start, stop = _range(dataset, start, stop)
    system.mode = "lockstep"
    t0 = time.perf_counter()
    with ProgressBar(stop - start, progress, description) as bar:
        for n, i in enumerate(range(start, stop), 1):
            if before_frame is not None:
                before_frame(i)
            frame = load_frame(system, dataset, i)
            items = system.process_frame(frame) if frame is not None else None
            if after_frame is not None:
                after_frame(i, items)
            bar.update(n, system)
    system.wall_s += time.perf_counter() - t0


class LatestSlot:
    """A one-item mailbox: ``put`` replaces what is there (reporting it), ``take`` waits."""

    def __init__(self) -> None:
        self._cond = threading.Condition()
        self._item: Any = None
        self._closed = False

    def put(self, item: Any) -> bool:
        """Store ``item``; True when an unconsumed item was replaced (dropped)."""
        with self._cond:
            dropped = self._item is not None
            self._item = item
            self._cond.notify_all()
            return dropped

    def take(self, timeout: float | None = None) -> Any:
        """The item (waiting for one), or None once closed and empty (or on timeout)."""
        with self._cond:
            end = None if timeout is None else time.monotonic() + timeout
            while self._item is None and not self._closed:
                remaining = None if end is None else end - time.monotonic()
                if remaining is not None and remaining <= 0:
                    return None
                self._cond.wait(remaining)
            item, self._item = self._item, None
            return item

    def take_nowait(self) -> Any:
        """The item or None, without waiting."""
        with self._cond:
            item, self._item = self._item, None
            return item

    def close(self) -> None:
        """No more items: wake every waiter."""
        with self._cond:
            self._closed = True
            self._cond.notify_all()

    @property
    def closed(self) -> bool:
        """True after :meth:`close`."""
        with self._cond:
            return self._closed


def frame_times(dataset: Any, fps: float | None) -> list[float]:
    """Arrival times of all frames: ``index / fps`` when ``fps`` is set, else the dataset's stamps.

    Raises:
        ValueError: The stamps are not non-decreasing, or all equal (set ``fps``).
    """
    n = len(dataset)
    if fps is not None:
        if not fps > 0:
            raise ValueError(f"realtime: fps must be positive, got {fps}")
        return [i / float(fps) for i in range(n)]
    ts = [float(t) for t in dataset.timestamps()]
    if len(ts) != n:
        raise ValueError(f"realtime: dataset gives {len(ts)} time stamps for {n} frames")
    if any(b < a for a, b in zip(ts, ts[1:], strict=False)):
        raise ValueError(
            "realtime: dataset time stamps decrease; set realtime.fps to replay at a fixed rate"
        )
    if n > 1 and ts[-1] == ts[0]:
        raise ValueError("realtime: dataset time stamps are all equal; set realtime.fps")
    return ts


def bootstrap_first(system: Any, dataset: Sequence[Frame], start: int, stop: int) -> int:
    """Start the map on the first usable frame of ``start .. stop-1`` (before any clock runs).

    Returns:
        The position after the bootstrapped frame (``stop`` when no frame could start it).
    """
    first = start
    while system.state.num_keyframes == 0 and first < stop:
        frame = load_frame(system, dataset, first)
        first += 1
        if frame is None:
            continue
        frame = system.prepare(frame)
        if system.can_bootstrap(frame):
            tr = system.bootstrap(frame)
            system.emit(frame.index, system.frame_items(frame, tr, True, {}))
    return first


class _Realtime:
    """The three threads of one realtime replay (module doc) and what they share."""

    def __init__(
        self, system: Any, dataset: Sequence[Frame], first: int, arrivals: list[float]
    ) -> None:
        self.system, self.dataset, self.first, self.arrivals = system, dataset, first, arrivals
        self.slot, self.inbox = LatestSlot(), LatestSlot()
        self.stop_event = threading.Event()
        self.tracking_done = threading.Event()
        self.errors: list[BaseException] = []
        self.clock0 = time.perf_counter()

    def sensor(self) -> None:
        """Load each frame when it arrives into the one-frame slot; count what is dropped."""
        st, arrivals = self.system.state, self.arrivals
        try:
            k = 0  # position in arrivals
            while k < len(arrivals) and not self.stop_event.is_set():
                now = time.perf_counter() - self.clock0
                newest = bisect.bisect_right(arrivals, now) - 1
                if newest < k:
                    self.stop_event.wait(min(arrivals[k] - now, 0.05))
                    continue
                if newest > k:  # the loader itself fell behind: those frames never reached us
                    st.count("frames_dropped", newest - k)
                    k = newest
                item = load_frame(self.system, self.dataset, self.first + k)
                if item is not None and self.slot.put(item):
                    st.count("frames_dropped")
                k += 1
        except BaseException as exc:  # noqa: BLE001 - re-raised by the caller
            self.errors.append(exc)
        finally:
            self.slot.close()

    def mapping(self, threads: int) -> None:
        """Mapping rounds back to back on the newest tracked frame, until tracking is done."""
        system = self.system
        torch.set_num_threads(max(1, int(threads)))
        try:
            while not self.stop_event.is_set():
                item = self.inbox.take_nowait()
                if item is None and self.tracking_done.is_set():
                    system.fill_keyframe_features()
                    break
                if system.lost:  # no mapping on unknown poses
                    self.stop_event.wait(0.02)
                    continue
                current = system.current_window_frame(*item) if item is not None else None
                system.map_round(current)
        except BaseException as exc:  # noqa: BLE001
            self.errors.append(exc)
            self.stop_event.set()

    def tracking(self, bar: ProgressBar, start: int, stop: int) -> None:
        """Track the newest frame, keyframe it or hand it to the mapper (the caller's thread)."""
        system = self.system
        while not self.stop_event.is_set():
            frame = self.slot.take(timeout=0.5)
            if frame is None:
                if self.slot.closed:
                    break
                continue
            frame = system.prepare(frame)
            tr, added = system.track(frame)
            if not tr.diverged and not added:
                self.inbox.put((frame, tr.pose))
            system.emit(frame.index, system.frame_items(frame, tr, added, {}))
            bar.update(frame.index - start + 1, system)
        bar.update(stop - start, system)


def run_realtime(
    system: Any,
    dataset: Sequence[Frame],
    *,
    fps: float | None = None,
    speed: float = 1.0,
    tracking_threads: int = 1,
    mapping_threads: int = 1,
    start: int = 0,
    stop: int | None = None,
    progress: bool = True,
) -> None:
    """Replay frames ``start .. stop-1`` at sensor rate with concurrent tracking and mapping.

    Args:
        system: The online system.
        dataset: Frame source (``timestamps()`` unless ``fps`` is given).
        fps: Replay rate; None uses the dataset's time stamps.
        speed: Time-stamp speed-up factor (2 = twice as fast as recorded).
        tracking_threads: torch threads of the tracking thread.
        mapping_threads: torch threads of the mapping thread.
        start: First frame.
        stop: One past the last frame (None: all).
        progress: Show the progress bar.
    """
    if not speed > 0:
        raise ValueError(f"realtime: speed must be positive, got {speed}")
    start, stop = _range(dataset, start, stop)
    if stop <= start:
        return
    times = frame_times(dataset, fps)
    system.mode = "realtime"
    t_wall0 = time.perf_counter()
    first = bootstrap_first(system, dataset, start, stop)
    if first >= stop:
        system.wall_s += time.perf_counter() - t_wall0
        return
    t_base = times[first - 1] if first > start else times[first]
    run = _Realtime(
        system, dataset, first, [(times[i] - t_base) / speed for i in range(first, stop)]
    )
    threads_before = torch.get_num_threads()
    sensor_t = threading.Thread(target=run.sensor, name="ffusion-sensor", daemon=True)
    mapper_t = threading.Thread(
        target=run.mapping, args=(mapping_threads,), name="ffusion-mapping", daemon=True
    )
    sensor_t.start()
    mapper_t.start()
    torch.set_num_threads(max(1, int(tracking_threads)))
    try:
        with ProgressBar(stop - start, progress, "ffusion run (realtime)") as bar:
            run.tracking(bar, start, stop)
    except BaseException:
        run.stop_event.set()
        raise
    finally:
        run.tracking_done.set()
        mapper_t.join()
        run.stop_event.set()
        sensor_t.join()
        torch.set_num_threads(threads_before)
        system.wall_s += time.perf_counter() - t_wall0
    if run.errors:
        raise run.errors[0]
