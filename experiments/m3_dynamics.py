"""M3 in regions II and III: is the dynamics 'apparently chaotic' (sect. 5, Fig. 6A)?

Makes, into ``-o`` (default results/m3):
- bif_vbar_a1.5.png / .nc: states, exponent, rotation number vs vbar at alpha3 = 1.5
  (regions III, II, I from left to right);
- bif_vbar_a0.5.png / .nc: the same at the paper's alpha3 = 0.5, vbar in [0.02, 0.3];
- bif_alpha3_v0.3.png / .nc: vs alpha3 at vbar = 0.3 (regions I, II, III);
- chart.png / scan.nc: largest exponent, longest period and rotation number over a
  (vbar, alpha3) grid of regions II and III, with the Fig. 6A curves;
- iterates_*.png: Sigma_r, Sigma_r^10, ^15, ^20 at the example points (the paper names none);
- summary.json: everything printed.

Prints per region: fraction of orbits (points) with a positive exponent, the periods found,
the rotation numbers, and the contraction bound (an upper bound on every orbit's exponent
from the slopes of Sigma^n, ``m3dyn.contraction_bound``) on a coarse grid.

    python experiments/m3_dynamics.py [-o results/m3] [--quick]
"""

from __future__ import annotations

import argparse
import json
import pathlib
import time

import numpy as np

from legjax import theory
from legjax.plot import m3 as m3plot
from legjax.theory import m3dyn, paper

NS = (1, 10, 15, 20, 40, 80, 160)  # iterates whose pieces are counted


def _print_summary(name, ds) -> dict:
    s = m3dyn.summary(ds)
    print(f"\n== {name} ==")
    for reg, d in s.items():
        per = d["periods"]
        longest = max(per) if per else 0
        print(
            f"  region {reg:>3}: {d['points']} points x {d['orbits'] // d['points']} ics; "
            f"exponent > 0: {d['positive']:.3f} of orbits, {d['points_positive']:.3f} of "
            f"points; max exponent {d['max_lyapunov']:.4f}; |slope| > 1 at "
            f"{d['slope_above_1']:.2f} of points"
        )
        print(
            f"               periods found: {len(per)} distinct, longest {longest}, "
            f"no period <= {ds.attrs['p_max']}: {d['aperiodic']:.3f}; chatter orbits "
            f"{d['chatter']}"
        )
        print(f"               periods (period: orbits): {_short(per)}")
        print(f"               rotation numbers (most common): {d['rotations']}")
    return s


def _short(d, k=25):
    items = list(d.items())
    txt = ", ".join(f"{a}: {b}" for a, b in items[:k])
    return txt + (f", ... ({len(items)} in all)" if len(items) > k else "")


def _chart(scan, out):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    v, a = scan.vbar.values, scan.alpha3.values
    lam = scan.lyapunov.values.max(1)
    per = scan.period.values.max(1)
    rot = scan.rotation.values.mean(1)
    fig, ax = plt.subplots(1, 3, figsize=(15, 4.5), sharey=True)
    for axis, val, title, kw in (
        (ax[0], lam, "largest exponent over ics", dict(cmap="viridis")),
        (ax[1], np.log10(np.where(per > 0, per, np.nan)), "log10 longest period", {}),
        (ax[2], rot, "rotation number (L2 onsets / L1 cycle)", dict(cmap="turbo")),
    ):
        sc = axis.scatter(v, a, c=val, s=6, marker="s", **kw)
        fig.colorbar(sc, ax=axis)
        axis.set_title(title)
        g = np.linspace(1e-3, 1, 400)
        for name, curve in paper.m3_region_boundaries(g).items():
            axis.plot(g, curve, "k", lw=0.8)
            i = 100 if name == "2 vbar" else 40
            axis.text(g[i], curve[i], f" {name}", fontsize=7, rotation=30)
        axis.set_xlabel(r"$\bar v$")
        axis.set_ylim(0, a.max())
    ax[0].set_ylabel(r"$\alpha_3$")
    fig.tight_layout()
    fig.savefig(out, dpi=130)
    plt.close(fig)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("-o", "--out", default="results/m3")
    ap.add_argument("--quick", action="store_true", help="small grids (a smoke run)")
    args = ap.parse_args(argv)
    out = pathlib.Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    q = args.quick
    t0 = time.time()
    run = dict(transient=4000, n=4000, keep=150, p_max=1000)
    report: dict = {"run": run}

    sweeps = {
        "bif_vbar_a1.5": (np.linspace(0.02, 1.0, 60 if q else 400), 1.5),
        "bif_vbar_a0.5": (np.linspace(0.02, 0.3, 40 if q else 281), 0.5),
        "bif_alpha3_v0.3": (0.3, np.linspace(0.01, 1.99, 60 if q else 397)),
    }
    for name, (v, a) in sweeps.items():
        ds = m3dyn.bifurcation(v, a, **run)
        ds.to_netcdf(out / f"{name}.nc")
        m3plot.plot_bifurcation(ds, out / f"{name}.png")
        report[name] = _print_summary(f"{name} ({time.time() - t0:.0f} s)", ds)
        report[name]["crossings"] = m3dyn.crossings(ds)

    # regions II and III over a grid (alpha3 < 2: at alpha3 = 2 the PEP reaches the AEP)
    nv = 30 if q else 100
    V, A = np.meshgrid(np.linspace(0.02, 1.0, nv), np.linspace(0.02, 1.98, nv))
    V, A = V.ravel(), A.ravel()
    keep = np.array([m3dyn.region(x, y) != "I" for x, y in zip(V, A, strict=True)])
    scan = m3dyn.bifurcation(V[keep], A[keep], x0s=[-0.9, -0.3, 0.3, 0.9], transient=3000,
                             n=2000, keep=1, p_max=1000)  # fmt: skip
    scan.to_netcdf(out / "scan.nc")
    _chart(scan, out / "chart.png")
    report["scan"] = _print_summary(f"scan of II/III ({time.time() - t0:.0f} s)", scan)

    # the contraction bound: sup over all orbits (attracting or not) of the exponent
    nb = 8 if q else 24
    V, A = np.meshgrid(np.linspace(0.03, 0.99, nb), np.linspace(0.05, 1.95, nb))
    pts = [(x, y) for x, y in zip(V.ravel(), A.ravel(), strict=True) if m3dyn.region(x, y) != "I"]
    bounds = [(x, y, *m3dyn.contraction_bound(x, y, n_max=256)) for x, y in pts]
    b = np.array([r[2] for r in bounds])
    worst = bounds[int(np.argmax(b))]
    report["bound"] = dict(points=len(b), negative=float(np.mean(b < 0)), max=float(b.max()),
                           worst=worst, n_used=sorted({r[3] for r in bounds}))  # fmt: skip
    print(
        f"\n== contraction bound on a {nb}x{nb} grid ({len(b)} points in II/III, "
        f"{time.time() - t0:.0f} s) ==\n  bound < 0 (every orbit contracts) at "
        f"{np.mean(b < 0):.3f} of points; largest bound {b.max():.4f} at vbar = {worst[0]:.3f}, "
        f"alpha3 = {worst[1]:.3f} (n = {worst[3]}); n used: {report['bound']['n_used']}"
    )

    # example iterates: the paper names no parameters for its 'apparently chaotic' sample
    # the region-III point of a coarse grid whose Sigma_r^20 has the most pieces (the most
    # fragmented iterates: what a plot like Fig. 6A's would show as 'apparently chaotic')
    ng = 12 if q else 36
    grid = [(float(x), float(y)) for x in np.linspace(0.02, 1.0, ng)
            for y in np.linspace(0.02, 1.98, ng) if m3dyn.region(x, y) == "III"]  # fmt: skip
    n20 = [len(theory.iterate(3, x, y, "retraction", 20)) for x, y in grid]
    s3 = scan.region.values == "III"
    i3 = np.flatnonzero(s3)[np.argmax(scan.period.values[s3].max(1))]
    examples = {
        "paper_alpha3": (0.1, 0.5),
        "most_pieces_III": grid[int(np.argmax(n20))],
        "longest_period_III": (float(scan.vbar[i3]), float(scan.alpha3[i3])),
    }
    report["pieces_sigma_r20_III"] = dict(max=max(n20), median=float(np.median(n20)))
    print(f"\n  pieces of Sigma_r^20 on a {ng}x{ng} grid of region III: median "
          f"{np.median(n20):.0f}, max {max(n20)}")  # fmt: skip
    report["examples"] = {}
    print("\n== example points (Sigma_r^n of Fig. 6A; no parameters given in the paper) ==")
    for name, (v, a) in examples.items():
        m3plot.plot_example_iterates(v, a, out / f"iterates_{name}.png")
        pieces = [len(theory.iterate(3, v, a, "retraction", n)) for n in NS]
        lam = m3dyn.lyapunov(v, a, 0.0, "retraction")
        rot = m3dyn.rotation_number(v, a, 0.0, "retraction")
        per = m3dyn.periodic_orbit(v, a, 0.0, "retraction")
        bnd = m3dyn.contraction_bound(v, a)
        report["examples"][name] = dict(vbar=v, alpha3=a, region=m3dyn.region(v, a),
                                        pieces=dict(zip(NS, pieces, strict=True)), lyapunov=lam,
                                        rotation=rot, period=per, bound=bnd)  # fmt: skip
        print(
            f"  {name}: vbar = {v:.4f}, alpha3 = {a:.4f} (region {m3dyn.region(v, a)}): "
            f"pieces of Sigma_r^n for n = {NS}: {pieces}; exponent {lam:.4f}, "
            f"rotation {rot:.4f}, period {per}, bound {bnd[0]:.4f} (n = {bnd[1]})"
        )
    report["seconds"] = time.time() - t0
    (out / "summary.json").write_text(json.dumps(report, indent=1, default=str))
    print(f"\nwrote {out}/ in {report['seconds']:.0f} s")


if __name__ == "__main__":
    main()
