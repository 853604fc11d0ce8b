"""By-hand benchmark of the Euler engine on the hexapod network (the Fig. 2 protocol) against
the vectorised numpy baseline (``legjax.engine.reference``), measured in the same process on
the same
inputs. Not run in CI.

1. The Fig. 2 protocol: the hexapod preset (6 legs, reference L3), 50 vbar x 100 seeded
   initial states = 5,000 runs, dt = 0.01, transient 100 + window 200 = 30,000 steps.
   JAX float64 and float32, numpy float64. Wall time is the best of ``--repeats`` calls (JAX:
   after a first, compiling call; compile ~= first call - best call). The float64 JAX results
   are checked against numpy's (phase max |difference|, ``cycles`` equal), so the two timed
   the same computation. The issue's targets (<= 2.4 s after compilation in float64, i.e. 5x
   numpy; stretch 1 s) are printed beside the measurement.
2. Peak RSS of a fresh child process (this script in its hidden ``--child`` mode) at two window
   lengths on the same grid, to show that memory does not grow with the number of steps.

Usage::

    python benchmarks/bench_network.py                  # full protocol (a few minutes)
    python benchmarks/bench_network.py --quick          # smoke test, 10 vbar x 20 ICs
    python benchmarks/bench_network.py --markdown results/bench_network.md
"""

from __future__ import annotations

import json
import os
import sys
import tempfile
from collections.abc import Sequence
from pathlib import Path

import numpy as np

# One XLA CPU device per core, as the legjax command has: importing legjax changes nothing,
# so ask for them before jax first computes (float64 is scoped to legjax's own calls).
import legjax
from legjax import config
from legjax.engine import reference, simulate

legjax.use_cpu_devices()

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import common  # noqa: E402  (the benchmarks' shared scaffolding)
from bench_euler import Case  # noqa: E402  (one timed workload, as in the Euler benchmark)
from common import (  # noqa: E402
    Timing,
    agreement,
    fmt_rate,
    fmt_ratio,
    fmt_s,
    host_note,
    machine_info,
    measure,
    render,
)

FULL_GRID = (50, 100)  # (vbar, seeded initial states), the Fig. 2 caption
QUICK_GRID = (10, 20)
MEMORY_WINDOWS = (100.0, 400.0)
TRANSIENT = 100.0
WINDOW = 200.0
DT = 0.01
TARGET_S = 2.4  # the target for the full protocol after compilation, float64 (5x numpy)
TARGET_RATIO = 5.0
STRETCH_S = 1.0


# ---------------------------------------------------------------------------------------------
# setup


def make_config(grid: tuple[int, int], *, dtype: str, window: float = WINDOW) -> config.Config:
    """The Fig. 2 protocol config (hexapod preset) on ``grid = (n_vbar, n_ic)``."""
    n_vbar, n_ic = grid
    return config.from_dict(
        {
            "network": {"preset": "hexapod"},
            "sweep": {
                "vbar": {"start": 0.1, "stop": 1.0, "num": n_vbar},
                "ic": {"num": n_ic, "seed": 0},
            },
            "integrate": {"dt": DT, "transient": TRANSIENT, "window": window, "dtype": dtype},
            "run": {"chunk_size": 8192},
        }
    )


def jax_case(cfg: config.Config) -> Case:
    state, params, _ = simulate.network_grid(cfg)
    ref = cfg.network.ref

    def call() -> dict[str, np.ndarray]:
        return simulate.run_chunks(
            state,
            params,
            n_transient=cfg.n_transient,
            n_window=cfg.n_window,
            chunk_size=cfg.chunk_size,
            ref=ref,
        )

    return Case(cfg, state.x.shape[0], state.x.shape[1], call)


def numpy_case(cfg: config.Config) -> Case:
    # The baseline builds its own inputs from the coupling entries (reference.network_inputs,
    # not simulate.network_grid); it knows the paper's three PEP channels only (M1, M2, M3),
    # which is all the hexapod preset uses (it raises on M4 targeting or the M2 timer).
    net = cfg.network
    inputs = reference.network_inputs(
        net.legs, [c.to_dict() for c in net.couplings], cfg.vbar, cfg.alpha, n_ic=net.n_ic,
        seed=net.seed, reference=net.reference, scaled=net.scaled, vp=cfg.vp, dt=cfg.dt,
        iaep=cfg.iaep, ipep=cfg.ipep,
    )  # fmt: skip

    def call() -> dict[str, np.ndarray]:
        return reference.run(
            **inputs,
            iaep=cfg.iaep,
            ipep=cfg.ipep,
            c=cfg.c,
            n_transient=cfg.n_transient,
            n_window=cfg.n_window,
            dtype=cfg.dtype,
        )

    return Case(cfg, inputs["x0"].shape[0], inputs["x0"].shape[1], call)


def same_computation(a: dict[str, np.ndarray], b: dict[str, np.ndarray]) -> tuple[bool, str]:
    """``(identical, text)``: max |phase difference| (plain, not circular) where both are
    finite, whether the NaN patterns match, and whether ``cycles`` are equal entry by entry."""
    pa, pb = np.asarray(a["phase"], np.float64), np.asarray(b["phase"], np.float64)
    nan_same = bool(np.array_equal(np.isnan(pa), np.isnan(pb)))
    both = np.isfinite(pa) & np.isfinite(pb)
    dmax = float(np.abs(pa[both] - pb[both]).max()) if both.any() else 0.0
    ca, cb = np.asarray(a["cycles"]), np.asarray(b["cycles"])
    cyc_same = bool(np.array_equal(ca, cb))
    frac = float(np.mean(ca == cb))
    text = (
        f"phase max abs diff {dmax:.1e}, NaN pattern {'equal' if nan_same else 'DIFFERS'}, "
        f"cycles {'equal' if cyc_same else f'DIFFER ({100 * frac:.2f}% equal)'}"
    )
    return nan_same and cyc_same and dmax < 1e-9, text


def grid_text(grid: tuple[int, int], case: Case) -> str:
    nt, nw = case.cfg.n_transient, case.cfg.n_window
    return (
        f"hexapod preset (reference {case.cfg.network.reference}), {grid[0]} vbar x {grid[1]} "
        f"seeded ICs = {case.runs:,} runs, {nt:,} + {nw:,} = {nt + nw:,} steps x {case.legs} "
        f"legs = {case.leg_steps:.3g} leg-steps"
    )


# ---------------------------------------------------------------------------------------------
# the two sections


def target_cell(wall: float, numpy_wall: float, full: bool) -> str:
    ratio = numpy_wall / wall
    parts = [f"5x numpy: {'met' if ratio >= TARGET_RATIO else 'NOT met'} ({ratio:.1f}x)"]
    if full:
        parts.insert(0, f"<= {TARGET_S:g} s: {'met' if wall <= TARGET_S else 'NOT met'}")
        parts.append(f"stretch <= {STRETCH_S:g} s: {'met' if wall <= STRETCH_S else 'not met'}")
    return "; ".join(parts)


def bench_fig2(grid: tuple[int, int], repeats: int, full: bool) -> tuple[str, bool]:
    """Section 1; returns the table and whether float64 JAX equals numpy."""
    cases: dict[str, Case] = {}
    timings: dict[str, Timing] = {}
    for key, make, dtype, warmup in (
        ("jax-float64", jax_case, "float64", True),
        ("jax-float32", jax_case, "float32", True),
        ("numpy-float64", numpy_case, "float64", False),
    ):
        print(f"  fig2 {key} ...", file=sys.stderr, flush=True)
        cases[key] = make(make_config(grid, dtype=dtype))
        timings[key] = measure(cases[key], repeats, warmup=warmup)
    base = timings["numpy-float64"]
    identical, check = same_computation(timings["jax-float64"].results, base.results)
    c_rate, c_line = c_reference(cases["numpy-float64"].runs, repeats)
    rows = []
    for key in ("jax-float64", "jax-float32", "numpy-float64"):
        t, case = timings[key], cases[key]
        engine, dtype = key.split("-")
        is_jax = engine == "jax"
        if key == "jax-float64":
            vs = check
        elif is_jax:
            vs = agreement(t.results, base.results) + " (vs numpy float64)"
        else:
            vs = "(baseline)"
        rows.append(
            [
                "JAX" if is_jax else "numpy",
                dtype,
                fmt_s(t.wall),
                fmt_s(t.compile) if is_jax else "-",
                fmt_rate(case.leg_steps / t.wall),
                fmt_ratio(base.wall / t.wall),
                f"{case.leg_steps / t.wall / c_rate:.2f}",
                target_cell(t.wall, base.wall, full) if key == "jax-float64" else "-",
                vs,
            ]
        )
    targets = (
        f"Targets (issue): <= {TARGET_S:g} s after compilation in float64 (5x numpy), stretch "
        f"{STRETCH_S:g} s"
        + ("." if full else "; the absolute ones apply to the full grid, not to --quick.")
    )
    text = render(
        "1. Fig. 2 protocol (hexapod preset)",
        [
            "engine",
            "dtype",
            "wall [s]",
            "compile [s]",
            "leg-steps/s",
            "numpy f64 / wall",
            "vs C",
            "target",
            "vs numpy",
        ],
        rows,
        f"Grid: {grid_text(grid, cases['numpy-float64'])}. Wall: best of {repeats} (JAX: after "
        "the compiling call). Compile ~= first call - best call. leg-steps/s = runs x steps x "
        f"legs / wall. {targets} Float64 JAX vs numpy: "
        f"{'IDENTICAL' if identical else 'NOT IDENTICAL'} ({check}). vs C: leg-steps/s over "
        f"the hand-vectorised C's on the same protocol (`ref b`, {common.usable_cores()} "
        f"threads, best of {repeats} runs after the legjax rows): {c_rate:.3g} leg-steps/s; "
        f"`{c_line}`",
    )
    return text, identical


def c_reference(runs: int, repeats: int) -> tuple[float, str]:
    """The best leg-steps/s of ``repeats`` runs of ``ref b`` (the Fig. 2 protocol) on its
    first ``runs`` runs, and that run's line (NaN without gcc or ref.c)."""
    best, best_line = float("nan"), "ref.c, gcc or the build missing"
    with tempfile.TemporaryDirectory() as tmp:
        exe = common.build_reference(tmp)
        for _ in range(repeats if exe else 0):
            _, rate, line = common.run_reference(exe, "b", common.usable_cores(), runs)
            if not rate <= best:  # NaN-safe max
                best, best_line = rate, line
    return best, best_line


def bench_memory(grid: tuple[int, int]) -> str:
    return common.memory_table(
        __file__,
        lambda engine, window: {"engine": engine, "grid": grid, "window": window},
        MEMORY_WINDOWS,
        "2. Peak memory vs number of steps (float64, hexapod)",
        f"Each row is a fresh child process (`{Path(__file__).name} --child ...`, same grid as "
        f"section 1, transient {TRANSIENT:g}) making one call (JAX: compile + run). Peak and "
        "setup (after imports and grid construction) are the child's {source} "
        "(see `common.peak_rss_mib`).",
    )


def child_main(spec: dict) -> None:
    """Hidden mode: one run in this (fresh) process, then print its peak RSS as JSON."""
    cfg = make_config(tuple(spec["grid"]), dtype="float64", window=spec["window"])
    case = jax_case(cfg) if spec["engine"] == "jax" else numpy_case(cfg)
    common.child_measure(case.call, cfg.n_transient + cfg.n_window)


# ---------------------------------------------------------------------------------------------


def main(argv: Sequence[str] | None = None) -> None:
    args = common.parse_args(argv, __doc__, quick_help="small grid (10 vbar x 20 ICs)",
                             repeats=3)  # fmt: skip
    if args.child:
        child_main(json.loads(args.child))
        return
    grid = QUICK_GRID if args.quick else FULL_GRID
    report = common.Report()
    report.emit("# Network (Fig. 2) benchmark" + (" (--quick)" if args.quick else "") + "\n")
    report.emit(host_note())
    report.emit(machine_info())
    fig2, identical = bench_fig2(grid, args.repeats, full=not args.quick)
    report.emit(fig2)
    report.emit(bench_memory(grid))
    report.total()
    report.write(args.markdown)
    if not identical:
        sys.exit("float64 JAX and numpy results differ: the timings are not of one computation")


if __name__ == "__main__":
    main()
