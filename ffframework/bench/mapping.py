"""``ffusion bench mapping``: ms per mapping step of the run's own mapper, per scene option.

Method: for each case (default ``mlp``: the run's defaults, and ``grid``: ``preset=grid``;
``--case NAME=OVERRIDE,...`` names others) the run config is composed exactly as
``ffusion run`` composes it (``conf/run.yaml``, the case's overrides, then ``--set``
overrides), the online system is built and fed the first ``--frames`` frames of the
dataset (lockstep, so the window holds real keyframes), and then
:meth:`ffframework.slam.mapper.Mapper.step` is timed on windows chosen as the run
chooses them. Per thread count (``--threads``, e.g. ``2,1``), ``--warmup`` untimed steps,
then ``--repeats`` timed steps, the options interleaved step by step (round-robin) so
both see the same machine load; ``step_ms`` is the median. ``--profile`` adds the
``torch.profiler`` table of the named cases' steps at the first thread count (where the
time goes, by operator, self CPU time).

The target (reported, not asserted): a mapping step of the defaults takes <= 100 ms on
2 cores.
"""

from __future__ import annotations

import argparse
import statistics
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

TARGET_MS = 100.0

#: The cases timed by default: the run's defaults (the MLP) and the grid map.
DEFAULT_CASES = {"mlp": [], "grid": ["preset=grid"]}


def build(overrides: Sequence[str], frames: int, seed: int) -> Any:
    """The online system of ``ffusion run *overrides`` after ``frames`` frames."""
    from ffframework.config.compose import compose_config
    from ffframework.plugins import registry
    from ffframework.slam.system import build_system

    cfg = compose_config("run", ["viz=none", "progress=false", f"seed={seed}", *overrides])
    system = build_system(cfg)
    dataset = registry.build("dataset", cfg["dataset"])
    for i in range(min(frames, len(dataset))):
        system.process_frame(dataset[i])
    return system


def _step(system: Any) -> float:
    win = system.mapper.window(None)
    t0 = time.perf_counter()
    system.mapper.step(win)
    if str(system.state.device).startswith("cuda"):
        import torch

        torch.cuda.synchronize()
    return (time.perf_counter() - t0) * 1000.0


def run(args: argparse.Namespace) -> dict[str, Any]:
    """Time every option at every thread count; return the JSON record."""
    import torch

    cases = dict(DEFAULT_CASES)
    if args.case:
        cases = {}
        for spec in args.case:
            name, _, over = spec.partition("=")
            cases[name.strip()] = [o for o in over.split(",") if o.strip()]
    scenes = list(cases)
    threads = [int(t) for t in args.threads.split(",") if t.strip()]
    systems = {s: build([*cases[s], *args.set], args.frames, args.seed) for s in scenes}
    from ffframework.bench.report import load_average, machine_info

    result: dict[str, Any] = {
        "benchmark": "mapping",
        "machine": machine_info(),
        "load_average_start": load_average(),
        "overrides": list(args.set),
        "frames": args.frames,
        "seed": args.seed,
        "target_ms": TARGET_MS,
        "cases": [],
    }
    for n in threads:
        torch.set_num_threads(n)
        samples: dict[str, list[float]] = {s: [] for s in scenes}
        for r in range(args.warmup + args.repeats):
            order = scenes[r % len(scenes) :] + scenes[: r % len(scenes)]
            for s in order:
                ms = _step(systems[s])
                if r >= args.warmup:
                    samples[s].append(ms)
        for s in scenes:
            scene = systems[s].scene
            result["cases"].append(
                {
                    "case": s,
                    "overrides": cases[s],
                    "scene": type(scene).__name__,
                    "threads": n,
                    "step_ms": statistics.median(samples[s]),
                    "samples_ms": samples[s],
                    "scene_params": sum(p.numel() for p in scene.parameters()),
                }
            )
    names = [n.strip() for n in (args.profile or "").split(",") if n.strip()]
    if names:
        result["profiles"] = {n: profile(systems[n], threads[0], args.repeats) for n in names}
    return result


def profile(system: Any, threads: int, steps: int) -> dict[str, Any]:
    """Self CPU time per operator over ``steps`` mapping steps (top 15), and the total."""
    import torch
    from torch.profiler import ProfilerActivity
    from torch.profiler import profile as torch_profile

    torch.set_num_threads(threads)
    with torch_profile(activities=[ProfilerActivity.CPU]) as prof:
        for _ in range(steps):
            _step(system)
    events = prof.key_averages()
    total = sum(e.self_cpu_time_total for e in events) or 1.0
    top = sorted(events, key=lambda e: e.self_cpu_time_total, reverse=True)[:15]
    return {
        "threads": threads,
        "steps": steps,
        "total_ms_per_step": total / 1000.0 / steps,
        "top": [
            {
                "op": e.key,
                "ms_per_step": e.self_cpu_time_total / 1000.0 / steps,
                "share": e.self_cpu_time_total / total,
            }
            for e in top
        ],
    }


def render_markdown(result: dict[str, Any]) -> str:
    """The summary table (one row per option and thread count)."""
    lines = ["| case | threads | step (ms, median) | parameters | target <= 100 ms |"]
    lines.append("|---|---|---|---|---|")
    for c in result["cases"]:
        met = "met" if c["step_ms"] <= TARGET_MS else "missed"
        lines.append(
            f"| {c['case']} | {c['threads']} | {c['step_ms']:.0f} | {c['scene_params']:,} | "
            f"{met if c['threads'] == 2 else '-'} |"
        )
    for name, prof in result.get("profiles", {}).items():
        lines += [
            "",
            f"Profile of `{name}` ({prof['threads']} threads, {prof['steps']} steps, "
            f"{prof['total_ms_per_step']:.0f} ms of operator time per step):",
            "",
        ]
        lines += ["| operator | ms per step | share |", "|---|---|---|"]
        lines += [
            f"| `{t['op']}` | {t['ms_per_step']:.1f} | {100 * t['share']:.0f} % |"
            for t in prof["top"]
        ]
    return "\n".join(lines) + "\n"


def build_parser() -> argparse.ArgumentParser:
    """Command-line options of ``ffusion bench mapping``."""
    p = argparse.ArgumentParser(prog="ffusion bench mapping", description=__doc__.split("\n")[0])
    from ffframework.bench.report import add_table_argument

    p.add_argument("--out", required=True, help="JSON result file")
    add_table_argument(p)
    p.add_argument(
        "--case",
        action="append",
        default=[],
        help="NAME=OVERRIDE,OVERRIDE,... (repeatable; default: mlp= and grid=preset=grid)",
    )
    p.add_argument("--threads", default="2,1", help="torch thread counts, comma-separated")
    p.add_argument("--frames", type=int, default=10, help="frames fed before timing")
    p.add_argument("--warmup", type=int, default=3)
    p.add_argument("--repeats", type=int, default=15)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument(
        "--profile", default=None, help="cases to profile (torch.profiler), comma-separated"
    )
    p.add_argument(
        "--set", action="append", default=[], help="a run-config override, e.g. dataset=..."
    )
    return p


def main(argv: Sequence[str] | None = None) -> int:
    """Run the benchmark and write its JSON (and table)."""
    from ffframework.bench.report import update_docs_section, write_json

    args = build_parser().parse_args(argv)
    result = run(args)
    write_json(Path(args.out), result)
    table = render_markdown(result)
    if args.table:
        update_docs_section("mapping", table, args.table)
    print(table)
    return 0
