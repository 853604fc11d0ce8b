"""Float chart against the exact references: wrong cells per field, speed, exact fallbacks.

    python experiments/chart_float_vs_exact.py --mech 1                 # this checkout
    git archive 85ade3b | tar -x -C /tmp/before                         # the code before the fix
    python experiments/chart_float_vs_exact.py --mech 1 --root /tmp/before

Classifies every cell of the 100 x 100 reference grid (tests/data/chart_exact_m{mech}.npz,
``experiments/chart_references.py``) in floats, in one process, and prints the cells whose
fields differ from the exact ones, cells per CPU second (the machine may be shared) and,
for a checkout with guarded floats, the share of cells recomputed in rationals. ``--root``
imports legjax from another tree.
"""

from __future__ import annotations

import argparse
import pickle
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
FIELDS = ("iterations", "status", "period", "multiple_stepping", "pieces_first",
          "pieces_asymptotic", "signature")  # fmt: skip


def classify_grid(mech: int, root: str | None) -> dict:
    """Every cell of the 100 x 100 reference grid in floats, timed, with the legjax of
    ``root``."""
    sys.path.insert(0, str(Path(root or ROOT).resolve()))
    sys.path.insert(0, str(ROOT / "experiments"))
    from chart_references import grids

    from legjax.theory import chart

    print("legjax from", Path(chart.__file__).resolve().parents[2], flush=True)
    vb, al = grids(mech)
    kw = dict(nx=2001, n_max=60, band=0.05, iaep=1.0, ipep=-1.0, c=0.1, vp=1.0)
    t0, c0 = time.perf_counter(), time.process_time()
    rows = [chart.classify(mech, float(v), float(a), **kw) for v in vb for a in al]
    dt, cpu = time.perf_counter() - t0, time.process_time() - c0
    return {"rows": rows, "shape": (vb.size, al.size), "vbar": vb, "wall": dt, "cpu": cpu}


def compare(mech: int, res: dict) -> None:
    with np.load(ROOT / f"tests/data/chart_exact_m{mech}.npz") as z:
        ref = {k: z[k] for k in z.files}
    names = [str(s) for s in ref["signatures"]]
    nv, na = res["shape"]
    wrong = {f: 0 for f in FIELDS}
    any_wrong, cols = 0, {}
    fallback = sum(bool(r.get("exact_fallback", False)) for r in res["rows"])
    for c, r in enumerate(res["rows"]):
        i, j = divmod(c, na)
        bad = False
        for f in FIELDS:
            want = names[ref[f][i, j]] if f == "signature" else ref[f][i, j]
            if not np.array_equal(np.asarray(r[f]), np.asarray(want)):
                wrong[f] += 1
                bad = True
        if bad:
            any_wrong += 1
            v = round(float(res["vbar"][i]), 4)
            cols[v] = cols.get(v, 0) + 1
    n, cpu = nv * na, res["cpu"]
    print(
        f"M{mech}: {n} cells, {n / cpu:.1f} cells per CPU second ({cpu:.0f} s CPU, "
        f"{res['wall']:.0f} s wall), exact fallback {fallback} ({100 * fallback / n:.1f} %)"
    )
    print(f"  wrong cells: {any_wrong}; per field: {wrong}")
    worst = sorted(cols.items(), key=lambda kv: -kv[1])[:6]
    print(f"  vbar columns with most wrong cells: {worst}", flush=True)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--mech", type=int, choices=(1, 2), required=True)
    ap.add_argument("--root", help="import legjax from this tree (default: this checkout)")
    ap.add_argument("--save", help="also pickle the float cells here (compare later: --load)")
    ap.add_argument("--load", help="compare pickled float cells instead of computing them")
    args = ap.parse_args()
    if args.load:
        res = pickle.loads(Path(args.load).read_bytes())
    else:
        res = classify_grid(args.mech, args.root)
        if args.save:
            Path(args.save).write_bytes(pickle.dumps(res))
    if (ROOT / f"tests/data/chart_exact_m{args.mech}.npz").exists():
        compare(args.mech, res)


if __name__ == "__main__":
    main()
