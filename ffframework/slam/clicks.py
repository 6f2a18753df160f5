"""The click queue of a run: clicks waiting for their frame, the class limit, undo.

A click names a pixel of a frame and a class. A click on a frame that has not arrived
yet waits in the :class:`ClickQueue` until the frame arrives (the system then makes
that frame a keyframe and records the click), or is dropped with a warning when the
frame turns out unusable. The queue also refuses class names that would overflow the
scene's semantic head (:class:`ClassLimitError`) before anything is recorded.

The queue's :attr:`ClickQueue.lock` serialises clicks from other threads (the web UI)
with the SLAM loop; the recorded clicks themselves live in the
:class:`~ffframework.slam.state.SlamState`.
"""

from __future__ import annotations

import threading
import warnings
from collections.abc import Iterable
from typing import Any

from ffframework.interfaces import SceneNetwork
from ffframework.slam.state import ClickRecord, SlamState

__all__ = ["ClassLimitError", "ClickQueue", "PendingClick"]

#: ``(frame, u, v, class)`` of a click waiting for its frame.
PendingClick = tuple[int, float, float, str]


class ClassLimitError(ValueError):
    """A click names more classes than the scene's semantic head can hold."""


class ClickQueue:
    """Clicks waiting for frames still to come, and the class limit of the scene.

    Args:
        state: The SLAM state holding the recorded clicks and class names.
        scene: The scene network; its ``max_classes`` (None: unbounded) bounds the class count.
    """

    def __init__(self, state: SlamState, scene: SceneNetwork) -> None:
        self.state = state
        self.scene = scene
        #: Held while a click is checked and recorded or queued (not re-entrant).
        self.lock = threading.Lock()
        self._pending: list[PendingClick] = []

    # ------------------------------------------------------------------ queue

    def pending(self) -> list[PendingClick]:
        """Clicks ``(frame, u, v, class)`` waiting for frames still to come; thread-safe."""
        with self.lock:
            return list(self._pending)

    def replace(self, clicks: Iterable[PendingClick]) -> None:
        """Replace the queue (a resumed run's queue); thread-safe."""
        with self.lock:
            self._pending = [(int(f), float(u), float(v), str(c)) for f, u, v, c in clicks]

    def defer(self, frame: int, u: float, v: float, cls: str) -> None:
        """Queue a click for a frame still to come; the caller holds :attr:`lock`."""
        self._pending.append((int(frame), float(u), float(v), cls))

    def take(self, frame_index: int) -> list[PendingClick]:
        """Remove and return the queued clicks of frame ``frame_index``; thread-safe."""
        with self.lock:
            mine = [c for c in self._pending if c[0] == frame_index]
            self._pending = [c for c in self._pending if c[0] != frame_index]
            return mine

    def has(self, frame_index: int) -> bool:
        """True when a click waits for frame ``frame_index``; thread-safe."""
        with self.lock:
            return any(c[0] == frame_index for c in self._pending)

    def reject(self, frame_index: int, why: str) -> None:
        """Drop the queued clicks of a frame that cannot take them, warning and recording why.

        Args:
            frame_index: The frame whose clicks are dropped.
            why: Completes "the frame ...", e.g. ``"was skipped (it could not be used)"``.
        """
        for f, _, _, cls in self.take(frame_index):
            msg = f"click {cls!r} on frame {f} dropped: the frame {why}"
            warnings.warn(msg, RuntimeWarning, stacklevel=3)
            self.state.record_event("click_rejected", f, message=msg)

    def undo(self) -> ClickRecord:
        """Remove the newest click (a still-pending one first); thread-safe.

        Returns:
            The removed click (``class_id`` -1 for a click that was still pending).

        Raises:
            IndexError: There is no click.
        """
        with self.lock:
            if self._pending:
                f, u, v, cls = self._pending.pop()
                return ClickRecord(f, u, v, cls, -1)
            return self.state.remove_last_click()

    # ------------------------------------------------------------------ class limit

    def capacity(self) -> int | None:
        """Classes the scene's semantic head can hold (``scene.max_classes``), or None."""
        limit = self.scene.max_classes
        return None if limit is None else int(limit)

    def check_class_limit(self, names: Any, source: str, *, pending: bool = True) -> None:
        """Refuse class names that would overflow the semantic head (before anything runs).

        Does not take :attr:`lock` (a click holds it while it checks).

        Args:
            names: Class names about to be clicked, in order.
            source: What the names come from (for the message), e.g. a click file.
            pending: Also count the classes of clicks still waiting for their frame.

        Raises:
            ClassLimitError: The known classes plus the new ones exceed ``scene.max_classes``.
        """
        limit = self.capacity()
        if limit is None:
            return
        known = list(self.state.class_names)
        if pending:
            known += [c for _, _, _, c in self._pending if c not in known]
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
