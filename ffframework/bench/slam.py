"""``ffusion bench slam``: ATE, per-frame cost and memory of the online loop on real sequences.

Cases (each a run of the system composed from ``conf/run.yaml`` plus the overrides
recorded in the JSON), each run once per tracker option of ``--trackers`` (default
:data:`TRACKERS`: ``imap``, ``rgbd_odometry``, ``hybrid``, side by side; the fast preset
takes only the tracker settings an option has, :data:`FAST_TRACKER_OVERRIDES`) and once
per frame stride of ``--strides`` (``dataset.stride=S``: every S-th frame, i.e. S times
the motion between frames, as a camera moved faster or frames dropped):

* ``lockstep`` on each sequence of :data:`SEQUENCES` (``sun3d-office-a``,
  ``sun3d-office-b``, ``icl-livingroom-micro``, ``tum-fr1-xyz``; 640x480, the default
  ``efficientnet_lite0`` features, the default CPU configuration), the whole sequence
  unless ``--frames`` says fewer: ATE RMSE by evo after SE(3) Umeyama alignment
  (``ffframework.slam.metrics``; the sun3d and ICL reference poses are reconstructions,
  fr1/xyz's motion capture), milliseconds per frame, their course over the run
  (``frame_ms_curve``: mean per tenth of the run), peak RSS of the case
  (``peak_rss_mb``), keyframes kept and evicted and their memory, and the label-free
  feature fidelity of the map on the frames that were not keyframes
  (:func:`ffframework.eval.fidelity.run_fidelity`; ``--no-fidelity`` skips it).
* ``realtime``: frames arriving at the recorded 30 Hz (divided by the stride), with the
  default configuration and (on the first sequence only, to bound the time) the faster
  :data:`FAST_OVERRIDES` preset with features on and off: tracking and mapping rates
  (1 / mean time per call), mapping rounds, dropped frames.

``--seconds S`` plays each realtime sequence forwards and backwards for ``S`` seconds
of sensor time (:class:`PingPong`) for steadier rates; the turn at each end is an
instantaneous reversal that the constant-velocity prediction cannot follow, so the
ATE of such runs is not meaningful.

Writes the JSON to ``--out`` (rewritten after every case) and, with ``--table PAGE``,
the records' table into the ``slam`` section of ``PAGE``. Targets and measured results:
``docs/benchmarks.md``.
"""

from __future__ import annotations

import argparse
import math
import os
import time
from collections.abc import Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, NamedTuple

__all__ = [
    "main",
    "PingPong",
    "CPU_OVERRIDES",
    "FAST_OVERRIDES",
    "FAST_TRACKER_OVERRIDES",
    "TRACKERS",
    "fast_overrides",
    "run_case",
    "per_frame_curve",
    "peak_rss_mb",
    "reset_peak_rss",
    "table",
]

#: Lockstep sequences of ``../shared/data`` and the dataset option that reads each.
SEQUENCES: dict[str, tuple[str, ...]] = {
    "sun3d-office-a": ("dataset=threedmatch",),
    "sun3d-office-b": ("dataset=threedmatch",),
    "icl-livingroom-micro": ("dataset=open3d_recon",),
    "tum-fr1-xyz": ("dataset=tum",),
    # not in ../shared/data: a long generated orbit for runs at constant cost, made first
    # with e.g. `ffusion synth frames=2000 orbit_degrees=2500 out=DATA/synthetic-orbit`
    "synthetic-orbit": ("dataset=synthetic",),
}

#: Sequences run when ``--sequences`` is not given: the real ones, not the generated orbit.
DEFAULT_SEQUENCES: tuple[str, ...] = tuple(q for q in SEQUENCES if q != "synthetic-orbit")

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
    name: str,
    overrides: Sequence[str],
    frames: int | None,
    realtime: bool,
    seconds: float = 0.0,
    fidelity: bool = True,
) -> dict[str, Any]:
    """Run one case and return its record.

    Args:
        name: Case label.
        overrides: Hydra overrides of ``conf/run.yaml``.
        frames: Frames of the (strided) sequence to use; None: all of them.
        realtime: Realtime mode (else lockstep).
        seconds: Realtime only: loop the sequence (:class:`PingPong`) for this sensor time.
        fidelity: Lockstep only: score the label-free feature fidelity of the map.
    """
    import torch

    from ffframework.plugins import registry
    from ffframework.slam.system import build_system

    threads = torch.get_num_threads()
    cfg = _compose(overrides)
    dataset = registry.build("dataset", cfg.dataset)
    frames = len(dataset) if frames is None else min(int(frames), len(dataset))
    reset_peak_rss()
    t0, cpu0 = time.perf_counter(), time.process_time()
    system = build_system(cfg)
    try:
        stream = _run_loop(system, dataset, cfg, frames, realtime, seconds)
    finally:
        torch.set_num_threads(threads)
    wall_s = time.perf_counter() - t0
    cpu_s = time.process_time() - cpu0
    system.finish()  # after the clocks: its time is the record's final_s, not per frame
    m = system.metrics()
    peak_rss = peak_rss_mb()  # of the run itself, before the fidelity readout
    scores = None
    if fidelity and not realtime:  # a realtime case's PingPong stream re-indexes its frames
        from ffframework.eval.fidelity import run_fidelity

        scores = run_fidelity(system, dataset, seed=int(cfg.seed))
    return _case_record(
        name,
        overrides,
        cfg,
        system,
        m,
        frames_offered=min(frames, len(stream)) if not (realtime and seconds > 0) else len(stream),
        wall_s=wall_s,
        cpu_s=cpu_s,
        peak_rss=peak_rss,
        scores=scores,
    )


def _run_loop(
    system: Any, dataset: Any, cfg: Any, frames: int, realtime: bool, seconds: float
) -> Any:
    """Feed ``frames`` frames of ``dataset`` to ``system`` in lockstep or in real time.

    Args:
        system: The SLAM system.
        dataset: The sequence.
        cfg: The composed run config (its ``dataset.fps`` and ``realtime`` threads).
        frames: Frames to feed (realtime with ``seconds``: the whole looped stream).
        realtime: Realtime mode (else lockstep).
        seconds: Realtime only: loop the sequence (:class:`PingPong`) for this sensor time.

    Returns:
        The stream the system was fed: ``dataset``, or its :class:`PingPong` loop.
    """
    from ffframework.slam.loop import run_lockstep, run_realtime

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
    return stream


def _case_record(
    name: str,
    overrides: Sequence[str],
    cfg: Any,
    system: Any,
    m: dict[str, Any],
    *,
    frames_offered: int,
    wall_s: float,
    cpu_s: float,
    peak_rss: float | None,
    scores: dict[str, Any] | None,
) -> dict[str, Any]:
    """The JSON record of a finished case.

    Args:
        name: Case label.
        overrides: Its Hydra overrides.
        cfg: Its composed config.
        system: The system after the run.
        m: ``system.metrics()``.
        frames_offered: Frames the stream offered the system.
        wall_s: Wall time of the run (building the system and the loop), seconds.
        cpu_s: CPU time of all the process's threads over the same span, seconds.
        peak_rss: Peak resident memory of the run, MiB (None where unknown).
        scores: The feature-fidelity scores, None when not measured.
    """
    timings = system.timings
    return {
        "case": name,
        "mode": m["mode"],
        "sequence": Path(str(cfg.dataset.path)).name,
        "stride": int(cfg.dataset.get("stride", 1)),
        "features": bool(system.features_enabled),
        "frontend": type(system.frontend).__name__ if system.frontend is not None else None,
        "frames_offered": frames_offered,
        "frames": m["frames"],
        "frames_dropped": m["frames_dropped"],
        "keyframes": m["keyframes"],
        "tracking_failures": m["tracking_failures"],
        "ate_rmse_cm": 100 * m["ate_rmse_m"] if "ate_rmse_m" in m else None,
        # the aligned position error over the run, mean per tenth: drift rises
        "ate_curve_cm": [round(100 * x, 2) for x in m["ate"]["curve"]] if "ate" in m else None,
        "tracking_hz": m["tracking_hz"],
        "mapping_hz": m["mapping_hz"],
        "mapping_rounds": m.get("mapping_rounds"),
        "track_ms": 1000 * _mean(timings["track"]),
        "map_round_ms": 1000 * _mean(timings["map"]),
        "features_ms": m["features_ms"],
        "bootstrap_s": m["bootstrap_s"],
        "final_s": m.get("final_s"),  # the final pass, after the stream (outside wall_s)
        "wall_s": wall_s,
        "ms_per_frame": 1000 * wall_s / m["frames"] if m["frames"] else None,
        # CPU time of all the process's threads: on a machine shared with other work the
        # wall time grows with the load, this much less
        "cpu_s": cpu_s,
        "cpu_ms_per_frame": 1000 * cpu_s / m["frames"] if m["frames"] else None,
        "frame_ms_curve": per_frame_curve(timings["frame"]),
        "params_bytes": m["params_bytes"],
        "peak_rss_mb": peak_rss,
        "keyframes_evicted": int(m.get("keyframes_evicted", 0)),
        "keyframe_mb": system.state.keyframe_bytes() / 2**20,
        "frames_lost": len(system.lost_frames()),
        "fidelity_cosine": None if scores is None else scores["mean_cosine"],
        "fidelity_agreement": None if scores is None else scores["label_agreement"],
        "feature_fidelity": scores,
        "tracker": str(cfg.tracker._target_).rsplit(".", 1)[-1],
        "overrides": list(overrides),
    }


def reset_peak_rss() -> bool:
    """Reset this process's peak resident memory (Linux ``clear_refs`` 5); False where unsupported.

    So each case of a benchmark reports its own peak, not the largest of the cases before it.
    """
    try:
        Path("/proc/self/clear_refs").write_text("5")
        return True
    except OSError:
        return False


def peak_rss_mb() -> float | None:
    """Peak resident memory of this process since the last :func:`reset_peak_rss`, MiB.

    ``VmHWM`` of ``/proc/self/status``; elsewhere the process's lifetime peak
    (``getrusage``), or None where the OS says neither.
    """
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("VmHWM:"):
                return int(line.split()[1]) / 1024  # kB
    except (OSError, ValueError, IndexError):
        pass
    try:
        import resource

        return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024  # KiB on Linux
    except (ImportError, OSError):  # pragma: no cover - not Linux
        return None


def per_frame_curve(seconds: Sequence[float], parts: int = 10) -> list[float]:
    """Mean milliseconds per frame in each of ``parts`` consecutive, equal parts of the run.

    A flat curve is a run at constant cost; a rising one grows with the map or keyframes.
    Fewer frames than ``parts`` give one value per frame.
    """
    from ffframework.slam.metrics import part_means

    return [round(1000 * x, 1) for x in part_means(seconds, parts)]


def _mean(xs: Sequence[float]) -> float:
    return sum(xs) / len(xs) if xs else math.nan


#: Columns of the Markdown table (``--table``).
TABLE_COLUMNS: tuple[str, ...] = (
    "case",
    "sequence",
    "stride",
    "frames",
    "frames_dropped",
    "frames_lost",
    "keyframes",
    "keyframes_evicted",
    "ate_rmse_cm",
    "tracking_hz",
    "mapping_hz",
    "ms_per_frame",
    "cpu_ms_per_frame",
    "track_ms",
    "map_round_ms",
    "features_ms",
    "peak_rss_mb",
    "fidelity_cosine",
)


def table(records: list[dict[str, Any]], info: dict[str, Any]) -> str:
    """A Markdown table of ``records`` under one line saying where they were measured."""
    from ffframework.bench.report import markdown_table

    return "\n".join(
        [
            "## SLAM: the records of the last `ffusion bench slam --table` run",
            "",
            f"Machine: {info.get('processor')}, {info.get('cpu_count')} cores, torch "
            f"{info.get('torch')}, device {info.get('device')}, {info.get('date')}; 1-minute "
            f"load average {info.get('load_average_before')} before, "
            f"{info.get('load_average_after')} after.",
            "",
            markdown_table(records, list(TABLE_COLUMNS)),
            "",
        ]
    )


def main(argv: Sequence[str]) -> int:
    """Run the benchmark; ``--help`` lists the options."""
    ns = _parser().parse_args(list(argv))
    if ns.from_json:
        return _table_from_json(ns.from_json, ns.table)
    selection = _selection(ns)
    if isinstance(selection, str):
        print(f"ffusion bench slam: {selection}")
        return 2
    results = _Results(ns.out, ns.table)
    for case in _cases(ns, selection):
        if case.realtime:
            rec = run_case(case.name, case.overrides, ns.frames, True, ns.seconds)
        else:
            rec = run_case(case.name, case.overrides, ns.frames, False, fidelity=not ns.no_fidelity)
        results.add(rec)
    results.finish()
    return 0


def _parser() -> argparse.ArgumentParser:
    """The command line of ``ffusion bench slam``."""
    from ffframework.bench.report import add_table_argument

    p = argparse.ArgumentParser(prog="ffusion bench slam", description=__doc__.split("\n\n")[0])
    p.add_argument("--out", required=True, help="JSON file to write")
    add_table_argument(p)
    p.add_argument(
        "--data", default=None, help="folder holding the sequences (default ../shared/data)"
    )
    p.add_argument(
        "--frames", type=int, default=None, help="frames of each (strided) sequence (default: all)"
    )
    p.add_argument(
        "--strides", default="1", help="comma-separated frame strides, each case per stride"
    )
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
        default=",".join(DEFAULT_SEQUENCES),
        help="comma-separated sequences (default: the real ones; also synthetic-orbit, a scene "
        "generated into --data by ffusion synth)",
    )
    p.add_argument("--skip-lockstep", action="store_true")
    p.add_argument("--skip-realtime", action="store_true")
    p.add_argument("--no-fast", action="store_true", help="no fast-preset realtime cases")
    p.add_argument("--no-fidelity", action="store_true", help="skip the feature-fidelity score")
    p.add_argument("--from-json", default=None, help="only write --table's section from this JSON")
    p.add_argument("overrides", nargs="*", help="extra Hydra overrides for every case (key=value)")
    return p


def _table_from_json(saved_json: str, page: str | None) -> int:
    """Write the ``slam`` section of ``page`` from a saved benchmark JSON; the exit status."""
    import json

    from ffframework.bench.report import update_docs_section

    if not page:
        print("ffusion bench slam: --from-json writes a table: give --table PAGE")
        return 2
    saved = json.loads(Path(saved_json).read_text())
    update_docs_section("slam", table(saved["records"], saved["machine"]), page)
    return 0


@dataclass(frozen=True)
class _Selection:
    """What the command line asks to run, checked.

    Attributes:
        strides: Frame strides, each positive.
        data: The folder holding the sequences.
        sequences: Names of :data:`SEQUENCES`, each a folder under ``data``.
        trackers: Registered tracker options.
    """

    strides: list[int]
    data: Path
    sequences: list[str]
    trackers: list[str]


def _selection(ns: argparse.Namespace) -> _Selection | str:
    """The strides, sequences and trackers of the command line, or what is wrong with them."""
    try:
        strides = [int(x) for x in ns.strides.split(",") if x.strip()]
    except ValueError:
        strides = []
    if not strides or min(strides) < 1:
        return f"--strides takes positive integers, got {ns.strides!r}"
    data = Path(ns.data) if ns.data else _shared_data()
    sequences = [q.strip() for q in ns.sequences.split(",") if q.strip()]
    if not sequences or set(sequences) - set(SEQUENCES):
        return f"--sequences takes names of {', '.join(SEQUENCES)}"
    missing = sorted({s for s in sequences if not (data / s).is_dir()})
    if missing:
        return f"sequences {missing} not found under {data} (set --data or FFUSION_SHARED_DATA)"
    trackers = [t.strip() for t in ns.trackers.split(",") if t.strip()]
    from ffframework.plugins import registry

    known = sorted(registry.discover().get("tracker", {}))
    unknown = [t for t in trackers if t not in known]
    if unknown or not trackers:
        return f"unknown tracker options {unknown or trackers}; known: {known}"
    return _Selection(strides, data, sequences, trackers)


class _Case(NamedTuple):
    """One run of the benchmark: its label, its Hydra overrides and its mode."""

    name: str
    overrides: list[str]
    realtime: bool


def _cases(ns: argparse.Namespace, sel: _Selection) -> list[_Case]:
    """The cases to run, in order: per stride, the lockstep cases, then the realtime ones.

    Each sequence is run with each tracker; the fast presets (features on and off) only
    on the first sequence, to bound the time.
    """
    base = [*CPU_OVERRIDES, *ns.overrides]

    def sequence_overrides(seq: str, stride: int) -> list[str]:
        return [
            *base,
            *SEQUENCES[seq],
            f"dataset.path={sel.data / seq}",
            f"dataset.stride={stride}",
        ]

    cases: list[_Case] = []
    for stride in sel.strides:
        if not ns.skip_lockstep:
            for seq in sel.sequences:
                for tracker in sel.trackers:
                    ov = [*sequence_overrides(seq, stride), "mode=lockstep", f"tracker={tracker}"]
                    cases.append(_Case(f"lockstep, {tracker}", ov, False))
        if not ns.skip_realtime:
            for seq in sel.sequences:
                for tracker in sel.trackers:
                    fast = fast_overrides(tracker)
                    variants: list[tuple[str, list[str]]] = [("realtime", [])]
                    if seq == sel.sequences[0] and not ns.no_fast:  # presets on the first only
                        variants += [
                            ("realtime, fast", fast),
                            ("realtime, fast, features off", [*fast, "features=false"]),
                        ]
                    for name, extra in variants:
                        ov = [
                            *sequence_overrides(seq, stride),
                            "mode=realtime",
                            f"tracker={tracker}",
                            *extra,
                        ]
                        cases.append(_Case(f"{name}, {tracker}", ov, True))
    return cases


class _Results:
    """The records of the cases run so far, written out after every case.

    The JSON (and ``--table``'s section) is rewritten after every case, so an interrupted
    benchmark keeps its cases.

    Args:
        out: The JSON file.
        page: The Markdown page whose ``slam`` section gets the table, or None.
    """

    def __init__(self, out: str, page: str | None) -> None:
        from ffframework.bench.report import load_average, machine_info

        self.out, self.page = out, page
        self.records: list[dict[str, Any]] = []
        self.info = machine_info("cpu")
        self.info["load_average_before"] = load_average()

    def add(self, rec: dict[str, Any]) -> None:
        """Keep ``rec``, print its line and rewrite the JSON (and the table)."""
        from ffframework.bench.report import load_average, update_docs_section

        self.records.append(rec)
        print(_line(rec), flush=True)
        self.info["load_average_after"] = load_average()
        self._write_json()
        if self.page:
            update_docs_section("slam", table(self.records, self.info), self.page)

    def finish(self) -> None:
        """Write the JSON with the load average after the last case."""
        from ffframework.bench.report import load_average

        self.info["load_average_after"] = load_average()
        self._write_json()

    def _write_json(self) -> None:
        from ffframework.bench.report import write_json

        write_json(self.out, {"benchmark": "slam", "machine": self.info, "records": self.records})


def _line(r: dict[str, Any]) -> str:
    def f(x: Any, fmt: str) -> str:
        return (
            "-" if x is None or (isinstance(x, float) and not math.isfinite(x)) else format(x, fmt)
        )

    return (
        f"{r['case']:<40} {r['sequence']:<20} stride {r.get('stride', 1)} frames {r['frames']:>4} "
        f"dropped {r['frames_dropped']:>4} kf {r['keyframes']:>3} "
        f"ATE {f(r['ate_rmse_cm'], '.2f')} cm  track {f(r['tracking_hz'], '.2f')} Hz  "
        f"map {f(r['mapping_hz'], '.2f')} Hz  {f(r.get('ms_per_frame'), '.0f')} ms/frame  "
        f"RSS {f(r.get('peak_rss_mb'), '.0f')} MB  wall {r['wall_s']:.0f} s"
    )
