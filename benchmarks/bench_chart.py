"""By-hand benchmark of the chart cell (``legjax.theory.chart.classify``), issue 16 item 2.
Not run in CI.

One seeded sample of (vbar, alpha) cells per mechanism, drawn from the ranges of
``configs/chart_m{1,2,3}.toml`` (nx = 2001; n_max 60, 60, 120 as there), is classified in
the same process by

- ``now``: the guarded-float cell as shipped, with ``theory.jump`` (the cycles of a probe
  that provably repeat one decision path skipped in closed form);
- ``before``, by ``--against``: ``iterate`` (default), the same code running every cycle
  (``returnmap.JUMP = False``, the path before the jump); or ``enclosures``, the loose
  enclosures of the release before the guarded-float fixes (``fmax``/``fmin`` taking the max
  of both bounds, re-anchoring above 2^-40, no jump), whose cells fall back to whole-cell
  rationals far more often;
  or a git revision (``--against main``, ``--against HEAD~3``): the package as shipped
  there (``git archive`` into a temporary directory, imported beside this one as
  ``legjax_rev``, the two alternating cell by cell), whose every walk is also compared bit
  for bit
  (``digest``: every piece's float values *and* error bounds, both starts, Sigma and Sigma*);
- ``exact`` (``--exact``): every cell in rationals (``Fraction(float)`` inputs), the
  reference both must equal; slow (seconds per M3 cell).

It prints cells per second and the speedup now / before (and now / exact) on the same
cells, the cells that fell back to rationals, and the cells whose fields differ (must be 0;
compared: iterations, pieces, signature, status, period, multiple stepping,
compression; the fallbacks are counted apart). The machine
may be shared: the speedups are ratios measured in one process, back to back; the absolute
times are as noisy as the machine.

``--grid N`` instead times every cell of an N x N grid spanning the config's ranges and
extrapolates the 400 x 400 chart's wall time on 2 workers from the mean cost per cell (cost
varies strongly by alpha row: the first M3 rows run every piece for all n_max cycles, the
rows above D chatter); with ``--compare`` the grid is also timed with every cycle run
(``before``), fields compared cell by cell.

Usage::

    python benchmarks/bench_chart.py                 # 40 cells per mechanism (a few min)
    python benchmarks/bench_chart.py --quick         # 8 cells per mechanism
    python benchmarks/bench_chart.py --cells 100 --mech 1 --exact
    python benchmarks/bench_chart.py --grid 10 --mech 3 --compare  # cost per alpha row
    python benchmarks/bench_chart.py --cells 40 --against main      # against a git revision
"""

from __future__ import annotations

import argparse
import contextlib
import os
import sys
import time
from fractions import Fraction

import numpy as np

from legjax.theory import chart, cycle, returnmap

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import common  # noqa: E402

FIELDS = ("iterations", "pieces_first", "pieces_asymptotic", "signature", "status", "period",
          "multiple_stepping", "compression")  # fmt: skip
RANGES = {1: (-2.0, -0.005, 60), 2: (0.005, 2.5, 60), 3: (0.005, 2.5, 120)}
GEOM = dict(iaep=1.0, ipep=-1.0, c=0.1, vp=1.0)


def _loose_fmax(x, y):
    return cycle.Fl(max(x.v, y.v), max(x.e, y.e))


def _loose_fmin(x, y):
    return cycle.Fl(min(x.v, y.v), max(x.e, y.e))


@contextlib.contextmanager
def enclosures():
    """The previous release's enclosures (``fmax``/``fmin`` and ``_REANCHOR``), patched in,
    every cycle run."""
    saved = cycle.fmax, cycle.fmin, returnmap.fmax, returnmap._REANCHOR
    cycle.fmax, cycle.fmin, returnmap.fmax = _loose_fmax, _loose_fmin, _loose_fmax
    returnmap._REANCHOR = 2.0**-40
    try:
        with iterate():
            yield
    finally:
        cycle.fmax, cycle.fmin, returnmap.fmax, returnmap._REANCHOR = saved


@contextlib.contextmanager
def iterate():
    """Every cycle of every probe run (no ``theory.jump``): the per-cycle path."""
    saved = returnmap.JUMP
    returnmap.JUMP = False
    try:
        yield
    finally:
        returnmap.JUMP = saved


BEFORE = {"iterate": iterate, "enclosures": enclosures}


def _clear(rm=returnmap):
    """Walks and exact shadows are cached per geometry: each path starts cold."""
    rm._walk_cached.cache_clear()
    rm._shadow.cache_clear()


def run(mech: int, cells, exact: bool = False, mods=None) -> list[dict]:
    """Classify ``cells``, each from cold caches; mods: (chart, returnmap) modules to use
    (default: this tree's; ``--against REV``: the revision's)."""
    ch, rm = mods or (chart, returnmap)
    lo, hi, n_max = RANGES[mech]
    kw = dict(nx=2001, n_max=n_max, band=0.05)
    out = []
    for v, a in cells:
        _clear(rm)
        t0 = time.perf_counter()
        if exact:
            g = {k: Fraction(x) for k, x in GEOM.items()}
            r = ch.classify(mech, Fraction(v), Fraction(a), **kw, **g)
        else:
            r = ch.classify(mech, v, a, **kw, **GEOM)
        out.append({**r, "seconds": time.perf_counter() - t0})
    return out


def _timed(mech: int, cells, before, repeat: int) -> tuple[list[dict], list[dict]]:
    """(now, before) results, each cell's time the least of ``repeat`` runs, the two paths
    alternating (a loaded machine's drift hits both alike): cell by cell for a git
    revision, run by run for the patched paths."""
    now = old = None
    for i in range(repeat):
        order = ("now", "before") if i % 2 == 0 else ("before", "now")
        if isinstance(before, _Rev):
            pairs = [[None, None] for _ in cells]
            for j, c in enumerate(cells):
                for which in order if j % 2 == 0 else order[::-1]:
                    k = which == "before"
                    pairs[j][k] = run(mech, [c], mods=before.mods if k else None)[0]
            got_now, got_old = [p[0] for p in pairs], [p[1] for p in pairs]
        else:
            got_now = run(mech, cells) if order[0] == "now" else None
            with before():
                got_old = run(mech, cells)
            got_now = got_now or run(mech, cells)
        if now is not None:
            got_now = [{**g, "seconds": min(g["seconds"], p["seconds"])}
                       for g, p in zip(got_now, now, strict=True)]  # fmt: skip
            got_old = [{**g, "seconds": min(g["seconds"], p["seconds"])}
                       for g, p in zip(got_old, old, strict=True)]  # fmt: skip
        now, old = got_now, got_old
    return now, old


def _differs(r, s) -> bool:
    return any(not np.array_equal(np.asarray(r[f]), np.asarray(s[f])) for f in FIELDS)


def grid(mech: int, n: int, compare: bool = False) -> None:
    """Time every cell of an n x n grid over the config's ranges; print the cost per alpha
    row and the 400 x 400 chart's wall time extrapolated to 2 workers (``compare``: also
    with every cycle run, the same cells, fields compared)."""
    lo, hi, _ = RANGES[mech]
    vbar, alpha = np.linspace(0.0025, 1.0, n), np.linspace(lo, hi, n)
    cells = [[(float(v), float(a)) for v in vbar] for a in alpha]
    rows = [run(mech, c) for c in cells]
    cost = np.array([[r["seconds"] for r in row] for row in rows])  # (alpha, vbar)
    fb = sum(r["exact_fallback"] for row in rows for r in row)
    if compare:
        with iterate():
            ref = [run(mech, c) for c in cells]
        old = np.array([[r["seconds"] for r in row] for row in ref])
        bad = sum(_differs(r, s) for a, b in zip(rows, ref, strict=True)
                  for r, s in zip(a, b, strict=True))  # fmt: skip
    print(f"M{mech} {n} x {n}: seconds per cell by alpha row (mean, max)"
          + (", every cycle run (mean), speedup" if compare else ""))  # fmt: skip
    for i, (a, row) in enumerate(zip(alpha, cost, strict=True)):
        extra = f" {old[i].mean():7.3f} {old[i].sum() / row.sum():5.1f}x" if compare else ""
        print(f"  alpha {a:8.4f}: {row.mean():7.3f} {row.max():7.3f}{extra}")
    mean = cost.mean()
    print(f"mean {mean:.3f} s per cell (sum {cost.sum():.1f} s, fallbacks {fb}): 400 x 400 on 2 "
          f"workers ~ {400 * 400 * mean / 2 / 60:.1f} min; per-cell cost share of the first "
          f"alpha row {cost[0].sum() / cost.sum():.0%}")  # fmt: skip
    if compare:
        print(f"every cycle run: mean {old.mean():.3f} s per cell (400 x 400 on 2 workers ~ "
              f"{400 * 400 * old.mean() / 2 / 60:.1f} min); speedup {old.sum() / cost.sum():.1f}x;"
              f" cells differing {bad}")  # fmt: skip


def digest(mech: int, cells, mods=None) -> list:
    """Every piece of every guarded walk of each cell (first return and Sigma*, both starts),
    its numbers as (value, bound) floats: equal digests are bit-identical walks."""
    cy, rm = mods or (cycle, returnmap)
    _, _, n_max = RANGES[mech]

    def num(v):
        if isinstance(v, cy.Fl):
            return ("Fl", v.v, v.e)
        return tuple(num(u) for u in v) if isinstance(v, tuple) else repr(v)

    out = []
    for v, a in cells:
        _clear(rm)
        g = rm.geometry(mech, cy.Fl(v), cy.Fl(a), **{k: cy.Fl(x) for k, x in GEOM.items()})
        walks = []
        for prot in (False, True):
            for n, detect in ((1, False), (n_max, True)):
                try:
                    ps = rm._walk(g, prot, n, detect, 64, 4096)
                except cy.Undecided as e:
                    walks.append(("Undecided", type(e).__name__))
                    continue
                walks.append(tuple(
                    (num(p.lo), num(p.hi), num(p.slope), num(p.intercept), p.protracting,
                     p.sequence, p.onsets, num(tuple(p.onset_time) if p.onset_time else None),
                     p.chatter, p.status, p.l, p.q, p.cycles, p.phase_l,
                     None if p.lo_form is None else p.lo_form[:3] + p.lo_form[4:])
                    for p in ps))  # fmt: skip
        out.append(walks)
    return out


class _Rev:
    """The legjax package of git revision ``rev`` (``--against``), imported beside this one
    as ``legjax_rev`` (``common.package_at``)."""

    def __init__(self, rev: str):
        import importlib

        common.package_at(rev, "legjax_rev")
        mod = {m: importlib.import_module(f"legjax_rev.theory.{m}")
               for m in ("chart", "cycle", "returnmap")}  # fmt: skip
        self.mods = (mod["chart"], mod["returnmap"])
        self.digest_mods = (mod["cycle"], mod["returnmap"])


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="8 cells per mechanism")
    ap.add_argument("--cells", type=int, default=40, help="cells per mechanism (40)")
    ap.add_argument("--mech", type=int, nargs="+", default=[1, 2, 3], choices=[1, 2, 3])
    ap.add_argument("--exact", action="store_true", help="also every cell in rationals")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--grid", type=int, default=0, metavar="N", help="time an N x N grid")
    ap.add_argument("--compare", action="store_true", help="--grid: also every cycle run")
    ap.add_argument("--repeat", type=int, default=2, help="runs per cell and path (least)")
    ap.add_argument("--against", default="iterate",
                    help="the 'before' path (iterate: every cycle run; enclosures: the "
                    "loose enclosures of the release before; else a git revision, imported "
                    "beside this tree and compared bit for bit)")  # fmt: skip
    args = ap.parse_args(argv)
    if args.grid:
        for mech in args.mech:
            grid(mech, args.grid, args.compare)
        return 0
    n = 8 if args.quick else args.cells
    if n < 1:
        ap.error("--cells must be >= 1")
    before = BEFORE[args.against] if args.against in BEFORE else _Rev(args.against)
    rows = []
    for mech in args.mech:
        lo, hi, _ = RANGES[mech]
        rng = np.random.default_rng(args.seed + mech)
        cells = [(float(v), float(a)) for v, a in
                 zip(rng.uniform(0.0025, 1.0, n), rng.uniform(lo, hi, n), strict=True)]  # fmt: skip
        run(mech, cells[:1])  # warm-up (imports, first-call costs): not timed
        now, old = _timed(mech, cells, before, args.repeat)
        if isinstance(before, _Rev):
            theirs = digest(mech, cells, before.digest_mods)
            walks = sum(x != y for x, y in zip(digest(mech, cells), theirs, strict=True))
            print(
                f"M{mech}: cells whose walks differ from {args.against} bit for bit "
                f"(values or bounds): {walks}",
                flush=True,
            )
        ref = run(mech, cells, exact=True) if args.exact else old
        t_now, t_old = (sum(r["seconds"] for r in rs) for rs in (now, old))
        row = [f"M{mech}", str(n), f"{n / t_old:.1f}", f"{n / t_now:.1f}", f"{t_old / t_now:.1f}x",
               f"{sum(r['exact_fallback'] for r in old)} / {sum(r['exact_fallback'] for r in now)}",
               str(sum(_differs(r, s) for r, s in zip(now, ref, strict=True)))]  # fmt: skip
        if args.exact:
            t_ex = sum(r["seconds"] for r in ref)
            row += [f"{n / t_ex:.2f}", f"{t_ex / t_now:.1f}x"]
        rows.append(row)
        print(" | ".join(row), flush=True)
    head = ["chart", "cells", "cells/s before", "cells/s now", "speedup", "fallbacks before / now",
            "cells differing from " + ("exact" if args.exact else "before")]  # fmt: skip
    if args.exact:
        head += ["cells/s exact", "now vs exact"]
    print("\n| " + " | ".join(head) + " |\n|" + "---|" * len(head))
    for row in rows:
        print("| " + " | ".join(row) + " |")
    print("\nOne process, one core, cells back to back (cold caches per cell); the machine may "
          "be shared.")  # fmt: skip
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
