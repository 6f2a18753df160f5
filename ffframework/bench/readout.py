"""``ffusion bench readout``: seconds to segment one view with the map, per readout setting.

The map is the run's (``conf/run.yaml`` plus the overrides given; ``k`` = 1280 as with
EfficientNet-Lite), its weights untrained: a readout's cost depends on the number of
rays and samples, not on the weight values (the band path takes a fixed number of
samples per ray, the full path its ``n_coarse + n_fine``). The view is 640x480 by
default, its measured depth a tilted plane 1.2-3 m away with ``--holes`` of its pixels
cut out in blocks (real sensors lose about a tenth); a nearest-click head with
``--classes`` random anchors classifies it (folded through ``G`` into the latent space
by the fast readout, on the decoded features by the full one,
:func:`ffframework.labels.segment.classify_view`). Each case is run ``--warmup`` times,
then timed ``--repeats`` times (the full readout ``--full-repeats`` times): median wall
seconds and process CPU seconds, on ``--threads`` torch threads (one core by default, as
the target is stated). Whether a readout keeps the mIoU is measured by ``ffusion eval``
(``docs/results.md``), not here.

Writes ``--out`` (JSON) and, with ``--table PAGE``, the ``readout`` section of ``PAGE``.
"""

from __future__ import annotations

import argparse
import math
import statistics
import time
from collections.abc import Sequence
from typing import Any

from ffframework.bench.report import add_table_argument

__all__ = ["CASES", "main", "make_view", "time_case"]

#: ``(name, classify_view keywords)`` of the timed cases.
CASES: tuple[tuple[str, dict[str, Any]], ...] = (
    ("full", {"readout": "full"}),
    ("fast, 4 band samples, holes from a 4x coarser grid", {"readout": "fast", "band_samples": 4}),
    ("fast, 2 band samples, holes from a 4x coarser grid", {"readout": "fast", "band_samples": 2}),
    ("fast, 1 band sample, holes from a 4x coarser grid", {"readout": "fast", "band_samples": 1}),
    (
        "fast, 1 band sample, holes skipped (labelled by the front-end)",
        {"readout": "fast", "band_samples": 1, "skip_holes": True},
    ),
)

#: The target of the readout (seconds per 640x480 view on one core).
TARGET_S = 5.0


def make_view(width: int, height: int, holes: float, seed: int = 0) -> tuple[Any, Any, Any]:
    """A view to read out: intrinsics, identity pose and a ``(H, W)`` plane depth with holes.

    Args:
        width: Image width.
        height: Image height.
        holes: Share of pixels without depth, cut out as 16x16 blocks.
        seed: Seed of the block positions.

    Returns:
        ``(Intrinsics, (4, 4) pose, (H, W) depth)``.
    """
    import torch

    from ffframework.interfaces import Intrinsics

    f = 525.0 * width / 640.0
    intr = Intrinsics(fx=f, fy=f, cx=width / 2, cy=height / 2, width=width, height=height)
    rows = torch.arange(height, dtype=torch.float32)[:, None].expand(height, width)
    depth = 1.2 + 1.8 * rows / max(height - 1, 1)  # a floor-like tilted plane
    g = torch.Generator().manual_seed(seed)
    bh, bw = math.ceil(height / 16), math.ceil(width / 16)
    cut = torch.rand(bh, bw, generator=g) < holes
    mask = cut.repeat_interleave(16, 0).repeat_interleave(16, 1)[:height, :width]
    return intr, torch.eye(4), depth.masked_fill(mask, 0.0)


def _head(k: int, classes: int, seed: int) -> Any:
    import torch

    from ffframework.interfaces import RenderOutput
    from ffframework.labels.heads import FeatureNNHead

    g = torch.Generator().manual_seed(seed)
    head = FeatureNNHead(k)
    for c in range(classes):
        head.add_class(f"class{c}")
    feats = torch.randn(classes, k, generator=g)
    z = torch.zeros(classes)
    head.fit(
        RenderOutput(depth=z, depth_var=z, weights=z[:, None], z_vals=z[:, None], feature=feats),
        torch.arange(classes),
    )
    return head


def time_case(fn: Any, warmup: int, repeats: int) -> tuple[float, float, list[float]]:
    """Median wall and process-CPU seconds of ``fn()`` over ``repeats`` runs after ``warmup``."""
    for _ in range(warmup):
        fn()
    walls, cpus = [], []
    for _ in range(repeats):
        w0, c0 = time.perf_counter(), time.process_time()
        fn()
        walls.append(time.perf_counter() - w0)
        cpus.append(time.process_time() - c0)
    return statistics.median(walls), statistics.median(cpus), walls


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="ffusion bench readout", description=__doc__.splitlines()[0])
    p.add_argument("--out", required=True, help="JSON file to write")
    p.add_argument("--width", type=int, default=640)
    p.add_argument("--height", type=int, default=480)
    p.add_argument("--holes", type=float, default=0.1, help="share of pixels without depth")
    p.add_argument("--feature-dim", type=int, default=1280, help="k decoded by G")
    p.add_argument("--classes", type=int, default=9, help="clicked classes (anchors)")
    p.add_argument("--threads", type=int, default=1, help="torch threads (default 1)")
    p.add_argument("--warmup", type=int, default=1)
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--full-repeats", type=int, default=1, help="timed runs of the full readout")
    p.add_argument("--seed", type=int, default=0)
    add_table_argument(p)
    p.add_argument("overrides", nargs="*", help="Hydra overrides of conf/run.yaml (the map)")
    return p


def main(argv: Sequence[str]) -> int:
    """Run the benchmark; ``--help`` lists the options."""
    ns = _parser().parse_args(list(argv))
    if not 0 <= ns.holes < 1:
        print(f"ffusion bench readout: --holes must be in [0, 1), got {ns.holes}")
        return 2
    import torch

    from ffframework.assembly import build_map
    from ffframework.bench.report import (
        load_average,
        machine_info,
        update_docs_section,
        write_json,
    )
    from ffframework.config.compose import compose_config
    from ffframework.labels.segment import classify_view

    torch.manual_seed(ns.seed)
    torch.set_num_threads(max(1, ns.threads))
    cfg = compose_config("run", list(ns.overrides))
    modules = build_map(cfg, ns.feature_dim)
    scene, renderer = modules.scene.eval(), modules.renderer.eval()
    intr, pose, depth = make_view(ns.width, ns.height, ns.holes, ns.seed)
    head = {"feature_nn": _head(ns.feature_dim, ns.classes, ns.seed)}
    near, far = float(cfg.near), float(cfg.far)
    info = machine_info("cpu")
    info["load_average_before"] = load_average()
    records: list[dict[str, Any]] = []
    for name, kw in CASES:
        repeats = ns.full_repeats if kw["readout"] == "full" else ns.repeats

        def run(kw: dict[str, Any] = kw) -> None:
            classify_view(head, scene, renderer, intr, pose, near, far, depth=depth, **kw)

        wall, cpu, walls = time_case(run, ns.warmup if kw["readout"] != "full" else 0, repeats)
        rec = {
            "case": name,
            "settings": kw,
            "s_per_view": round(wall, 3),
            "cpu_s_per_view": round(cpu, 3),
            "walls": [round(w, 3) for w in walls],
            "pixels": ns.width * ns.height,
            "holes": ns.holes,
        }
        records.append(rec)
        print(f"{name:<66} {wall:8.2f} s  (cpu {cpu:.2f} s)", flush=True)
        info["load_average_after"] = load_average()
        write_json(ns.out, {"benchmark": "readout", "machine": info, "records": records,
                            "overrides": list(ns.overrides)})  # fmt: skip
    if ns.table:
        update_docs_section("readout", _body(records, info, ns, cfg), ns.table)
    return 0


def _body(records: list[dict[str, Any]], info: dict[str, Any], ns: Any, cfg: Any) -> str:
    from ffframework.bench.report import markdown_table

    full = next((r["s_per_view"] for r in records if r["settings"]["readout"] == "full"), None)
    for r in records:
        r["x_faster_than_full"] = round(full / r["s_per_view"], 1) if full else None
        r["target_met"] = "yes" if r["s_per_view"] <= TARGET_S else "**no**"
    return "\n".join(
        [
            "## Readout: segmenting one view (`ffusion bench readout`)",
            "",
            f"Machine: {info['processor']}, {info['cpu_count']} cores, torch {info['torch']}, "
            f"{ns.threads} torch thread(s), {info['date']}; 1-minute load average "
            f"{info.get('load_average_before')} before and {info.get('load_average_after')} "
            "after (other processes on the cores stretch the wall time more than the process "
            "CPU time, `cpu_s_per_view`). The map of `conf/run.yaml` "
            f"(h = {cfg.scene.hidden_dim}, `{str(cfg.encoder._target_).rsplit('.', 1)[-1]}`, "
            f"{cfg.renderer.n_coarse} + {cfg.renderer.n_fine} samples, k = {ns.feature_dim}), "
            f"one {ns.width}x{ns.height} view with {100 * ns.holes:.0f} % of its pixels "
            f"without depth, a nearest-click head with {ns.classes} classes. Median of "
            f"{ns.repeats} timed runs ({ns.full_repeats} for the full readout). Target: "
            f"<= {TARGET_S:g} s per 640x480 view on one core. 'holes skipped' is the "
            "default (`segmentation.holes=front_end`) without the front-end pass that labels "
            "the holes (the `frontend` table above: about 1-1.6 s for EfficientNet-Lite0 at "
            "640x480, a pass the 2D baseline makes too). The mIoU of each setting: "
            'docs/results.md ("The readout").',
            "",
            markdown_table(
                records,
                ["case", "s_per_view", "cpu_s_per_view", "x_faster_than_full", "target_met"],
            ),
            "",
            "Reproduce: `ffusion bench readout --out docs/bench/readout.json`.",
        ]
    )
