"""By-hand benchmark of the Euler sweep engine (``legjax.engine.simulate``) against the vectorised
numpy baseline (``legjax.engine.reference``). Not run in CI.

Every ratio is taken against a baseline measured in the same process, on the same grid:

1. The Fig. 4B protocol (50 vbar x 200 ICs x 2 starts = 20,000 runs, 5,000 transient + 10,000
   window steps, M1 alpha = -0.6): JAX and numpy, float64 and float32. Wall time is the best of
   ``--repeats`` runs after compilation; JAX compile time ~= first call - best call.
2. The three mechanisms (M1 alpha = -0.6, M2 alpha = 0.25, M3 alpha = 0.5) at float64.
3. Peak RSS of a fresh child process (this script in its hidden ``--child`` mode) at two window
   lengths on the same grid, to show that memory does not grow with the number of steps.

Usage::

    python benchmarks/bench_euler.py                  # full protocol (a few minutes)
    python benchmarks/bench_euler.py --quick          # smoke test, 10 vbar x 40 ICs
    python benchmarks/bench_euler.py --markdown results/bench_euler.md
"""

from __future__ import annotations

import json
import os
import sys
from collections.abc import Callable, Sequence
from dataclasses import dataclass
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
from common import (  # noqa: E402
    Timing,
    agreement,
    fmt_rate,
    fmt_ratio,
    fmt_s,
    machine_info,
    measure,
    render,
)

FULL_GRID = (50, 200)  # (vbar, ICs per start), the Fig. 4 caption
QUICK_GRID = (10, 40)
MECHANISMS: tuple[tuple[int, float], ...] = ((1, -0.6), (2, 0.25), (3, 0.5))
MEMORY_WINDOWS = (100.0, 400.0)
TRANSIENT = 50.0
DT = 0.01


# ---------------------------------------------------------------------------------------------
# setup and timed calls


def make_config(
    grid: tuple[int, int], *, mechanism: int, alpha: float, dtype: str, window: float = 100.0
) -> config.Config:
    """A validated pair-sweep config: ``grid = (n_vbar, n_ic)``, both starts."""
    n_vbar, n_ic = grid
    return config.from_dict(
        {
            "network": {"mechanism": mechanism},
            "sweep": {
                "vbar": {"start": 0.1, "stop": 1.0, "num": n_vbar},
                "alpha": [alpha],
                "ic": {"num": n_ic, "start": ["retraction", "protraction"]},
            },
            "integrate": {"dt": DT, "transient": TRANSIENT, "window": window, "dtype": dtype},
        }
    )


@dataclass
class Case:
    """One engine run of one config; ``call()`` integrates every run and returns the results."""

    cfg: config.Config
    runs: int
    legs: int
    call: Callable[[], dict[str, np.ndarray]]

    @property
    def leg_steps(self) -> int:
        return self.legs * self.runs * (self.cfg.n_transient + self.cfg.n_window)


def jax_case(cfg: config.Config) -> Case:
    state, params, _ = simulate.pair_grid(cfg)

    def call() -> dict[str, np.ndarray]:
        return simulate.run_chunks(
            state,
            params,
            n_transient=cfg.n_transient,
            n_window=cfg.n_window,
            chunk_size=cfg.chunk_size,
        )

    return Case(cfg, state.x.shape[0], state.x.shape[1], call)


def numpy_case(cfg: config.Config) -> Case:
    # The baseline builds its own inputs from the config's numbers (not simulate.pair_grid).
    inputs = reference.pair_grid_inputs(cfg.starts, cfg.alpha, cfg.vbar, cfg.x0, cfg.mechanism,
                                        cfg.vp, cfg.dt, ipep=cfg.ipep)  # fmt: skip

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


def grid_text(grid: tuple[int, int], case: Case) -> str:
    nt, nw = case.cfg.n_transient, case.cfg.n_window
    return (
        f"{grid[0]} vbar x {grid[1]} ICs x 2 starts = {case.runs:,} runs, "
        f"{nt:,} + {nw:,} = {nt + nw:,} steps, {case.leg_steps:.3g} leg-steps ({case.legs} legs)"
    )


# ---------------------------------------------------------------------------------------------
# the three sections


def bench_fig4b(grid: tuple[int, int], repeats: int) -> tuple[str, dict[str, Timing]]:
    """Section 1; returns the table and the timings keyed ``"{engine}-{dtype}"``."""
    timings: dict[str, Timing] = {}
    cases: dict[str, Case] = {}
    for dtype in ("float64", "float32"):
        cfg = make_config(grid, mechanism=1, alpha=-0.6, dtype=dtype)
        for engine, make, warmup in (("numpy", numpy_case, False), ("jax", jax_case, True)):
            print(f"  fig4b {engine:5s} {dtype} ...", file=sys.stderr, flush=True)
            key = f"{engine}-{dtype}"
            cases[key] = make(cfg)
            timings[key] = measure(cases[key], repeats, warmup=warmup)
    base = timings["numpy-float64"].wall
    table = []
    for engine, dtype in (
        ("jax", "float64"),
        ("jax", "float32"),
        ("numpy", "float64"),
        ("numpy", "float32"),
    ):
        t, case = timings[f"{engine}-{dtype}"], cases[f"{engine}-{dtype}"]
        is_jax = engine == "jax"
        table.append(
            [
                "JAX" if is_jax else "numpy",
                dtype,
                fmt_s(t.wall),
                fmt_s(t.compile) if is_jax else "-",
                fmt_rate(case.leg_steps / t.wall),
                fmt_ratio(base / t.wall),
                agreement(t.results, timings[f"numpy-{dtype}"].results) if is_jax else "(baseline)",
            ]
        )
    case = cases["numpy-float64"]
    text = render(
        "1. Fig. 4B protocol (M1, alpha = -0.6)",
        [
            "engine",
            "dtype",
            "wall [s]",
            "compile [s]",
            "leg-steps/s",
            "speedup vs numpy f64",
            "vs numpy, same dtype",
        ],
        table,
        f"Grid: {grid_text(grid, case)}. Wall: best of {repeats} after compilation. "
        "Compile ~= first call - best call. Speedup = numpy float64 wall / wall.",
    )
    return text, timings


def bench_mechanisms(grid: tuple[int, int], repeats: int, m1: dict[str, Timing]) -> str:
    table = []
    for mechanism, alpha in MECHANISMS:
        cfg = make_config(grid, mechanism=mechanism, alpha=alpha, dtype="float64")
        jcase = jax_case(cfg)
        if mechanism == 1:  # the same grid and settings as section 1: reuse its measurements
            nt, jt = m1["numpy-float64"], m1["jax-float64"]
        else:
            print(f"  mechanisms M{mechanism} ...", file=sys.stderr, flush=True)
            nt = measure(numpy_case(cfg), repeats, warmup=False)
            jt = measure(jcase, repeats, warmup=True)
        table.append(
            [
                f"M{mechanism}",
                f"{alpha:g}",
                fmt_s(nt.wall),
                fmt_s(jt.wall),
                fmt_s(jt.compile),
                fmt_rate(jcase.leg_steps / jt.wall),
                fmt_ratio(nt.wall / jt.wall),
                agreement(jt.results, nt.results),
            ]
        )
    return render(
        "2. Mechanisms, float64",
        [
            "mechanism",
            "alpha",
            "numpy [s]",
            "JAX [s]",
            "JAX compile [s]",
            "JAX leg-steps/s",
            "JAX speedup",
            "JAX vs numpy",
        ],
        table,
        f"Same grid as section 1; best of {repeats}; speedup = numpy wall / JAX wall, "
        "both measured in this process (M1 reuses the section-1 measurements).",
    )


def bench_memory(grid: tuple[int, int]) -> str:
    return common.memory_table(
        __file__,
        lambda engine, window: {"engine": engine, "grid": grid, "window": window},
        MEMORY_WINDOWS,
        "3. Peak memory vs number of steps (float64, M1)",
        f"Each row is a fresh child process (`{Path(__file__).name} --child ...`, same grid as "
        f"section 1, transient {TRANSIENT:g}) making one call (JAX: compile + run). Peak and "
        "setup (after imports and grid construction) are the child's {source}. ru_maxrss is "
        "shown as well, but on Linux it is inherited across fork + execve, so in a child it "
        "cannot drop below the parent's peak at spawn time and does not isolate the child.",
        maxrss=True,
    )


def child_main(spec: dict) -> None:
    """Hidden mode: one run in this (fresh) process, then print its peak RSS as JSON."""
    cfg = make_config(tuple(spec["grid"]), mechanism=1, alpha=-0.6, dtype="float64",
                      window=spec["window"])  # fmt: skip
    case = jax_case(cfg) if spec["engine"] == "jax" else numpy_case(cfg)
    common.child_measure(case.call, cfg.n_transient + cfg.n_window)


# ---------------------------------------------------------------------------------------------


def main(argv: Sequence[str] | None = None) -> None:
    args = common.parse_args(argv, __doc__, quick_help="small grid (10 vbar x 40 ICs)",
                             repeats=3)  # fmt: skip
    if args.child:
        child_main(json.loads(args.child))
        return
    grid = QUICK_GRID if args.quick else FULL_GRID
    report = common.Report()
    report.emit("# Euler engine benchmark" + (" (--quick)" if args.quick else "") + "\n")
    report.emit(machine_info())
    fig4b, m1 = bench_fig4b(grid, args.repeats)
    report.emit(fig4b)
    report.emit(bench_mechanisms(grid, args.repeats, m1))
    report.emit(bench_memory(grid))
    report.total()
    report.write(args.markdown)


if __name__ == "__main__":
    main()
