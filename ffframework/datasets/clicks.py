"""Click files: the one-click-per-class annotations of the paper's protocol.

A click file is a JSON or YAML list of ``{frame, u, v, class}`` mappings: frame
index in the dataset, pixel coordinates in ffframework's convention (``u`` =
column, ``v`` = row, pixel centres at ``+0.5``), class name. The synthetic
generator writes ``clicks.json`` next to its frames.

:func:`check_pixel` is the one pixel check of a click (finite, inside the image,
valid depth) used by the click files' validation (:mod:`ffframework.labels.clicks`),
the running system (``OnlineSystem.add_click``) and the web UI; each words the
problem for its own users.
"""

from __future__ import annotations

import json
import math
import unicodedata
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

#: Longest class name accepted (characters).
MAX_CLASS_NAME_LENGTH = 64

# Bidirectional embedding, override and isolate controls: they make a name display
# differently from what it is.
_BIDI_CONTROLS = frozenset("\u202a\u202b\u202c\u202d\u202e\u2066\u2067\u2068\u2069")


def class_name_problem(name: object) -> str | None:
    """Why ``name`` cannot be a class name, or None when it can.

    Any Unicode text works (``Stuhl-ä``, ``椅子``, spaces inside) except an empty or
    blank name, one longer than :data:`MAX_CLASS_NAME_LENGTH` characters, and one
    holding control characters (newline, tab, NUL, ...), line or paragraph
    separators, lone surrogates or bidirectional override characters.

    Args:
        name: The class name as given (leading and trailing spaces are not a problem,
            other whitespace such as a newline is, wherever it is).

    Returns:
        A message naming the problem, or None.
    """
    if not isinstance(name, str):
        return f"class name must be a string, got {type(name).__name__}"
    stripped = name.strip()
    if not stripped:
        return "class name must not be empty"
    if len(stripped) > MAX_CLASS_NAME_LENGTH:
        return f"class name must be at most {MAX_CLASS_NAME_LENGTH} characters, got {len(stripped)}"
    for ch in name:  # also outer ones: names from files are used unstripped
        if unicodedata.category(ch) in ("Cc", "Cs", "Zl", "Zp") or ch in _BIDI_CONTROLS:
            return (
                f"class name {name!r} contains the control character U+{ord(ch):04X}; "
                "use printable characters only"
            )
    return None


#: :attr:`PixelProblem.kind` values. The first two are errors (the click cannot be
#: used), the last a warning (the click is used, its ray is still supervised).
NOT_FINITE, OUTSIDE, NO_DEPTH = "not_finite", "outside", "no_depth"


@dataclass(frozen=True)
class PixelProblem:
    """What is wrong with a clicked pixel (see :func:`check_pixel`).

    Attributes:
        kind: :data:`NOT_FINITE`, :data:`OUTSIDE` or :data:`NO_DEPTH`.
        u: Column coordinate as given.
        v: Row coordinate as given.
        width: Image width (None when no image size was given).
        height: Image height (None when no image size was given).
    """

    kind: str
    u: float
    v: float
    width: int | None = None
    height: int | None = None

    @property
    def is_error(self) -> bool:
        """True when the click cannot be used (not finite, outside the image)."""
        return self.kind != NO_DEPTH


def check_pixel(
    u: float, v: float, hw: tuple[int, int] | None = None, depth: Any | None = None
) -> PixelProblem | None:
    """The problem of the clicked pixel ``(u, v)``, or None when it is fine.

    The checks, in order: ``u`` and ``v`` are finite; with ``hw`` the pixel lies in
    the image (``0 <= u < W``, ``0 <= v < H``); with ``depth`` the depth at the
    pixel is finite and positive (an invalid depth is only a warning).

    Args:
        u: Column coordinate (pixel centres at ``+0.5``).
        v: Row coordinate.
        hw: ``(H, W)`` of the clicked image, when known.
        depth: ``(H, W)`` depth (tensor or array, ``0`` = invalid); needs ``hw``.

    Returns:
        The first problem found, or None.

    Raises:
        TypeError, ValueError: ``u`` or ``v`` is not a number.
    """
    fu, fv = float(u), float(v)
    h, w = (None, None) if hw is None else hw
    if not (math.isfinite(fu) and math.isfinite(fv)):
        return PixelProblem(NOT_FINITE, u, v, w, h)
    if h is None or w is None:
        return None
    if not (0 <= fu < w and 0 <= fv < h):
        return PixelProblem(OUTSIDE, u, v, w, h)
    if depth is not None:
        from ffframework.geometry import pixel_index  # torch: only when a depth is checked

        d = float(depth[pixel_index(fv), pixel_index(fu)])
        if not (math.isfinite(d) and d > 0):
            return PixelProblem(NO_DEPTH, u, v, w, h)
    return None


@dataclass(frozen=True)
class Click:
    """One user click.

    Attributes:
        frame: Frame index in the dataset.
        u: Column coordinate in pixels (pixel centres at +0.5).
        v: Row coordinate in pixels.
        cls: Class name.
    """

    frame: int
    u: float
    v: float
    cls: str

    def to_dict(self) -> dict[str, Any]:
        """The file form ``{frame, u, v, class}``."""
        return {"frame": self.frame, "u": self.u, "v": self.v, "class": self.cls}

    @property
    def pixel(self) -> tuple[int, int]:
        """``(row, col)`` of the pixel the click falls in."""
        from ffframework.geometry import pixel_index  # torch: only when a pixel is asked for

        return pixel_index(self.v), pixel_index(self.u)


def interior_pixel(
    mask: Any, min_dist: float = 0.0, valid: Any = None
) -> tuple[float, float, float] | None:
    """The most interior pixel of ``mask``: ``(u, v, distance to its edge)``.

    The distance is the Euclidean distance to the nearest pixel outside ``mask`` (the
    image border counts as outside), so a click there sits as deep inside the region as
    the image allows.

    Args:
        mask: ``(H, W)`` bool region.
        min_dist: Smallest distance accepted (pixels).
        valid: ``(H, W)`` bool where the pixel may lie (e.g. valid depth), or None.

    Returns:
        ``(u, v, distance)`` with ``u``, ``v`` pixel centres (``+0.5``), or None when no
        pixel of the region (where valid) is at least ``min_dist`` from its edge.
    """
    import numpy as np
    from scipy.ndimage import distance_transform_edt

    mask = np.asarray(mask, dtype=bool)
    if not mask.any():
        return None
    dist = distance_transform_edt(np.pad(mask, 1))[1:-1, 1:-1]
    if valid is not None:
        dist = np.where(np.asarray(valid, dtype=bool), dist, 0.0)
    r, c = divmod(int(np.argmax(dist)), mask.shape[1])
    if dist[r, c] <= 0 or dist[r, c] < min_dist:
        return None
    return c + 0.5, r + 0.5, float(dist[r, c])


def _parse(entry: Any, where: str) -> Click:
    if not isinstance(entry, dict):
        raise ValueError(
            f"{where}: a click must be a mapping {{frame, u, v, class}}, got {entry!r}"
        )
    missing = [k for k in ("frame", "u", "v", "class") if k not in entry]
    if missing:
        raise ValueError(f"{where}: click {entry!r} lacks {', '.join(missing)}")
    extra = set(entry) - {"frame", "u", "v", "class"}
    if extra:
        raise ValueError(f"{where}: click {entry!r} has unknown keys {sorted(extra)}")
    try:
        frame = int(entry["frame"])
        u, v = float(entry["u"]), float(entry["v"])
    except (TypeError, ValueError) as exc:
        raise ValueError(
            f"{where}: click {entry!r}: frame must be an int and u, v numbers"
        ) from exc
    if frame != entry["frame"] or frame < 0:
        raise ValueError(f"{where}: click {entry!r}: frame must be a non-negative integer")
    if not (math.isfinite(u) and math.isfinite(v)) or u < 0 or v < 0:
        raise ValueError(f"{where}: click {entry!r}: u and v must be finite and non-negative")
    cls = entry["class"]
    if not isinstance(cls, str) or not cls.strip():
        raise ValueError(f"{where}: click {entry!r}: class must be a non-empty string")
    problem = class_name_problem(cls)
    if problem is not None:
        raise ValueError(f"{where}: click {entry!r}: {problem}")
    return Click(frame, u, v, cls)


def load_clicks(path: str | Path) -> list[Click]:
    """Read a JSON (``.json``) or YAML (anything else) click file.

    Raises:
        FileNotFoundError: The file does not exist.
        ValueError: It is not a list of ``{frame, u, v, class}`` (the message says which entry).
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"missing click file {path}")
    try:
        text = path.read_text(encoding="utf-8")  # class names may be any Unicode text
    except UnicodeDecodeError as exc:
        raise ValueError(f"{path}: a click file must be UTF-8 text: {exc}") from exc
    try:
        if path.suffix.lower() == ".json":
            data = json.loads(text)
        else:
            import yaml

            data = yaml.safe_load(text)
    except Exception as exc:  # noqa: BLE001 - re-raised with the file name
        raise ValueError(f"{path}: cannot parse click file: {exc}") from exc
    if not isinstance(data, list):
        raise ValueError(
            f"{path}: a click file must be a list of {{frame, u, v, class}}, got "
            f"{type(data).__name__}"
        )
    return [_parse(e, f"{path} entry {i}") for i, e in enumerate(data)]


def save_clicks(path: str | Path, clicks: Iterable[Click]) -> Path:
    """Write clicks as JSON (``.json``) or YAML (``.yaml``/``.yml``); returns the path."""
    path = Path(path)
    rows = [c.to_dict() for c in clicks]
    if path.suffix.lower() in (".yaml", ".yml"):
        import yaml

        text = yaml.safe_dump(rows, sort_keys=False)
    else:
        text = json.dumps(rows, indent=2) + "\n"
    path.write_text(text, encoding="utf-8")
    return path
