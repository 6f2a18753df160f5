"""What the web UI needs from a running system (or a saved map): the ``LiveSession`` interface.

The server (:mod:`ffframework.ui.server`) only talks to this interface, so the
same page drives a live ``ffusion run ... ui=web`` and an offline
``ffusion label map=PATH ui=web``. Clicks go through :meth:`LiveSession.add_click`,
which implementations route to the same API as scripted clicks.
"""

from __future__ import annotations

import abc
from dataclasses import dataclass, field
from typing import Any

from ffframework.datasets.clicks import check_pixel, class_name_problem


class SessionError(ValueError):
    """A request the session refuses (unknown keyframe, pixel out of range, ...).

    Attributes:
        status: HTTP status the server answers with (4xx).
    """

    def __init__(self, message: str, status: int = 400) -> None:
        super().__init__(message)
        self.status = status


@dataclass
class SessionState:
    """A small snapshot pushed to the page a few times a second.

    Attributes:
        frame: Index of the newest processed frame (-1 before the first).
        frames_total: Frames in the sequence, or None when unknown (live sensor).
        tracking_hz: Current tracking rate.
        mapping_hz: Current mapping rate.
        classes: Class names in id order.
        colours: ``[r, g, b]`` (0-255) per class, same order.
        keyframes: Ids of the keyframes that can be clicked on.
        clicks: The clicks so far, as ``{frame, u, v, class}`` dicts.
        version: Increases whenever the images or labels change.
        running: False once the run has finished (always False for a saved map).
        messages: Recent warnings for the user (e.g. a click on invalid depth).
        training: True while clicks are still being trained into a saved map's
            semantic head (their classes are listed, the overlay follows when done).
        source: ``"run"`` for a live run, ``"map"`` for a saved map.
        text: The phrases of the current text query (their classes follow the clicked ones).
    """

    frame: int = -1
    frames_total: int | None = None
    tracking_hz: float = 0.0
    mapping_hz: float = 0.0
    classes: list[str] = field(default_factory=list)
    colours: list[list[int]] = field(default_factory=list)
    keyframes: list[int] = field(default_factory=list)
    clicks: list[dict[str, Any]] = field(default_factory=list)
    version: int = 0
    running: bool = True
    messages: list[str] = field(default_factory=list)
    training: bool = False
    source: str = "run"
    text: list[str] = field(default_factory=list)


class LiveSession(abc.ABC):
    """The running system as the web UI sees it. Implementations must be thread-safe."""

    @abc.abstractmethod
    def state(self) -> SessionState:
        """The current snapshot."""

    @abc.abstractmethod
    def image_png(self, which: str, keyframe: int | None = None) -> bytes:
        """A PNG of the newest frame (``keyframe=None``) or of a keyframe.

        Args:
            which: ``"rgb"`` for the colour image or ``"overlay"`` for the
                segmentation overlay.
            keyframe: Keyframe id, or None for the newest frame.

        Raises:
            SessionError: Unknown keyframe (404), or no frame yet (404).
        """

    @abc.abstractmethod
    def image_size(self, keyframe: int) -> tuple[int, int]:
        """``(width, height)`` of a keyframe's image, for validating clicks.

        Raises:
            SessionError: Unknown keyframe (404).
        """

    @abc.abstractmethod
    def add_click(self, keyframe: int, u: float, v: float, cls: str) -> dict[str, Any]:
        """Add a click on keyframe ``keyframe`` at pixel ``(u, v)`` with class ``cls``.

        Returns:
            The click as stored (``{frame, u, v, class}``).

        Raises:
            SessionError: The click is refused (nothing changes).
        """

    @abc.abstractmethod
    def undo_click(self) -> dict[str, Any]:
        """Remove the newest click; returns it.

        Raises:
            SessionError: There is no click to undo (409).
        """

    @abc.abstractmethod
    def segmentation_counts(self, keyframe: int | None = None) -> dict[str, int]:
        """Pixels per class name in the current segmentation of a keyframe or the newest frame.

        Raises:
            SessionError: Unknown keyframe (404), or no frame yet (404).
        """

    def set_text_query(self, text: str, threshold: float | None = None) -> dict[str, Any]:
        """Query the map by comma-separated phrases (a map fused with ``frontend=clip``).

        Returns:
            ``{"phrases": [...], "threshold": t}``.

        Raises:
            SessionError: This session cannot answer text queries (the default), or bad text.
        """
        raise SessionError(
            "text queries work on a saved map fused with frontend=clip: "
            "ffusion label map=MAP ui=web",
            status=400,
        )

    @abc.abstractmethod
    def save_map(self) -> str:
        """Save the map (atomically); returns the path."""

    @abc.abstractmethod
    def export_mesh(self) -> str:
        """Export the labelled mesh; returns the path."""


def validate_click(session: LiveSession, keyframe: int, u: float, v: float, cls: str) -> str:
    """Common checks of a click before it reaches a session; returns the stripped class name.

    Raises:
        SessionError: Empty class name, one with control characters or longer than 64
            characters (400), unknown keyframe (404), non-finite coordinates or pixel
            outside the image (400).
    """
    problem = class_name_problem(cls)
    if problem is not None:
        raise SessionError(problem)
    name = cls.strip()
    if check_pixel(u, v) is not None:  # before the size: a bad pixel is a 400, not a 404
        raise SessionError(f"pixel coordinates must be finite numbers, got ({u}, {v})")
    width, height = session.image_size(keyframe)
    if check_pixel(u, v, (height, width)) is not None:
        raise SessionError(
            f"pixel ({u:g}, {v:g}) is outside keyframe {keyframe}'s {width}x{height} image"
        )
    return name
