"""Writing benchmark results: a JSON file and a marked section of ``docs/benchmarks.md``.

Every benchmark (``ffusion bench NAME``) writes its records as JSON to ``--out``
and replaces the text between ``<!-- bench:NAME -->`` and ``<!-- /bench:NAME -->``
in the benchmarks page, so the page always shows the latest measured numbers.
"""

from __future__ import annotations

import os
import platform
from collections.abc import Mapping, Sequence
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

DOCS_PAGE = Path(__file__).resolve().parents[1] / "docs" / "benchmarks.md"


def machine_info(device: str = "cpu") -> dict[str, Any]:
    """Where a benchmark ran: host CPU, core count, torch version and device name."""
    import torch

    info: dict[str, Any] = {
        "platform": platform.platform(),
        "processor": platform.processor() or platform.machine(),
        "cpu_count": os.cpu_count(),
        "torch": torch.__version__,
        "torch_threads": torch.get_num_threads(),
        "device": device,
        "date": datetime.now(timezone.utc).strftime("%Y-%m-%d %H:%M UTC"),
    }
    if device.startswith("cuda") and torch.cuda.is_available():
        info["device_name"] = torch.cuda.get_device_name(torch.device(device))
    return info


def write_json_atomic(path: str | os.PathLike[str], data: Any) -> Path:
    """Write JSON to ``path`` atomically (:func:`ffframework.atomic_files.write_json`)."""
    from ffframework.atomic_files import write_json

    return write_json(path, data)


def markdown_table(records: Sequence[Mapping[str, Any]], columns: Sequence[str]) -> str:
    """A markdown table of ``records`` restricted to ``columns`` (floats: 3 significant digits)."""

    def fmt(v: Any) -> str:
        if isinstance(v, float):
            return f"{v:.3g}" if abs(v) < 1e4 else f"{v:.0f}"
        return "" if v is None else str(v)

    lines = ["| " + " | ".join(columns) + " |", "|" + "---|" * len(columns)]
    lines += ["| " + " | ".join(fmt(r.get(c)) for c in columns) + " |" for r in records]
    return "\n".join(lines)


def update_docs_section(name: str, body: str, page: str | os.PathLike[str] | None = None) -> Path:
    """Replace (or append) the ``<!-- bench:NAME -->`` section of the benchmarks page."""
    page = Path(page) if page is not None else DOCS_PAGE
    start, end = f"<!-- bench:{name} -->", f"<!-- /bench:{name} -->"
    text = page.read_text() if page.exists() else "# Benchmarks\n"
    block = f"{start}\n{body.rstrip()}\n{end}"
    if start in text and end in text:
        head, rest = text.split(start, 1)
        _, tail = rest.split(end, 1)
        text = head + block + tail
    else:
        text = text.rstrip() + "\n\n" + block + "\n"
    page.parent.mkdir(parents=True, exist_ok=True)
    page.write_text(text)
    return page
