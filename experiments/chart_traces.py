"""How many chart cells share one decision trace: the potential of replaying a trace.

    python experiments/chart_traces.py --mech 1 --grid 100    # ~4 min on 2 busy cores
    python experiments/chart_traces.py --mech 3 --grid 20     # M3 cells cost ~0.2 s each

A chart cell (``theory.chart.classify``) is a guarded-float walk whose every branch is a
sign returned by an ``Oracle`` (``theory.cycle``). Two cells whose oracles return the same
signs in the same order ran the same straight-line program on different inputs (vbar,
alpha): their discrete fields (signature, piece counts, status, period) are equal, and the
numbers differ only through that program's arithmetic. So the number of distinct traces on
an N x N grid bounds what "record one cell, replay the rest of its class vectorised" could
save: one recorded walk per class instead of one per cell.

The grid spans ``configs/chart_m{1,2,3}.toml``'s ranges (nx 2001, n_max 60; 120 for M3).
Prints the cells and wall time, the distinct traces (cells that fell back to rationals
count by their trace too), the largest classes, the singletons, the median and largest
number of decisions per cell, and the mean run of equal traces along alpha.
"""

from __future__ import annotations

import argparse
import collections
import time

import numpy as np

from legjax.theory import chart, cycle

RANGES = {1: (-2.0, -0.005, 60), 2: (0.005, 2.5, 60), 3: (0.005, 2.5, 120)}
GEOM = dict(iaep=1.0, ipep=-1.0, c=0.1, vp=1.0)


def traces(mech: int, n: int) -> dict[tuple[int, int], tuple]:
    """Per cell (i_vbar, i_alpha): every oracle's sign sequence, in creation order."""
    made: list = []
    init = cycle.Oracle.__init__

    def recording(self, *a, **k):
        init(self, *a, **k)
        made.append(self)

    lo, hi, n_max = RANGES[mech]
    out = {}
    cycle.Oracle.__init__ = recording
    try:
        for i, v in enumerate(np.linspace(0.0025, 1.0, n)):
            for j, a in enumerate(np.linspace(lo, hi, n)):
                made.clear()
                chart.classify(mech, float(v), float(a), nx=2001, n_max=n_max, **GEOM)
                out[i, j] = tuple(tuple(o.trace) for o in made)
    finally:
        cycle.Oracle.__init__ = init
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--mech", type=int, choices=(1, 2, 3), default=1)
    ap.add_argument("--grid", type=int, default=40, help="N of the N x N grid")
    args = ap.parse_args()
    t0 = time.perf_counter()
    keys = traces(args.mech, args.grid)
    wall = time.perf_counter() - t0
    classes = collections.Counter(keys.values())
    sizes = sorted(classes.values(), reverse=True)
    decisions = [sum(len(t) for t in k) for k in keys.values()]
    runs = []
    for i in range(args.grid):
        row = [keys[i, j] for j in range(args.grid)]
        runs.append(1 + sum(a != b for a, b in zip(row, row[1:], strict=False)))
    print(f"M{args.mech}, {args.grid} x {args.grid} = {len(keys)} cells in {wall:.1f} s")
    print(f"distinct traces {len(classes)} ({len(keys) / len(classes):.1f} cells per trace); "
          f"largest classes {sizes[:8]}; singletons {sum(s == 1 for s in sizes)}")  # fmt: skip
    print(f"decisions per cell: median {np.median(decisions):.0f}, max {max(decisions)}")
    print(f"mean run of equal traces along alpha: {args.grid / np.mean(runs):.2f} cells")


if __name__ == "__main__":
    main()
