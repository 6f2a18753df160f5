"""Atomic file writes for every output of a run (maps, metrics, trajectories, benchmarks).

:func:`atomic_write` writes into a temporary file in the same folder named
``.<name>.<pid>.<random>.tmp``, flushes and fsyncs it, gives it the usual file mode
(``0666`` less the umask), renames it over the target (``os.replace``) and fsyncs the
folder, so an interrupted write leaves the previous file intact and a completed one
survives a power cut. Temporary files of this pattern whose writing process is gone
are deleted first. Imports nothing heavy: the benchmark writers and the CLI use it too.
"""

from __future__ import annotations

import json
import os
import re
import secrets
import time
from collections.abc import Callable
from pathlib import Path
from typing import IO, Any

__all__ = [
    "PROCESS_START",
    "atomic_write",
    "file_mode",
    "remove_stale_temp_files",
    "write_json",
    "write_text",
]

_TEMP_RE = re.compile(r"^\.(?P<name>.+?)\.(?:(?P<pid>\d+)\.)?[A-Za-z0-9_]{6,16}\.tmp$")


def _process_start() -> float:
    """Wall-clock time this process started (Linux ``/proc``; else this module's import)."""
    try:
        stat = Path("/proc/self/stat").read_text()
        ticks = int(stat.rsplit(")", 1)[1].split()[19])
        btime = next(
            int(line.split()[1])
            for line in Path("/proc/stat").read_text().splitlines()
            if line.startswith("btime")
        )
        return btime + ticks / os.sysconf("SC_CLK_TCK")
    except (OSError, ValueError, IndexError, StopIteration):
        return _IMPORTED


_IMPORTED = time.time()
PROCESS_START = _process_start()


def file_mode() -> int:
    """The mode a plain ``open(path, "w")`` would give a new file: ``0o666`` less the umask."""
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("Umask:"):
                return 0o666 & ~int(line.split()[1], 8)
    except (OSError, ValueError):
        pass
    mask = os.umask(0o022)
    os.umask(mask)
    return 0o666 & ~mask


def _pid_alive(pid: int) -> bool:
    if pid == os.getpid():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except (PermissionError, OverflowError):
        return pid < 2**22  # someone else's live process (or a pid out of range: dead)
    return True


def remove_stale_temp_files(
    folder: str | os.PathLike[str], names: set[str] | None = None
) -> list[Path]:
    """Delete temporary files of :func:`atomic_write` left behind by crashed processes.

    A file counts as stale when its name has the pattern ``.<name>.[<pid>.]<random>.tmp``
    (``<name>`` in ``names`` when given) and the process that wrote it is gone: the
    ``<pid>`` in its name is no running process, or, for names without a pid (older
    versions, other writers), it was last modified before this process started.

    Returns:
        The files deleted.
    """
    removed: list[Path] = []
    try:
        entries = list(os.scandir(folder))
    except OSError:
        return removed
    for entry in entries:
        m = _TEMP_RE.match(entry.name)
        if m is None or (names is not None and m["name"] not in names):
            continue
        try:
            if not entry.is_file(follow_symlinks=False):
                continue
            if m["pid"] is not None:
                if _pid_alive(int(m["pid"])):
                    continue
            elif entry.stat(follow_symlinks=False).st_mtime >= PROCESS_START:
                continue
            os.unlink(entry.path)
            removed.append(Path(entry.path))
        except OSError:
            continue
    return removed


def _fsync_dir(folder: Path) -> None:
    try:
        fd = os.open(folder, os.O_RDONLY | getattr(os, "O_DIRECTORY", 0))
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def atomic_write(path: str | os.PathLike[str], write: Callable[[IO[bytes]], None]) -> Path:
    """Write a file atomically: ``write(fh)`` into a temporary file, fsync, rename, fsync dir.

    The file gets :func:`file_mode`; stale temporary files of earlier crashes with the
    same target name are deleted first (:func:`remove_stale_temp_files`).

    Returns:
        The path written.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    remove_stale_temp_files(path.parent, {path.name})
    tmp = path.parent / f".{path.name}.{os.getpid()}.{secrets.token_hex(4)}.tmp"
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    try:
        with os.fdopen(fd, "wb") as fh:
            write(fh)
            fh.flush()
            os.fsync(fh.fileno())
            os.fchmod(fh.fileno(), file_mode())
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    _fsync_dir(path.parent)
    return path


def write_text(path: str | os.PathLike[str], text: str) -> Path:
    """Write UTF-8 text atomically (:func:`atomic_write`)."""
    return atomic_write(path, lambda fh: fh.write(text.encode("utf-8")))


def write_json(path: str | os.PathLike[str], data: Any) -> Path:
    """Write JSON (indented, one trailing newline) atomically (:func:`atomic_write`)."""
    return write_text(path, json.dumps(data, indent=2) + "\n")
