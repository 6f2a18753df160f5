"""``ffusion bench render``: cost of one mapping step, naive vs latent rendering, over k.

For ``k`` in {0 (geometry only), 64, 384, 1280, 1536} and both renderers, one
*mapping step* is: render a fixed batch of rays (default 1200 rays x (32 + 12)
samples, iMAP's budget) through the paper's scene MLP (off-axis encoding, h = 256,
4 layers), iMAP's geometric loss plus the L2 feature loss, backward, and one Adam
step over the network, ``G`` and 5 keyframe poses (iMAP's mapper optimises the
keyframe poses jointly, so gradients also flow through the encoding to the rays).

Method:

* Timing: ``--warmup`` untimed rounds, then ``--repeats`` timed rounds; in every
  round each configuration runs one step, round-robin (the order rotates from
  round to round), and the machine's dense matmul rate is measured once, so all
  configurations see the same machine load.
  ``step_ms`` is the median over rounds.
* Peak memory: CUDA: ``torch.cuda.max_memory_allocated`` during one step minus the
  memory allocated before it. CPU: growth of the process's peak resident set
  during one step (Linux ``VmHWM`` after resetting it through
  ``/proc/self/clear_refs`` and ``malloc_trim``), i.e. activations + gradients +
  optimiser temporaries; tracemalloc does not see torch's allocations.
* FLOPs: analytic matmul FLOPs of the forward pass (``2 * in * out`` per linear
  layer per sample, plus ``G``'s ``2 h k`` per ray), times 3 for
  forward + backward (the backward pass does two matmuls per forward one).
  ``achieved_gflops`` = step FLOPs / step time (so everything else the step does,
  sampling, encoding, compositing, Adam, counts against it);
  ``machine_gflops`` = median rate of a dense ``n^3`` float32 matmul (``--matmul-size``, 2048).

Targets (reported, not asserted): latent at k = 1536 costs at most 1.2x the
geometry-only step; naive at k = 1536 costs at least 3x latent; the MLP reaches at
least half the machine's matmul rate.
"""

from __future__ import annotations

import argparse
import ctypes
import ctypes.util
import gc
import statistics
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ffframework.bench.report import add_table_argument

KS = (0, 64, 384, 1280, 1536)
RENDERERS = ("naive", "latent")
HIDDEN = 256
N_KEYFRAMES = 5


# --------------------------------------------------------------------------- memory


def _proc_status(key: str) -> float | None:
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith(key + ":"):
                return float(line.split()[1]) / 1024.0  # kB -> MiB
    except OSError:
        return None
    return None


def _malloc_trim() -> None:
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
        libc.malloc_trim(0)
    except (OSError, AttributeError):
        pass


def _reset_peak_rss() -> bool:
    try:
        Path("/proc/self/clear_refs").write_text("5")
        return True
    except OSError:
        return False


def measure_peak_mb(fn: Callable[[], None], device: str) -> tuple[float | None, str]:
    """Peak extra memory (MiB) while ``fn`` runs, and the method used."""
    import torch

    gc.collect()
    if device.startswith("cuda"):
        torch.cuda.synchronize()
        base = torch.cuda.memory_allocated()
        torch.cuda.reset_peak_memory_stats()
        fn()
        torch.cuda.synchronize()
        return (torch.cuda.max_memory_allocated() - base) / 2**20, "cuda.max_memory_allocated delta"
    _malloc_trim()
    if not _reset_peak_rss():
        return None, "unavailable (no /proc/self/clear_refs)"
    base = _proc_status("VmRSS")
    fn()
    peak = _proc_status("VmHWM")
    if base is None or peak is None:
        return None, "unavailable (no /proc/self/status)"
    return max(peak - base, 0.0), "peak RSS growth (VmHWM after clear_refs reset)"


# --------------------------------------------------------------------------- set-up


@dataclass
class Case:
    """One benchmarked configuration and its live objects."""

    renderer: str
    k: int
    encoder: str
    step: Callable[[], None]
    flops: float
    scene_params: int
    renderer_params: int
    times: list[float] = field(default_factory=list)
    wall: list[float] = field(default_factory=list)
    cpu: list[float] = field(default_factory=list)


def _sync(device: str) -> None:
    import torch

    if device.startswith("cuda"):
        torch.cuda.synchronize()


def make_batch(n_rays: int, device: str, seed: int = 0) -> dict[str, Any]:
    """A fixed mapping batch: rays of ``N_KEYFRAMES`` keyframes of a 640x480 camera in a room."""
    import torch

    from ffframework.interfaces import Intrinsics

    g = torch.Generator().manual_seed(seed)
    intr = Intrinsics(525.0, 525.0, 319.5, 239.5, 640, 480)
    pix = torch.rand(n_rays, 2, generator=g) * torch.tensor([640.0, 480.0])
    frame = torch.arange(n_rays) % N_KEYFRAMES
    base = torch.zeros(N_KEYFRAMES, 6)
    base[:, 0] = torch.linspace(-0.5, 0.5, N_KEYFRAMES)  # keyframes spread along x
    base[:, 4] = torch.linspace(-0.3, 0.3, N_KEYFRAMES)  # and turned about y
    depth = 0.5 + 3.0 * torch.rand(n_rays, generator=g)
    return {
        "intrinsics": intr,
        "pixels": pix.to(device),
        "frame": frame.to(device),
        "twists": base.to(device),
        "depth": depth.to(device),
    }


def make_case(
    renderer: str,
    k: int,
    batch: dict[str, Any],
    device: str,
    *,
    encoder: str = "off_axis",
    n_coarse: int = 32,
    n_fine: int = 12,
    seed: int = 0,
) -> Case:
    """Build renderer, scene (``feature_dim = renderer.scene_feature_dim``), optimiser and step."""
    import torch

    from ffframework.assembly import build_map_by_name
    from ffframework.geometry import generate_rays, se3_exp
    from ffframework.renderers.losses import feature_loss, geometric_loss

    torch.manual_seed(seed)
    modules = build_map_by_name(
        k,
        HIDDEN,
        renderer=renderer,
        encoder=encoder,
        overrides={
            "renderer": {"n_coarse": n_coarse, "n_fine": n_fine},
            "scene": {"hidden_dim": HIDDEN},
        },
    )
    rend, scene = modules.renderer.to(device), modules.scene.to(device)
    twists = batch["twists"].clone().requires_grad_(True)
    params = list(scene.parameters()) + list(rend.parameters())
    opt = torch.optim.Adam([{"params": params, "lr": 1e-3}, {"params": [twists], "lr": 1e-4}])
    g = torch.Generator(device=device).manual_seed(seed)
    target = torch.randn(
        len(batch["depth"]), k, generator=torch.Generator().manual_seed(seed + 1)
    ).to(device)
    rend.train()
    scene.train()

    def step() -> None:
        opt.zero_grad(set_to_none=True)
        poses = se3_exp(twists)[batch["frame"]]  # (N, 4, 4), differentiable
        rays = generate_rays(batch["pixels"], batch["intrinsics"], poses)
        out = rend(scene, rays, 0.1, 6.0, generator=g)
        loss = geometric_loss(out, batch["depth"])
        if k:
            loss = loss + feature_loss(out.feature, target)
        loss.backward()
        opt.step()

    n_rays = len(batch["depth"])
    n_pts = n_rays * (n_coarse + n_fine)
    fwd = n_pts * scene.matmul_flops_per_point()
    if renderer == "latent" and k:
        fwd += n_rays * 2 * HIDDEN * k
    return Case(
        renderer=renderer,
        k=k,
        encoder=encoder,
        step=step,
        flops=3.0 * fwd,
        scene_params=scene.param_count(),
        renderer_params=sum(p.numel() for p in rend.parameters()),
    )


def _clock(timer: str) -> Callable[[], float]:
    return time.process_time if timer == "cpu" else time.perf_counter


def machine_matmul_gflops(
    device: str, n: int = 2048, reps: int = 3, timer: str = "wall", m: int | None = None
) -> float:
    """Dense float32 ``(m x n) @ (n x n)`` rate (``m = n`` by default), GFLOP/s.

    Best of ``reps`` on the chosen clock. ``m = rays * samples, n = 256`` gives the rate
    of the MLP's own (tall, narrow) layer shape.
    """
    import torch

    clock = _clock(timer)
    m = n if m is None else m
    a = torch.randn(m, n, device=device)
    b = torch.randn(n, n, device=device)
    best = float("inf")
    for _ in range(reps):
        _sync(device)
        t0 = clock()
        (a @ b).sum()
        _sync(device)
        best = min(best, clock() - t0)
    return 2.0 * m * n * n / max(best, 1e-9) / 1e9


def _time(fn: Callable[[], None], device: str) -> tuple[float, float]:
    """``(wall, process CPU)`` seconds of one call."""
    _sync(device)
    w0, c0 = time.perf_counter(), time.process_time()
    fn()
    _sync(device)
    return time.perf_counter() - w0, time.process_time() - c0


def encoder_records(
    n_points: int, device: str, repeats: int, timer: str = "wall"
) -> list[dict[str, Any]]:
    """Forward+backward time of each encoder alone on ``n_points`` points (with point gradients)."""
    import torch

    from ffframework.plugins.registry import build_by_name

    recs = []
    pts = (torch.rand(n_points, 3, generator=torch.Generator().manual_seed(0)) * 6 - 3).to(device)
    for name in ("off_axis", "fourier", "gaussian", "hash_grid"):
        enc = build_by_name("encoder", name).to(device)
        p = pts.clone().requires_grad_(True)

        grad = torch.randn(n_points, enc.out_dim, generator=torch.Generator().manual_seed(1))
        grad = grad.to(device)

        def run(enc: Any = enc, p: Any = p, grad: Any = grad) -> None:
            enc(p).backward(grad)  # a fixed upstream gradient: no loss op is timed

        run()
        idx = 1 if timer == "cpu" else 0
        times = [_time(run, device)[idx] for _ in range(max(repeats, 1))]
        recs.append(
            {
                "encoder": name,
                "points": n_points,
                "out_dim": int(enc.out_dim),
                "params": sum(q.numel() for q in enc.parameters()),
                "fwd_bwd_ms": 1e3 * statistics.median(times),
            }
        )
    return recs


# --------------------------------------------------------------------------- report


def _per_round(records: list[dict[str, Any]], machine: list[float]) -> dict[str, list[float]]:
    """The three target ratios of every timed round (rounds are paired: same machine load)."""
    by = {(r["renderer"], r["k"]): r for r in records}
    geo = [by[(n, 0)]["step_ms_all"] for n in RENDERERS if (n, 0) in by]
    out: dict[str, list[float]] = {}
    lat, nai = by.get(("latent", 1536)), by.get(("naive", 1536))
    if geo and lat:
        g = [statistics.mean(v) for v in zip(*geo, strict=True)]
        out["latent_vs_geometry"] = [a / b for a, b in zip(lat["step_ms_all"], g, strict=True)]
    if lat and nai:
        out["naive_vs_latent"] = [
            a / b for a, b in zip(nai["step_ms_all"], lat["step_ms_all"], strict=True)
        ]
    if lat:
        out["mlp_vs_machine"] = [
            lat["step_gflop"] / (t / 1e3) / m
            for t, m in zip(lat["step_ms_all"], machine, strict=True)
        ]
    return out


def _target_lines(
    records: list[dict[str, Any]], machine: list[float] | None = None
) -> list[dict[str, Any]]:
    by = {(r["renderer"], r["k"], r.get("encoder", "off_axis")): r for r in records}
    rounds = _per_round(records, machine) if machine else {}

    def spread(key: str) -> str:
        v = rounds.get(key)
        return f"{min(v):.2f}-{max(v):.2f}x" if v else ""

    out = []
    geo, lat, nai = (
        by.get(("latent", 0, "off_axis")),
        by.get(("latent", 1536, "off_axis")),
        by.get(("naive", 1536, "off_axis")),
    )
    if geo and lat:
        ratio = lat["step_ms"] / lat["geometry_step_ms"]
        out.append(
            {
                "target": "latent@1536 step <= 1.2x geometry-only",
                "measured": f"{ratio:.2f}x",
                "per_round": spread("latent_vs_geometry"),
                "reached": ratio <= 1.2,
            }
        )
    if lat and nai:
        ratio = nai["step_ms"] / lat["step_ms"]
        out.append(
            {
                "target": "naive@1536 step >= 3x latent@1536",
                "measured": f"{ratio:.2f}x",
                "per_round": spread("naive_vs_latent"),
                "reached": ratio >= 3.0,
            }
        )
    if lat:
        frac = lat["achieved_gflops"] / lat["machine_gflops"]
        out.append(
            {
                "target": "MLP GFLOP/s >= 0.5x machine matmul (latent@1536)",
                "measured": f"{frac:.2f}x",
                "per_round": spread("mlp_vs_machine"),
                "reached": frac >= 0.5,
            }
        )
    return out


def render_markdown(result: dict[str, Any]) -> str:
    """The tables of the ``render`` section (``--table PAGE``)."""
    from ffframework.bench.report import markdown_table

    rows = [
        {
            **r,
            "x_geometry": r["step_ms"] / r["geometry_step_ms"],
            "mlp_frac": r["achieved_gflops"] / r["machine_gflops"],
        }
        for r in result["records"]
    ]
    cols = [
        "renderer",
        "k",
        "step_ms",
        "x_geometry",
        "peak_mem_mb",
        "achieved_gflops",
        "machine_gflops",
        "mlp_frac",
        "scene_params",
        "renderer_params",
    ]
    lines = [*_caption(result), markdown_table(rows, cols)]
    lines += [
        "",
        "Targets (measured, not asserted; `measured` from the medians, `per_round` the range of "
        "the same ratio within each timed round; a target whose range straddles its threshold "
        "is not conclusively met or missed):",
        "",
        markdown_table(
            [{**t, "reached": "yes" if t["reached"] else "**no**"} for t in result["targets"]],
            ["target", "measured", "per_round", "reached"],
        ),
    ]
    return "\n".join(lines + _encoder_tables(result))


def _caption(result: dict[str, Any]) -> list[str]:
    """The section's heading and what one record measured, with the run's settings."""
    m = result["machine"]
    cfg = result["config"]
    timer = (
        "Timer: process CPU time per step (with 1 torch thread this is the compute the step "
        "costs, robust to other jobs on the shared cores; wall-clock times are in the JSON)."
        if cfg.get("timer") == "cpu"
        else "Timer: wall clock."
    )
    return [
        "## Render: mapping-step cost, naive vs latent rendering",
        "",
        f"Command: `{cfg['command']}`. Device: {m.get('device_name', m['device'])} "
        f"({m['processor']}, {m['cpu_count']} cores, torch {m['torch']}, "
        f"{m['torch_threads']} threads), {m['date']}.",
        "",
        f"One mapping step = render {cfg['rays']} rays x ({cfg['n_coarse']} + {cfg['n_fine']}) "
        f"samples (hierarchical) through `imap_mlp` (h={HIDDEN}, 4 layers, `off_axis` encoding), "
        f"geometric + L2 feature loss, backward, Adam over network, G and {N_KEYFRAMES} keyframe "
        "poses. Median of "
        f"{cfg['repeats']} round-robin rounds (rotating order) after {cfg['warmup']} warm-up "
        "round(s). Memory: "
        f"{result['memory_method']}. FLOPs: analytic matmul FLOPs x 3 (forward + backward); "
        f"machine: dense {cfg['matmul_size']}^3 float32 matmul measured in every round. "
        + timer
        + f" A lone ({cfg['rays'] * cfg['n_coarse']} x {HIDDEN}) @ ({HIDDEN} x {HIDDEN}) matmul, "
        f"the MLP's own layer shape, runs at {result['layer_shape_gflops']:.0f} GFLOP/s "
        f"({result['layer_shape_gflops'] / result['records'][0]['machine_gflops']:.2f}x the "
        "square matmul). `x_geometry` = step / geometry-only step (median of both k = 0 rows).",
        "",
    ]


def _encoder_tables(result: dict[str, Any]) -> list[str]:
    """The hash-grid step records and the encoders alone, when measured."""
    from ffframework.bench.report import markdown_table

    lines: list[str] = []
    if result.get("hash_grid_records"):
        lines += [
            "",
            "Hash-grid encoder (speed option), same step with `encoder=hash_grid` "
            "(16 levels x 2 features, 2^16 entries per level, plain PyTorch):",
            "",
            markdown_table(
                result["hash_grid_records"],
                ["renderer", "k", "encoder", "step_ms", "x_off_axis", "peak_mem_mb"]
                + ["scene_params"],
            ),
        ]
    if result.get("encoder_records"):
        lines += [
            "",
            f"Encoders alone, forward + backward (with point gradients) on "
            f"{result['encoder_records'][0]['points']} points:",
            "",
            markdown_table(
                result["encoder_records"], ["encoder", "out_dim", "params", "fwd_bwd_ms"]
            ),
        ]
    return lines


# --------------------------------------------------------------------------- main


def run(args: argparse.Namespace) -> dict[str, Any]:
    """Run the benchmark described by parsed ``args``; returns the JSON-able result."""
    import torch

    device = _check_device(args)
    torch.manual_seed(0)
    batch = make_batch(args.rays, device)
    ks = [int(k) for k in args.ks]
    settings = {"n_coarse": args.n_coarse, "n_fine": args.n_fine}
    cases = [make_case(r, k, batch, device, **settings) for k in ks for r in RENDERERS]
    hash_cases = []
    if not args.no_hash_grid:
        hash_cases = [
            make_case("latent", k, batch, device, encoder="hash_grid", **settings)
            for k in (0, max(ks))
        ]
    machine, layer = _timed_rounds(args, cases + hash_cases, device)
    mems: dict[int, float | None] = {}
    method = ""
    for c in cases + hash_cases:
        mems[id(c)], method = measure_peak_mb(c.step, device)
    rates = (statistics.median(machine), statistics.median(layer))
    records = _step_records(cases, mems, rates, args.timer, device)
    hash_records = _hash_records(hash_cases, records, mems, rates[0], device)
    enc_recs = encoder_records(
        args.rays * (args.n_coarse + args.n_fine), device, args.repeats, args.timer
    )
    result = {
        "benchmark": "render",
        "machine": _machine(device),
        "config": _config(args, ks, torch.get_num_threads()),
        "memory_method": method,
        "flops_method": "3 x analytic forward matmul FLOPs "
        "(2*in*out per linear per sample, + 2*h*k per ray for G)",
        "layer_shape_gflops": statistics.median(layer),
        "records": records,
        "hash_grid_records": hash_records,
        "encoder_records": enc_recs,
    }
    result["machine_gflops_per_round"] = machine
    result["targets"] = _target_lines(records, machine)
    return result


def _machine(device: str) -> dict[str, Any]:
    from ffframework.bench.report import machine_info

    return machine_info(device)


def _check_device(args: argparse.Namespace) -> str:
    """The device to run on, after the thread count is set; exits on an impossible request."""
    import torch

    device = args.device
    if args.threads:
        torch.set_num_threads(args.threads)
    if args.timer == "cpu" and device.startswith("cuda"):
        raise SystemExit("ffusion bench render: --timer cpu measures CPU time; use wall on CUDA")
    if device.startswith("cuda") and not torch.cuda.is_available():
        raise SystemExit("ffusion bench render: --device cuda requested but CUDA is not available")
    return device


def _timed_rounds(
    args: argparse.Namespace, all_cases: list[Any], device: str
) -> tuple[list[float], list[float]]:
    """Warm-up and timed round-robin rounds; each case's times are appended to it.

    Returns:
        ``(machine matmul GFLOP/s, layer-shape matmul GFLOP/s)`` of every timed round.
    """
    machine: list[float] = []
    layer: list[float] = []
    n_pts = args.rays * args.n_coarse  # the coarse pass's (N*S, 256) @ (256, 256) layer shape
    for rnd in range(args.warmup + args.repeats):
        timed = rnd >= args.warmup
        machine_rate = machine_matmul_gflops(device, args.matmul_size, timer=args.timer)
        layer_rate = machine_matmul_gflops(device, HIDDEN, timer=args.timer, m=n_pts)
        if timed:
            machine.append(machine_rate)
            layer.append(layer_rate)
        # rotate the order every round so no configuration always runs first / last
        shift = rnd % len(all_cases)
        for c in all_cases[shift:] + all_cases[:shift]:
            wall, cpu = _time(c.step, device)
            if timed:
                c.wall.append(wall)
                c.cpu.append(cpu)
                c.times.append(cpu if args.timer == "cpu" else wall)
        if args.verbose:
            print(f"round {rnd + 1}/{args.warmup + args.repeats} done", file=sys.stderr)
    return machine, layer


def _step_records(
    cases: list[Any],
    mems: dict[int, float | None],
    rates: tuple[float, float],
    timer: str,
    device: str,
) -> list[dict[str, Any]]:
    """One record per (renderer, k) case with the off-axis encoder.

    ``rates``: the machine's and the layer-shape matmul GFLOP/s (medians of the rounds).
    """
    machine_gflops, layer_gflops = rates
    # k = 0 is the same geometry-only network for both renderers: pool its samples
    geo_ms = 1e3 * statistics.median([t for c in cases if c.k == 0 for t in c.times])
    records = []
    for c in cases:
        step_s = statistics.median(c.times)
        records.append(
            {
                "renderer": c.renderer,
                "k": c.k,
                "encoder": c.encoder,
                "step_ms": 1e3 * step_s,
                "step_ms_min": 1e3 * min(c.times),
                "step_ms_all": [1e3 * t for t in c.times],
                "step_wall_ms": 1e3 * statistics.median(c.wall),
                "step_cpu_ms": 1e3 * statistics.median(c.cpu),
                "step_wall_ms_all": [1e3 * t for t in c.wall],
                "step_cpu_ms_all": [1e3 * t for t in c.cpu],
                "timer": timer,
                "peak_mem_mb": mems[id(c)],
                "achieved_gflops": c.flops / step_s / 1e9,
                "machine_gflops": machine_gflops,
                "layer_shape_gflops": layer_gflops,
                "step_gflop": c.flops / 1e9,
                "geometry_step_ms": geo_ms,
                "scene_params": c.scene_params,
                "renderer_params": c.renderer_params,
                "device": device,
            }
        )
    return records


def _hash_records(
    hash_cases: list[Any],
    records: list[dict[str, Any]],
    mems: dict[int, float | None],
    machine_gflops: float,
    device: str,
) -> list[dict[str, Any]]:
    """One record per hash-grid case, its step relative to the off-axis one of the same k."""
    off_axis_ms = {r["k"]: r["step_ms"] for r in records if r["renderer"] == "latent"}
    out = []
    for c in hash_cases:
        step_s = statistics.median(c.times)
        out.append(
            {
                "renderer": c.renderer,
                "k": c.k,
                "encoder": c.encoder,
                "step_ms": 1e3 * step_s,
                "x_off_axis": 1e3 * step_s / off_axis_ms[c.k] if c.k in off_axis_ms else None,
                "peak_mem_mb": mems[id(c)],
                "achieved_gflops": c.flops / step_s / 1e9,
                "machine_gflops": machine_gflops,
                "scene_params": c.scene_params,
                "device": device,
            }
        )
    return out


def _config(args: argparse.Namespace, ks: list[int], threads: int) -> dict[str, Any]:
    """The settings the result was measured with (and the command that reproduces it)."""
    command = "ffusion bench render " + " ".join(args.argv)
    return {
        "command": command.strip(),
        "rays": args.rays,
        "n_coarse": args.n_coarse,
        "n_fine": args.n_fine,
        "repeats": args.repeats,
        "warmup": args.warmup,
        "ks": ks,
        "hidden_dim": HIDDEN,
        "keyframes": N_KEYFRAMES,
        "matmul_size": args.matmul_size,
        "timer": args.timer,
        "threads": threads,
    }


def build_parser() -> argparse.ArgumentParser:
    """Command-line options of ``ffusion bench render``."""
    p = argparse.ArgumentParser(prog="ffusion bench render", description=__doc__.split("\n")[0])
    p.add_argument("--out", required=True, help="JSON file to write")
    p.add_argument("--device", default="cpu", help="cpu or cuda (default cpu)")
    p.add_argument(
        "--quick", action="store_true", help="small batch and one timed round (smoke run)"
    )
    p.add_argument(
        "--rays", type=int, default=None, help="rays per step (default 1200; --quick: 128)"
    )
    p.add_argument("--n-coarse", type=int, default=32)
    p.add_argument("--n-fine", type=int, default=12)
    p.add_argument("--repeats", type=int, default=None, help="timed rounds (default 5; --quick: 1)")
    p.add_argument("--warmup", type=int, default=1)
    p.add_argument("--ks", type=int, nargs="+", default=list(KS))
    p.add_argument("--matmul-size", type=int, default=2048, help="n of the n^3 machine matmul")
    p.add_argument("--threads", type=int, default=None, help="torch.set_num_threads (CPU)")
    p.add_argument(
        "--timer",
        choices=("wall", "cpu"),
        default="wall",
        help="wall clock, or process CPU time (robust on a shared CPU with --threads 1)",
    )
    p.add_argument("--no-hash-grid", action="store_true", help="skip the hash-grid step records")
    add_table_argument(p)
    p.add_argument("-v", "--verbose", action="store_true")
    return p


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``ffusion bench render``."""
    from ffframework.bench.report import update_docs_section, write_json

    argv = list(sys.argv[1:] if argv is None else argv)
    args = build_parser().parse_args(argv)
    args.argv = argv
    if args.rays is None:
        args.rays = 128 if args.quick else 1200
    if args.repeats is None:
        args.repeats = 1 if args.quick else 5
    if args.rays < 1 or args.repeats < 1 or args.warmup < 0:
        print(
            "ffusion bench render: need --rays >= 1, --repeats >= 1, --warmup >= 0", file=sys.stderr
        )
        return 2
    if 0 not in args.ks:
        args.ks = [0, *args.ks]  # the geometry-only baseline is always measured
    result = run(args)
    write_json(args.out, result)
    if args.table:
        update_docs_section("render", render_markdown(result), args.table)
    for t in result["targets"]:
        print(f"{t['target']}: {t['measured']} ({'reached' if t['reached'] else 'NOT reached'})")
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
