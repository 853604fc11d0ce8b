"""By-hand benchmark of dense sweeps and of scaling (wall time and memory against grid size,
chunk size and number of steps). Not run in CI. The Fig. 4B and Fig. 2 protocols are in
``bench_euler.py`` / ``bench_exact.py`` / ``bench_network.py``; this script reuses their helpers.

Every sweep here is a one-way pair (M1 unless stated) over vbar in [0.1, 1] x alpha x ICs
equally spaced in [IPEP, IAEP], retraction start only, the paper's protocol (50 s transient,
100 s window, dt = 0.01 for Euler), float64. M1 alpha values are ``-2 + 2 k / n`` (k = 0..n-1:
[-2, 0), zero left out); M2 takes alpha in [0, 1], M3 in [0, 2] (``linspace``).

1. Dense sweep, 256 vbar x 256 alpha x 64 ICs = 4,194,304 runs (M1), exact engine: wall time
   of one call over the whole grid after compilation (compiled by a first call on the first
   chunk only), measured in a fresh child process (so its peak RSS is the sweep's own), with
   runs/s, events/s and the Euler-equivalent leg-steps/s, at the "auto" chunk size and at
   4,096 runs per chunk (the exact engine's vmapped event loop runs as long as the slowest run
   of a chunk needs, so the chunk size matters). Against the issue's target of 10 s.
2. Euler on a 1/64-size grid over the same ranges (64 vbar x 64 alpha x 16 ICs = 65,536 runs)
   for M1, M2 and M3, JAX and the numpy baseline (``legjax.engine.reference``) in this process
   on the same grid. The whole dense grid (~1.3e11 leg-steps) is not run with Euler: its time is
   **extrapolated** per leg-step from the subsample, and the exact engine's ratio to numpy is
   taken against that extrapolated numpy time (numpy has no exact engine).
3. Scaling, each point a fresh child process: wall and peak RSS against grid size (4 sizes,
   Euler M1 and exact M1, fixed chunk), against chunk size (fixed grid) and against the
   number of steps (window 100 vs 400, fixed grid and chunk). ``--quick`` runs these for
   Euler only.

Usage::

    python benchmarks/bench_scale.py                  # full run (~5-8 minutes on 2 cores)
    python benchmarks/bench_scale.py --quick          # smoke test (small grids, < 1 minute)
    python benchmarks/bench_scale.py --markdown results/bench_scale.md
"""

from __future__ import annotations

import json
import os
import sys
from collections.abc import Callable, Sequence

import numpy as np

# One XLA CPU device per core, as the legjax command has: importing legjax changes nothing,
# so ask for them before jax first computes (float64 is scoped to legjax's own calls).
import legjax
from legjax import config
from legjax.engine import exact, simulate

legjax.use_cpu_devices()

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import common  # noqa: E402  (the benchmarks' shared scaffolding)
from bench_euler import jax_case, numpy_case  # noqa: E402  (the Euler workloads)
from bench_exact import leg_cycles  # noqa: E402
from common import (  # noqa: E402
    agreement,
    fmt_rate,
    fmt_ratio,
    fmt_s,
    host_note,
    machine_info,
    measure,
    peak_rss_mib,
    render,
    rss_fields,
    timed,
)

Grid = tuple[int, int, int]  # (n_vbar, n_alpha, n_ic)

DENSE = (256, 256, 64)
DENSE_CHUNKS: tuple[int | str, ...] = ("auto", 4096)
QUICK_DENSE_CHUNKS: tuple[int | str, ...] = ("auto", 1024)
SUB = (64, 64, 16)  # 1/64 of DENSE
QUICK_DENSE = (64, 64, 16)
QUICK_SUB = (16, 16, 4)
# (grid sizes, their chunk size), (chunk-size grid, chunk sizes), (steps grid, chunk)
SCALING = ([(16, 16, 16), (32, 32, 16), (64, 64, 16), (128, 128, 16)], 4096)
QUICK_SCALING = ([(4, 4, 16), (8, 8, 16), (16, 16, 16), (32, 32, 16)], 256)
CHUNKS = ((64, 64, 16), (4096, 16384, 65536))
QUICK_CHUNKS = ((16, 16, 16), (256, 4096))
STEPS = ((64, 64, 16), 16384)
QUICK_STEPS = ((16, 16, 16), 1024)
WINDOWS = (100.0, 400.0)
MECHANISMS = (1, 2, 3)
TARGET_S = 10.0  # the target for the dense M1 sweep with the exact method
TRANSIENT = 50.0
DT = 0.01


# ---------------------------------------------------------------------------------------------
# setup


def alpha_values(mechanism: int, n: int) -> list[float]:
    """M1: ``-2 + 2 k / n``, k < n ([-2, 0) without 0); M2: [0, 1]; M3: [0, 2] (inclusive)."""
    if mechanism == 1:
        return [float(v) for v in -2.0 + 2.0 * np.arange(n) / n]
    top = 1.0 if mechanism == 2 else 2.0
    return [float(v) for v in np.linspace(0.0, top, n)] if n > 1 else [top / 2]


def alpha_text(mechanism: int) -> str:
    return {1: "[-2, 0)", 2: "[0, 1]", 3: "[0, 2]"}[mechanism]


def make_config(
    grid: Grid,
    *,
    method: str = "euler",
    mechanism: int = 1,
    window: float = 100.0,
    chunk: int | str = "auto",
) -> config.Config:
    n_vbar, n_alpha, n_ic = grid
    return config.from_dict(
        {
            "network": {"mechanism": mechanism},
            "sweep": {
                "vbar": {"start": 0.1, "stop": 1.0, "num": n_vbar},
                "alpha": alpha_values(mechanism, n_alpha),
                "ic": {"num": n_ic, "start": ["retraction"]},
            },
            "integrate": {
                "method": method,
                "dt": DT,
                "transient": TRANSIENT,
                "window": window,
                "dtype": "float64",
            },
            "run": {"chunk_size": chunk},
        }
    )


def runs_of(grid: Grid) -> int:
    return grid[0] * grid[1] * grid[2]


def leg_steps(cfg: config.Config) -> float:
    """2 legs x runs x Euler steps: the Euler work of the protocol (for the exact engine, the
    Euler work it stands in for)."""
    return 2.0 * cfg.n_runs * (cfg.n_transient + cfg.n_window)


def grid_text(grid: Grid) -> str:
    return f"{grid[0]} vbar x {grid[1]} alpha x {grid[2]} ICs = {runs_of(grid):,} runs"


def engine_calls(cfg: config.Config) -> tuple[Callable[[], dict], Callable[[], dict]]:
    """``(full, head)``: a call over every run of ``cfg`` with its method and chunk size, and
    one over the first chunk only (the same padded shape, so it compiles what ``full`` runs)."""
    if cfg.method == "exact":
        args, _, n_cycles = exact.pair_grid(cfg)

        def run(a):
            return exact.run_chunks(a, n_cycles, chunk_size=cfg.chunk_size)
    else:
        state, params, _ = simulate.pair_grid(cfg)
        args = (state, params)

        def run(a):
            return simulate.run_chunks(
                *a, n_transient=cfg.n_transient, n_window=cfg.n_window, chunk_size=cfg.chunk_size
            )

    import jax

    head = jax.tree_util.tree_map(lambda a: a[: cfg.chunk_size], args)
    return (lambda: run(args)), (lambda: run(head))


def events(cfg: config.Config, out: dict[str, np.ndarray]) -> tuple[float, str]:
    """``(count, what)``: the engine's own event count where its results carry one, else
    leg-cycles (``bench_exact.leg_cycles``: 2 legs x L1 cycles in transient + window)."""
    if "events" in out:
        return float(np.sum(out["events"], dtype=np.float64)), "events"
    return leg_cycles(cfg), "leg-cycles"


# ---------------------------------------------------------------------------------------------
# child processes


def run_child(
    method: str, grid: Grid, *, window: float = 100.0, chunk: int | str, mode: str
) -> dict:
    """One measurement in a fresh process (``--child``). mode: "twice" (first call, i.e.
    compile + run, then a timed second call), "once" (one call) or "head" (compile on the
    first chunk, then one timed call over the whole grid)."""
    spec = {"method": method, "grid": grid, "window": window, "chunk": chunk, "mode": mode}
    return common.run_child(__file__, spec)


def child_main(spec: dict) -> None:
    cfg = make_config(
        tuple(spec["grid"]), method=spec["method"], window=spec["window"], chunk=spec["chunk"]
    )
    full, head = engine_calls(cfg)
    setup = peak_rss_mib()
    if spec["mode"] == "head":
        first, _ = timed(head)
        wall, out = timed(full)
    else:
        first, out = timed(full)
        wall = timed(full)[0] if spec["mode"] == "twice" else None
    mem = rss_fields(setup, peak_rss_mib())
    n_events, what = events(cfg, out) if cfg.method == "exact" else (0.0, "")
    print(
        json.dumps(
            {
                "runs": cfg.n_runs,
                "steps": cfg.n_transient + cfg.n_window,
                "chunk": cfg.chunk_size,
                "first": first,
                "wall": wall,
                "events": n_events,
                "events_what": what,
                "cycles": int(np.sum(out["cycles"])),
                **{k: mem[k] for k in ("setup_mib", "peak_mib", "peak_source")},
            }
        )
    )


def mib(r: dict, key: str) -> str:
    return f"{r[key]:.0f}"


def adds(r: dict) -> str:
    return f"{r['peak_mib'] - r['setup_mib']:+.0f}"


# ---------------------------------------------------------------------------------------------
# sections


def bench_subsample(sub: Grid, repeats: int) -> tuple[str, dict[int, dict[str, float]]]:
    """Section 2: Euler JAX and numpy on ``sub`` for M1..M3; returns the table and, per
    mechanism, the leg-steps/s of both engines (for the extrapolation)."""
    rows, rates = [], {}
    for mechanism in MECHANISMS:
        cfg = make_config(sub, mechanism=mechanism)
        print(f"  Euler subsample M{mechanism} ...", file=sys.stderr, flush=True)
        ncase, jcase = numpy_case(cfg), jax_case(cfg)
        nt = measure(ncase, repeats, warmup=False)
        jt = measure(jcase, repeats, warmup=True)
        rates[mechanism] = {"jax": jcase.leg_steps / jt.wall, "numpy": ncase.leg_steps / nt.wall}
        rows.append(
            [
                f"M{mechanism} {alpha_text(mechanism)}",
                fmt_s(nt.wall),
                fmt_s(jt.wall),
                f"{jt.compile:.2f}",
                fmt_rate(rates[mechanism]["numpy"]),
                fmt_rate(rates[mechanism]["jax"]),
                fmt_ratio(nt.wall / jt.wall),
                agreement(jt.results, nt.results),
            ]
        )
    cfg = make_config(sub)
    text = render(
        "2. Euler on a 1/64 subsample of the dense grid",
        [
            "mechanism, alpha",
            "numpy [s]",
            "JAX [s]",
            "JAX compile [s]",
            "numpy leg-steps/s",
            "JAX leg-steps/s",
            "JAX / numpy",
            "JAX vs numpy",
        ],
        rows,
        f"Grid: {grid_text(sub)}, {cfg.n_transient:,} + {cfg.n_window:,} steps, "
        f"{leg_steps(cfg):.3g} leg-steps per mechanism, chunk {cfg.chunk_size:,} (auto). "
        f"Best of {repeats} (JAX: after the compiling call); numpy and JAX in this process on "
        "the same grid.",
    )
    return text, rates


def bench_dense(
    dense: Grid, chunks: Sequence[int | str], rates: dict[int, dict[str, float]], full: bool
) -> str:
    """Section 1: the dense M1 sweep with the exact engine at each chunk size (one child
    process each), and the Euler times extrapolated from section 2's rates."""
    cfg = make_config(dense, method="exact")
    work = leg_steps(cfg)
    numpy_s = work / rates[1]["numpy"]
    euler_s = work / rates[1]["jax"]
    rows, measured = [], []
    for chunk in chunks:
        print(f"  dense exact {grid_text(dense)}, chunk {chunk} ...", file=sys.stderr, flush=True)
        r = run_child("exact", dense, chunk=chunk, mode="head")
        measured.append(r)
        wall = float(r["wall"])
        if full:
            target = f"< {TARGET_S:g} s: {'met' if wall < TARGET_S else 'NOT met'}"
        else:
            target = "(applies to the full grid)"
        rows.append(
            [
                f"exact, chunk {int(r['chunk']):,}" + (" (auto)" if chunk == "auto" else ""),
                fmt_s(wall),
                f"{float(r['first']):.2f}",
                fmt_rate(cfg.n_runs / wall),
                f"{fmt_rate(r['events'] / wall)} ({r['events_what']})",
                fmt_rate(work / wall),
                fmt_ratio(numpy_s / wall),
                fmt_ratio(euler_s / wall),
                f"{r['setup_mib']:.0f} / {r['peak_mib']:.0f}",
                target,
            ]
        )
    rows += [
        [
            "Euler JAX (extrapolated)",
            f"~{euler_s:.0f}",
            "-",
            fmt_rate(cfg.n_runs / euler_s),
            "-",
            fmt_rate(rates[1]["jax"]),
            fmt_ratio(numpy_s / euler_s),
            "1.00x",
            "-",
            "-",
        ],
        [
            "Euler numpy (extrapolated)",
            f"~{numpy_s:.0f}",
            "-",
            fmt_rate(cfg.n_runs / numpy_s),
            "-",
            fmt_rate(rates[1]["numpy"]),
            "1.00x",
            fmt_ratio(euler_s / numpy_s),
            "-",
            "-",
        ],
    ]
    r = measured[0]
    return render(
        "1. Dense sweep (M1)",
        [
            "engine",
            "wall [s]",
            "compile + 1st chunk [s]",
            "runs/s",
            "events/s",
            "(Euler-equiv.) leg-steps/s",
            "numpy / wall",
            "Euler JAX / wall",
            "RSS setup / peak [MiB]",
            "target",
        ],
        rows,
        f"Grid: {grid_text(dense)}, transient {TRANSIENT:g} + window {cfg.window:g}, "
        f"{work:.3g} Euler leg-steps at dt = {DT:g}. Exact: one timed call over the whole grid in "
        "a fresh child process per chunk size (auto: from run.max_memory = 1 GiB), after a "
        f"compiling call on the first chunk; RSS is that child's {r['peak_source']} after grid "
        "setup and at the end (its peak). The exact results carry no event count, so events/s "
        "counts leg-cycles (2 legs x L1 cycles in transient + window; "
        f"each is two switches); window cycles with a phase: {r['cycles']:,}. The Euler rows "
        "are NOT measured on this grid: extrapolated per leg-step from section 2 (M1). numpy "
        "has no exact engine, so the exact row's numpy ratio is against the extrapolated numpy "
        "Euler time of the same protocol.",
    )


def bench_grid_scaling(sizes: list[Grid], chunk: int, methods: Sequence[str]) -> str:
    rows = []
    for method in methods:
        for grid in sizes:
            print(f"  scaling {method} {runs_of(grid):,} runs ...", file=sys.stderr, flush=True)
            r = run_child(method, grid, chunk=chunk, mode="twice")
            cfg = make_config(grid, method=method, chunk=chunk)
            wall = float(r["wall"])
            rows.append(
                [
                    method,
                    f"{runs_of(grid):,}",
                    fmt_s(r["first"]),
                    fmt_s(wall),
                    f"{1e3 * wall / (runs_of(grid) / 1024):.1f}",
                    fmt_rate(leg_steps(cfg) / wall),
                    mib(r, "setup_mib"),
                    mib(r, "peak_mib"),
                    adds(r),
                ]
            )
    return render(
        "3a. Scaling with grid size (M1, fixed chunk)",
        [
            "engine",
            "runs",
            "1st call [s]",
            "2nd call [s]",
            "ms per 1k runs",
            "(Euler-equiv.) leg-steps/s",
            "after setup [MiB]",
            "peak [MiB]",
            "run adds [MiB]",
        ],
        rows,
        f"Grids {', '.join(f'{g[0]}x{g[1]}x{g[2]}' for g in sizes)} (vbar x alpha x ICs), chunk "
        f"{chunk:,} runs for all. Each row a fresh child process: the first call compiles and "
        "runs, the second is timed after compilation. Peak and setup (after imports and grid "
        "construction) are the child's VmHWM (see `common.peak_rss_mib`).",
    )


def bench_chunk_scaling(grid: Grid, chunks: Sequence[int], methods: Sequence[str]) -> str:
    rows = []
    for method in methods:
        for chunk in chunks:
            print(f"  chunk {method} {chunk:,} ...", file=sys.stderr, flush=True)
            r = run_child(method, grid, chunk=chunk, mode="once")
            rows.append(
                [
                    method,
                    f"{chunk:,}",
                    mib(r, "setup_mib"),
                    mib(r, "peak_mib"),
                    adds(r),
                    fmt_s(r["first"]),
                ]
            )
    return render(
        "3b. Peak memory vs chunk size (M1, fixed grid)",
        ["engine", "chunk [runs]", "after setup [MiB]", "peak [MiB]", "run adds [MiB]", "wall [s]"],
        rows,
        f"Grid: {grid_text(grid)}. Each row a fresh child process making one call (compile + "
        "run); VmHWM.",
    )


def bench_step_scaling(grid: Grid, chunk: int, methods: Sequence[str]) -> str:
    rows = []
    for method in methods:
        for window in WINDOWS:
            print(f"  steps {method} window {window:g} ...", file=sys.stderr, flush=True)
            r = run_child(method, grid, window=window, chunk=chunk, mode="once")
            rows.append(
                [
                    method,
                    f"{window:g}",
                    f"{int(r['steps']):,}",
                    mib(r, "setup_mib"),
                    mib(r, "peak_mib"),
                    adds(r),
                    fmt_s(r["first"]),
                ]
            )
    return render(
        "3c. Peak memory vs number of steps (M1, fixed grid and chunk)",
        [
            "engine",
            "window",
            "Euler steps",
            "after setup [MiB]",
            "peak [MiB]",
            "run adds [MiB]",
            "wall [s]",
        ],
        rows,
        f"Grid: {grid_text(grid)}, chunk {chunk:,}, transient {TRANSIENT:g}. Each row a fresh "
        "child process making one call (compile + run); VmHWM. The exact engine has no steps: "
        "its window sets the static cycle count.",
    )


# ---------------------------------------------------------------------------------------------


def main(argv: Sequence[str] | None = None) -> None:
    args = common.parse_args(argv, __doc__, quick_help="small grids (smoke test, < 1 min)",
                             repeats=2)  # fmt: skip
    if args.child:
        child_main(json.loads(args.child))
        return
    q = args.quick
    dense, sub = (QUICK_DENSE, QUICK_SUB) if q else (DENSE, SUB)
    sizes, size_chunk = QUICK_SCALING if q else SCALING
    chunk_grid, chunks = QUICK_CHUNKS if q else CHUNKS
    step_grid, step_chunk = QUICK_STEPS if q else STEPS
    report = common.Report()
    report.emit("# Dense sweep and scaling benchmark" + (" (--quick)" if q else "") + "\n")
    report.emit(host_note())
    report.emit(machine_info())
    sub_text, rates = bench_subsample(sub, args.repeats)
    report.emit(bench_dense(dense, QUICK_DENSE_CHUNKS if q else DENSE_CHUNKS, rates, full=not q))
    report.emit(sub_text)
    # --quick: the scaling tables for Euler only (fewer child processes; section 1 runs the
    # exact engine in a child all the same)
    methods = ("euler",) if q else ("exact", "euler")
    report.emit(bench_grid_scaling(sizes, size_chunk, methods))
    report.emit(bench_chunk_scaling(chunk_grid, chunks, methods))
    report.emit(bench_step_scaling(step_grid, step_chunk, methods))
    load = " / ".join(f"{v:.2f}" for v in os.getloadavg())
    report.total(f"; load average at end: {load}")
    report.write(args.markdown)


if __name__ == "__main__":
    main()
