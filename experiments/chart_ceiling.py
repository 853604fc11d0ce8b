"""What share of a chart cell is exact (rational) work: the ceiling of any float speed-up.

    python experiments/chart_ceiling.py                  # 200 / 200 / 120 cells, ~1 min
    python experiments/chart_ceiling.py --mech 3 --cells 80

A guarded chart cell (``theory.chart.classify``) does two kinds of work: guarded-float
arithmetic and its decisions (``cycle._one_cycle_fl``, ``Oracle._float_decide``, the jump's
checks), and exact work in rationals: the exact one-cycle maps of each decision path
(``returnmap._Shadow.cycle``, ``jump.path_forms``), the exact states (``_Chain.state``) of
the zero tests Sigma^(l+1) = Sigma^l, the exact replays of comparisons too close to call
(``_Shadow.form``, ``Oracle._exact_decide``, ``_sign_at``), the exact roots of contested
piece ends (``_root``, ``settle``) and ``Fraction`` arithmetic itself. Routes that share or
vectorise the float work across cells (a recorded trace replayed over a class of cells,
lockstep walks; docs/chart.md) leave the exact work per cell as it is, so by Amdahl's law
no such route can beat 1 / (exact share), however fast its float side.

Each cell of a seeded sample of the config's grid (``configs/chart_m{1,2,3}.toml``) is
classified from cold caches under ``cProfile``; each function's own time counts as exact
when it is one of the functions above or lives in ``fractions.py``. cProfile's per-call
overhead weighs most on the float side (many cheap calls), so the exact share printed is,
if anything, low and the ceiling high (a sampling profiler, py-spy at 400 Hz on the same
samples, gave 24 / 43 / 38 % against cProfile's 20 / 30 / 31 %).
"""

from __future__ import annotations

import argparse
import cProfile
import pstats

import numpy as np

from legjax.theory import chart, returnmap

# (file suffix, function name) of the exact side; "" matches any function of the file
EXACT = {
    ("fractions.py", ""),
    ("cycle.py", "_exact_decide"), ("cycle.py", "settle"), ("cycle.py", "exact_bounds"),
    ("cycle.py", "x_exact"), ("cycle.py", "_root"), ("cycle.py", "_fl"),
    ("cycle.py", "_sign_at"), ("cycle.py", "_one_cycle_q"), ("cycle.py", "_q4"),
    ("cycle.py", "_qreduce"), ("cycle.py", "exact"),
    ("returnmap.py", "_compose"), ("returnmap.py", "cycle"), ("returnmap.py", "cycle_forms"),
    ("returnmap.py", "_form"), ("returnmap.py", "form"), ("returnmap.py", "state"),
    ("returnmap.py", "time"), ("returnmap.py", "get"), ("returnmap.py", "_next"),
    ("returnmap.py", "next4"), ("returnmap.py", "_past"), ("jump.py", "path_forms"),
}  # fmt: skip
# issue 16's targets (M1 in 30 s, every chart in 3 min) against the quiet-machine charts of
# docs/performance.md: M1 481.7 s, M2 524.9 s measured; M3 about 4700 s (bench_chart.py
# --grid 16 --mech 3; 5546 s measured on a partly loaded machine)
NEEDED = {1: 481.7 / 30, 2: 524.9 / 180, 3: 4700 / 180}


def _exact(file: str, name: str) -> bool:
    return any(file.endswith(f) and (not n or n == name) for f, n in EXACT)


def share(mech: int, cells: int, seed: int) -> tuple[float, float, int]:
    """(exact share of the own time, seconds profiled, cells that fell back to rationals)."""
    cfg = chart.load_chart_config(f"configs/chart_m{mech}.toml")
    kw = dict(nx=cfg.nx, n_max=cfg.n_max, band=cfg.band, **cfg.geom)
    rng = np.random.default_rng(seed)
    prof, fallbacks = cProfile.Profile(), 0
    for i, j in rng.integers(0, len(cfg.vbar), (cells, 2)):
        returnmap._walk_cached.cache_clear()
        returnmap._shadow.cache_clear()
        prof.enable()
        r = chart.classify(mech, float(cfg.vbar[i]), float(cfg.alpha[j]), **kw)
        prof.disable()
        fallbacks += r["exact_fallback"]
    stats = pstats.Stats(prof).stats
    total = sum(v[2] for v in stats.values())
    exact = sum(v[2] for (f, _, name), v in stats.items() if _exact(f, name))
    return exact / total, total, fallbacks


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--mech", type=int, nargs="+", default=[1, 2, 3], choices=[1, 2, 3])
    ap.add_argument("--cells", type=int, default=0, help="cells per mechanism (200; M3 120)")
    ap.add_argument("--seed", type=int, default=7)
    args = ap.parse_args(argv)
    print("| chart | cells | profiled s | fallbacks | exact share | ceiling | needed |")
    print("|---|---|---|---|---|---|---|")
    for m in args.mech:
        n = args.cells or (120 if m == 3 else 200)
        s, total, fb = share(m, n, args.seed)
        print(f"| M{m} | {n} | {total:.1f} | {fb} | {s:.0%} | {1 / s:.1f}x | "
              f"{NEEDED[m]:.0f}x |")  # fmt: skip
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
