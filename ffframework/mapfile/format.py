"""Saved maps: one file, written atomically, with a format version and a checksum.

A map file is a ``torch.save`` dictionary holding the network and renderer weights,
the keyframes (ids, poses and the sparse data needed to go on mapping: depth,
compact colour, feature maps), the trajectory, the clicks and class names, the
config (as text, for the record, without secrets such as the web token), the
*components* (for each of ``renderer``, ``encoder``, ``scene``, ... the registered
option name and its settings, so loading builds registered options only) and the
versions that wrote it. A SHA-256 over the tensors and the metadata is stored with
it.

Writes go through :func:`atomic_write`: a temporary file in the same folder named
``.<name>.<pid>.<random>.tmp``, flushed and fsynced, given the usual file mode
(``0666`` less the umask, as every output of a run), renamed over the target
(``os.replace``), then the folder is fsynced, so an interrupted save leaves the
previous file intact and a completed one survives a power cut. Temporary files of
this pattern whose writing process is gone (crashed or killed earlier) are deleted
first.

Loading (:func:`load_map`) refuses, with a one-line :class:`MapFormatError`, a file
that is not a map, a format version it does not read, a checksum that does not match,
missing or mistyped fields and non-finite tensors. Only plain containers and tensors
are stored, so it loads with ``weights_only=True``.
"""

from __future__ import annotations

import hashlib
import math
import os
import platform
import warnings
from collections.abc import Mapping
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

import torch

from ffframework import __version__
from ffframework.interfaces import Intrinsics

# the file helpers are re-exported: callers of the map's writer use them
from ffframework.io.atomic import (
    atomic_write,
    file_mode,
    remove_stale_temp_files,
    write_json,
    write_text,
)
from ffframework.slam.state import Keyframe, SlamState

__all__ = [
    "FORMAT",
    "FORMAT_VERSION",
    "READABLE_VERSIONS",
    "MapFormatError",
    "save_map",
    "load_map",
    "payload_checksum",
    "atomic_write",
    "write_text",
    "write_json",
    "remove_stale_temp_files",
    "file_mode",
    "strip_secrets",
    "validate_payload",
    "components_payload",
    "keyframes_payload",
    "keyframes_from_payload",
]

FORMAT = "ffframework-map"
#: Bumped whenever the layout changes incompatibly. 2: option names and checksum.
FORMAT_VERSION = 2
#: Format versions :func:`load_map` reads (1: no checksum, components from ``_target_``).
READABLE_VERSIONS = (1, 2)
#: Config keys whose values are secrets and never written into a map.
SECRET_KEYS = frozenset({"token"})


class MapFormatError(ValueError):
    """A file that is not a valid ffframework map: unreadable, corrupt, crafted or too new."""

    def __init__(self, message: str) -> None:
        super().__init__(one_line(message))


def one_line(text: str, limit: int = 400) -> str:
    """``text`` on one line (whitespace runs folded), at most ``limit`` characters."""
    flat = " ".join(str(text).split())
    return flat if len(flat) <= limit else flat[: limit - 3] + "..."


def versions() -> dict[str, str]:
    """Versions of what wrote a map."""
    return {
        "ffframework": str(__version__),
        "torch": str(torch.__version__),
        "python": platform.python_version(),
    }


# ---------------------------------------------------------------------- checksum


def _feed(h: Any, obj: Any, where: str) -> None:
    if isinstance(obj, torch.Tensor):
        if obj.layout != torch.strided:
            raise TypeError(f"{where}: a {obj.layout} tensor cannot be stored")
        t = obj.detach().cpu().contiguous()
        h.update(f"T{t.dtype}{tuple(t.shape)}|".encode())
        if t.numel():
            h.update(t.reshape(-1).view(torch.uint8).numpy().data)
    elif isinstance(obj, Mapping):
        h.update(f"D{len(obj)}|".encode())
        for key in sorted(obj, key=lambda k: (type(k).__name__, repr(k))):
            _feed(h, key, where)
            _feed(h, obj[key], f"{where}.{key}")
    elif isinstance(obj, list | tuple):
        h.update(f"L{len(obj)}|".encode())
        for i, item in enumerate(obj):
            _feed(h, item, f"{where}[{i}]")
    elif isinstance(obj, str):
        b = obj.encode("utf-8", "surrogatepass")
        h.update(f"S{len(b)}|".encode() + b)
    elif isinstance(obj, bool):
        h.update(b"B1" if obj else b"B0")
    elif isinstance(obj, int):
        h.update(f"I{obj}|".encode())
    elif isinstance(obj, float):
        h.update(f"F{obj.hex()}|".encode())
    elif obj is None:
        h.update(b"N")
    else:
        raise TypeError(f"{where}: a {type(obj).__name__} cannot be stored in a map")


def payload_checksum(data: Mapping[str, Any]) -> str:
    """SHA-256 (hex) over every tensor and value of ``data`` except its ``checksum`` entry.

    Raises:
        TypeError: ``data`` holds something other than tensors and plain data.
    """
    h = hashlib.sha256()
    _feed(h, {k: v for k, v in data.items() if k != "checksum"}, "map")
    return h.hexdigest()


# ---------------------------------------------------------------------- config


def strip_secrets(cfg: Any) -> Any:
    """A copy of a plain config container with every secret (``token``) set to None."""
    if isinstance(cfg, Mapping):
        return {k: None if k in SECRET_KEYS else strip_secrets(v) for k, v in cfg.items()}
    if isinstance(cfg, list | tuple):
        return [strip_secrets(v) for v in cfg]
    return cfg


# ---------------------------------------------------------------------- save / load


def save_map(path: str | os.PathLike[str], payload: dict[str, Any]) -> Path:
    """Write ``payload`` (plus format, version and checksum fields) to ``path`` atomically.

    Returns:
        The path written.
    """
    data = dict(payload)
    data.pop("checksum", None)
    data.update(
        format=FORMAT,
        format_version=FORMAT_VERSION,
        versions=versions(),
        created=datetime.now(timezone.utc).isoformat(timespec="seconds"),
    )
    data["checksum"] = {"algorithm": "sha256", "hex": payload_checksum(data)}
    return atomic_write(path, lambda fh: torch.save(data, fh))


def _fail(path: Path, what: str) -> MapFormatError:
    return MapFormatError(f"{path}: {what}")


def _is_int(x: Any) -> bool:
    return isinstance(x, int) and not isinstance(x, bool)


def _is_num(x: Any) -> bool:
    return isinstance(x, int | float) and not isinstance(x, bool)


def _tensor(path: Path, value: Any, where: str, ndim: int | None = None) -> torch.Tensor:
    if not isinstance(value, torch.Tensor) or value.layout != torch.strided:
        raise _fail(path, f"{where} is a {type(value).__name__}, not a tensor")
    if ndim is not None and value.dim() != ndim:
        raise _fail(path, f"{where} has shape {tuple(value.shape)}, expected {ndim} dimensions")
    if (value.is_floating_point() or value.is_complex()) and not bool(torch.isfinite(value).all()):
        bad = int((~torch.isfinite(value)).sum())
        raise _fail(path, f"{where} holds {bad} non-finite values (NaN or infinity)")
    return value


def _pose(path: Path, value: Any, where: str, finite: bool = True) -> None:
    if not isinstance(value, torch.Tensor) or tuple(value.shape) != (4, 4):
        shape = tuple(value.shape) if isinstance(value, torch.Tensor) else type(value).__name__
        raise _fail(path, f"{where} must be a (4, 4) pose, got {shape}")
    if finite:
        _tensor(path, value, where)


def _weights(path: Path, value: Any, where: str) -> None:
    if not isinstance(value, Mapping) or not all(isinstance(k, str) for k in value):
        raise _fail(path, f"{where} must map parameter names to tensors")
    for k, v in value.items():
        _tensor(path, v, f"{where}[{k!r}]")


def validate_payload(data: Mapping[str, Any], path: str | os.PathLike[str] = "map") -> None:
    """Check the fields of a loaded map: types, shapes, finite tensors.

    The sections are checked in a fixed order, so the same file always names the same
    problem.

    Raises:
        MapFormatError: The first problem found, named.
    """
    path = Path(path)
    _check_required(path, data)
    _check_model(path, data)
    clicks = _list(path, data["clicks"], "clicks")
    _check_counters(path, data["counters"])
    for i, kf in enumerate(_list(path, data["keyframes"], "keyframes")):
        _keyframe(path, kf, f"keyframe {i}")
    _check_trajectory(path, data["trajectory"])
    _check_gt_poses(path, data.get("gt_poses", {}))
    pending = _list(path, data.get("pending_clicks", []), "pending_clicks")
    _check_clicks(path, clicks, pending)
    _check_lost_reasons(path, data.get("lost_reasons", {}))
    _check_skipped_frames(path, data.get("skipped_frames", []))
    _check_components(path, data.get("components"))


def _check_required(path: Path, data: Mapping[str, Any]) -> None:
    """Every field a map must hold is there."""
    required = (
        "config", "scene", "renderer", "feature_dim", "scene_feature_dim", "num_classes",
        "class_names", "clicks", "keyframes", "trajectory", "next_frame", "counters",
    )  # fmt: skip
    missing = [k for k in required if k not in data]
    if missing:
        raise _fail(path, f"missing map fields {missing}")


def _check_model(path: Path, data: Mapping[str, Any]) -> None:
    """The config text, the weights, the feature sizes, the frame counter and the classes."""
    if not isinstance(data["config"], str | Mapping):
        raise _fail(path, "config must be text")
    _weights(path, data["scene"], "scene weights")
    _weights(path, data["renderer"], "renderer weights")
    for key in ("feature_dim", "scene_feature_dim", "next_frame"):
        if not _is_int(data[key]) or not 0 <= data[key] < 2**31:
            raise _fail(path, f"{key} must be a non-negative integer, got {data[key]!r:.40}")
    if not _is_int(data["num_classes"]) or not 0 <= data["num_classes"] <= 100_000:
        raise _fail(
            path, f"num_classes must be an integer in 0..100000, got {data['num_classes']!r:.40}"
        )
    names = data["class_names"]
    if not isinstance(names, list) or not all(isinstance(n, str) for n in names):
        raise _fail(path, "class_names must be a list of strings")


def _list(path: Path, value: Any, name: str) -> list:
    """``value`` itself when it is a list."""
    if not isinstance(value, list):
        raise _fail(path, f"{name} must be a list")
    return value


def _check_counters(path: Path, counters: Any) -> None:
    """The run's counters: names to integers."""
    if not isinstance(counters, Mapping) or not all(
        isinstance(k, str) and _is_int(v) for k, v in counters.items()
    ):
        raise _fail(path, "counters must map names to integers")


def _check_trajectory(path: Path, traj: Any) -> None:
    """Frames, timestamps, ``(N, 4, 4)`` finite poses and good flags, all of one length."""
    if not isinstance(traj, Mapping) or not {"frames", "timestamps", "poses", "good"} <= set(traj):
        raise _fail(path, "trajectory must hold frames, timestamps, poses and good")
    frames, ts, poses, good = traj["frames"], traj["timestamps"], traj["poses"], traj["good"]
    if not isinstance(frames, list) or not all(_is_int(f) for f in frames):
        raise _fail(path, "trajectory frames must be a list of integers")
    if not isinstance(ts, list) or not all(_is_num(t) for t in ts):
        raise _fail(path, "trajectory timestamps must be a list of numbers")
    if not isinstance(good, list) or not all(isinstance(g, bool) for g in good):
        raise _fail(path, "trajectory good must be a list of booleans")
    n = len(frames)
    if not (isinstance(poses, torch.Tensor) and n == 0 and poses.numel() == 0):
        _tensor(path, poses, "trajectory poses", 3)
        if tuple(poses.shape) != (n, 4, 4):
            raise _fail(path, f"trajectory poses have shape {tuple(poses.shape)} for {n} frames")
    if len(ts) != n or len(good) != n:
        raise _fail(path, f"trajectory has {n} frames but {len(ts)} timestamps, {len(good)} flags")


def _check_gt_poses(path: Path, gt: Any) -> None:
    """Ground-truth poses by frame index (``(4, 4)``, NaN allowed for unknown ones)."""
    if not isinstance(gt, Mapping) or not all(_is_int(k) for k in gt):
        raise _fail(path, "gt_poses must map frame indices to poses")
    for k, v in gt.items():
        _pose(path, v, f"ground-truth pose of frame {k}", finite=False)


def _check_clicks(path: Path, clicks: list, pending: list) -> None:
    """Every click and pending click is ``{frame: int, u, v: finite numbers, class: str}``."""
    for i, c in enumerate([*clicks, *pending]):
        ok = (
            isinstance(c, Mapping)
            and _is_int(c.get("frame"))
            and _is_num(c.get("u"))
            and _is_num(c.get("v"))
            and math.isfinite(c["u"])
            and math.isfinite(c["v"])
            and isinstance(c.get("class"), str)
        )
        if not ok:
            kind = "click" if i < len(clicks) else "pending click"
            raise _fail(
                path, f"{kind} {i} must be {{frame: int, u, v: finite numbers, class: str}}"
            )


def _check_lost_reasons(path: Path, lost: Any) -> None:
    """Why tracking was lost, by frame index."""
    if not isinstance(lost, Mapping) or not all(
        _is_int(k) and isinstance(v, str) for k, v in lost.items()
    ):
        raise _fail(path, "lost_reasons must map frame indices to text")


def _check_skipped_frames(path: Path, skipped: Any) -> None:
    """The frames the run skipped: ``{frame: int, file: str or None, reason: str}`` each."""
    if not isinstance(skipped, list) or not all(
        isinstance(s, Mapping)
        and _is_int(s.get("frame"))
        and isinstance(s.get("reason"), str)
        and (s.get("file") is None or isinstance(s.get("file"), str))
        for s in skipped
    ):
        raise _fail(path, "skipped_frames must be a list of {frame: int, file, reason: str}")


def _check_components(path: Path, comps: Any) -> None:
    """The registered option and settings of each component group (absent in old maps)."""
    if comps is None:
        return
    if not isinstance(comps, Mapping):
        raise _fail(path, "components must be a mapping")
    for group, entry in comps.items():
        if (
            not isinstance(group, str)
            or not isinstance(entry, Mapping)
            or not (entry.get("option") is None or isinstance(entry.get("option"), str))
            or not isinstance(entry.get("config"), Mapping)
        ):
            raise _fail(path, f"component {group!r} must be {{option: name, config: mapping}}")


def _keyframe(path: Path, kf: Any, where: str) -> None:
    """One keyframe: ids, camera, depth and colour of the camera's size, finite pose, flags."""
    keys = {"id", "frame_index", "timestamp", "intrinsics", "rgb", "depth", "pose", "fixed"}
    if not isinstance(kf, Mapping) or not keys <= set(kf):
        raise _fail(path, f"{where} must hold {sorted(keys)}")
    if not _is_int(kf["id"]) or not _is_int(kf["frame_index"]) or not _is_num(kf["timestamp"]):
        raise _fail(path, f"{where}: id and frame_index must be integers, timestamp a number")
    intr = kf["intrinsics"]
    if (
        not isinstance(intr, list | tuple)
        or len(intr) != 6
        or not all(_is_num(x) and math.isfinite(x) for x in intr)
        or not (intr[0] > 0 and intr[1] > 0 and _is_int(intr[4]) and _is_int(intr[5]))
        or not (0 < intr[4] <= 1 << 15 and 0 < intr[5] <= 1 << 15)
    ):
        raise _fail(path, f"{where}: intrinsics must be [fx>0, fy>0, cx, cy, width, height]")
    w, h = int(intr[4]), int(intr[5])
    depth = _tensor(path, kf["depth"], f"{where} depth", 2)
    if tuple(depth.shape) != (h, w):
        raise _fail(path, f"{where} depth is {tuple(depth.shape)}, its camera {h}x{w}")
    if bool((depth < 0).any()):
        raise _fail(path, f"{where} depth holds negative values")
    rgb = _tensor(path, kf["rgb"], f"{where} colour", 3)
    if tuple(rgb.shape) != (h, w, 3):
        raise _fail(path, f"{where} colour is {tuple(rgb.shape)}, expected ({h}, {w}, 3)")
    if kf.get("features") is not None:
        _tensor(path, kf["features"], f"{where} features", 3)
    _pose(path, kf["pose"], f"{where} pose")
    if not isinstance(kf["fixed"], bool):
        raise _fail(path, f"{where}: fixed must be a boolean")
    if "loss" in kf and not _is_num(kf["loss"]):
        raise _fail(path, f"{where}: loss must be a number")


def load_map(
    path: str | os.PathLike[str], map_location: str | torch.device = "cpu"
) -> dict[str, Any]:
    """Read and check a map file.

    Args:
        path: The file.
        map_location: Where the tensors go (``torch.load``'s argument).

    Returns:
        The payload, its checksum verified and its fields checked (:func:`validate_payload`).

    Raises:
        FileNotFoundError: ``path`` does not exist.
        MapFormatError: Not an ffframework map, an incompatible format version, a checksum
            that does not match (a corrupt or edited file), or invalid content.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"map file {path} does not exist")
    try:
        data = torch.load(path, map_location=map_location, weights_only=True)
    except Exception as exc:  # noqa: BLE001 - reported with context
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else ""
        raise MapFormatError(
            f"{path} is not a readable ffframework map ({type(exc).__name__}: {first})"
        ) from exc
    if not isinstance(data, dict) or data.get("format") != FORMAT:
        raise MapFormatError(f"{path} is not an ffframework map (no '{FORMAT}' format marker)")
    version = data.get("format_version")
    # exactly an int: True or 1.0 compare equal to 1 but are not what a writer stores
    if type(version) is not int or version not in READABLE_VERSIONS:
        made = data.get("versions")
        made_by = made.get("ffframework") if isinstance(made, Mapping) else None
        raise MapFormatError(
            f"{path} has map format version {version!r:.20} (written by ffframework "
            f"{made_by or 'an unknown version'!s:.40}); this ffframework {__version__} reads "
            f"format versions {', '.join(map(str, READABLE_VERSIONS))}. Re-run the sequence to "
            "rebuild the map, or load it with the ffframework version that wrote it."
        )
    if version >= 2:
        stored = data.get("checksum")
        if not isinstance(stored, Mapping) or stored.get("algorithm") != "sha256":
            raise MapFormatError(f"{path}: the map has no SHA-256 checksum; it is incomplete")
        try:
            actual = payload_checksum(data)
        except TypeError as exc:
            raise MapFormatError(f"{path}: {exc}") from exc
        if actual != stored.get("hex"):
            raise MapFormatError(
                f"{path}: checksum mismatch (stored {str(stored.get('hex'))[:12]}..., content "
                f"{actual[:12]}...): the file is corrupt or was modified after it was saved"
            )
    validate_payload(data, path)
    return data


#: Groups whose registered option and settings a map records.
COMPONENT_GROUPS = ("frontend", "encoder", "scene", "renderer", "tracker", "keyframe")


def components_payload(
    cfg: Mapping[str, Any], names: Mapping[str, str] | None = None
) -> dict[str, dict[str, Any]]:
    """``{group: {"option": name, "config": settings}}`` of a plain run config, for a map.

    The option name is the one in ``names`` (Hydra's choices) when its implementation is
    the configured ``_target_``, else the registered option with that ``_target_`` whose
    structured config accepts the settings; None when no registered option fits (such a
    map cannot be opened by ``ffusion export`` / ``label``).
    """
    from ffframework.plugins import registry

    out: dict[str, dict[str, Any]] = {}
    for group in COMPONENT_GROUPS:
        node = cfg.get(group)
        if not isinstance(node, Mapping):
            continue
        settings = strip_secrets({k: v for k, v in node.items() if k != "_target_"})
        target = node.get("_target_")
        candidates = registry.options_with_target(group, str(target)) if target else []
        hint = (names or {}).get(group)
        if hint in candidates:
            candidates = [hint, *(c for c in candidates if c != hint)]
        name, problem = None, None
        for option in candidates:
            try:
                registry.check_config_fields(
                    registry.get(group, option).spec.config, settings, group
                )
            except registry.PluginConfigError as exc:
                problem = problem or exc
                continue
            name = option
            break
        if name is None:
            warnings.warn(
                f"saved map: no registered {group} option accepts the run's settings "
                f"(_target_ {target!r}: {problem or 'no option has this _target_'}); "
                "ffusion export / label will refuse this map",
                RuntimeWarning,
                stacklevel=2,
            )
        out[group] = {"option": name, "config": settings}
    return out


def keyframes_payload(state: SlamState) -> list[dict[str, Any]]:
    """The keyframes of ``state`` as plain dictionaries (poses folded, tensors on CPU)."""
    out = []
    for kf in state.keyframe_list():
        i = kf.intrinsics
        out.append(
            {
                "id": kf.id,
                "frame_index": kf.frame_index,
                "timestamp": kf.timestamp,
                "intrinsics": [i.fx, i.fy, i.cx, i.cy, i.width, i.height],
                "rgb": kf.rgb.cpu(),
                "depth": kf.depth.cpu(),
                "features": None if kf.features is None else kf.features.cpu(),
                "pose": kf.pose().cpu(),
                "fixed": kf.fixed,
                "loss": kf.loss,
            }
        )
    return out


def keyframes_from_payload(
    items: list[dict[str, Any]], device: torch.device | str
) -> list[Keyframe]:
    """Rebuild keyframes written by :func:`keyframes_payload`."""
    kfs = []
    for d in items:
        fx, fy, cx, cy, w, h = d["intrinsics"]
        fixed = bool(d["fixed"])
        kfs.append(
            Keyframe(
                id=int(d["id"]),
                frame_index=int(d["frame_index"]),
                timestamp=float(d["timestamp"]),
                intrinsics=Intrinsics(float(fx), float(fy), float(cx), float(cy), int(w), int(h)),
                rgb=d["rgb"].to(device),
                depth=d["depth"].to(device),
                base_pose=d["pose"].to(device=device, dtype=torch.float32),
                delta=torch.zeros(6, device=device, requires_grad=not fixed),
                features=None if d["features"] is None else d["features"].to(device),
                fixed=fixed,
                loss=float(d["loss"]),
            )
        )
    return kfs
