"""``ffusion eval``: run an experiment (primary config ``conf/eval.yaml``).

Writes ``results.json``, ``results.md`` and ``overlays/*.png`` into the Hydra output
directory (one per job of a sweep; ``ffusion eval summarize DIR`` gathers a sweep).
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from ffframework.eval.summarize import summarize, to_markdown
from ffframework.io.atomic import write_json

__all__ = ["eval_task", "summarize_main"]


def eval_task(cfg: Any) -> dict[str, Any]:
    """Hydra task of ``ffusion eval``.

    Args:
        cfg: The composed ``conf/eval.yaml`` (schema :class:`ffframework.config.run.EvalRunConfig`).

    Returns:
        The ``results.json`` content.
    """
    import torch

    from ffframework.eval.protocols import run_experiment
    from ffframework.eval.report import fmt_pct
    from ffframework.eval.text_queries import check_queries
    from ffframework.io.job import output_dir, seed_everything

    try:
        check_queries(cfg.get("queries"))
    except ValueError as exc:
        raise SystemExit(f"ffusion eval: {exc}") from exc
    seed_everything(int(cfg.seed))
    if cfg.threads:
        torch.set_num_threads(int(cfg.threads))
    out = Path(cfg.eval.get("out") or output_dir())
    results = run_experiment(cfg, out)
    print(f"ffusion eval {results['experiment']}: mean mIoU over {len(results['scenes'])} scene(s)")
    for m, v in results["mean_miou"].items():
        print(f"  {m:<44} {fmt_pct(v):>6}")
    for k, v in results["margins"].items():
        print(f"  margin {k}: {v:+.1f} points")
    print(f"outputs: {out} (results.json, results.md, overlays/)")
    return results


def summarize_main(argv: Sequence[str] | None = None) -> int:
    """``ffusion eval summarize DIR [--out DIR]``; returns the exit code."""
    p = argparse.ArgumentParser(
        prog="ffusion eval summarize",
        description="one table of a sweep's results.json files, mean and spread over seeds",
    )
    p.add_argument(
        "dir", type=Path, help="a sweep directory (multirun/eval/...) or any folder of results"
    )
    p.add_argument(
        "--out", type=Path, default=None, help="where to write summary.{json,md} (default: DIR)"
    )
    args = p.parse_args(list(argv) if argv is not None else None)
    if not args.dir.is_dir():
        print(f"ffusion eval summarize: {args.dir} is not a directory")
        return 2
    try:
        summary = summarize(args.dir)
    except FileNotFoundError as exc:
        print(exc)
        return 1
    out = args.out or args.dir
    write_json(out / "summary.json", summary)
    md = to_markdown(summary)
    (out / "summary.md").write_text(md)
    print(md)
    print(f"wrote {out / 'summary.json'} and {out / 'summary.md'}")
    return 0
