"""Every number of docs/beyond.md: combined one-way mechanisms on a pair (issue 17 item 3).

Prints (and writes ``-o``/beyond_numbers.json):
1. per coupling set and speed, the fixed sets of Sigma (exact rationals) and the basins and
   cycle counts (float iteration of the exact maps, ``legjax.theory.combined``);
2. the exact network engine (engine/exact_network.py) against them: L1 at IPEP starting to
   protract, L2 at 41 positions of each colour, windowed circular-mean phase vs the theory's
   phase of that start after 400 cycles;
3. the exact pair engine (engine/exact.py, which takes (a1, a2, a3) together) iterated from
   three starts: its states against Sigma's and the ratio of successive deviations from x*;
4. configs/beyond_pair_m1m2.toml (random states of both legs, exact engine): every run's phase
   lies in the set the theory allows (stable phases and the neutral continua's intervals).

5. with ``--charts DIR``: region statistics of the charts ``legjax reproduce --beyond`` wrote.

    legjax reproduce --beyond -o results/beyond     # the charts (about 12 minutes, 2 cores)
    python experiments/beyond_numbers.py --charts results/beyond   # about 4 minutes
"""

from __future__ import annotations

import argparse
import json
import pathlib

import numpy as np

from legjax.theory import combined

SETS = {"M2 0.25": {2: 0.25}, "M1 -0.6": {1: -0.6}, "M1 -0.6 + M2 0.25": {1: -0.6, 2: 0.25},
        "M1 + M2 + M3 0.5": {1: -0.6, 2: 0.25, 3: 0.5}, "M2 0.25 + M3 0.5": {2: 0.25, 3: 0.5},
        "M1 -0.6 + M3 0.5": {1: -0.6, 3: 0.5}}  # fmt: skip
SPEEDS = (0.1, 0.3, 0.5, 0.7, 0.9, 0.95)


def table() -> list[dict]:
    rows = []
    for label, cp in SETS.items():
        for v in SPEEDS:
            c = combined.cell(cp, v)
            b = combined.basin(cp, v, c)
            xs = [s.lo for s in c.sets if s.lo == s.hi]
            rows.append({"set": label, "vbar": v, **c._replace(sets=None)._asdict(),
                         **b._asdict(), "isolated_x": xs})  # fmt: skip
            del rows[-1]["sets"]
            print(label, v, {k: (round(x, 4) if isinstance(x, float) else x)
                             for k, x in rows[-1].items() if k not in ("set", "vbar")})  # fmt: skip
    return rows


CHECKS = [(0.3, {1: -0.6, 2: 0.25}), (0.5, {1: -0.6, 2: 0.25}), (0.9, {1: -0.6, 2: 0.25}),
          (0.5, {1: -0.6, 2: 0.25, 3: 0.5}), (0.9, {1: -0.6, 2: 0.25, 3: 0.5})]  # fmt: skip


def _theory_phases(cp, v, nx):
    """Each start's onset phase in cycle 400 (float iteration of the exact maps)."""
    from fractions import Fraction

    from legjax import theory

    mechs, al = combined._args(cp)
    maps = {c: theory.first_return(mechs, combined.exact(v), al, s)
            for c, s in ((False, "retraction"), (True, "protraction"))}  # fmt: skip
    tabs = {c: combined._table(m) for c, m in maps.items()}
    x = np.tile(np.linspace(-1, 1, nx), 2)
    p = np.repeat([False, True], nx)
    x0, p0 = x.copy(), p.copy()
    for _ in range(400):
        x, p, t = combined._step(tabs, x, p)
    return x0, p0, np.mod(t / float(maps[False].geometry.T1 * Fraction(1)), 1.0)


def net_check(nx: int = 41) -> list[dict]:
    """The exact network engine against the theory, start by start."""
    from legjax.engine import exact_network as en
    from legjax.network import CHANNELS

    rows = []
    for v, cp in CHECKS:
        x0, p0, want = _theory_phases(cp, v, nx)
        a = np.zeros((len(CHANNELS), 2, 2))
        for m, al in cp.items():
            a[m - 1, 0, 1] = al
        st = en.Static(ref=0, transient=400 * (2 + 2 / v), window=20 * (2 + 2 / v))
        got = np.array([en.run_one([-1.0, x], [True, bool(p)], v, a, st)["phase"][0]
                        for x, p in zip(x0, p0, strict=True)])  # fmt: skip
        ok = np.isfinite(want) & np.isfinite(got)
        d = np.abs(np.mod(got - want + 0.5, 1.0) - 0.5)[ok]
        rows.append({"vbar": v, "couplings": str(cp), "starts": int(len(x0)),
                     "compared": int(ok.sum()), "max_abs_phase_diff": float(d.max())})  # fmt: skip
        print("network engine", rows[-1])
    return rows


def pair_check(cycles: int = 30) -> list[dict]:
    """engine/exact.py (JAX, a = (a1, a2, a3) together) against Sigma, cycle by cycle."""
    import jax

    jax.config.update("jax_enable_x64", True)
    from legjax.engine import exact

    rows = []
    for v, cp in CHECKS[:3]:
        mechs, al = combined._args(cp)
        from legjax import theory

        tabs = {c: combined._table(theory.first_return(mechs, combined.exact(v), al, s))
                for c, s in ((False, "retraction"), (True, "protraction"))}  # fmt: skip
        p = exact.params(v, [cp.get(1, 0.0), cp.get(2, 0.0), cp.get(3, 0.0)])
        step = jax.jit(lambda x, pr, p=p: exact.one_cycle(x, pr, p)[:2])
        for x0 in (2 * v - 1 - 0.05, 2 * v - 1 + 0.04, -0.9):
            xe, pe, xt, pt = x0, False, np.array([x0]), np.array([False])
            dev, diff = [], 0.0
            for _ in range(cycles):
                xj, pj = step(xe, pe)
                xe, pe = float(xj), bool(pj)
                xt, pt, _t = combined._step(tabs, xt, pt)
                diff = max(diff, abs(xe - float(xt[0])))
                dev.append(xe - (2 * v - 1))
            ratio = [dev[k + 1] / dev[k] for k in range(3) if abs(dev[k]) > 1e-12]
            rows.append({"vbar": v, "x0": x0, "max_abs_x_diff": diff,
                         "first_deviation_ratios": ratio, "final_x": xe})  # fmt: skip
            print("pair engine", rows[-1])
    return rows


def config_check() -> dict:
    """configs/beyond_pair_m1m2.toml: every run's phase in the theory's set of phases."""
    from legjax import config, sweep

    cfg = config.load(pathlib.Path(__file__).parents[1] / "configs" / "beyond_pair_m1m2.toml")
    ds = sweep.run_sweep(cfg)
    out = {}
    for v in cfg.vbar:
        ph = ds["phase"].sel(vbar=v).values.ravel()
        allowed = combined.neutral_phases({1: -0.6, 2: 0.25}, float(v))
        dist = np.array([min(max(lo - f, 0, f - hi) for lo, hi in allowed) for f in ph])
        at = np.abs(ph - v / (v + 1)) <= 1e-6
        out[f"{v:g}"] = {"runs": int(len(ph)), "max_dist_to_allowed": float(np.nanmax(dist)),
                         "at_rising_edge": float(at.mean())}  # fmt: skip
        print("config", v, out[f"{v:g}"])
    return out


def closed_forms() -> dict:
    """M1 + M2 (a1 < 0 < a2) against the closed forms of docs/beyond.md on a grid: the stable
    point x* = IPEP + vbar D with multiplier -vbar both sides and phase vbar/(vbar+1); the
    retracting continuum's measure max(0, D(1-vbar) - IAEP c - a2)/D; the protracting one's
    min(1, max(0, D - IAEP c - a2)/(D vbar))."""
    err = {"x_star": 0.0, "multiplier": 0.0, "phase": 0.0, "neutral_r": 0.0, "neutral_p": 0.0}
    n = 0
    for v in np.linspace(0.05, 0.95, 10):
        for a1 in (-2.0, -1.0, -0.6, -0.1):
            for a2 in (0.05, 0.25, 0.5, 1.0, 1.5, 1.85):
                c = combined.cell({1: a1, 2: a2}, v)
                st = [s for s in c.sets if s.lo == s.hi]
                assert c.n_stable == 1 and len(st) == 1, (v, a1, a2)
                got = {"x_star": st[0].lo, "multiplier": max(abs(c.mult_left + v),
                       abs(c.mult_right + v)), "phase": c.phase, "neutral_r": c.neutral_r,
                       "neutral_p": c.neutral_p}  # fmt: skip
                want = {"x_star": -1 + 2 * v, "multiplier": 0.0, "phase": v / (v + 1),
                        "neutral_r": max(0.0, 2 * (1 - v) - 0.1 - a2) / 2,
                        "neutral_p": min(1.0, max(0.0, 1.9 - a2) / (2 * v))}  # fmt: skip
                for k in err:
                    err[k] = max(err[k], abs(got[k] - want[k]))
                n += 1
    print("closed forms, max abs error over", n, "points:", err)
    return {"points": n, **err}


def chart_summary(folder) -> dict:
    """Region statistics of the ``legjax reproduce --beyond`` charts in ``folder``."""
    import xarray as xr

    out = {}
    for name in ("beyond_a1a2_v05", "beyond_a1a2_v09"):
        ds = xr.open_dataset(pathlib.Path(folder) / f"{name}.nc")
        v = float(ds["vbar"])
        both = (ds["alpha1"] < 0) & (ds["alpha2"] > 0)
        one = ds["n_stable"] == 1
        out[name] = {"cells_a1<0<a2": int(both.sum()),
                     "one_stable_there": float(one.where(both).mean()),
                     "rate_minus_vbar_max_err": float(abs(ds["rate"] - v).where(both).max()),
                     "no_stable_on_axes": bool(((ds["n_stable"] == 0) | both).all()),
                     "basin_range": [float(ds["basin_stable"].where(both).min()),
                                     float(ds["basin_stable"].where(both).max())],
                     "cycles_state_range": [int(ds["cycles_state"].where(both).min()),
                                            int(ds["cycles_state"].where(both).max())],
                     "cycles_phase_max": int(ds["cycles_phase"].where(both).max())}  # fmt: skip
    ds = xr.open_dataset(pathlib.Path(folder) / "beyond_vbar_a3.nc")
    v, a3 = ds["vbar"], ds["alpha3"]
    # M3's region I (a3 < 2 vbar), off the boundary cells; vbar >= 0.97 contracts by >= 0.97
    # a cycle, too slowly for END_TOL within n_max = 400 cycles: left out and reported
    reg1 = (a3 > 0) & (a3 < 2 * v - 0.025) & (v < 0.97)
    mid = (a3 > 2 * v + 0.025) & (a3 < 1.25)
    one = (ds["n_stable"] == 1) & (ds["neutral_r"] == 0) & (ds["neutral_p"] == 0)
    glob = one & (ds["basin_stable"] >= 0.99)
    coexist = reg1 & one & (ds["basin_periodic"] > 0.01)
    out["beyond_vbar_a3"] = {
        "region_I_cells": int(reg1.sum()), "global_lock_there": float(glob.where(reg1).mean()),
        "one_stable_no_neutral_there": float(one.where(reg1).mean()),
        "rate_minus_vbar_max_err_region_I": float(abs(ds["rate"] - v).where(reg1).max()),
        "coexisting_periodic_cells": int(coexist.sum()),
        "coexisting_vbar_min": float(v.where(coexist).min()),
        "coexisting_periodic_basin_max": float(ds["basin_periodic"].where(coexist).max()),
        "coexisting_periods": sorted({int(k) for k in np.unique(ds["period"].where(coexist))
                                      if k == k}),
        "two_stable_cells": int((ds["n_stable"] == 2).sum()),
        "cells_2v<a3<1.25": int(mid.sum()),
        "no_stable_there": float((ds["n_stable"] == 0).where(mid).mean()),
        "periodic_basin_there_mean": float(ds["basin_periodic"].where(mid).mean()),
        "steps_above_1.3": sorted({int(k) for k in np.unique(
            ds["steps"].where((a3 > 1.3) & (ds["n_stable"] > 0)).values) if k == k}),
    }  # fmt: skip
    print(json.dumps(out, indent=1))
    return out


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("-o", "--out", default="results/beyond")
    ap.add_argument("--charts", help="also summarise the charts of `legjax reproduce --beyond`"
                    " in this folder (e.g. results/beyond)")  # fmt: skip
    args = ap.parse_args()
    out = pathlib.Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    res = {"closed_forms": closed_forms(), "table": table(), "network_engine": net_check(),
           "pair_engine": pair_check(), "config": config_check()}  # fmt: skip
    if args.charts:
        res["charts"] = chart_summary(args.charts)
    (out / "beyond_numbers.json").write_text(json.dumps(res, indent=1, default=float))


if __name__ == "__main__":
    np.set_printoptions(precision=4)
    main()
