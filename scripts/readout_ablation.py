"""Score one trained fused map with several readouts: mIoU and seconds per view of each.

``ffusion eval`` trains the map once per scene and reads it out once; this script runs
the same experiment and, where the eval reads the fused map out, reads it out with every
setting of :data:`READOUTS` first (same map, same heads, same frames), so the
differences between the rows are the readout's alone. Used for docs/results.md
("The readout").

Usage::

    python scripts/readout_ablation.py OUT.json [--readouts full,fast_b1] [--run] OVERRIDES...

``--run`` runs ``ffusion run`` (``conf/run.yaml``; the demo with no overrides) instead of
``ffusion eval`` (``conf/eval.yaml``, e.g. ``experiment=labelfusion_shelf``).
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path
from typing import Any

#: Readout settings compared (merged over the config's own readout settings).
READOUTS: dict[str, dict[str, Any]] = {
    "full": {"readout": "full"},
    "fast_b4": {"readout": "fast", "band_samples": 4, "band": None},
    "fast_b2": {"readout": "fast", "band_samples": 2, "band": None},
    "fast_b2_05": {"readout": "fast", "band_samples": 2, "band": 0.05},
    "fast_b1": {"readout": "fast", "band_samples": 1, "band": None},
}


def main() -> None:
    """Run the experiment with the patched readout; write the records to ``OUT.json``."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("out", help="JSON file for the records")
    p.add_argument("--readouts", default=",".join(READOUTS), help="comma-separated names")
    p.add_argument("--run", action="store_true", help="ffusion run instead of ffusion eval")
    p.add_argument("overrides", nargs="*", help="Hydra overrides")
    ns = p.parse_args()
    chosen = {k: READOUTS[k] for k in ns.readouts.split(",")}

    from ffframework.config.compose import compose_config
    from ffframework.eval import protocols, runner
    from ffframework.eval.scoring import score_predictions
    from ffframework.io.atomic import write_json

    records: dict[str, Any] = {}
    original = runner.readout_heads

    def every_readout(system, heads, frames, intrinsics, chunk=4096, readout=None):
        for name, settings in chosen.items():
            ro = {**dict(readout or {}), **settings}
            snap = runner._snapshot(system, heads, ro)
            t0 = time.perf_counter()
            preds = runner._readout(system, snap, frames, intrinsics, chunk, ro)
            rec: dict[str, Any] = {
                "s_per_view": round((time.perf_counter() - t0) / len(frames.frames), 2)
            }
            for head, p_head in preds.items():
                sc = score_predictions(frames, p_head).to_dict()
                rec[head] = {"miou": sc["miou"], "per_class": sc["per_class_iou"]}
            records[name] = rec
            print(name, json.dumps(rec), flush=True)
            write_json(ns.out, records)  # after every readout: an interrupted run keeps them
        return original(system, heads, frames, intrinsics, chunk, readout)

    runner.readout_heads = every_readout
    protocols.readout_heads = every_readout
    out_dir = Path(tempfile.mkdtemp(prefix="readout_ablation_"))
    if ns.run:
        from ffframework.cli.run import run_task

        run_task(compose_config("run", ns.overrides), out_dir)
    else:
        protocols.run_experiment(compose_config("eval", ns.overrides), out_dir)


if __name__ == "__main__":
    main()
