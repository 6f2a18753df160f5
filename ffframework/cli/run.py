"""``ffusion run``: the online system on a dataset, outputs in the Hydra output directory.

Writes ``metrics.json`` (``status``: ok, failed, interrupted or lost; frames, frames_dropped,
keyframes, tracking_hz, mapping_hz, wall_s, params_bytes, tracking failures, and
``ate_rmse_m`` when the frames carry ground-truth poses), ``trajectory.txt`` (TUM
format) and ``map.pt`` (:mod:`ffframework.mapfile.format`). With clicks (by default
the dataset's own, see ``clicks`` in :class:`ffframework.config.run.RunConfig`) and label images,
``metrics.json`` also holds the segmentation scores (``miou``, ``per_class_iou``,
``feature_knn_2d``) and ``segmentation/`` the overlay images
(:func:`score_segmentation`). The map and the trajectory are checkpointed during the
run and written on a failure or an interruption too (:func:`run_task`), so a run never
loses more than ``checkpoint.every_s`` seconds of work. Every job seeds ``random``,
numpy and torch from ``seed`` first, so multirun jobs in one process do not leak state.
"""

from __future__ import annotations

import math
import os
import signal
import sys
import threading
import time
import warnings
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any, NoReturn

from ffframework.config.run import CheckpointConfig
from ffframework.io.job import hydra_choices, output_dir, seed_everything, set_on_command_line
from ffframework.mapfile.system import resume_system, save_system
from ffframework.slam.system import OnlineSystem, build_system

__all__ = [
    "run_task",
    "Checkpointer",
    "RunInterrupted",
    "stop_signals",
    "write_trajectory",
    "seed_everything",
    "output_dir",
    "build_system",
    "load_click_file",
    "queue_clicks",
    "score_segmentation",
    "measure_fidelity",
]


def run_mode(cfg: Any, dataset: Any) -> str:
    """``lockstep`` or ``realtime``: the config's ``mode``; a live source defaults to realtime.

    A live camera delivers frames whether the system is ready or not, so unless the
    command line asks for ``mode=lockstep`` it runs in real time (frames that arrive
    while the system is busy are dropped and counted).

    Raises:
        ValueError: ``mode`` is neither (a composed config cannot hold another value:
            :class:`ffframework.config.run.RunMode`; a hand-made one can).
    """
    mode = str(cfg.mode)
    if getattr(dataset, "live", False) and not set_on_command_line("mode"):
        mode = "realtime"
    if mode not in ("lockstep", "realtime"):
        raise ValueError(f"mode must be 'lockstep' or 'realtime', got {mode!r}")
    return mode


def _abs(path: str) -> Path:
    try:
        from hydra.utils import to_absolute_path

        return Path(to_absolute_path(str(path)))
    except (ImportError, ValueError):
        return Path(path).resolve()


def load_click_file(system: OnlineSystem, path: Path) -> int:
    """Queue the clicks of a JSON/YAML click file; bad clicks are warned about and skipped.

    Returns:
        The number of clicks accepted (now or for frames still to come).
    """
    from ffframework.datasets.clicks import load_clicks

    return _add_clicks(system, load_clicks(path), str(path))


def _add_clicks(system: OnlineSystem, clicks: Any, source: str) -> int:
    """Add ``clicks`` to ``system``; a click it refuses is warned about (naming ``source``).

    Raises:
        ClassLimitError: The clicks name more classes than ``scene.max_classes`` (checked
            before any is added, so the run does not start).
    """
    clicks = list(clicks)
    system.check_class_limit([c.cls for c in clicks], source)
    n = 0
    for c in clicks:
        try:
            system.add_click(c.frame, c.u, c.v, c.cls)
            n += 1
        except ValueError as exc:
            warnings.warn(f"{source}: {exc}", RuntimeWarning, stacklevel=3)
    return n


def queue_clicks(system: OnlineSystem, dataset: Any, clicks: Any) -> int:
    """Queue the run's clicks: ``clicks`` is ``dataset``, a click file or None.

    ``dataset`` takes the dataset's own clicks when it ships them (the synthetic scenes'
    one click per class on frame 0, ``clicks.json``); other datasets have none, and a
    resumed map that already holds clicks keeps its own. Bad clicks are warned about and
    skipped.

    Returns:
        The number of clicks queued.
    """
    if clicks is None or str(clicks) in ("", "none", "null"):
        return 0
    if str(clicks) == "dataset":
        own = getattr(dataset, "clicks", None)
        if not callable(own) or system.state.clicks:
            return 0  # no clicks of its own, or a resumed map that already holds them
        return _add_clicks(system, own(), "the dataset's clicks")
    return load_click_file(system, _abs(str(clicks)))


def score_segmentation(cfg: Any, system: OnlineSystem, dataset: Any, out: Path) -> dict[str, Any]:
    """Segment and score the run's labelled frames for ``metrics.json`` (``segmentation``).

    With clicks and a dataset with label images, ~5% of the tracked, labelled frames are
    segmented with ``segmentation.head`` and with the ``feature_knn_2d`` baseline (same
    clicks, same frames), scored against the labels (:func:`ffframework.eval.protocols.
    score_run`) and written as overlay PNGs to ``out/segmentation/``.

    Returns:
        ``miou``, ``per_class_iou``, ``pixel_accuracy``, ``scored_frames``, ``head`` and
        ``feature_knn_2d``; or ``{}`` when nothing can be scored or scoring is off.
    """
    seg = cfg.segmentation
    if not seg.enabled or not system.state.clicks:
        return {}
    from ffframework.eval.protocols import score_run
    from ffframework.eval.runner import readout_settings

    return score_run(
        system,
        dataset,
        head=str(seg.head),
        knn=bool(seg.knn) and bool(cfg.features),
        fraction=float(seg.fraction),
        min_frames=int(seg.min_frames),
        out_dir=out,
        readout=readout_settings(cfg),
    )


def measure_fidelity(cfg: Any, system: OnlineSystem, dataset: Any) -> dict[str, Any] | None:
    """``metrics.json``'s ``feature_fidelity`` (label-free; ``fidelity`` in the config).

    Returns:
        :func:`ffframework.eval.fidelity.run_fidelity`'s dict, or None when it is off or
        cannot be measured (no features fused, a live source, no tracked non-keyframe).
    """
    fid = cfg.fidelity
    if not fid.enabled:
        return None
    from ffframework.eval.fidelity import run_fidelity

    return run_fidelity(
        system,
        dataset,
        max_frames=int(fid.max_frames),
        n_probes=int(fid.n_probes),
        seed=int(cfg.seed),
    )


class RunInterrupted(BaseException):
    """SIGINT or SIGTERM asked the run to stop (a ``BaseException``, like ``KeyboardInterrupt``).

    Attributes:
        signum: The signal number.
    """

    def __init__(self, signum: int) -> None:
        self.signum = int(signum)
        super().__init__(f"interrupted by {signal.Signals(self.signum).name}")


@contextmanager
def stop_signals() -> Iterator[None]:
    """While inside, SIGINT and SIGTERM raise :class:`RunInterrupted` in the main thread.

    Outside the main thread (where handlers cannot be set) nothing changes. The previous
    handlers are restored on exit.
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def handler(signum: int, frame: Any) -> None:
        raise RunInterrupted(signum)

    old = {}
    for sig in (signal.SIGINT, signal.SIGTERM):
        try:
            old[sig] = signal.signal(sig, handler)
        except (ValueError, OSError):  # pragma: no cover - not the main interpreter
            pass
    try:
        yield
    finally:
        for sig, previous in old.items():
            signal.signal(sig, previous)


def write_trajectory(out: Path, system: OnlineSystem) -> Path:
    """Write the trajectory so far as ``out/trajectory.txt`` (TUM) and ``out/lost.txt``."""
    from ffframework.mapfile.format import file_mode, remove_stale_temp_files

    path = out / "trajectory.txt"
    remove_stale_temp_files(out, {path.name, "lost.txt"})
    for written in system.write_trajectory(out):  # tracked frames; lost.txt: frames without
        os.chmod(written, file_mode())
    return path


class Checkpointer:
    """A frame hook that writes ``map.pt`` and ``trajectory.txt`` while a run goes on.

    A checkpoint is written after the frame at which ``every_s`` seconds have passed
    since the last one (or since the start), and after every ``every_keyframes``-th new
    keyframe; 0 turns either trigger off. Each write is atomic
    (:func:`ffframework.mapfile.format.save_map`), so a run killed at any moment
    leaves the previous checkpoint, which ``resume=`` continues from.

    Args:
        system: The online system.
        out: The run's output directory.
        every_s: Seconds between checkpoints (0: no time trigger; default: the run
            config's, :class:`ffframework.config.run.CheckpointConfig`).
        every_keyframes: Keyframes between checkpoints (0: no keyframe trigger).
        save_map: Write ``map.pt`` (``save_map=false``: only the trajectory).

    Attributes:
        written: Checkpoints written so far.
        last_frame: Index of the last frame the hook saw (the last fully processed one).
    """

    def __init__(
        self,
        system: OnlineSystem,
        out: Path,
        every_s: float = CheckpointConfig.every_s,
        every_keyframes: int = CheckpointConfig.every_keyframes,
        save_map: bool = True,
    ) -> None:
        if every_s < 0 or every_keyframes < 0:
            raise ValueError(
                f"checkpoint.every_s and checkpoint.every_keyframes must be >= 0, got "
                f"{every_s} and {every_keyframes}"
            )
        self.system, self.out = system, out
        self.every_s, self.every_keyframes, self.save_map = every_s, every_keyframes, save_map
        self.written = 0
        self.last_frame: int | None = None
        self._new_keyframes = 0
        self._last = time.monotonic()

    def __call__(self, frame_index: int, items: dict[str, Any]) -> None:
        """After each frame: note it, count a new keyframe, checkpoint when one is due."""
        self.last_frame = int(frame_index)
        if items.get("is_keyframe"):
            self._new_keyframes += 1
        due_time = self.every_s > 0 and time.monotonic() - self._last >= self.every_s
        due_kf = self.every_keyframes > 0 and self._new_keyframes >= self.every_keyframes
        if due_time or due_kf:
            self.write()

    def write(self) -> None:
        """Write the checkpoint now (trajectory first, then the map)."""
        write_trajectory(self.out, self.system)
        if self.save_map:
            save_system(self.system, self.out / "map.pt")
        self.written += 1
        self._new_keyframes = 0
        self._last = time.monotonic()


def _close_ui(run_ui: Any) -> None:
    """Stop a run's web UI at once (no ``keep_open_s``) after a failed or interrupted run."""
    for part, method in (("session", "close"), ("ui", "stop")):
        try:
            getattr(getattr(run_ui, part), method)()
        except Exception as exc:  # noqa: BLE001 - the run's own error matters more
            warnings.warn(f"stopping the web UI: {exc}", RuntimeWarning, stacklevel=2)


def run_task(cfg: Any, out_dir: str | Path | None = None) -> dict[str, Any]:
    """Hydra task of ``ffusion run`` (primary config ``conf/run.yaml``).

    The map and trajectory are checkpointed while the run goes on (:class:`Checkpointer`,
    ``checkpoint`` block). On an exception, SIGINT or SIGTERM during the loop the map,
    the trajectory so far and ``metrics.json`` (``"status": "failed"`` or
    ``"interrupted"``, ``"error"``, ``"last_frame"``) are written before the error is
    passed on: an exception is re-raised (exit 1), an interruption exits with
    ``128 + signal``. A finished run has ``"status": "ok"``.

    Args:
        cfg: The composed config (schema :class:`ffframework.config.run.RunConfig`).
        out_dir: Where to write the outputs; None = Hydra's runtime output directory.

    Returns:
        The metrics written to ``metrics.json``.

    Raises:
        SystemExit: The run was interrupted (code 130 for SIGINT, 143 for SIGTERM).
    """
    from ffframework.plugins import registry

    out = Path(out_dir) if out_dir is not None else output_dir()
    out.mkdir(parents=True, exist_ok=True)
    system = build_system(cfg)
    system.option_names = hydra_choices()
    dataset = registry.build("dataset", cfg["dataset"])
    try:
        return _run(cfg, system, dataset, out)
    finally:
        # a camera stops streaming, a recording is finalised, a bag reader closes
        close_dataset = getattr(dataset, "close", None)
        if callable(close_dataset):
            close_dataset()


def _run(cfg: Any, system: OnlineSystem, dataset: Any, out: Path) -> dict[str, Any]:
    """The body of :func:`run_task` once the system and the dataset are built."""
    from ffframework.mapfile.format import write_json
    from ffframework.plugins import registry
    from ffframework.slam.loop import run_lockstep, run_realtime

    start = 0
    if cfg.resume:
        resume_system(system, _abs(str(cfg.resume)))
        start = system.next_frame
    queue_clicks(system, dataset, cfg.clicks)

    viz_cfg = cfg.viz
    if viz_cfg is not None and viz_cfg.get("_target_"):
        system.visualizers.append(registry.build("viz", viz_cfg))

    mode = run_mode(cfg, dataset)
    save_map = bool(cfg.save_map)
    checkpoints = Checkpointer(
        system,
        out,
        every_s=float(cfg.checkpoint.every_s),
        every_keyframes=int(cfg.checkpoint.every_keyframes),
        save_map=save_map,
    )
    system.hooks.append(checkpoints)

    from ffframework.ui.launch import start_run_ui

    run_ui = start_run_ui(cfg, system, out, len(dataset))
    stop = cfg.max_frames
    progress = bool(cfg.progress)
    status, error, exit_code = "ok", None, 0
    failure: BaseException | None = None
    wall_before, t0 = system.wall_s, time.perf_counter()
    try:
        with stop_signals():
            try:
                if mode == "lockstep":
                    run_lockstep(system, dataset, start=start, stop=stop, progress=progress)
                else:
                    rt = cfg.realtime
                    run_realtime(
                        system,
                        dataset,
                        fps=rt.fps,
                        speed=float(rt.speed),
                        tracking_threads=int(rt.tracking_threads),
                        mapping_threads=int(rt.mapping_threads),
                        start=start,
                        stop=stop,
                        progress=progress,
                    )
                system.finish()  # the mapper's final pass (when configured) on a normal end
            finally:
                for v in system.visualizers:
                    v.close()
    except RunInterrupted as exc:
        if exc.signum == signal.SIGINT and getattr(dataset, "live", False):
            # a live camera has no last frame: Ctrl-C ends its stream, and the run
            # finishes like any other (map, trajectory, metrics, exit 0)
            print("ffusion run: Ctrl-C ends the live stream; finishing the run", flush=True)
        else:
            status, error, exit_code = "interrupted", str(exc), 128 + exc.signum
    except KeyboardInterrupt:
        status, error, exit_code = "interrupted", "interrupted by SIGINT", 128 + signal.SIGINT
    except Exception as exc:  # noqa: BLE001 - saved first, then re-raised
        status, error, failure = "failed", f"{type(exc).__name__}: {exc}", exc

    if system.wall_s == wall_before:  # the loop ended early and did not book its time
        system.wall_s += time.perf_counter() - t0
    if status != "ok":
        if run_ui is not None:
            _close_ui(run_ui)
        _save_after_failure(
            system, dataset, out, save_map, checkpoints, status, error, exit_code, failure
        )

    write_trajectory(out, system)
    if save_map:
        save_system(system, out / "map.pt")
    metrics = _metrics(system, dataset, out, checkpoints, "ok")
    if metrics.get("frames", 0) == 0 and metrics.get("frames_skipped", 0) > 0:
        metrics["status"], metrics["error"] = "failed", "none of the frames could be used"
    elif metrics.get("tracking_mostly_lost"):
        metrics["status"] = "lost"  # outputs written, but not a usable reconstruction
    metrics["kf_depth_l1_m"] = _finite_or_none(system.keyframe_depth_error())
    metrics.update(score_segmentation(cfg, system, dataset, out))
    fidelity = measure_fidelity(cfg, system, dataset)
    if fidelity is not None:
        metrics["feature_fidelity"] = fidelity
    write_json(out / "metrics.json", metrics)
    _summary(metrics, out)
    if run_ui is not None:
        run_ui.finish()
    _exit_if_mostly_lost(metrics, out)
    return metrics


def _exit_if_mostly_lost(m: dict[str, Any], out: Path) -> None:
    """Exit non-zero (outputs written) when most frames have no pose or none could be used."""
    if m.get("frames", 0) == 0 and m.get("frames_skipped", 0) > 0:
        raise SystemExit(
            f"ffusion run: none of the frames could be used ({m['frames_skipped']} skipped, see "
            f"metrics.json 'skipped_frames'); outputs in {out}"
        )
    if m.get("tracking_mostly_lost"):
        raise SystemExit(
            f"ffusion run: tracking was lost for {m['tracking_lost_frames']} of {m['frames']} "
            f"frames (listed in {out / 'lost.txt'}); the outputs in {out} are not a usable "
            "reconstruction"
        )


def _metrics(
    system: OnlineSystem, dataset: Any, out: Path, checkpoints: Checkpointer, status: str
) -> dict[str, Any]:
    metrics = {"status": status, **system.metrics()}
    metrics["dataset"] = getattr(dataset, "name", "dataset")
    metrics["components"] = hydra_choices()
    metrics["output_dir"] = str(out)
    metrics["checkpoints"] = checkpoints.written
    metrics["last_frame"] = checkpoints.last_frame
    return metrics


def _save_after_failure(
    system: OnlineSystem,
    dataset: Any,
    out: Path,
    save_map: bool,
    checkpoints: Checkpointer,
    status: str,
    error: str | None,
    exit_code: int,
    failure: BaseException | None,
) -> NoReturn:
    """Write what the run has after a failure or an interruption, then pass it on."""
    from ffframework.mapfile.format import write_json

    written, problems = [], []
    steps: list[tuple[str, Callable[[], Any]]] = [
        ("trajectory.txt", lambda: write_trajectory(out, system))
    ]
    if save_map:
        steps.append(("map.pt", lambda: save_system(system, out / "map.pt")))
    for name, step in steps:
        try:
            step()
            written.append(name)
        except Exception as exc:  # noqa: BLE001 - keep the earlier checkpoint, report why
            problems.append(f"{name}: {type(exc).__name__}: {exc}")
    try:
        metrics = _metrics(system, dataset, out, checkpoints, status)
    except Exception as exc:  # noqa: BLE001 - the metrics of a broken state may fail too
        metrics = {"status": status, "output_dir": str(out), "last_frame": checkpoints.last_frame}
        problems.append(f"metrics: {type(exc).__name__}: {exc}")
    metrics["error"] = error
    if problems:
        metrics["save_errors"] = problems
    write_json(out / "metrics.json", metrics)
    written.append("metrics.json")
    last = checkpoints.last_frame
    done = "no frame" if last is None else f"frames up to {last}"
    print(
        f"ffusion run: {status} ({error}) after {done}; wrote {', '.join(written)} to {out}"
        + (f"; could not write {'; '.join(problems)}" if problems else ""),
        file=sys.stderr,
        flush=True,
    )
    if failure is not None:
        raise failure
    raise SystemExit(exit_code)


def _finite_or_none(x: float) -> float | None:
    return x if math.isfinite(x) else None


def _summary(m: dict[str, Any], out: Path) -> None:
    def f(x: Any, fmt: str) -> str:
        return "-" if x is None else format(x, fmt)

    def pct(x: float | None) -> str:
        return "-" if x is None else f"{100 * x:.1f}"

    line = (
        f"ffusion run: {m['frames']} frames ({m['frames_dropped']} dropped), "
        f"{m['keyframes']} keyframes, "
        f"tracking {f(m['tracking_hz'], '.1f')} Hz, mapping {f(m['mapping_hz'], '.2f')} Hz, "
        f"{m['tracking_failures']} tracking failures"
    )
    if m.get("frames_skipped"):
        line += f", {m['frames_skipped']} frames skipped (could not be read)"
    if m.get("tracking_lost_frames"):
        line += f", {m['tracking_lost_frames']} frames without a pose (lost.txt)"
    if "ate_rmse_m" in m:
        line += f", ATE {100 * m['ate_rmse_m']:.2f} cm"
        if m.get("tracking_lost_frames"):
            line += f" over the {m['ate_frames']} tracked frames"
    print(line)
    if "miou" in m:
        seg = (
            f"segmentation ({m['head']} head, {len(m['classes'])} clicked classes, "
            f"frames {m['scored_frames']}): mIoU {pct(m['miou'])}"
        )
        if "feature_knn_2d" in m:
            seg += f" vs feature_knn_2d {pct(m['feature_knn_2d']['miou'])}"
        print(seg)
        print("  per class: " + ", ".join(f"{c} {pct(v)}" for c, v in m["per_class_iou"].items()))
        if m["miou"] is None:
            print("  (no clicked class is named in the ground truth: '-' = not scored)")
    fid = m.get("feature_fidelity")
    if fid:
        probe = "click" if fid["probe_source"] == "clicks" else "probe"
        print(
            f"feature fidelity on {fid['n_frames']} non-keyframes: cosine "
            f"{fid['mean_cosine']:.3f}, nearest-{probe} labels agree on "
            f"{pct(fid['label_agreement'])} % of cells"
        )
    print(f"outputs: {out}")
