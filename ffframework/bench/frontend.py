"""``ffusion bench frontend``: milliseconds per 640x480 frame of every built-in front-end.

Each front-end is built with its default config (``dino_vits16`` with seeded random
weights of the real ViT-S/16 shape and ``clip`` from a random checkpoint with CLIP
ViT-B/16's vision tower, since their checkpoints are user-supplied: speed does not depend
on the weight values), run ``--warmup`` times, then timed ``--repeats``
times on one frame already on the device (synchronising CUDA); the median, 90th
percentile and minimum are reported.
Results go to ``--out`` (JSON) and, with ``--table PAGE``, the ``frontend`` section of ``PAGE``.
"""

from __future__ import annotations

import argparse
import importlib
import statistics
import sys
import tempfile
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from ffframework.bench.report import add_table_argument

DEFAULT_OPTIONS = (
    "efficientnet_lite0",
    "efficientnet_lite1",
    "efficientnet_lite2",
    "dinov2_s14",
    "dino_vits16",
    "clip",
    "random_projection",
)
# Options that need a user file get a weight-free build of the same architecture.
_TIMING_OVERRIDES: dict[str, dict[str, Any]] = {"dino_vits16": {"pretrained": False}}
# ... or a random checkpoint of the real shape, written once into a temporary folder.
_TIMING_FACTORIES: dict[str, str] = {
    "clip": "ffframework.frontends.clip_fixtures:vit_b16_timing_factory",
}


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="ffusion bench frontend", description=__doc__.splitlines()[0])
    p.add_argument("--out", required=True, help="JSON file to write")
    p.add_argument("--device", default="cpu", help="cpu | cuda | cuda:N (default cpu)")
    p.add_argument("--options", nargs="+", default=list(DEFAULT_OPTIONS), help="front-ends to time")
    p.add_argument("--width", type=int, default=640)
    p.add_argument("--height", type=int, default=480)
    p.add_argument("--warmup", type=int, default=2, help="untimed runs first (default 2)")
    p.add_argument("--repeats", type=int, default=10, help="timed runs (default 10)")
    p.add_argument("--threads", type=int, default=None, help="torch CPU threads (default: torch's)")
    p.add_argument("--seed", type=int, default=0)
    add_table_argument(p)
    return p


def _sync(device: str) -> None:
    import torch

    if device.startswith("cuda"):
        torch.cuda.synchronize(torch.device(device))


def time_frontend(
    name: str, device: str, hw: tuple[int, int], warmup: int, repeats: int, seed: int = 0
) -> dict[str, Any]:
    """Build ``frontend/name`` on ``device`` and time its forward on one ``(H, W)`` frame.

    Returns:
        A record: option, feature_dim, stride, input (network input ``HxW``), output
        (``H'xW'``), ms_median, ms_p90, ms_min, repeats, note.
    """
    import torch

    from ffframework.plugins.registry import build_by_name

    overrides = dict(_TIMING_OVERRIDES.get(name, {}))
    with tempfile.TemporaryDirectory(prefix="ffusion-bench-") as tmp:
        if name in _TIMING_FACTORIES:
            module, func = _TIMING_FACTORIES[name].split(":")
            overrides.update(getattr(importlib.import_module(module), func)(tmp))
            random_weights = True
        else:
            random_weights = overrides.get("pretrained") is False
        fe = build_by_name("frontend", name, overrides).to(device)
    gen = torch.Generator().manual_seed(seed)
    rgb = torch.rand(1, 3, *hw, generator=gen).to(device)
    for _ in range(max(0, warmup)):
        out = fe(rgb)
    _sync(device)
    times, cpu = [], []
    for _ in range(max(1, repeats)):
        c0, t0 = time.thread_time(), time.perf_counter()
        out = fe(rgb)
        _sync(device)
        times.append((time.perf_counter() - t0) * 1e3)
        cpu.append((time.thread_time() - c0) * 1e3)
    times.sort()
    in_hw = fe.input_size(hw) if hasattr(fe, "input_size") else hw
    return {
        "option": name,
        "feature_dim": int(fe.feature_dim),
        "stride": int(fe.stride),
        "input": f"{in_hw[1]}x{in_hw[0]}",
        "output": f"{out.shape[-1]}x{out.shape[-2]}",
        "ms_median": statistics.median(times),
        "ms_p90": times[min(len(times) - 1, int(round(0.9 * (len(times) - 1))))],
        "ms_min": times[0],
        # CPU time of this thread: with one torch thread on a shared machine, the time the
        # frame takes on an idle core (wall times then also count other processes' turns)
        "cpu_ms_median": statistics.median(cpu),
        "repeats": len(times),
        "note": "random weights (timing only)" if random_weights else "",
    }


def main(argv: Sequence[str] | None = None) -> int:
    """Run the benchmark; returns a process exit code."""
    args = _parser().parse_args(list(argv) if argv is not None else None)
    import torch

    from ffframework.bench.report import (
        load_average,
        machine_info,
        update_docs_section,
        write_json,
    )

    if args.device.startswith("cuda") and not torch.cuda.is_available():
        print("ffusion bench frontend: --device cuda but CUDA is not available", file=sys.stderr)
        return 2
    if args.threads:
        torch.set_num_threads(args.threads)
    hw = (args.height, args.width)
    load_before = load_average()
    records = []
    for name in args.options:
        rec = time_frontend(name, args.device, hw, args.warmup, args.repeats, args.seed)
        print(
            f"{name:<20} {rec['feature_dim']:>5}-d stride {rec['stride']:>2} "
            f"{rec['input']:>8} -> {rec['output']:>6}: {rec['ms_median']:9.1f} ms/frame (median)"
        )
        records.append(rec)
    info = machine_info(args.device)
    info["load_average_1m"] = [load_before, load_average()]  # other processes on the cores
    result = {
        "benchmark": "frontend",
        "frame": f"{args.width}x{args.height}",
        "machine": info,
        "records": records,
    }
    write_json(args.out, result)
    if args.table:
        update_docs_section("frontend", docs_body(result, args.out), args.table)
    return 0


def docs_body(result: dict[str, Any], out: str | Path) -> str:
    """The markdown of the ``frontend`` section of the benchmarks page."""
    from ffframework.bench.report import markdown_table

    m = result["machine"]
    where = (
        m.get("device_name")
        or f"{m['processor']}, {m['cpu_count']} cores, {m['torch_threads']} torch threads"
    )
    cols = ["option", "feature_dim", "stride", "input", "output", "ms_median", "ms_p90", "ms_min"]
    cols += ["cpu_ms_median", "note"]
    return "\n".join(
        [
            "## Feature front-ends",
            "",
            f"Milliseconds per {result['frame']} frame (batch 1, after warm-up; median, 90th "
            "percentile and minimum; the frame is already on the device), including the "
            "module's own resizing and normalisation. The paper runs the front-end at the "
            "mapping rate (2 Hz), i.e. a budget of 500 ms per keyframe. `cpu_ms_median` is "
            "the CPU time of the timing thread per frame (with one torch thread: the time on "
            "an idle core, whatever else the machine runs).",
            "",
            f"Measured on `{m['device']}` ({where}), torch {m['torch']}, {m['date']}."
            + _load_note(m),
            f"Command: `ffusion bench frontend --out {out} --device {m['device']}`.",
            "",
            markdown_table([_readable(r) for r in result["records"]], cols),
        ]
    )


def _readable(record: dict[str, Any]) -> dict[str, Any]:
    """Times of 100 ms and more as whole milliseconds (the table shows floats to 3 digits)."""
    out = dict(record)
    for key in ("ms_median", "ms_p90", "ms_min", "cpu_ms_median"):
        if isinstance(out.get(key), float) and out[key] >= 100:
            out[key] = int(round(out[key]))
    return out


def _load_note(machine: dict[str, Any]) -> str:
    """A sentence on the CPU load (1-minute average before and after the run), CPU runs only."""
    load = machine.get("load_average_1m")
    if not load or None in load or machine.get("device", "cpu") != "cpu":
        return ""
    cores = machine.get("cpu_count") or 1
    note = f" 1-minute load average {load[0]:.1f} before and {load[1]:.1f} after the run."
    if load[0] > 0.5 * cores:
        note += f" Other processes were using the {cores} cores: read these times as upper bounds."
    return note


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
