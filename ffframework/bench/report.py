"""Writing benchmark results: a JSON file and a marked section of ``docs/benchmarks.md``.

Every benchmark (``ffusion bench NAME``) writes its records as JSON to ``--out``
and replaces the text between ``<!-- bench:NAME -->`` and ``<!-- /bench:NAME -->``
in the benchmarks page, so the page always shows the latest measured numbers.
"""

from __future__ import annotations

import os
import platform
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

from ffframework.io.atomic import write_json
from ffframework.io.tables import markdown_table

__all__ = [
    "DOCS_PAGE",
    "load_average",
    "machine_info",
    "markdown_table",
    "update_docs_section",
    "write_json",
]

DOCS_PAGE = Path(__file__).resolve().parents[2] / "docs" / "benchmarks.md"


def load_average() -> float | None:
    """1-minute system load average (other processes sharing the cores); None without one."""
    try:
        return round(os.getloadavg()[0], 2)
    except (AttributeError, OSError):  # pragma: no cover - Windows
        return None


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
