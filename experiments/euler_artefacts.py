"""Euler artefacts, quantified: where the paper's protocol (explicit Euler, dt = 0.01) departs
from the exact asymptotic densities of Figs. 4B and 6B/C, and how that shrinks with dt.

    python experiments/euler_artefacts.py [--ic 200] [--out results/euler_artefacts]
                                          [--png docs/img/euler_artefacts.png]

For M1 at alpha1 = -0.6 (configs/fig4b.toml: retraction starts, 50 s + 100 s) and M3 at
alpha3 = 0.5 (configs/fig6.toml: both starts, 100 s + 200 s) it computes, on the paper's
50 vbar in [0.1, 1]:

- Euler cubes at dt = 0.01 (the paper's), 0.005, 0.0025, all other settings the config's;
- the exact event-driven cube (``integrate.method = "exact"``) with the same initial
  positions and the same transient and window: it differs from Euler by the time stepping
  only, so Euler-vs-exact is the pure discretisation error;
- the theory cube (``legjax.theory.cube.run_theory``: uniform starts, t -> infinity); exact-vs-
  theory is the part that no dt removes (finite window, equally spaced starts).

and the circular W1 per vbar slice (``legjax.cube.compare.distances``). It prints a table per
(config, start) -- median and max W1 per dt, on and off the knife-edge speeds where L1's
retraction ``D / (vbar v_p dt)`` is a whole number of steps -- writes the W1 values as
``w1.nc`` and ``w1.csv`` under ``--out`` and draws W1 against vbar per dt (log y) with the
knife-edge speeds of each dt marked (``docs/img/euler_artefacts.png``, shown in
``docs/reproduction.md``). The "why" is printed and drawn too: the per-run drift of Euler
from exact at vbar = 1 and 0.98 for later and later windows (``drift``, the figure's right
panel), the two legs' mean Euler periods against T1/dt (``periods``, numpy baseline), and
W1 at vbar = 0.98, 1 for a step incommensurate with D and a finer one (``other_steps``).
About 55 s on 2 cores with the paper's 200 starts.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
DTS = (0.01, 0.005, 0.0025)
CASES = (("fig4b", "M1, alpha1 = -0.6 (Fig. 4B)"), ("fig6", "M3, alpha3 = 0.5 (Fig. 6B/C)"))
COLORS = {0.01: "tab:red", 0.005: "tab:orange", 0.0025: "tab:blue"}


def knife_edges(vbar, dt: float, D: float = 2.0, vp: float = 1.0, tol: float = 1e-6):
    """Mask of the speeds where L1's retraction D / (vbar v_p dt) is a whole number of steps
    (its protraction, D / (v_p dt) = 200 steps at dt = 0.01, always is)."""
    n = D / (np.asarray(vbar, float) * vp * dt)
    return np.abs(n - np.round(n)) < tol * n


def cubes(name: str, n_ic: int) -> dict:
    """{"theory", "exact", dt...: cube} for configs/<name>.toml with ``n_ic`` starts."""
    import legjax
    from legjax import config
    from legjax.theory.cube import run_theory

    sets = [f"sweep.ic.num={n_ic}"]
    base = config.load(ROOT / "configs" / f"{name}.toml", sets)
    out = {"theory": run_theory(base)}
    out["exact"] = legjax.run_sweep(
        config.load(ROOT / "configs" / f"{name}.toml", [*sets, 'integrate.method="exact"'])
    )
    for dt in DTS:
        out[dt] = legjax.run_sweep(
            config.load(ROOT / "configs" / f"{name}.toml", [*sets, f"integrate.dt={dt}"])
        )
    return out


def w1_table(cs: dict):
    """W1 per (reference, method, start, vbar) as an xarray DataArray."""
    import xarray as xr

    from legjax.cube import compare

    methods = [*(f"euler dt={dt:g}" for dt in DTS), "exact"]
    refs = ["exact", "theory"]
    arrs = []
    for ref in refs:
        row = []
        for key in (*DTS, "exact"):
            if key == ref:
                w = compare.distances(cs[ref], cs[ref])["w1"] * np.nan
            else:
                w = compare.distances(cs[ref], cs[key])["w1"]
            row.append(w.isel(alpha=0, drop=True))
        arrs.append(xr.concat(row, dim=xr.DataArray(methods, dims="run")))
    return xr.concat(arrs, dim=xr.DataArray(refs, dims="reference")).rename("w1")


def summary(w1, name: str) -> list[str]:
    """Median / max W1 per (reference, start, dt), all speeds and off the knife edges."""
    lines = [f"## {name}",
             "reference | start | method | median W1 | max W1 (vbar) | median off knife "
             "edges | max off knife edges (vbar) | median on knife edges"]  # fmt: skip
    v = w1["vbar"].values
    for ref in w1["reference"].values:
        for start in w1["start"].values:
            for m in w1["run"].values:
                w = w1.sel(reference=ref, start=start, run=m).values
                if np.all(np.isnan(w)):
                    continue
                dt = float(m.split("=")[1]) if m.startswith("euler") else None
                ke = knife_edges(v, dt) if dt else np.zeros(len(v), bool)
                ok = np.isfinite(w)
                off, on = ok & ~ke, ok & ke
                i, j = np.nanargmax(w), np.nanargmax(np.where(off, w, np.nan))
                cells = [ref, start, m, f"{np.nanmedian(w):.4f}", f"{w[i]:.4f} ({v[i]:.3f})",
                         f"{np.median(w[off]):.4f}", f"{w[j]:.4f} ({v[j]:.3f})",
                         f"{np.median(w[on]):.4f}" if on.any() else "-"]  # fmt: skip
                lines.append(" | ".join(cells))
    return lines


def drift(n_ic: int = 100, starts=(50.0, 100.0, 200.0)) -> dict:
    """Why: median |phi_Euler - phi_exact| per run (dt = 0.01, M1, alpha1 = -0.6, same starts)
    for 100 s windows that begin later and later, at vbar = 1 and at its neighbour 0.98. A
    difference of the two legs' Euler periods accumulates (neutral stability: nothing pulls the
    phase back); a fixed O(dt) bias does not grow."""
    import legjax
    from legjax import config
    from legjax.cube import reduce

    out = {}
    for t in starts:
        sets = ["sweep.vbar=[0.98, 1.0]", f"sweep.ic.num={n_ic}", f"integrate.transient={t}"]
        path = ROOT / "configs" / "fig4b.toml"
        eu = legjax.run_sweep(config.load(path, sets))
        ex = legjax.run_sweep(config.load(path, [*sets, 'integrate.method="exact"']))
        d = reduce.circ_distance(eu["phase"].values, ex["phase"].values)
        out[t] = np.nanmedian(np.abs(d.reshape(2, -1)), axis=1)
    return out


def periods(dt: float = 0.01, vbars=(0.9, 0.98, 1.0), n_ic: int = 100) -> list[str]:
    """Mean Euler periods (steps) of L1 and L2 over 400 s after a 50 s transient (M1,
    alpha1 = -0.6, retraction starts; ``legjax.engine.reference``, the numpy baseline) against the
    exact T1 / dt."""
    from legjax.engine import reference

    lines = [f"Euler periods at dt = {dt:g} (steps; M1, alpha1 = -0.6, {n_ic} starts)",
             "vbar | exact T1/dt | L1 (sender) | L2 (mean over runs) | L2 - L1 median"]  # fmt: skip
    nt, nw = round(50 / dt), round(400 / dt)
    for v in vbars:
        inp = reference.pair_inputs(v, -0.6, 1, np.linspace(-1, 1, n_ic), False, dt=dt)
        on = reference.run(**inp, n_transient=nt, n_window=nw, record_onsets=400)["onsets"]

        def mean_period(rows):
            res = []
            for r in rows:
                r = r[r >= nt]
                res.append((r[-1] - r[0]) / (len(r) - 1) if len(r) > 2 else np.nan)
            return np.array(res)

        p1, p2 = mean_period(on[:, 0]), mean_period(on[:, 1])
        lines.append(f"{v:g} | {(2 + 2 / v) / dt:.2f} | {np.nanmean(p1):.3f} | "
                     f"{np.nanmean(p2):.3f} | {np.nanmedian(p2 - p1):+.3f}")  # fmt: skip
    return lines


def other_steps(n_ic: int = 100) -> list[str]:
    """W1 of Euler against exact at vbar = 0.98 and 1 for a step incommensurate with D
    (dt = 50/5376 ~ 0.0093: 215.04 steps per half-cycle at vbar = 1, still a whole number of
    steps in the transient and the window) and for a finer one (dt = 0.00125)."""
    import legjax
    from legjax import config
    from legjax.cube import compare

    lines = ["W1 Euler vs exact at vbar = 0.98 | 1 for other steps"]
    for name, _ in CASES:
        path = ROOT / "configs" / f"{name}.toml"
        sets = ["sweep.vbar=[0.98, 1.0]", f"sweep.ic.num={n_ic}"]
        ex = legjax.run_sweep(config.load(path, [*sets, 'integrate.method="exact"']))
        for dt in (50 / 5376, 0.00125):
            eu = legjax.run_sweep(config.load(path, [*sets, f"integrate.dt={dt!r}"]))
            d = compare.distances(ex, eu)["w1"].isel(alpha=0)
            for start in d["start"].values:
                w = d.sel(start=start).values
                lines.append(f"{name} {start} dt = {dt:.6g}: {w[0]:.4f} | {w[1]:.4f}")
    return lines


FLOOR = 1.5e-5  # W1 = 0 (identical histograms) is drawn here on the log axis


def plot(results: dict, png: Path, drifted: dict | None = None) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    panels = [(name, title, s) for name, title in CASES for s in results[name]["start"].values]
    n = len(panels) + (drifted is not None)
    fig, axes = plt.subplots(1, n, figsize=(3.6 * n, 3.5), constrained_layout=True)
    for ax, (name, title, start) in zip(axes, panels, strict=False):
        w1 = results[name]
        v = w1["vbar"].values
        if name == "fig6":
            ax.axvspan(0.08, 0.25, color="0.85", lw=0)
            ax.text(0.1, 1.5e-1, "II/III:\nno phi*", fontsize=7, color="0.3")
        for dt in DTS:
            for ke in np.flatnonzero(knife_edges(v, dt)):
                ax.axvline(v[ke], color=COLORS[dt], lw=0.6, ls=":", alpha=0.8)
            w = w1.sel(reference="exact", start=start, run=f"euler dt={dt:g}").values
            ax.semilogy(v, np.maximum(w, FLOOR), "o-", ms=2.5, lw=1, color=COLORS[dt],
                        label=f"Euler dt = {dt:g} vs exact")  # fmt: skip
        w = w1.sel(reference="theory", start=start, run="exact").values
        ax.semilogy(v, np.maximum(w, FLOOR), "-", lw=1.2, color="0.45",
                    label="exact vs theory")  # fmt: skip
        ax.axhline(0.0075, color="k", lw=0.5, ls="--")
        ax.text(0.3, 0.0075 * 1.15, "one bin (0.0075)", fontsize=7)
        ax.set_xlabel("vbar")
        ax.set_title(f"{title}\n{start} starts", fontsize=9)
        ax.set_xlim(0.08, 1.02)
        ax.set_ylim(1e-5, 0.4)
    axes[0].set_ylabel("circular W1 per vbar slice (cycles)")
    axes[0].legend(fontsize=7, loc="upper left")
    if drifted is not None:
        ax = axes[-1]
        t = np.array(sorted(drifted))
        for k, (v, c) in enumerate(((0.98, "tab:green"), (1.0, "tab:red"))):
            ax.plot(t, [drifted[x][k] for x in t], "o-", color=c, label=f"vbar = {v:g}")
        ax.set_xlabel("start of the 100 s window (s)")
        ax.set_ylabel("median per-run |phi_Euler - phi_exact|")
        ax.set_title("why: drift at vbar = 1 (M1, dt = 0.01)\ngrows with time; 0.98: fixed bias",
                     fontsize=9)  # fmt: skip
        ax.set_ylim(0, None)
        ax.legend(fontsize=7)
    fig.suptitle("Euler (paper protocol) against the exact engine, same starts and window. "
                 "Dotted: D/(vbar v_p dt) a whole number of steps (per dt colour); "
                 f"W1 = 0 drawn at {FLOOR:g}; gray band: M3 regions II/III",
                 fontsize=9)  # fmt: skip
    png.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(png, dpi=100)
    plt.close(fig)
    return png


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--ic", type=int, default=200, help="starts per family (paper: 200)")
    ap.add_argument("--out", type=Path, default=ROOT / "results" / "euler_artefacts")
    ap.add_argument("--png", type=Path, default=ROOT / "docs" / "img" / "euler_artefacts.png")
    args = ap.parse_args(argv)
    import xarray as xr

    t0 = time.perf_counter()
    results, lines = {}, []
    for name, title in CASES:
        t1 = time.perf_counter()
        w1 = w1_table(cubes(name, args.ic))
        results[name] = w1
        lines += summary(w1, f"{name}: {title}")
        lines.append(f"({time.perf_counter() - t1:.1f} s)")
    args.out.mkdir(parents=True, exist_ok=True)
    ds = xr.Dataset({f"w1_{k}": v for k, v in results.items()})
    ds.attrs["knife_edge_rule"] = "D/(vbar v_p dt) within 1e-6 of an integer"
    ds.to_netcdf(args.out / "w1.nc")
    ds.to_dataframe().to_csv(args.out / "w1.csv")
    drifted = drift()
    lines.append("median |phi_Euler - phi_exact| (M1, dt = 0.01) by window start (s): "
                 + "; ".join(f"{t:g}: vbar 0.98 {d[0]:.4f}, vbar 1 {d[1]:.4f}"
                             for t, d in drifted.items()))  # fmt: skip
    lines += periods()
    lines += other_steps()
    png = plot(results, args.png, drifted)
    lines.append(f"wrote {png} and {args.out}/w1.nc in {time.perf_counter() - t0:.1f} s")
    text = "\n".join(lines)
    print(text)
    (args.out / "summary.txt").write_text(text + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
