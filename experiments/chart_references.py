"""Exact references for the float/exact chart equality tests (``tests/theory/test_chart_exact.py``).

    python experiments/chart_references.py --workers 2      # ~40 min of 2 cores (M3: 36)

Classifies, in rational arithmetic (``chart.classify`` with ``Fraction(float)`` inputs, the
geometry keywords included: every float is a dyadic rational, and a cell that lies exactly on a
boundary is decided by that value, not by the decimal grid value), every cell of

- the 100 x 100 M1 and M2 charts of ``configs/chart_m{1,2}.toml`` (vbar and alpha ranges of
  those configs, ``num = 100``, nx = 2001, n_max = 60, band 0.05), and
- the M1 columns where the float chart had whole columns wrong (docs/chart.md): vbar = 0.510,
  0.585, 0.784 of the 400 x 400 grid and 0.5869 of the 100 x 100 grid, at 400 alphas, and
- the 16 x 16 M3 chart of ``configs/chart_m3.toml`` at its n_max = 120, each cell's rational
  walk capped at 120 s (``M3``; the capped ones are left out and marked ``capped``),

and writes them to ``tests/data/chart_exact_m{1,2,3}.npz`` (fields:
``vbar``, ``alpha`` grids; ``iterations``, ``status``, ``period``, ``multiple_stepping``,
``pieces_first``/``pieces_asymptotic`` (..., 2); ``signature`` an index into ``signatures``;
``compression`` (float64: the fraction of the 2 x 1999 starts in the band, as the exact
computation rounds it); ``known``: the cell is computed (-9 elsewhere); for M1 the same
fields prefixed ``col_`` over (``col_vbar``, ``alpha400``)). Cells are computed in the
order the tests check them (the artefact columns at every 4th alpha, the first 250 of each
grid's seeded order, then the rest) and logged one per line as they finish, so a run can be
interrupted and resumed.
"""

from __future__ import annotations

import argparse
import concurrent.futures as cf
import json
import multiprocessing
import signal
import time
from fractions import Fraction
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
KW = dict(nx=2001, n_max=60, band=0.05)
# M3: its config's n_max, a 16 x 16 grid, and a cap on each cell's rational walk (those of
# the weakest couplings follow 120 cycles of growing denominators: minutes a cell); a cell
# past the cap is left out of the reference (``known`` False, ``capped`` True)
M3 = dict(num=16, n_max=120, cap_s=120)
GEOM = dict(iaep=1.0, ipep=-1.0, c=0.1, vp=1.0)
FIELDS = ("iterations", "status", "period", "multiple_stepping", "pieces_first",
          "pieces_asymptotic", "signature", "compression")  # fmt: skip


def grids(mech: int) -> tuple[np.ndarray, np.ndarray]:
    """The (vbar, alpha) axes of configs/chart_m{mech}.toml at 100 x 100 (M3: 20 x 20)."""
    from legjax.theory import chart

    n = M3["num"] if mech == 3 else 100
    cfg = chart.load_chart_config(ROOT / f"configs/chart_m{mech}.toml",
                                  [f"chart.vbar.num={n}", f"chart.alpha.num={n}"])  # fmt: skip
    return cfg.vbar, cfg.alpha


def artefact_columns() -> tuple[np.ndarray, np.ndarray]:
    """The M1 vbar columns of docs/chart.md (grid values, not the rounded decimals) and the
    400 alphas of configs/chart_m1.toml."""
    from legjax.theory import chart

    cfg = chart.load_chart_config(ROOT / "configs/chart_m1.toml")  # 400 x 400
    v100 = grids(1)[0]
    cols = [cfg.vbar[np.argmin(abs(cfg.vbar - v))] for v in (0.510, 0.585, 0.784)]
    cols.append(v100[np.argmin(abs(v100 - 0.5869))])
    return np.array(sorted(cols)), cfg.alpha


class _Capped(Exception):
    pass


def _cap(signum, frame):
    raise _Capped


def exact_cell(args) -> tuple:
    from legjax.theory import chart

    key, mech, v, a = args
    g = {k: Fraction(x) for k, x in GEOM.items()}
    kw = dict(KW, n_max=M3["n_max"]) if mech == 3 else KW
    signal.signal(signal.SIGALRM, _cap)  # (a pool task runs in its worker's main thread)
    signal.alarm(M3["cap_s"] if mech == 3 else 0)
    try:
        r = chart.classify(mech, Fraction(float(v)), Fraction(float(a)), **kw, **g)
    except _Capped:
        return key, {"capped": True}
    finally:
        signal.alarm(0)
    return key, {f: np.asarray(r[f]).tolist() for f in FIELDS}


def order(n: int, mech: int) -> np.ndarray:
    """The seeded order in which grid cells are computed (and sampled by the tests)."""
    return np.random.default_rng(13 + mech).permutation(n)


def tasks() -> list[tuple]:
    """Every cell, the ones the tests check first: every 4th alpha of the artefact columns
    and the first 250 cells of each grid's seeded order; then the rest of both grids in that
    order, alternately; then the other alphas of the columns; then the M3 grid in its
    seeded order."""
    cv, a4 = artefact_columns()
    cols = [(("col", 1, i, j), 1, cv[i], a4[j]) for j in range(a4.size) for i in range(cv.size)]
    first, rest = [t for t in cols if t[0][3] % 4 == 0], []
    for mech in (1, 2):
        vb, al = grids(mech)
        perm = [divmod(int(c), al.size) for c in order(vb.size * al.size, mech)]
        cells = [(("grid", mech, i, j), mech, vb[i], al[j]) for i, j in perm]
        first, rest = first + cells[:250], rest + [cells[250:]]
    both = [t for pair in zip(*rest, strict=True) for t in pair]  # M1, M2 alternately
    vb, al = grids(3)
    m3 = [(("grid", 3, *divmod(int(c), al.size)), 3) for c in order(vb.size * al.size, 3)]
    m3 = [(key, 3, vb[key[2]], al[key[3]]) for key, _ in m3]
    return first + both + [t for t in cols if t[0][3] % 4] + m3


def compute(workers: int, log: Path) -> None:
    """Classify every task not yet in ``log`` (one JSON line per cell, appended as they
    finish, so an interrupted run resumes)."""
    done = {tuple(json.loads(line)["key"]) for line in log.open()} if log.exists() else set()
    todo = [t for t in tasks() if t[0] not in done]
    print(f"{len(done)} cells done, {len(todo)} to go", flush=True)
    t0 = time.perf_counter()
    ctx = multiprocessing.get_context("spawn")
    with cf.ProcessPoolExecutor(workers, mp_context=ctx) as pool, log.open("a") as out:
        for n, (key, r) in enumerate(pool.map(exact_cell, todo, chunksize=4), 1):
            out.write(json.dumps({"key": key, **r}) + "\n")
            out.flush()
            if n % 200 == 0:
                print(f"{n} cells, {time.perf_counter() - t0:.0f} s", flush=True)


def write(log: Path) -> None:
    """tests/data/chart_exact_m{1,2,3}.npz from the cells in ``log``; cells not computed
    (yet, or past M3's cap) are marked False in ``known`` (``col_known``), those past the
    cap True in ``capped``."""
    rows = {tuple(d["key"]): d for d in map(json.loads, log.open())}
    cv, a4 = artefact_columns()
    for mech in (1, 2, 3):
        vb, al = grids(mech)
        parts = [("", "grid", vb.size, al.size)]
        parts += [("col_", "col", cv.size, a4.size)] if mech == 1 else []
        data: dict = {"vbar": vb, "alpha": al}
        if mech == 1:
            data |= {"col_vbar": cv, "alpha400": a4}
        names: list[str] = []
        for prefix, kind, n0, n1 in parts:
            known, capped = np.zeros((n0, n1), bool), np.zeros((n0, n1), bool)
            arrs = {f: np.full((n0, n1, 2) if f.startswith("pieces") else (n0, n1), -9,
                               float if f == "compression" else np.int16)
                    for f in FIELDS}  # fmt: skip
            for i in range(n0):
                for j in range(n1):
                    d = rows.get((kind, mech, i, j))
                    if d is None or d.get("capped"):
                        capped[i, j] = d is not None
                        continue
                    known[i, j] = True
                    for f in FIELDS:
                        val = d[f]
                        if f == "signature":
                            if val not in names:
                                names.append(val)
                            val = names.index(val)
                        arrs[f][i, j] = val
            data |= {prefix + "known": known, prefix + "capped": capped,
                     **{prefix + f: v for f, v in arrs.items()}}  # fmt: skip
            print(f"M{mech} {kind}: {known.sum()} of {known.size} cells, "
                  f"{capped.sum()} past the cap")  # fmt: skip
        data["signatures"] = np.array(names)
        np.savez_compressed(ROOT / f"tests/data/chart_exact_m{mech}.npz", **data)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--log", default="results/chart_exact_cells.jsonl",
                    help="the cells computed so far (resumable)")  # fmt: skip
    ap.add_argument("--write-only", action="store_true", help="only write the npz files")
    args = ap.parse_args()
    log = Path(args.log)
    log.parent.mkdir(parents=True, exist_ok=True)
    if not args.write_only:
        compute(args.workers, log)
    write(log)


if __name__ == "__main__":
    main()
