"""By-hand benchmark of the exact event-driven engine
(``legjax.engine.exact``) against the Euler engine
(``legjax.engine.simulate``, dt = 0.01) in the same process, on the same grid. Not run in CI.

1. The Fig. 4B protocol (``configs/fig4b.toml`` with both starts: 50 vbar x 200 ICs x 2 starts
   = 20,000 runs, transient 50, window 100, M1 alpha = -0.6), float64 and float32.
2. The three mechanisms (M1 alpha = -0.6, M2 alpha = 0.25, M3 alpha = 0.5), float64.

Wall time is the best of ``--repeats`` calls after a first (compiling) call; compile ~= first
call - best call. Throughput is in leg-cycles/s: 2 legs x the cycles of L1 that fit in
transient + window, summed over runs; both engines cover the same physical time, so the
ratio of throughputs is the ratio of wall times. "vs Euler" is the per-run phase agreement
(Euler at dt = 0.01 carries its O(dt) error, see ``docs/exact.md``).

Usage::

    python benchmarks/bench_exact.py            # full protocol (under a minute)
    python benchmarks/bench_exact.py --quick    # 10 vbar x 40 ICs
"""

from __future__ import annotations

import os
import platform
import sys
import time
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
from common import render  # noqa: E402

FULL_GRID = (50, 200)  # (vbar, ICs per start), the Fig. 4 caption
QUICK_GRID = (10, 40)
MECHANISMS: tuple[tuple[int, float], ...] = ((1, -0.6), (2, 0.25), (3, 0.5))


def make_config(grid: tuple[int, int], method: str, mechanism: int, alpha: float, dtype: str):
    """``configs/fig4b.toml`` with both starts, the given grid, method, coupling and dtype."""
    n_vbar, n_ic = grid
    sets = [
        f'integrate.method="{method}"',
        f'integrate.dtype="{dtype}"',
        f"network.mechanism={mechanism}",
        f"sweep.alpha=[{alpha}]",
        f"sweep.vbar={{start=0.1, stop=1.0, num={n_vbar}}}",
        f'sweep.ic={{num={n_ic}, start=["retraction", "protraction"]}}',
    ]
    root = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..")
    return config.load(os.path.join(root, "configs", "fig4b.toml"), sets)


def engine_call(cfg) -> Callable[[], dict[str, np.ndarray]]:
    """A zero-argument call that integrates every run of ``cfg`` with its method (grid set
    up once, outside the timing)."""
    if cfg.method == "exact":
        args, _, n_cycles = exact.pair_grid(cfg)
        return lambda: exact.run_chunks(args, n_cycles, chunk_size=cfg.chunk_size)
    state, params, _ = simulate.pair_grid(cfg)
    kw = dict(n_transient=cfg.n_transient, n_window=cfg.n_window, chunk_size=cfg.chunk_size)
    return lambda: simulate.run_chunks(state, params, **kw)


def leg_cycles(cfg) -> float:
    """2 legs x cycles of L1 in transient + window, summed over the runs of ``cfg``."""
    t1 = exact.period(np.asarray(cfg.vbar, float), cfg.vp, cfg.iaep, cfg.ipep)
    per_vbar = (cfg.transient + cfg.window) / t1
    return 2.0 * float(per_vbar.sum()) * len(cfg.x0) * len(cfg.starts) * len(cfg.alpha)


def agreement(ex: dict[str, np.ndarray], eu: dict[str, np.ndarray]) -> str:
    pa, pb = ex["phase"][:, 0].astype(float), eu["phase"][:, 0].astype(float)
    both = np.isfinite(pa) & np.isfinite(pb)
    d = np.abs(np.mod(pa[both] - pb[both] + 0.5, 1.0) - 0.5)
    same = float(np.mean(ex["cycles"] == eu["cycles"]))
    within = float(np.mean(d < 0.0075))
    return (
        f"median |dphi| {np.median(d):.1e}, within a bin {100 * within:.1f}%, "
        f"cycles equal {100 * same:.1f}%"
    )


def compare(grid, mechanism: int, alpha: float, dtype: str, repeats: int) -> list[list[str]]:
    """Rows (exact, Euler) of one setting, measured back to back in this process."""
    timings = {}
    for method in ("euler", "exact"):
        print(f"  M{mechanism} {dtype} {method} ...", file=sys.stderr, flush=True)
        cfg = make_config(grid, method, mechanism, alpha, dtype)
        t = common.measure(engine_call(cfg), repeats, warmup=True)
        timings[method] = (cfg, t.wall, t.first, t.results)
    rows = []
    base = timings["euler"][1]
    for method in ("exact", "euler"):
        cfg, wall, first, out = timings[method]
        rows.append(
            [
                f"M{mechanism} {alpha:g}",
                dtype,
                method + ("" if method == "exact" else f" dt={cfg.dt:g}"),
                f"{wall:.3f}",
                f"{max(first - wall, 0):.2f}",
                f"{leg_cycles(cfg) / wall:.3g}",
                f"{base / wall:.1f}x",
                agreement(out, timings["euler"][3]) if method == "exact" else "(baseline)",
            ]
        )
    return rows


def main(argv: Sequence[str] | None = None) -> None:
    args = common.parse_args(argv, __doc__, quick_help="small grid (10 vbar x 40 ICs)",
                             repeats=5, repeats_help="timed calls after the first (5)",
                             markdown=False)  # fmt: skip
    grid = QUICK_GRID if args.quick else FULL_GRID
    import jax

    t0 = time.perf_counter()
    print(f"# Exact vs Euler benchmark{' (--quick)' if args.quick else ''}\n")
    print(
        f"python {platform.python_version()}, jax {jax.__version__}, legjax "
        f"{legjax.__version__}, devices: {', '.join(str(d) for d in jax.devices())}, "
        f"os.cpu_count() = {os.cpu_count()}\n"
    )
    header = ["setting", "dtype", "engine", "wall [s]", "compile [s]", "leg-cycles/s",
              "speedup vs Euler", "exact vs Euler"]  # fmt: skip
    cfg = make_config(grid, "exact", 1, -0.6, "float64")
    runs = len(cfg.vbar) * len(cfg.x0) * len(cfg.starts)
    grid_text = (
        f"{grid[0]} vbar x {grid[1]} ICs x 2 starts = {runs:,} runs, transient "
        f"{cfg.transient:g} + window {cfg.window:g}, {leg_cycles(cfg):.3g} leg-cycles"
    )
    rows = compare(grid, 1, -0.6, "float64", args.repeats)
    rows += compare(grid, 1, -0.6, "float32", args.repeats)
    note = f"Grid: {grid_text}. Best of {args.repeats} after the compiling call."
    print(render("1. Fig. 4B protocol (M1, alpha = -0.6)", header, rows, note))
    rows = []
    for mechanism, alpha in MECHANISMS[1:]:
        rows += compare(grid, mechanism, alpha, "float64", args.repeats)
    print(render("2. M2 and M3, float64", header, rows, "Same grid and protocol."))
    print(f"Total benchmark time: {time.perf_counter() - t0:.1f} s")


if __name__ == "__main__":
    main()
