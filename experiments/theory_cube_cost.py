"""Cost and effect of exact branch decisions in theory cubes (``legjax theory``).

    python experiments/theory_cube_cost.py            # Figs. 4B, 5B, 6B grids (~2 min, 2 cores)
    python experiments/theory_cube_cost.py --num 10   # coarser vbar grids

For each of ``configs/fig4b.toml``, ``fig5.toml`` and ``fig6.toml`` (50 vbar, both starts where
the config has them) it builds the theory cube twice in one process, back to back:
``arithmetic="float"`` (the plain tolerance-based walk, the behaviour before guarded floats
became the default) and the default ``"guarded"`` (every branch as exact arithmetic on the
same floats: guarded floats, exact fallback). It prints the wall time of each, their ratio,
the slices that fell back to rationals, and the slices where the float cube's density differs
from the guarded one (max |difference| over bins), i.e. the silent float errors the default
now removes. Times are wall clock on whatever else the machine runs: compare the ratios.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from legjax import config
from legjax.theory.cube import run_theory

CONFIGS = ("configs/fig4b.toml", "configs/fig5.toml", "configs/fig6.toml")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--num", type=int, default=0, help="vbar points (0: the config's 50)")
    args = ap.parse_args()
    total = {"float": 0.0, "guarded": 0.0}
    warm = config.load(CONFIGS[0], ["sweep.vbar=[0.3, 0.6]"])
    for arith in total:  # imports and first-call costs out of the timings
        run_theory(warm, arithmetic=arith)
    for path in CONFIGS:
        sets = [f"sweep.vbar={{start = 0.1, stop = 1.0, num = {args.num}}}"] if args.num else []
        cfg = config.load(path, sets)
        cubes, wall = {}, {}
        for arith in ("float", "guarded"):
            t0 = time.perf_counter()
            cubes[arith] = run_theory(cfg, arithmetic=arith)
            wall[arith] = time.perf_counter() - t0
            total[arith] += wall[arith]
        f, g = cubes["float"], cubes["guarded"]
        diff = np.abs(f["density"] - g["density"]).max("phi")
        bad = np.argwhere(diff.values > 1e-6)
        print(f"{path}: {f['density'].shape[0]} x {f['density'].shape[2]} slices  "
              f"float {wall['float']:.2f} s  guarded {wall['guarded']:.2f} s  "
              f"ratio {wall['guarded'] / wall['float']:.2f}  "
              f"exact fallbacks {int(g['exact_fallback'].sum())}")  # fmt: skip
        for i, j, k in bad:
            print(f"    float differs: start {f.start.values[i]}, alpha {float(f.alpha[j]):g}, "
                  f"vbar {float(f.vbar[k]):.6f}: max |density diff| {float(diff[i, j, k]):.3g}, "
                  f"max_iterations float {int(f.max_iterations[i, j, k])} "
                  f"exact {int(g.max_iterations[i, j, k])}")  # fmt: skip
    print(
        f"all: float {total['float']:.2f} s  guarded {total['guarded']:.2f} s  "
        f"ratio {total['guarded'] / total['float']:.2f}"
    )


if __name__ == "__main__":
    main()
