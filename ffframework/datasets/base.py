"""The reader machinery every dataset layout shares.

A layout reader only finds its frames (:class:`FrameRecord`: colour, depth, pose,
timestamp) and its intrinsics; :class:`FrameListDataset` does the rest, the same
way for every layout:

1. checks the poses (finite, rigid; ``on_bad_pose=skip`` drops bad ones) and
   re-orthonormalises them (text files carry 6-9 digits);
2. selects frames: positions ``first_frame..last_frame`` (inclusive), every
   ``stride``-th, at most ``max_frames``;
3. checks every selected frame's headers up front (files present, 16-bit depth,
   colour and depth of one size) so bad input fails when the dataset is built;
4. loads frames through open3d, decodes depth (``scale`` or a named decoder),
   drops invalid values and far depths, resizes (intrinsics scaled to match) and
   attaches optional label images.

A frame that cannot be used (a colour or depth image that does not decode
completely, or no valid depth at all) raises :class:`BadFrameError` when it is
loaded. The online loop skips such frames (``on_bad_frame=skip``, the default: a
warning naming the file, counted as ``frames_skipped``) or stops (``error``).
"""

from __future__ import annotations

import abc
import json
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F  # noqa: N812

from ffframework.datasets import cameras
from ffframework.datasets import io as dio
from ffframework.interfaces import Frame, Intrinsics, RGBDDataset

_RIGID_ATOL = 1e-3

#: Values of ``on_bad_frame``.
BAD_FRAME_POLICIES = ("skip", "error")
#: Frames tried at build time to find one that decodes (``on_bad_frame=skip``).
_BUILD_PROBE_FRAMES = 10


class BadFrameError(ValueError):
    """A frame that cannot be used: an image that does not decode completely, or no valid depth.

    Any dataset may raise it from ``load_frame``; the online loop then skips the frame
    or stops, as the dataset's ``on_bad_frame`` says.

    Attributes:
        index: Position of the frame in the dataset as configured (``Frame.index``).
        frame_id: The frame's id in the dataset's own numbering, or None.
        path: The offending file, or None.
        reason: What is wrong, one sentence.
    """

    def __init__(
        self,
        message: str,
        *,
        index: int,
        frame_id: int | None = None,
        path: Path | str | None = None,
        reason: str = "",
    ) -> None:
        super().__init__(message)
        self.index = int(index)
        self.frame_id = frame_id
        self.path = None if path is None else str(path)
        self.reason = reason or message


def check_common_options(
    name: str,
    stride: int,
    first_frame: int,
    last_frame: int | None,
    max_frames: int | None,
    depth_scale: float,
    resize: Sequence[int] | None,
) -> None:
    """Reject out-of-range selection and decoding options with a message naming the key."""
    if int(stride) < 1:
        raise ValueError(f"{name}: dataset.stride must be >= 1, got {stride}")
    if int(first_frame) < 0:
        raise ValueError(f"{name}: dataset.first_frame must be >= 0, got {first_frame}")
    if last_frame is not None and int(last_frame) < int(first_frame):
        raise ValueError(
            f"{name}: dataset.last_frame ({last_frame}) is before first_frame ({first_frame})"
        )
    if max_frames is not None and int(max_frames) < 1:
        raise ValueError(f"{name}: dataset.max_frames must be >= 1 or null, got {max_frames}")
    if not float(depth_scale) > 0:
        raise ValueError(f"{name}: dataset.depth_scale must be positive, got {depth_scale}")
    if resize is not None and (len(resize) != 2 or min(int(v) for v in resize) < 1):
        raise ValueError(
            f"{name}: dataset.resize must be [W, H] with positive sizes, got {list(resize)}"
        )


@dataclass
class FrameRecord:
    """One frame as found on disk.

    Attributes:
        id: The frame's number in the dataset's own naming (used for label files).
        colour: Colour image path.
        depth: Depth image path.
        pose: ``(4, 4)`` camera-to-world pose, or None.
        timestamp: Seconds, or None (then ``position / fps``).
    """

    id: int
    colour: Path
    depth: Path
    pose: np.ndarray | None = None
    timestamp: float | None = None


def pose_problem(pose: np.ndarray) -> str | None:
    """Why ``pose`` is not a rigid camera-to-world transform, or None when it is."""
    pose = np.asarray(pose, dtype=np.float64)
    if pose.shape != (4, 4):
        return f"has shape {pose.shape}, expected (4, 4)"
    if not np.isfinite(pose).all():
        return "contains NaN or infinite values"
    if not np.allclose(pose[3], [0, 0, 0, 1], atol=_RIGID_ATOL):
        return f"has last row {pose[3].tolist()}, expected [0, 0, 0, 1]"
    rot = pose[:3, :3]
    err = np.abs(rot @ rot.T - np.eye(3)).max()
    if err > _RIGID_ATOL:
        return f"has a rotation block that is not orthonormal (|R R^T - I| = {err:.3g})"
    if np.linalg.det(rot) < 0:
        return "has a reflection (det R = -1), not a rotation: check the axis convention"
    return None


def orthonormalise(pose: np.ndarray) -> np.ndarray:
    """The nearest rigid transform (SVD projection of the rotation block)."""
    out = np.array(pose, dtype=np.float64)
    u, _, vt = np.linalg.svd(out[:3, :3])
    out[:3, :3] = u @ vt
    out[3] = [0.0, 0.0, 0.0, 1.0]
    return out


def resolve_dir(path: str | Path | None, what: str) -> Path:
    """``path`` as an existing directory, or a clear error."""
    if path is None or str(path) == "":
        raise ValueError(f"{what}: dataset.path is not set; give dataset.path=DIR")
    p = Path(path).expanduser()
    if not p.exists():
        raise FileNotFoundError(f"{what}: dataset folder {p} does not exist")
    if not p.is_dir():
        raise NotADirectoryError(f"{what}: dataset path {p} is not a folder")
    return p


def resize_image(img: torch.Tensor, width: int, height: int, mode: str) -> torch.Tensor:
    """Resize ``(H, W)`` or ``(H, W, C)`` to ``height x width``.

    open3d's image resize only takes one uniform factor, so torch does it here:
    ``area``-style antialiased bilinear for colour, ``nearest-exact`` (pixel-centre
    aligned, never mixes values) for depth and labels.
    """
    if tuple(img.shape[:2]) == (height, width):
        return img
    x = img[None, None] if img.ndim == 2 else img.permute(2, 0, 1)[None]
    if mode == "bilinear":
        out = F.interpolate(
            x.float(), size=(height, width), mode="bilinear", antialias=True, align_corners=False
        )
    else:
        out = F.interpolate(x.double(), size=(height, width), mode="nearest-exact").to(img.dtype)
    out = out[0, 0] if img.ndim == 2 else out[0].permute(1, 2, 0)
    return out.contiguous()


class FrameListDataset(RGBDDataset):
    """A dataset described by a list of :class:`FrameRecord`; subclasses implement :meth:`discover`.

    Args:
        path: Dataset folder.
        max_frames: Keep at most this many frames.
        stride: Keep every ``stride``-th frame.
        first_frame: First position used (0-based).
        last_frame: Last position used (inclusive), or None for the end.
        depth_scale: Raw units per metre for the ``scale`` decoder.
        depth_decoder: ``scale`` or ``labelfusion`` (see
            :data:`ffframework.datasets.io.DEPTH_DECODERS`).
        invalid_depth: Raw values meaning "no measurement" besides 0.
        depth_trunc: Metres beyond which depth is dropped, or None.
        depth_min: Metres below which depth is dropped (sensor minimum range).
        resize: ``[W, H]`` output size, or None.
        labels: Folder of label images, or None; a relative path is looked up in the dataset
            folder first, then from the working directory (``.`` = the dataset folder).
        label_pattern: Label file name; ``{id}`` is :attr:`FrameRecord.id`.
        ignore_label: Label value not scored.
        fps: Frame rate for timestamps when the dataset has none.
        intrinsics: ``[fx, fy, cx, cy]`` override (calibration-file convention).
        camera: Intrinsics preset name, used when the dataset ships none.
        on_bad_pose: ``error`` or ``skip``.
        on_bad_frame: ``skip`` (default) or ``error``: what the online loop does with a
            frame whose colour or depth image does not decode completely, or whose
            depth has no valid value (:class:`BadFrameError`).
    """

    name = "dataset"
    #: Layout description used in "no frames found" errors.
    layout_help = ""
    #: When True, colour images of another size are resized to the depth size (ScanNet).
    colour_to_depth_size = False

    def __init__(
        self,
        path: str | None = None,
        max_frames: int | None = None,
        stride: int = 1,
        first_frame: int = 0,
        last_frame: int | None = None,
        depth_scale: float = 1000.0,
        depth_decoder: str = "scale",
        invalid_depth: Sequence[int] = (),
        depth_trunc: float | None = None,
        depth_min: float = 0.0,
        resize: Sequence[int] | None = None,
        labels: str | None = None,
        label_pattern: str = "frame-{id:06d}.label.png",
        ignore_label: int = 255,
        fps: float = 30.0,
        intrinsics: Sequence[float] | None = None,
        camera: str | None = None,
        on_bad_pose: str = "error",
        on_bad_frame: str = "skip",
    ) -> None:
        self._check_options(
            stride,
            first_frame,
            last_frame,
            max_frames,
            depth_scale,
            depth_decoder,
            resize,
            fps,
            on_bad_pose,
        )
        if on_bad_frame not in BAD_FRAME_POLICIES:
            raise ValueError(
                f"{self.name}: dataset.on_bad_frame must be 'skip' or 'error', got {on_bad_frame!r}"
            )
        self.on_bad_frame = on_bad_frame
        self.root = resolve_dir(path, self.name)
        self.depth_scale = float(depth_scale)
        self.depth_decoder = depth_decoder
        self.invalid_depth = tuple(int(v) for v in invalid_depth)
        self.depth_trunc = None if depth_trunc is None else float(depth_trunc)
        self.depth_min = float(depth_min)
        self.ignore_label = int(ignore_label)
        self.fps = float(fps)
        self.camera = camera
        self.intrinsics_override = None if intrinsics is None else list(intrinsics)

        records, native = self.discover(self.root)
        if not records:
            raise FileNotFoundError(
                f"{self.name}: no frames found in {self.root}. {self.layout_help}"
            )
        records, self._positions = self._select(
            self._check_poses(records, on_bad_pose), first_frame, last_frame, stride, max_frames
        )
        self.records = records
        width, height = self._check_headers(records)
        if intrinsics is not None:
            native = cameras.from_list(intrinsics, width, height)
        elif native is None:
            if camera is None:
                raise ValueError(
                    f"{self.name}: {self.root} ships no intrinsics; give dataset.camera=PRESET "
                    f"(one of {', '.join(cameras.PRESETS)}) or dataset.intrinsics=[fx,fy,cx,cy]"
                )
            native = cameras.preset_intrinsics(camera, width, height)
        elif (native.width, native.height) != (width, height):
            raise ValueError(
                f"{self.name}: intrinsics are for {native.width}x{native.height} images but "
                "the depth "
                f"images in {self.root} are {width}x{height}"
            )
        self.native_intrinsics = native
        if resize is not None:
            self.intrinsics = native.scaled(int(resize[0]), int(resize[1]))
        else:
            self.intrinsics = native
        self.labels_dir, self.label_pattern = self._resolve_labels(labels, label_pattern)
        self._class_names = self._read_class_names()
        self._probe_first_frame()  # a wrong depth scale/decoder fails at build time

    def _probe_first_frame(self) -> None:
        """Decode the first frame (with ``on_bad_frame=skip``: the first of a few that decodes).

        Raises:
            BadFrameError: The first frame is bad (``error``), or every probed frame is.
        """
        n = 1 if self.on_bad_frame == "error" else min(len(self.records), _BUILD_PROBE_FRAMES)
        first: BadFrameError | None = None
        for i in range(n):
            try:
                self.load_frame(i)
                return
            except BadFrameError as exc:
                first = first or exc
        assert first is not None
        if n > 1:
            raise BadFrameError(
                f"{first} (and the first {n} frames are all unusable, so this is not one bad "
                "frame)",
                index=first.index,
                frame_id=first.frame_id,
                path=first.path,
                reason=first.reason,
            ) from first
        raise first

    # ------------------------------------------------------------------ layout hooks

    @abc.abstractmethod
    def discover(self, root: Path) -> tuple[list[FrameRecord], Intrinsics | None]:
        """Find the frames of the layout in ``root``, in sequence order.

        Returns:
            The frames, and the dataset's own intrinsics (ffframework convention) if it ships
            any, else None (the ``camera`` preset or ``intrinsics`` option is then used).
        """

    # ------------------------------------------------------------------ construction helpers

    def _check_options(
        self, stride, first, last, max_frames, scale, decoder, resize, fps, on_bad_pose
    ) -> None:
        check_common_options(self.name, stride, first, last, max_frames, scale, resize)
        if decoder not in dio.DEPTH_DECODERS:
            raise ValueError(
                f"{self.name}: unknown dataset.depth_decoder {decoder!r}; decoders are: "
                f"{', '.join(dio.DEPTH_DECODERS)}"
            )
        if not float(fps) > 0:
            raise ValueError(f"{self.name}: dataset.fps must be positive, got {fps}")
        if on_bad_pose not in ("error", "skip"):
            raise ValueError(
                f"{self.name}: dataset.on_bad_pose must be 'error' or 'skip', got {on_bad_pose!r}"
            )

    def _check_poses(
        self, records: list[FrameRecord], on_bad_pose: str
    ) -> list[tuple[int, FrameRecord]]:
        kept: list[tuple[int, FrameRecord]] = []
        for pos, rec in enumerate(records):
            if rec.pose is not None:
                problem = pose_problem(rec.pose)
                if problem is not None:
                    if on_bad_pose == "skip":
                        continue
                    raise ValueError(
                        f"{self.name}: the pose of frame {rec.id} ({self._pose_source(rec)}) "
                        f"{problem}; "
                        "it is not a rigid camera-to-world transform (use dataset.on_bad_pose=skip "
                        "to drop such frames)"
                    )
                rec.pose = orthonormalise(rec.pose)
            kept.append((pos, rec))
        if not kept:
            raise ValueError(f"{self.name}: every frame in {self.root} has an invalid pose")
        return kept

    def _pose_source(self, rec: FrameRecord) -> str:
        """Where the pose of ``rec`` was read from (for error messages)."""
        return str(self.root)

    def _select(
        self, items, first, last, stride, max_frames
    ) -> tuple[list[FrameRecord], list[int]]:
        n = len(items)
        last_pos = n - 1 if last is None else min(int(last), n - 1)
        if int(first) > last_pos:
            raise ValueError(
                f"{self.name}: dataset.first_frame={first} but {self.root} has only {n} usable "
                "frames"
            )
        chosen = items[int(first) : last_pos + 1 : int(stride)]
        if max_frames is not None:
            chosen = chosen[: int(max_frames)]
        return [rec for _, rec in chosen], [pos for pos, _ in chosen]

    def _check_headers(self, records: list[FrameRecord]) -> tuple[int, int]:
        """Check every selected frame's files without decoding them; returns the size ``(W, H)``."""
        size: tuple[int, int] | None = None
        for rec in records:
            for p in (rec.colour, rec.depth):
                if not p.is_file():
                    raise FileNotFoundError(f"{self.name}: frame {rec.id}: missing file {p}")
            dh = dio.png_header(rec.depth)
            if dh is None:
                raise ValueError(
                    f"{self.name}: depth image {rec.depth} is not a PNG; depth must be a 16-bit PNG"
                )
            if dh.bit_depth != 16 or dh.colour_type != "grey":
                raise ValueError(
                    f"{self.name}: depth image {rec.depth} is {dh.bit_depth}-bit "
                    f"{dh.colour_type}; depth "
                    "must be a single-channel 16-bit PNG"
                )
            if size is None:
                size = (dh.width, dh.height)
            elif (dh.width, dh.height) != size:
                raise ValueError(
                    f"{self.name}: depth image {rec.depth} is {dh.width}x{dh.height} but "
                    "earlier frames are "
                    f"{size[0]}x{size[1]}"
                )
            csize = dio.image_size(rec.colour)
            if csize is not None and csize != size:
                self._colour_size_problem(rec, csize, size)
        assert size is not None
        return size

    def _colour_size_problem(
        self, rec: FrameRecord, colour: tuple[int, int], depth: tuple[int, int]
    ) -> None:
        if self.colour_to_depth_size:
            ratio_c, ratio_d = colour[0] / colour[1], depth[0] / depth[1]
            if abs(ratio_c - ratio_d) < 0.02:
                return
        raise ValueError(
            f"{self.name}: frame {rec.id}: colour image {rec.colour} is "
            f"{colour[0]}x{colour[1]} but depth "
            f"image {rec.depth} is {depth[0]}x{depth[1]}; colour and depth must be registered "
            "images of "
            "one size"
        )

    def _resolve_labels(self, labels: str | None, pattern: str) -> tuple[Path | None, str]:
        if labels is None:
            return None, pattern
        given = Path(labels).expanduser()
        candidates = [given] if given.is_absolute() else [self.root / given, given]
        found = next((c for c in candidates if c.is_dir()), None)
        if found is None:
            raise FileNotFoundError(
                f"{self.name}: labels folder {labels!r} not found (looked for "
                f"{' and '.join(str(c) for c in candidates)})"
            )
        try:
            pattern.format(id=0)
        except (KeyError, IndexError, ValueError) as exc:
            raise ValueError(
                f"{self.name}: dataset.label_pattern {pattern!r} must use only {{id}}: {exc}"
            ) from exc
        if not any((found / pattern.format(id=rec.id)).is_file() for rec in self.records):
            example = pattern.format(id=self.records[0].id)
            raise FileNotFoundError(
                f"{self.name}: no label image of any selected frame in {found} (expected names "
                "like "
                f"{example!r}; set dataset.label_pattern)"
            )
        return found, pattern

    def _read_class_names(self) -> dict[int, str] | None:
        if self.labels_dir is None:
            return None
        path = self.labels_dir / "classes.json"
        if not path.is_file():
            return None
        try:
            raw = json.loads(path.read_text())
            return {int(k): str(v) for k, v in sorted(raw.items(), key=lambda kv: int(kv[0]))}
        except (ValueError, AttributeError) as exc:
            raise ValueError(
                f'{self.name}: {path} must be a JSON object {{"id": "name"}}: {exc}'
            ) from exc

    # ------------------------------------------------------------------ RGBDDataset

    def __len__(self) -> int:
        return len(self.records)

    @property
    def class_names(self) -> Mapping[int, str] | None:
        """Label id -> class name from ``classes.json`` in the labels folder, if any."""
        return self._class_names

    @property
    def frame_ids(self) -> list[int]:
        """Each selected frame's id in the dataset's own numbering."""
        return [r.id for r in self.records]

    def timestamps(self) -> list[float]:
        """Dataset timestamps, or sequence position / fps when the layout has none."""
        return [
            r.timestamp if r.timestamp is not None else pos / self.fps
            for r, pos in zip(self.records, self._positions, strict=True)
        ]

    def gt_trajectory(self) -> torch.Tensor | None:
        """``(N, 4, 4)`` float64 camera-to-world poses, or None unless every frame has one."""
        if any(r.pose is None for r in self.records):
            return None
        return torch.from_numpy(np.stack([r.pose for r in self.records]))

    def bad_frame(self, index: int, path: Path | None, reason: str) -> BadFrameError:
        """A :class:`BadFrameError` for frame ``index`` naming ``path`` and ``reason``."""
        rec = self.records[index]
        where = f"{path}: " if path is not None else ""
        return BadFrameError(
            f"{self.name}: frame {rec.id} (position {index}): {where}{reason}",
            index=index,
            frame_id=rec.id,
            path=path,
            reason=reason,
        )

    def load_frame(self, index: int) -> Frame:
        """Read, check, decode and resize frame ``index``.

        Raises:
            BadFrameError: The colour or depth image does not decode completely, or the
                depth has no valid value.
        """
        rec = self.records[index]
        try:
            colour = dio.read_colour(rec.colour)
            raw = dio.read_depth_raw(rec.depth)
        except dio.IncompleteImageError as exc:
            raise self.bad_frame(index, exc.path, exc.reason) from exc
        h, w = raw.shape
        if colour.shape[:2] != (h, w):
            self._colour_size_problem(rec, (colour.shape[1], colour.shape[0]), (w, h))
        depth = dio.decode_depth(
            raw,
            self.depth_decoder,
            self.depth_scale,
            self.invalid_depth,
            self.depth_trunc,
            self.depth_min,
        )
        if not (depth > 0).any():
            raise BadFrameError(
                f"{self.name}: depth image {rec.depth} has no valid depth (all values are 0, "
                "invalid or "
                f"beyond depth_trunc after decoding with {self._decoder_text()}): check "
                "dataset.depth_scale "
                "/ dataset.depth_decoder",
                index=index,
                frame_id=rec.id,
                path=rec.depth,
                reason="no valid depth",
            )
        nat = self.native_intrinsics
        if (nat.width, nat.height) != (w, h):
            raise ValueError(
                f"{self.name}: depth image {rec.depth} is {w}x{h} but the intrinsics are for "
                f"{nat.width}x{nat.height}"
            )
        out_w, out_h = self.intrinsics.width, self.intrinsics.height
        rgb = resize_image(torch.from_numpy(colour), out_w, out_h, "bilinear").clamp_(0, 1)
        depth_t = resize_image(torch.from_numpy(depth), out_w, out_h, "nearest")
        labels = self._load_labels(rec, (w, h))
        extras: dict[str, Any] = {
            "id": rec.id,
            "colour_path": str(rec.colour),
            "depth_path": str(rec.depth),
        }
        extras.update(self.load_extras(rec, (w, h)))
        return Frame(
            index=index,
            timestamp=self._positions[index] / self.fps if rec.timestamp is None else rec.timestamp,
            rgb=rgb,
            depth=depth_t,
            intrinsics=self.intrinsics,
            pose_gt=None if rec.pose is None else torch.from_numpy(rec.pose.copy()),
            labels=labels,
            ignore_label=self.ignore_label,
            extras=extras,
        )

    def load_extras(self, rec: FrameRecord, native_size: tuple[int, int]) -> dict[str, Any]:
        """Layout-specific extra data of a frame (none by default)."""
        return {}

    def read_index_image(self, path: Path, native_size: tuple[int, int], what: str) -> torch.Tensor:
        """An id image (labels, instances, parts), checked against the frame size and resized."""
        arr = dio.read_label(path)
        if (arr.shape[1], arr.shape[0]) != native_size:
            raise ValueError(
                f"{self.name}: {what} image {path} is {arr.shape[1]}x{arr.shape[0]} but the "
                "frame is "
                f"{native_size[0]}x{native_size[1]}"
            )
        return resize_image(
            torch.from_numpy(arr), self.intrinsics.width, self.intrinsics.height, "nearest"
        )

    def _load_labels(self, rec: FrameRecord, native_size: tuple[int, int]) -> torch.Tensor | None:
        if self.labels_dir is None:
            return None
        path = self.labels_dir / self.label_pattern.format(id=rec.id)
        if not path.is_file():  # sparse annotation: only some frames are labelled
            return None
        try:
            return self.read_index_image(path, native_size, "label")
        except dio.IncompleteImageError as exc:  # the frame is still usable, just not scored
            import warnings

            warnings.warn(
                f"{self.name}: frame {rec.id}: {exc}; the frame is used without labels",
                RuntimeWarning,
                stacklevel=3,
            )
            return None

    def _decoder_text(self) -> str:
        if self.depth_decoder == "scale":
            return f"depth_scale={self.depth_scale:g}"
        return f"depth_decoder={self.depth_decoder}"

    def __repr__(self) -> str:
        i = self.intrinsics
        return f"{type(self).__name__}({self.root}, {len(self)} frames, {i.width}x{i.height})"
