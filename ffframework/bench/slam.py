"""``ffusion bench slam``: ATE and real-time rates of the online loop on real sequences.

Cases (each a run of the system composed from ``conf/run.yaml`` plus the overrides
recorded in the JSON), each run once per tracker option of ``--trackers`` (default
:data:`TRACKERS`: ``imap``, ``rgbd_odometry``, ``hybrid``, side by side; the fast preset
takes only the tracker settings an option has, :data:`FAST_TRACKER_OVERRIDES`):

* ``lockstep`` on ``sun3d-office-a``, ``sun3d-office-b`` and ``icl-livingroom-micro``
  (640x480, the default ``efficientnet_lite0`` features, the default CPU configuration):
  ATE RMSE against the sequences' reference poses (reconstructions, not motion capture)
  after SE(3) Umeyama alignment, and the label-free feature fidelity of the map on the
  frames that were not keyframes (:func:`ffframework.eval.fidelity.run_fidelity`).
  Targets: ATE <= 2 cm, <= 0.5 s per frame.
* ``realtime`` at 640x480 with ``efficientnet_lite0`` features, frames arriving at the
  recorded 30 Hz, on the same sequences: with the default configuration, and (on the
  first sequence only, to bound the time) with the faster :data:`FAST_OVERRIDES` preset
  (smaller network, fewer samples and iterations), with features on and off. Tracking
  and mapping rates (1 / mean time per call), mapping rounds, dropped frames. Targets:
  tracking >= 15 Hz, mapping >= 2 Hz, ATE <= 3 cm.

``--seconds S`` plays each realtime sequence forwards and backwards for ``S`` seconds
of sensor time (:class:`PingPong`) for steadier rates; the turn at each end is an
instantaneous reversal that the constant-velocity prediction cannot follow, so the
ATE of such runs is not meaningful.

Writes ``--out`` (JSON) and, with ``--table PAGE``, the ``slam`` section of ``PAGE``.
"""

from __future__ import annotations

import argparse
import math
import os
import time
from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any

__all__ = [
    "main",
    "PingPong",
    "CPU_OVERRIDES",
    "FAST_OVERRIDES",
    "FAST_TRACKER_OVERRIDES",
    "TRACKERS",
    "fast_overrides",
    "run_case",
]

#: Lockstep sequences of ``../shared/data`` and the dataset option that reads each.
SEQUENCES: dict[str, tuple[str, ...]] = {
    "sun3d-office-a": ("dataset=threedmatch",),
    "sun3d-office-b": ("dataset=threedmatch",),
    "icl-livingroom-micro": ("dataset=open3d_recon",),
}

#: Settings of every case (the CPU configuration of ``conf/run.yaml`` is used as is;
#: these only fix what the benchmark needs; one torch thread per thread of the loop).
CPU_OVERRIDES: tuple[str, ...] = (
    "progress=false",
    "save_map=false",
    "threads=1",
)

#: The tracker options every case is run with, side by side (``--trackers``).
TRACKERS: tuple[str, ...] = ("imap", "rgbd_odometry", "hybrid")

#: The map part of the fast preset: ``conf/preset/fast.yaml`` (a 64-wide MLP with Fourier
#: encoding, fewer mapping rays, steps and window frames).
FAST_MAP_OVERRIDES: tuple[str, ...] = ("preset=fast",)

#: The tracker part of the fast preset, per tracker option (only keys the option has:
#: the odometry has no iterations or pixels to cut, the hybrid keeps its few iterations).
FAST_TRACKER_OVERRIDES: dict[str, tuple[str, ...]] = {
    "imap": (
        "tracker.iterations=10",
        "tracker.n_pixels=100",
        "tracker.n_coarse=8",
        "tracker.n_fine=8",
    ),
    "hybrid": ("tracker.n_pixels=100", "tracker.n_coarse=8", "tracker.n_fine=8"),
    "rgbd_odometry": (),
}

#: A faster preset for real time on two CPU cores with the ``imap`` tracker: the map
#: part plus 8 + 8 samples in tracking, fewer pixels and iterations.
FAST_OVERRIDES: tuple[str, ...] = (*FAST_MAP_OVERRIDES, *FAST_TRACKER_OVERRIDES["imap"])


def fast_overrides(tracker: str) -> list[str]:
    """The fast preset for ``tracker`` (the map part, plus that option's tracker part)."""
    return [*FAST_MAP_OVERRIDES, *FAST_TRACKER_OVERRIDES.get(tracker, ())]


def _shared_data() -> Path:
    env = os.environ.get("FFUSION_SHARED_DATA")
    return Path(env) if env else Path(__file__).resolve().parents[2].parent / "shared" / "data"


class PingPong:
    """A sequence played forwards, backwards, forwards ... as one continuous stream.

    Frame ``i`` of the stream is frame ``j`` of ``dataset`` (``0, 1, ..., n-1, n-2, ..., 0, ...``)
    with index ``i`` and time stamp ``i / fps``, so the trajectory stays continuous and the
    reference poses stay valid.
    """

    def __init__(self, dataset: Any, length: int, fps: float) -> None:
        if len(dataset) < 2:
            raise ValueError("PingPong needs at least 2 frames")
        self.dataset, self.length, self.fps = dataset, int(length), float(fps)
        self.name = f"{getattr(dataset, 'name', 'dataset')}-pingpong"
        self.intrinsics = dataset.intrinsics

    def source_index(self, i: int) -> int:
        """Frame of the underlying dataset shown at stream position ``i``."""
        n = len(self.dataset)
        period = 2 * (n - 1)
        k = i % period
        return k if k < n else period - k

    def __len__(self) -> int:
        return self.length

    def __getitem__(self, i: int) -> Any:
        if not 0 <= i < self.length:
            raise IndexError(f"stream position {i} out of range ({self.length})")
        f = self.dataset[self.source_index(i)]
        return replace(f, index=i, timestamp=i / self.fps)

    def timestamps(self) -> list[float]:
        """``i / fps``."""
        return [i / self.fps for i in range(self.length)]


def _compose(overrides: Sequence[str]) -> Any:
    from ffframework.config.compose import compose_config

    return compose_config("run", overrides)


def run_case(
    name: str, overrides: Sequence[str], frames: int, realtime: bool, seconds: float = 0.0
) -> dict[str, Any]:
    """Run one case and return its record.

    Args:
        name: Case label.
        overrides: Hydra overrides of ``conf/run.yaml``.
        frames: Frames of the sequence to use.
        realtime: Realtime mode (else lockstep).
        seconds: Realtime only: loop the sequence (:class:`PingPong`) for this sensor time.
    """
    import torch

    from ffframework.plugins import registry
    from ffframework.slam.loop import run_lockstep, run_realtime
    from ffframework.slam.system import build_system

    threads = torch.get_num_threads()
    cfg = _compose(overrides)
    dataset = registry.build("dataset", cfg.dataset)
    t0 = time.perf_counter()
    system = build_system(cfg)
    try:
        stream: Any = dataset
        if not realtime:
            run_lockstep(system, dataset, stop=frames, progress=False)
        else:
            fps = float(cfg.dataset.fps)
            if seconds > 0:
                stream = PingPong(dataset, max(2, int(seconds * fps)), fps)
            rt = cfg.realtime
            run_realtime(
                system,
                stream,
                fps=fps,
                tracking_threads=int(rt.tracking_threads),
                mapping_threads=int(rt.mapping_threads),
                stop=None if seconds > 0 else frames,
                progress=False,
            )
    finally:
        torch.set_num_threads(threads)
    wall_s = time.perf_counter() - t0
    m = system.metrics()
    timings = system.timings
    fidelity = None
    if not realtime:  # a realtime case's PingPong stream re-indexes its frames
        from ffframework.eval.fidelity import run_fidelity

        fidelity = run_fidelity(system, dataset, seed=int(cfg.seed))
    rec: dict[str, Any] = {
        "case": name,
        "mode": m["mode"],
        "sequence": Path(str(cfg.dataset.path)).name,
        "features": bool(system.features_enabled),
        "frontend": type(system.frontend).__name__ if system.frontend is not None else None,
        "frames_offered": min(frames, len(stream))
        if not (realtime and seconds > 0)
        else len(stream),
        "frames": m["frames"],
        "frames_dropped": m["frames_dropped"],
        "keyframes": m["keyframes"],
        "tracking_failures": m["tracking_failures"],
        "ate_rmse_cm": 100 * m["ate_rmse_m"] if "ate_rmse_m" in m else None,
        "tracking_hz": m["tracking_hz"],
        "mapping_hz": m["mapping_hz"],
        "mapping_rounds": m.get("mapping_rounds"),
        "track_ms": 1000 * _mean(timings["track"]),
        "map_round_ms": 1000 * _mean(timings["map"]),
        "features_ms": m["features_ms"],
        "bootstrap_s": m["bootstrap_s"],
        "wall_s": wall_s,
        "ms_per_frame": 1000 * wall_s / m["frames"] if m["frames"] else None,
        "params_bytes": m["params_bytes"],
        "peak_rss_mb": _peak_rss_mb(),
        "fidelity_cosine": None if fidelity is None else fidelity["mean_cosine"],
        "fidelity_agreement": None if fidelity is None else fidelity["label_agreement"],
        "feature_fidelity": fidelity,
        "tracker": str(cfg.tracker._target_).rsplit(".", 1)[-1],
        "overrides": list(overrides),
    }
    return rec


def _peak_rss_mb() -> float | None:
    """Peak resident memory of this process so far, MiB (None where the OS does not say)."""
    try:
        import resource

        return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024  # KiB on Linux
    except (ImportError, OSError):  # pragma: no cover - not Linux
        return None


def _mean(xs: Sequence[float]) -> float:
    return sum(xs) / len(xs) if xs else math.nan


def _body(records: list[dict[str, Any]], info: dict[str, Any]) -> str:
    from ffframework.bench.report import markdown_table

    cols = [
        "case",
        "sequence",
        "frames",
        "frames_dropped",
        "keyframes",
        "ate_rmse_cm",
        "tracking_hz",
        "mapping_hz",
        "mapping_rounds",
        "ms_per_frame",
        "track_ms",
        "map_round_ms",
        "features_ms",
        "bootstrap_s",
        "peak_rss_mb",
        "fidelity_cosine",
        "fidelity_agreement",
        "tracking_failures",
    ]
    return "\n".join(
        [
            "## SLAM: ATE and real-time rates (`ffusion bench slam`)",
            "",
            f"Machine: {info['processor']}, {info['cpu_count']} cores, torch {info['torch']}, "
            f"device {info['device']}, {info['date']}; 1-minute load average "
            f"{info.get('load_average_before')} before and {info.get('load_average_after')} after "
            "(other processes share the cores: read times as upper bounds). "
            "Reference poses of the sun3d sequences come "
            "from a reconstruction (not motion capture). ATE: SE(3) Umeyama alignment of "
            "positions, no scale (docs/slam.md). `mapping_hz` counts mapping rounds "
            "(`mapper.iterations` steps "
            "on one window); rates are 1 / mean time per call.",
            "Targets: lockstep ATE <= 2 cm and <= 500 `ms_per_frame` (all in); realtime with "
            "features at 30 Hz: tracking >= 15 Hz, mapping >= 2 Hz, ATE <= 3 cm. "
            "`peak_rss_mb`: the benchmark process's peak so far (cases run one after another "
            "in one process). `fidelity_*`: label-free feature fidelity on the non-keyframes "
            "(mean cosine of decoded vs 2D features; agreement of nearest-probe labels).",
            "",
            markdown_table(records, cols),
            "",
            "Reproduce: `ffusion bench slam --out docs/bench/slam.json`.",
        ]
    )


def main(argv: Sequence[str]) -> int:
    """Run the benchmark; ``--help`` lists the options."""
    from ffframework.bench.report import (
        add_table_argument,
        load_average,
        machine_info,
        update_docs_section,
        write_json,
    )

    p = argparse.ArgumentParser(prog="ffusion bench slam", description=__doc__.split("\n\n")[0])
    p.add_argument("--out", required=True, help="JSON file to write")
    p.add_argument(
        "--data", default=None, help="folder holding the sequences (default ../shared/data)"
    )
    p.add_argument("--frames", type=int, default=50, help="frames of each lockstep sequence")
    p.add_argument(
        "--seconds", type=float, default=0.0, help="loop realtime cases for this sensor time"
    )
    p.add_argument(
        "--trackers",
        default=",".join(TRACKERS),
        help="comma-separated tracker options, each case is run with each (default: all three)",
    )
    p.add_argument(
        "--sequences",
        default=",".join(SEQUENCES),
        help="comma-separated lockstep sequences (default: all of them)",
    )
    p.add_argument("--skip-lockstep", action="store_true")
    p.add_argument("--skip-realtime", action="store_true")
    add_table_argument(p)
    p.add_argument("--from-json", default=None, help="only write --table's section from this JSON")
    p.add_argument("overrides", nargs="*", help="extra Hydra overrides for every case (key=value)")
    ns = p.parse_args(list(argv))
    if ns.from_json:
        import json

        saved = json.loads(Path(ns.from_json).read_text())
        if not ns.table:
            print("ffusion bench slam: --from-json writes a table: give --table PAGE")
            return 2
        update_docs_section("slam", _body(saved["records"], saved["machine"]), ns.table)
        return 0
    data = Path(ns.data) if ns.data else _shared_data()
    sequences = [q.strip() for q in ns.sequences.split(",") if q.strip()]
    if not sequences or set(sequences) - set(SEQUENCES):
        print(f"ffusion bench slam: --sequences takes names of {', '.join(SEQUENCES)}")
        return 2
    missing = sorted({s for s in sequences if not (data / s).is_dir()})
    if missing:
        print(
            f"ffusion bench slam: sequences {missing} not found under {data} "
            "(set --data or FFUSION_SHARED_DATA)"
        )
        return 2
    trackers = [t.strip() for t in ns.trackers.split(",") if t.strip()]
    from ffframework.plugins import registry

    known = sorted(registry.discover().get("tracker", {}))
    unknown = [t for t in trackers if t not in known]
    if unknown or not trackers:
        print(f"ffusion bench slam: unknown tracker options {unknown or trackers}; known: {known}")
        return 2
    base = [*CPU_OVERRIDES, *ns.overrides]
    load_before = load_average()
    records: list[dict[str, Any]] = []
    info = machine_info("cpu")
    info["load_average_before"] = load_before

    def record(rec: dict[str, Any]) -> None:
        # the JSON is rewritten after every case, so an interrupted benchmark keeps its cases
        records.append(rec)
        print(_line(rec), flush=True)
        info["load_average_after"] = load_average()
        write_json(ns.out, {"benchmark": "slam", "machine": info, "records": records})

    if not ns.skip_lockstep:
        for seq in sequences:
            reader = SEQUENCES[seq]
            for tracker in trackers:
                ov = [
                    *base,
                    *reader,
                    f"dataset.path={data / seq}",
                    "mode=lockstep",
                    f"tracker={tracker}",
                ]
                record(run_case(f"lockstep, {tracker}", ov, ns.frames, False))
    if not ns.skip_realtime:
        for seq in sequences:
            for tracker in trackers:
                fast = fast_overrides(tracker)
                variants: list[tuple[str, list[str]]] = [("realtime", [])]
                if seq == sequences[0]:  # the presets on the first sequence only (time)
                    variants += [
                        ("realtime, fast", fast),
                        ("realtime, fast, features off", [*fast, "features=false"]),
                    ]
                for name, extra in variants:
                    ov = [
                        *base,
                        *SEQUENCES[seq],
                        f"dataset.path={data / seq}",
                        "mode=realtime",
                        f"tracker={tracker}",
                        *extra,
                    ]
                    record(run_case(f"{name}, {tracker}", ov, ns.frames, True, ns.seconds))
    info["load_average_after"] = load_average()
    write_json(ns.out, {"benchmark": "slam", "machine": info, "records": records})
    if ns.table:
        update_docs_section("slam", _body(records, info), ns.table)
    return 0


def _line(r: dict[str, Any]) -> str:
    def f(x: Any, fmt: str) -> str:
        return (
            "-" if x is None or (isinstance(x, float) and not math.isfinite(x)) else format(x, fmt)
        )

    return (
        f"{r['case']:<40} {r['sequence']:<16} frames {r['frames']:>4} "
        f"dropped {r['frames_dropped']:>4} kf {r['keyframes']:>3} "
        f"ATE {f(r['ate_rmse_cm'], '.2f')} cm  track {f(r['tracking_hz'], '.2f')} Hz  "
        f"map {f(r['mapping_hz'], '.2f')} Hz  wall {r['wall_s']:.0f} s"
    )
