"""``ffusion bench viz``: what rerun logging costs the online loop, per frame.

:func:`measure_visualizer` times ``log_frame`` over given items (the SLAM benchmark
can pass its own); :func:`logging_cost` builds synthetic 640x480 items (input colour
and depth, a ready render of features and semantics, a labelled map) and measures a
visualiser option under several throttling settings; ``--with-map-render`` adds a
case where the visualiser renders a default-size map itself (what ``state`` costs).
Results go to ``--out`` (JSON) and, with ``--table PAGE``, the ``viz`` section of ``PAGE``.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch

from ffframework.bench.report import add_table_argument
from ffframework.interfaces import Frame, Intrinsics, Visualizer


def measure_visualizer(
    viz: Visualizer, items: Iterable[tuple[int, dict[str, Any]]]
) -> dict[str, Any]:
    """Time ``viz.log_frame`` on each ``(frame_index, items)`` and ``viz.close()``.

    Returns:
        ``frames``, ``ms_mean`` / ``ms_median`` / ``ms_max`` per ``log_frame`` call (what
        the loop waits for; the recording's one-off opening excluded when known),
        ``ms_close`` and, for a :class:`~ffframework.viz.rerun_viz.RerunVisualizer`,
        ``ms_open`` and ``ms_light``/``ms_render``/``ms_map`` (work per frame, wherever it
        ran: renders and the map run in a worker thread with ``background``) and
        ``heavy_skipped``.
    """
    times = []
    n = 0
    for index, it in items:
        t0 = time.perf_counter()
        viz.log_frame(index, it)
        times.append(time.perf_counter() - t0)
        n += 1
    t0 = time.perf_counter()
    viz.close()
    t_close = time.perf_counter() - t0
    if not times:
        raise ValueError("measure_visualizer: no items to log")
    timings = getattr(viz, "timings", None)
    t_open = float(timings.get("open", 0.0)) if isinstance(timings, dict) else 0.0
    times[0] = max(0.0, times[0] - t_open)
    rec: dict[str, Any] = {
        "frames": n,
        "ms_mean": 1000 * sum(times) / n,
        "ms_median": 1000 * statistics.median(times),
        "ms_max": 1000 * max(times),
        "ms_close": 1000 * t_close,
    }
    if isinstance(timings, dict):
        rec["ms_open"] = 1000 * t_open
        for key, total in timings.items():
            if key != "open":
                rec[f"ms_{key}"] = 1000 * total / n
    if hasattr(viz, "heavy_skipped"):
        rec["heavy_skipped"] = int(viz.heavy_skipped)
    return rec


def synthetic_items(
    frames: int = 30,
    width: int = 640,
    height: int = 480,
    feature_dim: int = 64,
    num_classes: int = 4,
    render_downscale: int = 4,
    map_points: int = 20000,
    seed: int = 0,
) -> list[tuple[int, dict[str, Any]]]:
    """Items of a camera moving along x: random colour, depth in 1-3 m, ready renders and map."""
    gen = torch.Generator().manual_seed(seed)
    K = Intrinsics(525.0, 525.0, width / 2, height / 2, width, height)
    h, w = height // render_downscale, width // render_downscale
    rng = np.random.default_rng(seed)
    rgb = torch.rand(height, width, 3, generator=gen)
    depth = 1.0 + 2.0 * torch.rand(height, width, generator=gen)
    render = {
        "depth": 1.0 + 2.0 * torch.rand(h, w, generator=gen),
        "feature": torch.randn(h, w, feature_dim, generator=gen),
        "semantics": torch.randn(h, w, num_classes, generator=gen),
    }
    world = {
        "points": rng.random((map_points, 3)) * 3,
        "colours": rng.integers(0, 255, (map_points, 3)).astype(np.uint8),
        "labels": rng.integers(-1, num_classes, map_points),
    }
    names = [f"class_{c}" for c in range(num_classes)]
    out = []
    for i in range(frames):
        pose = torch.eye(4)
        pose[0, 3] = 0.02 * i
        f = Frame(i, i / 30.0, rgb, depth, K, pose_gt=pose.double())
        out.append(
            (
                i,
                {
                    "frame": f,
                    "pose": pose,
                    "is_keyframe": i % 10 == 0,
                    "keyframe_poses": {j: pose for j in range(0, i + 1, 10)},
                    "class_names": names,
                    "clicks": [{"frame": 0, "u": 100.5, "v": 200.5, "class": names[0]}],
                    "metrics": {"tracking_loss": 0.1},
                    "render": render,
                    "map": world,
                },
            )
        )
    return out


def model_items(
    frames: int = 10, width: int = 640, height: int = 480, feature_dim: int = 64, seed: int = 0
) -> list[tuple[int, dict[str, Any]]]:
    """Like :func:`synthetic_items` but with a default-size map (iMAP MLP, latent renderer).

    The visualiser renders its views itself (``scene``/``renderer`` items), as it does
    when the loop passes its ``state``.
    """
    from ffframework.assembly import build_map_by_name

    modules = build_map_by_name(feature_dim, 256)
    scene, renderer = modules.scene, modules.renderer
    scene.add_class()
    scene.add_class()
    items = synthetic_items(frames, width, height, feature_dim, 2, seed=seed)
    for _, it in items:
        del it["render"]
        it.update(scene=scene, renderer=renderer, near=0.1, far=6.0)
    return items


CASES: dict[str, dict[str, Any]] = {
    "defaults (renders 1/10, map 1/25, in background)": {},
    "defaults, inline (background=false)": {"background": False},
    "everything every frame, inline": {
        "render_every_n_frames": 1,
        "map_every_n_frames": 1,
        "background": False,
    },
    "images only (no renders, no map)": {"render_every_n_frames": 10**9, "map_every_n_frames": 0},
    "defaults + JPEG 90": {"jpeg_quality": 90},
    "defaults, input images at 1/2": {"image_downscale": 2},
}

#: Cases of the self-rendering map (``--with-map-render``).
MODEL_CASES: dict[str, dict[str, Any]] = {
    "renders an iMAP-size map itself (h=256, 160x120), 1/5, background": {
        "render_every_n_frames": 5
    },
    "renders an iMAP-size map itself (h=256, 160x120), 1/5, inline": {
        "render_every_n_frames": 5,
        "background": False,
    },
}


def logging_cost(
    option: str = "rerun_save",
    frames: int = 30,
    width: int = 640,
    height: int = 480,
    feature_dim: int = 64,
    cases: dict[str, dict[str, Any]] | None = None,
    with_map_render: bool = False,
    out_dir: str | Path | None = None,
    seed: int = 0,
) -> list[dict[str, Any]]:
    """Measure a viz option under several settings; one record per case.

    Args:
        option: The ``viz`` option (``rerun_save`` writes to ``out_dir`` or a temporary folder).
        frames: Frames per case.
        width: Image width.
        height: Image height.
        feature_dim: ``k`` of the rendered features.
        cases: ``{name: config overrides}`` (default :data:`CASES`).
        with_map_render: Add a case where the visualiser renders a default-size map itself.
        out_dir: Where recordings go (default: a temporary folder, removed afterwards).
        seed: Seed of the synthetic items.

    Returns:
        Records with ``case``, the overrides and :func:`measure_visualizer`'s numbers
        (plus ``rrd_mb`` for ``rerun_save``).
    """
    from ffframework.plugins.registry import build_by_name

    cases = CASES if cases is None else cases
    tmp = tempfile.TemporaryDirectory(prefix="ffusion-bench-viz-") if out_dir is None else None
    root = Path(out_dir) if out_dir is not None else Path(tmp.name)
    records = []
    try:
        items = synthetic_items(frames, width, height, feature_dim, seed=seed)
        todo = [(name, ov, items) for name, ov in cases.items()]
        if with_map_render:
            model = model_items(min(frames, 10), width, height, feature_dim, seed)
            todo += [(name, ov, model) for name, ov in MODEL_CASES.items()]
        # warm-up (not recorded): one-off costs of the first recording in a process
        warm = {"path": str(root / "warmup.rrd")} if option == "rerun_save" else {}
        measure_visualizer(build_by_name("viz", option, warm), items[: min(5, len(items))])
        for i, (name, overrides, its) in enumerate(todo):
            path = root / f"case{i}.rrd"
            ov = dict(overrides)
            if option == "rerun_save":
                ov["path"] = str(path)
            viz = build_by_name("viz", option, ov)
            rec = {
                "case": name,
                "option": option,
                "overrides": overrides,
                "width": width,
                "height": height,
            }
            rec.update(measure_visualizer(viz, its))
            if path.exists():
                rec["rrd_mb"] = path.stat().st_size / 2**20
            records.append(rec)
    finally:
        if tmp is not None:
            tmp.cleanup()
    return records


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="ffusion bench viz", description=__doc__.splitlines()[0])
    p.add_argument("--out", required=True, help="JSON file to write")
    p.add_argument(
        "--option", default="rerun_save", help="viz option to measure (default rerun_save)"
    )
    p.add_argument("--frames", type=int, default=30)
    p.add_argument("--width", type=int, default=640)
    p.add_argument("--height", type=int, default=480)
    p.add_argument("--feature-dim", type=int, default=64)
    p.add_argument("--with-map-render", action="store_true", help="add the self-rendering case")
    p.add_argument("--threads", type=int, default=None, help="torch CPU threads (default: torch's)")
    p.add_argument("--seed", type=int, default=0)
    add_table_argument(p)
    return p


def main(argv: Sequence[str] | None = None) -> int:
    """Run the benchmark, write JSON and the ``viz`` docs section."""
    from ffframework.bench.report import (
        machine_info,
        markdown_table,
        update_docs_section,
        write_json,
    )

    args = _parser().parse_args(argv)
    if args.threads:
        torch.set_num_threads(args.threads)
    records = logging_cost(
        args.option,
        args.frames,
        args.width,
        args.height,
        args.feature_dim,
        with_map_render=args.with_map_render,
        seed=args.seed,
    )
    info = machine_info("cpu")
    write_json(args.out, {"machine": info, "records": records})
    cols = [
        "case",
        "ms_mean",
        "ms_median",
        "ms_max",
        "ms_light",
        "ms_render",
        "ms_map",
        "heavy_skipped",
        "ms_close",
        "rrd_mb",
    ]
    body = (
        f"`ffusion bench viz --out FILE` ({args.option}, {args.frames} frames of "
        f"{args.width}x{args.height}, k={args.feature_dim}; {info['processor']}, "
        f"{info['cpu_count']} cores, torch {info['torch']} with {info['torch_threads']} threads, "
        f"{info['date']}). `ms_mean`/`ms_median`/`ms_max`: milliseconds the loop waits per "
        "`log_frame` call (opening the recording excluded). `ms_light`/`ms_render`/`ms_map`: "
        "work per frame on light items (images, pose, trajectory, clicks), renders (depth, "
        "feature PCA, segmentation) and the map, wherever it ran (a worker thread with "
        "`viz.background=true`, the default: the loop does not wait for it, jobs arriving "
        "while the worker is busy are dropped and counted in `heavy_skipped`). `ms_close`: "
        "finishing at the end. Throttle with `viz.every_n_frames`, `viz.render_every_n_frames`, "
        "`viz.map_every_n_frames`, `viz.render_downscale`, `viz.image_downscale`, "
        "`viz.jpeg_quality`.\n\n" + markdown_table(records, cols)
    )
    if args.table:
        update_docs_section("viz", body, args.table)
    for r in records:
        print(f"{r['case']:<62} {r['ms_mean']:8.1f} ms/frame")
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
