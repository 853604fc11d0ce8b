"""Float chart against the exact references: wrong cells per field, speed, exact fallbacks.

    python experiments/chart_float_vs_exact.py --mech 1                 # this checkout
    mkdir /tmp/before && git archive 85ade3b legjax | tar -x -C /tmp/before  # code before the fix
    python experiments/chart_float_vs_exact.py --mech 1 --root /tmp/before

Classifies every computed cell (``known``) of the 100 x 100 reference grid (M3: 20 x 20,
n_max 120; tests/data/chart_exact_m{mech}.npz, ``experiments/chart_references.py``), in the
seeded order, in floats, in one process, and prints the number of cells whose fields differ
from the exact ones, cells per CPU second (the machine may be shared) and,
for a checkout with guarded floats, the share of cells recomputed in rationals. ``--root``
imports legjax from another tree.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
FIELDS = ("iterations", "status", "period", "multiple_stepping", "pieces_first",
          "pieces_asymptotic", "signature", "compression")  # fmt: skip


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--mech", type=int, choices=(1, 2, 3), required=True)
    ap.add_argument("--root", help="import legjax from this tree (default: this checkout)")
    ap.add_argument("--cells", type=int, default=0,
                    help="only the first N known cells in the seeded order (0 = all)")  # fmt: skip
    args = ap.parse_args()
    sys.path.insert(0, str(Path(args.root or ROOT).resolve()))
    from legjax.theory import chart

    print("legjax from", Path(chart.__file__).resolve().parents[2], flush=True)
    with np.load(ROOT / f"tests/data/chart_exact_m{args.mech}.npz") as z:
        ref = {k: z[k] for k in z.files}
    names = [str(s) for s in ref["signatures"]]
    nv, na = ref["iterations"].shape
    perm = np.random.default_rng(13 + args.mech).permutation(nv * na)
    cells = [divmod(int(c), na) for c in perm if ref["known"].flat[c]]
    cells = cells[: args.cells] if args.cells else cells
    kw = dict(nx=2001, n_max=120 if args.mech == 3 else 60, band=0.05, iaep=1.0, ipep=-1.0,
              c=0.1, vp=1.0)  # fmt: skip
    wrong = {f: 0 for f in FIELDS}
    any_wrong, fallback, cols = 0, 0, {}
    t0, c0 = time.perf_counter(), time.process_time()
    for i, j in cells:
        r = chart.classify(args.mech, float(ref["vbar"][i]), float(ref["alpha"][j]), **kw)
        fallback += bool(r.get("exact_fallback", False))
        bad = False
        for f in FIELDS:
            want = names[ref[f][i, j]] if f == "signature" else ref[f][i, j]
            if not np.array_equal(np.asarray(r[f]), np.asarray(want)):
                wrong[f] += 1
                bad = True
        if bad:
            any_wrong += 1
            v = round(float(ref["vbar"][i]), 4)
            cols[v] = cols.get(v, 0) + 1
    dt, cpu = time.perf_counter() - t0, time.process_time() - c0
    n = len(cells)
    print(f"M{args.mech}: {n} cells of {nv * na}, {n / cpu:.1f} cells per CPU second "
          f"({cpu:.0f} s CPU, {dt:.0f} s wall), exact fallback {fallback} "
          f"({100 * fallback / max(n, 1):.1f} %)")  # fmt: skip
    print(f"  wrong cells: {any_wrong}; per field: {wrong}")
    worst = sorted(cols.items(), key=lambda kv: -kv[1])[:6]
    print(f"  vbar columns with most wrong cells: {worst}", flush=True)


if __name__ == "__main__":
    main()
