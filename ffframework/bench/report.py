"""Writing benchmark results: a JSON file, and a markdown table when asked for.

Every benchmark (``ffusion bench NAME``) writes its records as JSON to ``--out``; with
``--table PAGE`` it also replaces the text between ``<!-- bench:NAME -->`` and
``<!-- /bench:NAME -->`` of ``PAGE`` (created when missing) with its tables. Both paths
are the user's: nothing is written next to the installed package. The project's own
``docs/benchmarks.md`` is refreshed by ``make bench``, which passes it as ``--table``.
"""

from __future__ import annotations

import argparse
import os
import platform
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

from ffframework.io.atomic import write_json
from ffframework.io.tables import markdown_table

__all__ = [
    "add_table_argument",
    "load_average",
    "machine_info",
    "markdown_table",
    "update_docs_section",
    "write_json",
]


def add_table_argument(parser: argparse.ArgumentParser) -> None:
    """``--table PAGE``: also write the tables into PAGE's section (``args.table``, or None).

    ``--docs-page`` and ``--docs`` are older names of it; ``--no-docs`` is accepted and
    does nothing (writing no table is the default).
    """
    parser.add_argument(
        "--table",
        "--docs-page",
        "--docs",
        dest="table",
        default=None,
        metavar="PAGE",
        help="also write the results as markdown tables into the <!-- bench:NAME --> section "
        "of PAGE (e.g. docs/benchmarks.md; created when missing)",
    )
    parser.add_argument("--no-docs", action="store_true", help=argparse.SUPPRESS)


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


def update_docs_section(name: str, body: str, page: str | os.PathLike[str]) -> Path:
    """Replace (or append) the ``<!-- bench:NAME -->`` section of the markdown file ``page``."""
    page = Path(page)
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
