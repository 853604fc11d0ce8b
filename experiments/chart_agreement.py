"""Compute the three parameter charts at a modest resolution, draw them, and measure how far
the computed region edges lie from the paper's closed-form boundaries (``docs/chart.md``).

    python experiments/chart_agreement.py          # M1, M2 100 x 100 (+ zooms), M3 60 x 60
    python experiments/chart_agreement.py --only m1 --num 400 --exact 0   # a by-hand chart

Charts are written to ``--out`` (default results/chart_agreement/) as chart_{tag}.nc and
.png (tags: the keys of ``PLAN``) and reused on a rerun unless ``--fresh``; the agreement
table of each is printed and written to agreement_{tag}.txt. ``--exact N`` also classifies
N random cells of the M1 and M2 charts in exact rational arithmetic and counts the cells
where the float chart differs (float artefacts at exact coincidences of breakpoints, see
docs/chart.md), and checks the cells beside every unexplained unlisted edge the same way.
"""

from __future__ import annotations

import argparse
import concurrent.futures as cf
import multiprocessing
import os
import time
import warnings
from fractions import Fraction
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
# per chart: mechanism, grid size, alpha range (or a geometric zoom towards alpha = 0, where
# the infinite families of iteration and piece-count boundaries accumulate: the "expanded
# view" of Fig. 5A), nx, n_max. M3 needs n_max >= ~120: its region I converges
# geometrically (0.62 per cycle at (0.9, 0.5)) to TOL = 1e-12, and with n_max = 30 nearly all
# of region I reads "none"
PLAN = {
    "m1": dict(mech=1, num=100, alpha=(-2.0, -0.005), nx=2001, n_max=60),
    "m1z": dict(mech=1, num=80, geom=(-0.5, -0.02), nx=2001, n_max=60),
    "m2": dict(mech=2, num=100, alpha=(0.005, 2.5), nx=2001, n_max=60),
    "m2z": dict(mech=2, num=80, geom=(0.003, 0.3), nx=2001, n_max=60),
    "m3": dict(mech=3, num=60, alpha=(0.005, 2.5), nx=1001, n_max=120),
}


def chart_config(tag: str, num: int | None, workers: int, nx: int | None = None,
                 n_max: int | None = None):  # fmt: skip
    """The ChartConfig of ``PLAN[tag]`` (configs/chart_m{k}.toml with the grid overridden)."""
    import copy

    from legjax.theory import chart

    p = PLAN[tag]
    num = num or p["num"]
    sets = [f"chart.vbar.num={num}", f"chart.nx={nx or p['nx']}",
            f"chart.n_max={n_max or p['n_max']}", f"chart.workers={workers}"]  # fmt: skip
    cfg = chart.load_chart_config(ROOT / f"configs/chart_m{p['mech']}.toml", sets)
    full = copy.deepcopy(cfg.data)
    if "geom" in p:
        a0, a1 = p["geom"]
        grid = np.sign(a0) * np.geomspace(abs(a0), abs(a1), num)
        full["chart"]["alpha"] = sorted(float(a) for a in grid)
    else:
        full["chart"]["alpha"] = dict(start=p["alpha"][0], stop=p["alpha"][1], num=num)
    return chart.chart_from_dict(full)


def _exact_cell(args):
    from legjax.theory import chart

    mech, v, a, kw = args  # every float input read as the dyadic rational it is
    geom = {k: Fraction(kw[k]) for k in ("iaep", "ipep", "c", "vp") if k in kw}
    return chart.classify(mech, Fraction(v), Fraction(a), **{**kw, **geom})


def exact_check(ds, n: int, workers: int, seed: int = 0) -> str:
    """Classify ``n`` random cells of ``ds`` exactly; count where the float chart differs."""
    from legjax.theory import boundaries

    mech = int(ds.attrs["mechanism"])
    rng = np.random.default_rng(seed)
    nv, na = ds.sizes["vbar"], ds.sizes["alpha"]
    cells = rng.choice(nv * na, size=min(n, nv * na), replace=False)
    ij = [(int(c // na), int(c % na)) for c in cells]
    kw = dict(nx=int(ds.attrs["nx"]), n_max=int(ds.attrs["n_max"]), band=float(ds.attrs["band"]),
              **{k: float(ds.attrs[k]) for k in ("iaep", "ipep", "c", "vp")})  # fmt: skip
    vb, al = ds["vbar"].values, ds["alpha"].values
    tasks = [(mech, float(vb[i]), float(al[j]), kw) for i, j in ij]
    ctx = multiprocessing.get_context("spawn")
    with cf.ProcessPoolExecutor(workers, mp_context=ctx) as pool:
        exact = list(pool.map(_exact_cell, tasks, chunksize=8))
    lab, names = boundaries.region_labels(ds)
    t = ds.transpose("vbar", "alpha", ...)
    diff = {"iterations": [], "pieces_asymptotic": [], "signature": [], "status": []}
    for (i, j), r in zip(ij, exact, strict=True):
        diff["iterations"].append(int(t["iterations"].values[i, j]) != r["iterations"])
        fp = t["pieces_asymptotic"].values[i, j]
        diff["pieces_asymptotic"].append(bool(np.any(fp != r["pieces_asymptotic"])))
        diff["signature"].append(names[lab[i, j]] != r["signature"])
        diff["status"].append(int(t["status"].values[i, j]) != r["status"])
    bad = [(float(vb[i]), float(al[j])) for (i, j), *d in zip(ij, *diff.values(), strict=True)
           if any(d)]  # fmt: skip
    parts = [f"{k} {sum(v)}" for k, v in diff.items()]
    lines = [f"M{mech}: float chart vs exact rational arithmetic at {len(ij)} random cells: "
             f"cells that differ: {', '.join(parts)}"]  # fmt: skip
    lines += [f"  e.g. (vbar, alpha) = ({v:.4f}, {a:.4f})" for v, a in bad[:5]]
    return "\n".join(lines)


def _value(field: str, r: dict):
    return {"iterations": lambda: r["iterations"], "pieces": lambda: r["pieces_asymptotic"][0],
            "signature": lambda: r["signature"],
            "multiple_stepping": lambda: bool(r["multiple_stepping"])}[field]()  # fmt: skip


def verify_unexplained(ds, rows, workers: int, per: int = 6, seed: int = 0) -> str:
    """Classify the two cells beside up to ``per`` edges of each unexplained group of
    unlisted edges (outside the unanalysed zone) exactly: an edge whose two cells agree in
    exact arithmetic does not exist, it is a float artefact of the chart."""
    mech = int(ds.attrs["mechanism"])
    todo = [r for r in rows if r["kind"] == "unlisted" and not r["explained_by"]
            and r["unanalysed"] < 0.5]  # fmt: skip
    if not todo:
        return f"M{mech}: no unexplained edges outside the unanalysed zone"
    rng = np.random.default_rng(seed)
    kw = dict(nx=int(ds.attrs["nx"]), n_max=int(ds.attrs["n_max"]), band=float(ds.attrs["band"]),
              **{k: float(ds.attrs[k]) for k in ("iaep", "ipep", "c", "vp")})  # fmt: skip
    vb, al = ds["vbar"].values, ds["alpha"].values
    picks = []
    for r in todo:
        sel = rng.choice(len(r["pairs"]), size=min(per, len(r["pairs"])), replace=False)
        picks.append([r["pairs"][k] for k in sel])
    cells = sorted({c for pairs in picks for pair in pairs for c in pair})
    tasks = [(mech, float(vb[i]), float(al[j]), kw) for i, j in cells]
    ctx = multiprocessing.get_context("spawn")
    with cf.ProcessPoolExecutor(workers, mp_context=ctx) as pool:
        exact = dict(zip(cells, pool.map(_exact_cell, tasks, chunksize=4), strict=True))
    lines = [f"M{mech}: unexplained edges checked in exact arithmetic (both cells of each):"]
    for r, pairs in zip(todo, picks, strict=True):
        gone = sum(_value(r["field"], exact[a]) == _value(r["field"], exact[b]) for a, b in pairs)
        (v0, v1), (a0, a1) = r["vbar"], r["alpha"]
        verdict = "float artefact of the chart" if gone else "a genuine edge"
        lines.append(f"  {r['field']:10} {r['edges']:4d} edges, vbar {v0:.3f}..{v1:.3f}, alpha "
                     f"{a0:.3f}..{a1:.3f}: {gone} of {len(pairs)} edges vanish in exact "
                     f"arithmetic -> {verdict}")  # fmt: skip
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", default=str(ROOT / "results/chart_agreement"))
    ap.add_argument("--only", default=",".join(PLAN), help="charts (PLAN keys), comma-separated")
    ap.add_argument("--num", type=int, default=None, help="grid size (default: per mechanism)")
    ap.add_argument("--nx", type=int, default=None)
    ap.add_argument("--n-max", type=int, default=None)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--exact", type=int, default=300, help="random cells checked exactly")
    ap.add_argument("--fresh", action="store_true", help="recompute even if the .nc exists")
    args = ap.parse_args(argv)

    from legjax.cube.io import open_cube, write_cube
    from legjax.plot.chart import plot_chart
    from legjax.theory import boundaries, chart

    # chart.classify's phase compression warns on NaN phases (in the spawned workers too)
    os.environ.setdefault("PYTHONWARNINGS", "ignore::RuntimeWarning")
    warnings.simplefilter("ignore", RuntimeWarning)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    total = time.perf_counter()
    for key in args.only.split(","):
        cfg = chart_config(key, args.num, args.workers, args.nx, args.n_max)
        mech = cfg.mechanism
        tag = key + (f"_{args.num}" if args.num else "")
        nc = out / f"chart_{tag}.nc"
        if nc.exists() and not args.fresh:
            ds = open_cube(nc)
            print(f"{tag}: reusing {nc} ({ds.attrs['wall_time_s']} s when computed)")
        else:
            t0 = time.perf_counter()
            ds = chart.run_chart(cfg)
            write_cube(ds, nc)
            print(f"{tag}: {len(cfg.vbar)} x {len(cfg.alpha)} chart, nx={cfg.nx}, "
                  f"n_max={cfg.n_max}, {ds.attrs['workers']} workers: "
                  f"{time.perf_counter() - t0:.1f} s -> {nc}")  # fmt: skip
        t0 = time.perf_counter()
        png = plot_chart(ds, out / f"chart_{tag}.png")
        print(f"{tag}: plot {time.perf_counter() - t0:.1f} s -> {png}")
        rows = boundaries.agreement(ds)
        text = boundaries.render(rows)
        if args.exact and mech in (1, 2):  # (M3's limit pieces are too slow in rationals)
            text += "\n\n" + exact_check(ds, args.exact, args.workers)
            text += "\n" + verify_unexplained(ds, rows, args.workers)
        (out / f"agreement_{tag}.txt").write_text(text + "\n")
        print(text + "\n")
    print(f"total {time.perf_counter() - total:.1f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
