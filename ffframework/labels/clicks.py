"""Checking clicks against the frames they name, and scheduling them during a run.

A click is :class:`ffframework.datasets.clicks.Click` ``(frame, u, v, cls)``:
``frame`` is the frame's position in the dataset as configured (``Frame.index``),
``(u, v)`` a pixel position (column, row; pixel centres at ``+0.5``, so the image
spans ``[0, W) x [0, H)``). Problems are classified so that a bad click never
crashes a run:

* **errors** (the click cannot be used): non-finite or out-of-image coordinates,
  a frame the dataset does not have, an empty class name or one holding control
  characters (any other Unicode name is fine). With ``strict=True`` they
  raise :class:`ClickError`; otherwise the click is dropped with a warning.
* **warnings** (the click is used): no valid depth at the clicked pixel. The click's
  ray is still rendered through the field's own density, so it still teaches the
  class, but the user probably missed the object (e.g. clicked a black or glossy
  surface, or a depth hole).

A schedule says when each click is *given* to the system, "as if a user clicked
during the run": by default when the clicked frame arrives; ``at=N`` gives every
click at frame ``N`` (``N`` may be later than the clicked frame: the click names a
keyframe seen earlier).
"""

from __future__ import annotations

import warnings
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field

from ffframework.datasets.clicks import NO_DEPTH, OUTSIDE, Click, check_pixel, class_name_problem

__all__ = [
    "ClickError",
    "ClickProblem",
    "ClickWarning",
    "check_click",
    "validate_clicks",
    "validate_against_dataset",
    "ClickSchedule",
]


class ClickError(ValueError):
    """A click that cannot be used (raised only in strict mode)."""


class ClickWarning(UserWarning):
    """A click that is dropped (non-strict) or used with a caveat."""


@dataclass(frozen=True)
class ClickProblem:
    """What is wrong with one click.

    Attributes:
        click: The click.
        level: ``"error"`` (cannot be used) or ``"warning"`` (used with a caveat).
        message: A sentence naming the click and the problem.
    """

    click: Click
    level: str
    message: str


def _describe(c: Click) -> str:
    return f"click {c.cls!r} at (u={c.u}, v={c.v}) on frame {c.frame}"


def check_click(
    click: Click,
    *,
    num_frames: int | None = None,
    image_hw: tuple[int, int] | None = None,
    depth: object | None = None,
) -> list[ClickProblem]:
    """Problems of one click.

    Args:
        click: The click.
        num_frames: Frames in the dataset (``frame`` must be in ``[0, num_frames)``).
        image_hw: ``(H, W)`` of the clicked frame.
        depth: ``(H, W)`` depth of the clicked frame (tensor or array, 0 = invalid).

    Returns:
        The problems found (empty when the click is fine).
    """
    out: list[ClickProblem] = []
    what = _describe(click)
    if not isinstance(click.cls, str) or not click.cls.strip():
        out.append(ClickProblem(click, "error", f"{what}: the class name is empty"))
    elif (problem := class_name_problem(click.cls)) is not None:
        out.append(ClickProblem(click, "error", f"{what}: {problem}"))
    try:
        u, v = float(click.u), float(click.v)
    except (TypeError, ValueError):
        return [*out, ClickProblem(click, "error", f"{what}: coordinates are not numbers")]
    if check_pixel(u, v) is not None:
        return [*out, ClickProblem(click, "error", f"{what}: coordinates are not finite")]
    if not isinstance(click.frame, int) or isinstance(click.frame, bool):
        return [*out, ClickProblem(click, "error", f"{what}: frame must be an integer")]
    if click.frame < 0 or (num_frames is not None and click.frame >= num_frames):
        known = f"the dataset has frames 0..{num_frames - 1}" if num_frames else "no such frame"
        return [*out, ClickProblem(click, "error", f"{what}: unknown frame ({known})")]
    problem = None if image_hw is None else check_pixel(u, v, image_hw, depth)
    if problem is not None and problem.kind == OUTSIDE:
        w, h = problem.width, problem.height
        message = f"{what}: outside the {w}x{h} image (u must be in [0, {w}), v in [0, {h}))"
        out.append(ClickProblem(click, "error", message))
    elif problem is not None and problem.kind == NO_DEPTH:
        message = (
            f"{what}: no valid depth at that pixel; the click is used, but check it "
            "lands on the object (depth holes, black or glossy surfaces)"
        )
        out.append(ClickProblem(click, "warning", message))
    return out


def validate_clicks(
    clicks: Iterable[Click],
    *,
    num_frames: int | None = None,
    frame_info: Callable[[int], tuple[tuple[int, int], object | None]] | None = None,
    strict: bool = False,
    warn: bool = True,
) -> tuple[list[Click], list[ClickProblem]]:
    """Check clicks; keep the usable ones.

    Args:
        clicks: Clicks to check.
        num_frames: Number of frames of the dataset, when known.
        frame_info: ``frame index -> ((H, W), depth or None)`` for the clicked frame
            (e.g. ``lambda i: ((ds[i].height, ds[i].width), ds[i].depth)``); called once
            per distinct frame.
        strict: Raise :class:`ClickError` on the first error instead of dropping the click.
        warn: Emit a :class:`ClickWarning` per problem (errors and warnings).

    Returns:
        ``(usable clicks in input order, all problems found)``.

    Raises:
        ClickError: ``strict`` and a click has an error.
    """
    kept: list[Click] = []
    problems: list[ClickProblem] = []
    cache: dict[int, tuple[tuple[int, int], object | None]] = {}
    for c in clicks:
        found = check_click(c, num_frames=num_frames)
        if not any(p.level == "error" for p in found) and frame_info is not None:
            if c.frame not in cache:
                cache[c.frame] = frame_info(c.frame)
            hw, depth = cache[c.frame]
            found = check_click(c, num_frames=num_frames, image_hw=hw, depth=depth)
        errors = [p for p in found if p.level == "error"]
        if errors and strict:
            raise ClickError(errors[0].message)
        for p in found:
            if warn:
                suffix = "; click dropped" if p.level == "error" else ""
                warnings.warn(p.message + suffix, ClickWarning, stacklevel=2)
        problems.extend(found)
        if not errors:
            kept.append(c)
    return kept, problems


def validate_against_dataset(
    clicks: Iterable[Click], dataset: Sequence, *, strict: bool = False, warn: bool = True
) -> tuple[list[Click], list[ClickProblem]]:
    """:func:`validate_clicks` with frame sizes and depth read from ``dataset`` (an RGBDDataset)."""

    def info(i: int) -> tuple[tuple[int, int], object]:
        f = dataset[i]
        return (f.height, f.width), f.depth

    return validate_clicks(
        clicks, num_frames=len(dataset), frame_info=info, strict=strict, warn=warn
    )


@dataclass
class ClickSchedule:
    """When each click is given to the running system.

    Attributes:
        entries: ``(at_frame, click)`` pairs, kept sorted by ``at_frame`` (stable).
    """

    entries: list[tuple[int, Click]] = field(default_factory=list)

    def __post_init__(self) -> None:
        for at, c in self.entries:
            if at < c.frame:
                raise ClickError(
                    f"{_describe(c)} is scheduled at frame {at}, before its frame exists; "
                    "a click can only be given once its frame has been seen"
                )
        self.entries = sorted(self.entries, key=lambda e: e[0])

    @classmethod
    def build(cls, clicks: Iterable[Click], at: int | None = None) -> ClickSchedule:
        """Each click at its own frame (``at=None``) or every click at frame ``at``."""
        return cls([(c.frame if at is None else max(int(at), c.frame), c) for c in clicks])

    def add(self, click: Click, at: int | None = None) -> None:
        """Schedule one more click (at its own frame by default)."""
        self.entries.append((click.frame if at is None else int(at), click))
        self.__post_init__()

    def due(self, frame_index: int) -> list[Click]:
        """Pop the clicks due at or before ``frame_index`` (in schedule order)."""
        ready = [c for at, c in self.entries if at <= frame_index]
        self.entries = [(at, c) for at, c in self.entries if at > frame_index]
        return ready

    def __len__(self) -> int:
        return len(self.entries)

    @property
    def pending(self) -> list[Click]:
        """Clicks not given yet."""
        return [c for _, c in self.entries]
