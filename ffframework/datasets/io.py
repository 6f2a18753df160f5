"""Image and text I/O for the readers: open3d for pixels, clear errors for bad files.

Images are read with ``open3d.io.read_image`` and written with
``open3d.io.write_image``. :func:`png_header` reads a PNG's size and bit depth from
its ``IHDR`` chunk without decoding it, so a reader can check every frame when it
is built (fail early) at a negligible cost.

open3d decodes a truncated PNG or JPEG into an image with black (or grey) rows and
only prints a warning, so every read first checks that the file is complete
(:func:`image_problem`: the PNG ``IEND`` chunk or the JPEG end-of-image marker at the
end of the file; a file without it is decoded by Pillow, which raises on truncated
data) and raises :class:`IncompleteImageError` otherwise.
"""

from __future__ import annotations

import struct
from collections.abc import Callable
from pathlib import Path
from typing import NamedTuple

import numpy as np

_PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
_PNG_IEND = b"\x00\x00\x00\x00IEND\xaeB`\x82"  # the zero-length IEND chunk with its CRC
_JPEG_SOI, _JPEG_EOI = b"\xff\xd8", b"\xff\xd9"
_COLOUR_TYPES = {0: "grey", 2: "RGB", 3: "palette", 4: "grey+alpha", 6: "RGBA"}


class IncompleteImageError(ValueError):
    """An image file that does not decode completely (truncated or corrupt)."""

    def __init__(self, path: Path, reason: str) -> None:
        self.path = Path(path)
        self.reason = reason
        super().__init__(f"image {self.path} does not decode completely: {reason}")


class PNGHeader(NamedTuple):
    """Size and sample format of a PNG file."""

    width: int
    height: int
    bit_depth: int
    colour_type: str


def png_header(path: Path) -> PNGHeader | None:
    """The ``IHDR`` of ``path``, or None when it is not a PNG (e.g. a JPEG).

    Raises:
        FileNotFoundError: ``path`` does not exist.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"missing file {path}")
    with path.open("rb") as fh:
        head = fh.read(33)
    if len(head) < 33 or head[:8] != _PNG_MAGIC or head[12:16] != b"IHDR":
        return None
    width, height, bit_depth, colour_type = struct.unpack(">IIBB", head[16:26])
    return PNGHeader(width, height, bit_depth, _COLOUR_TYPES.get(colour_type, str(colour_type)))


def jpeg_size(path: Path) -> tuple[int, int] | None:
    """``(width, height)`` of a JPEG from its start-of-frame marker, or None when not a JPEG."""
    with Path(path).open("rb") as fh:
        data = fh.read(1 << 16)
    if data[:2] != b"\xff\xd8":
        return None
    i = 2
    while i + 9 < len(data):
        if data[i] != 0xFF:
            return None
        marker = data[i + 1]
        if marker in (0xD8, 0x01) or 0xD0 <= marker <= 0xD7:
            i += 2
            continue
        seg_len = struct.unpack(">H", data[i + 2 : i + 4])[0]
        # SOF0..SOF15 except DHT (C4), JPG (C8) and DAC (CC)
        if 0xC0 <= marker <= 0xCF and marker not in (0xC4, 0xC8, 0xCC):
            height, width = struct.unpack(">HH", data[i + 5 : i + 9])
            return width, height
        i += 2 + seg_len
    return None


def image_size(path: Path) -> tuple[int, int] | None:
    """``(width, height)`` of a PNG or JPEG read from its header, or None for other formats."""
    head = png_header(path)
    if head is not None:
        return head.width, head.height
    return jpeg_size(path)


def _ends_complete(path: Path) -> bool | None:
    """Whether a PNG/JPEG ends with its closing marker (None for other formats)."""
    with Path(path).open("rb") as fh:
        head = fh.read(8)
        fh.seek(0, 2)
        size = fh.tell()
        fh.seek(max(0, size - 64))
        tail = fh.read()
    if head == _PNG_MAGIC:
        return tail.endswith(_PNG_IEND)
    if head[:2] == _JPEG_SOI:
        # some encoders pad after the end-of-image marker
        return tail.rstrip(b"\x00\r\n\xff").endswith(_JPEG_EOI) or tail.endswith(_JPEG_EOI)
    return None


def _pillow_problem(path: Path) -> str | None:
    """Why Pillow cannot decode ``path`` completely, or None when it can."""
    import warnings

    from PIL import Image, ImageFile

    strict = not ImageFile.LOAD_TRUNCATED_IMAGES
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            with Image.open(path) as img:
                if not strict:  # Pillow was relaxed globally: truncation then decodes silently
                    img.verify()
                else:
                    img.load()
    except (OSError, SyntaxError, ValueError, EOFError) as exc:
        return str(exc) or type(exc).__name__
    except Image.DecompressionBombError as exc:  # pragma: no cover - huge images
        return str(exc)
    return None


def image_problem(path: Path, thorough: bool = False) -> str | None:
    """Why image ``path`` does not decode completely, or None when it does.

    A PNG must end with its ``IEND`` chunk and a JPEG with its end-of-image marker;
    a file that does not (a truncated download or copy), and with ``thorough`` every
    file, is decoded by Pillow, which raises on truncated or corrupt image data. A
    file that lacks the marker but decodes completely (trailing bytes after the
    image) is accepted.

    Args:
        path: Image file.
        thorough: Decode every file with Pillow (also finds corrupt data inside a
            complete-looking file; costs one extra decode).

    Returns:
        A short reason (``"truncated: ..."`` or ``"corrupt image data ..."``), or None.

    Raises:
        FileNotFoundError: ``path`` does not exist.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"missing file {path}")
    complete = _ends_complete(path)
    if complete and not thorough:
        return None
    if complete is None and not thorough:
        return None  # another format: leave it to the decoder
    problem = _pillow_problem(path)
    if problem is None:
        return None
    if complete is False:
        return f"truncated: the file ends before its end-of-image marker (Pillow: {problem})"
    return f"corrupt image data (Pillow: {problem})"


def check_complete(path: Path) -> None:
    """Raise :class:`IncompleteImageError` when ``path`` does not decode completely.

    Raises:
        IncompleteImageError: See :func:`image_problem` (the quick check).
    """
    problem = image_problem(path)
    if problem is not None:
        raise IncompleteImageError(path, problem)


def _read(path: Path) -> np.ndarray:
    import open3d as o3d

    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"missing file {path}")
    check_complete(path)
    arr = np.asarray(o3d.io.read_image(str(path)))
    if arr.size == 0:
        # an empty or corrupt file is a bad frame like a truncated one (skipped by policy)
        raise IncompleteImageError(path, "open3d could not decode it (corrupt or not an image)")
    return arr


def read_colour(path: Path) -> np.ndarray:
    """``(H, W, 3)`` float32 colour in ``[0, 1]`` (grey is repeated, alpha dropped)."""
    arr = _read(path)
    scale = 65535.0 if arr.dtype == np.uint16 else 255.0
    if arr.dtype not in (np.uint8, np.uint16):
        raise ValueError(f"colour image {path} has unsupported sample type {arr.dtype}")
    if arr.ndim == 2:
        arr = np.repeat(arr[..., None], 3, axis=2)
    elif arr.shape[2] == 4:
        arr = arr[..., :3]
    elif arr.shape[2] != 3:
        raise ValueError(f"colour image {path} has {arr.shape[2]} channels; expected 1, 3 or 4")
    return arr.astype(np.float32) / scale


def read_depth_raw(path: Path) -> np.ndarray:
    """``(H, W)`` uint16 raw depth.

    Raises:
        ValueError: The image is not single-channel 16-bit.
    """
    arr = _read(path)
    if arr.dtype != np.uint16 or arr.ndim != 2:
        kind = f"{arr.dtype} with {1 if arr.ndim == 2 else arr.shape[2]} channel(s)"
        raise ValueError(
            f"depth image {path} is {kind}; depth must be a single-channel 16-bit PNG "
            "(an 8-bit depth image has lost its precision; re-export it as 16-bit)"
        )
    return arr


def read_label(path: Path) -> np.ndarray:
    """``(H, W)`` int64 label ids from an 8- or 16-bit single-channel image."""
    arr = _read(path)
    if arr.ndim != 2 or arr.dtype not in (np.uint8, np.uint16):
        raise ValueError(
            f"label image {path} must be a single-channel 8- or 16-bit image of class ids, got "
            f"{arr.dtype} with shape {arr.shape} (colour-coded label images are not supported)"
        )
    return arr.astype(np.int64)


def write_image(path: Path, array: np.ndarray) -> None:
    """Write a uint8/uint16 ``(H, W)`` or ``(H, W, 3)`` array as PNG/JPEG through open3d."""
    import open3d as o3d

    if array.dtype not in (np.uint8, np.uint16):
        raise ValueError(f"write_image({path}): array must be uint8 or uint16, got {array.dtype}")
    ok = o3d.io.write_image(str(path), o3d.geometry.Image(np.ascontiguousarray(array)))
    if not ok:
        raise OSError(f"open3d could not write image {path}")


def read_matrix(path: Path, shape: tuple[int, int] = (4, 4)) -> np.ndarray:
    """A whitespace-separated text matrix of ``shape`` (float64).

    Raises:
        FileNotFoundError: ``path`` does not exist.
        ValueError: It does not parse as numbers of that shape.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"missing file {path}")
    try:
        values = np.array(path.read_text().split(), dtype=np.float64)
    except ValueError as exc:
        raise ValueError(f"{path}: not a whitespace-separated matrix of numbers ({exc})") from exc
    n = shape[0] * shape[1]
    if values.size < n:
        raise ValueError(
            f"{path}: expected a {shape[0]}x{shape[1]} matrix, found {values.size} numbers"
        )
    return values[:n].reshape(shape)


def format_matrix(mat: np.ndarray) -> str:
    """Text form of a matrix (one row per line, ``%.9e``), deterministic."""
    return "".join(" ".join(f"{x: .9e}" for x in row) + "\n" for row in np.asarray(mat))


# --------------------------------------------------------------------------- depth decoders


def _decode_scale(raw: np.ndarray, depth_scale: float) -> np.ndarray:
    return raw.astype(np.float32) / np.float32(depth_scale)


def _decode_labelfusion(raw: np.ndarray, depth_scale: float) -> np.ndarray:
    # LabelFusion packs depth as (value >> 3) / 1e4 metres (the low 3 bits carry no depth)
    del depth_scale
    return (raw >> 3).astype(np.float32) / np.float32(1e4)


#: Named depth decoders: ``(raw uint16 (H, W), depth_scale) -> metres float32 (H, W)``.
DEPTH_DECODERS: dict[str, Callable[[np.ndarray, float], np.ndarray]] = {
    "scale": _decode_scale,
    "labelfusion": _decode_labelfusion,
}


def decode_depth(
    raw: np.ndarray,
    decoder: str,
    depth_scale: float,
    invalid: tuple[int, ...] = (),
    trunc: float | None = None,
    minimum: float = 0.0,
) -> np.ndarray:
    """Metres from raw 16-bit depth: invalid raw values and far depths become 0.

    Args:
        raw: ``(H, W)`` uint16.
        decoder: Name in :data:`DEPTH_DECODERS`.
        depth_scale: Raw units per metre (``scale`` decoder).
        invalid: Raw values meaning "no measurement" (0 always does).
        trunc: Metres beyond which depth is dropped, or None.
        minimum: Metres below which depth is dropped.

    Returns:
        ``(H, W)`` float32 metres, 0 = invalid.
    """
    if decoder not in DEPTH_DECODERS:
        raise KeyError(
            f"unknown depth decoder {decoder!r}; decoders are: {', '.join(DEPTH_DECODERS)}"
        )
    depth = DEPTH_DECODERS[decoder](raw, depth_scale)
    bad = raw == 0
    for v in invalid:
        bad |= raw == v
    if trunc is not None:
        bad |= depth > trunc
    if minimum > 0:
        bad |= depth < minimum
    depth[bad | ~np.isfinite(depth)] = 0.0
    return depth
