"""Exact references for the float/exact chart equality tests (``tests/theory/test_chart_exact.py``).

    python experiments/chart_references.py --workers 2      # ~10 min on 2 cores

Classifies, in rational arithmetic (``chart.classify`` with ``Fraction(float)`` inputs, the
geometry keywords included: every float is a dyadic rational, and a cell that lies exactly on a
boundary is decided by that value, not by the decimal grid value), every cell of

- the 100 x 100 M1 and M2 charts of ``configs/chart_m{1,2}.toml`` (vbar and alpha ranges of
  those configs, ``num = 100``, nx = 2001, n_max = 60, band 0.05), and
- the M1 columns where the float chart had whole columns wrong (docs/chart.md): vbar = 0.510,
  0.585, 0.784 of the 400 x 400 grid and 0.5869 of the 100 x 100 grid, at 400 alphas,

and writes them to ``tests/data/chart_exact_m1.npz`` and ``chart_exact_m2.npz`` (fields:
``vbar``, ``alpha`` grids; ``iterations``, ``status``, ``period``, ``multiple_stepping``,
``pieces_first``/``pieces_asymptotic`` (..., 2); ``signature`` an index into ``signatures``;
for M1 the same fields prefixed ``col_`` over (``col_vbar``, ``alpha400``)).
"""

from __future__ import annotations

import argparse
import concurrent.futures as cf
import multiprocessing
import time
from fractions import Fraction
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
KW = dict(nx=2001, n_max=60, band=0.05)
GEOM = dict(iaep=1.0, ipep=-1.0, c=0.1, vp=1.0)
FIELDS = ("iterations", "status", "period", "multiple_stepping", "pieces_first",
          "pieces_asymptotic", "signature")  # fmt: skip


def grids(mech: int) -> tuple[np.ndarray, np.ndarray]:
    """The (vbar, alpha) axes of configs/chart_m{mech}.toml at 100 x 100."""
    from legjax.theory import chart

    cfg = chart.load_chart_config(ROOT / f"configs/chart_m{mech}.toml",
                                  ["chart.vbar.num=100", "chart.alpha.num=100"])  # fmt: skip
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


def exact_cell(args) -> dict:
    from legjax.theory import chart

    mech, v, a = args
    g = {k: Fraction(x) for k, x in GEOM.items()}
    return chart.classify(mech, Fraction(float(v)), Fraction(float(a)), **KW, **g)


def table(rows: list[dict], shape, prefix: str, names: list[str]) -> dict[str, np.ndarray]:
    out = {}
    for f in FIELDS:
        if f == "signature":
            idx = []
            for r in rows:
                if r[f] not in names:
                    names.append(r[f])
                idx.append(names.index(r[f]))
            out[prefix + f] = np.array(idx, np.int16).reshape(shape)
        elif f.startswith("pieces"):
            out[prefix + f] = np.array([r[f] for r in rows], np.int16).reshape(*shape, 2)
        else:
            dt = bool if f == "multiple_stepping" else np.int16
            out[prefix + f] = np.array([r[f] for r in rows], dt).reshape(shape)
    return out


def run(mech: int, workers: int) -> Path:
    vb, al = grids(mech)
    tasks = [(mech, v, a) for v in vb for a in al]
    extra = {}
    if mech == 1:
        cv, a4 = artefact_columns()
        tasks += [(mech, v, a) for v in cv for a in a4]
        extra = {"col_vbar": cv, "alpha400": a4}
    t0 = time.perf_counter()
    ctx = multiprocessing.get_context("spawn")
    with cf.ProcessPoolExecutor(workers, mp_context=ctx) as pool:
        rows = list(pool.map(exact_cell, tasks, chunksize=25))
    names: list[str] = []
    data = {"vbar": vb, "alpha": al, **extra,
            **table(rows[: vb.size * al.size], (vb.size, al.size), "", names)}  # fmt: skip
    if mech == 1:
        data |= table(rows[vb.size * al.size :], (cv.size, a4.size), "col_", names)
    data["signatures"] = np.array(names)
    data["params"] = np.array([KW["nx"], KW["n_max"]])
    path = ROOT / f"tests/data/chart_exact_m{mech}.npz"
    np.savez_compressed(path, **data)
    print(f"M{mech}: {len(tasks)} exact cells in {time.perf_counter() - t0:.0f} s -> {path}")
    return path


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--only", type=int, choices=(1, 2))
    args = ap.parse_args()
    for mech in (1, 2) if args.only is None else (args.only,):
        run(mech, args.workers)


if __name__ == "__main__":
    main()
