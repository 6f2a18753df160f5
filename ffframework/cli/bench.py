"""``ffusion bench NAME ...``: dispatch to the benchmark modules.

Each benchmark is a module with ``main(argv) -> int`` that takes at least
``--out FILE`` (JSON) and, with ``--table PAGE``, writes its tables into ``PAGE``
(``make bench`` passes ``docs/benchmarks.md``).
"""

from __future__ import annotations

import importlib
import importlib.util
import sys
from collections.abc import Sequence

BENCHMARKS: dict[str, tuple[str, str]] = {
    "render": (
        "ffframework.bench.render",
        "mapping-step cost of naive vs latent rendering over k",
    ),
    "mapping": (
        "ffframework.bench.mapping",
        "ms per mapping step of the run's mapper, per scene option (MLP vs grid)",
    ),
    "frontend": ("ffframework.bench.frontend", "ms per 640x480 frame of each feature front-end"),
    "slam": (
        "ffframework.bench.slam",
        "ATE and real-time rates of the online loop on real sequences",
    ),
    "viz": ("ffframework.bench.viz", "per-frame cost of rerun logging (light items, renders, map)"),
    "readout": ("ffframework.bench.readout", "seconds to segment one 640x480 view, per readout"),
}


def _available() -> dict[str, tuple[str, str]]:
    return {k: v for k, v in BENCHMARKS.items() if importlib.util.find_spec(v[0]) is not None}


def main(argv: Sequence[str]) -> int:
    """Run ``ffusion bench NAME [options]``."""
    avail = _available()
    args = list(argv)
    if not args or args[0] in ("-h", "--help"):
        print("usage: ffusion bench NAME [--out FILE] [options]\n\nbenchmarks:")
        for name, (_, desc) in avail.items():
            print(f"  {name:<10} {desc}")
        return 0
    if args[0] not in avail:
        print(
            f"ffusion bench: unknown benchmark {args[0]!r}; available: {', '.join(avail)}",
            file=sys.stderr,
        )
        return 2
    module = importlib.import_module(avail[args[0]][0])
    return int(module.main(args[1:]) or 0)
