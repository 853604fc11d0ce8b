"""By-hand benchmark and Fig. 2 measurement of the exact network engine
(``legjax.engine.exact_network``) against Euler. Not run in CI.

1. Speed (default): the Fig. 2 protocol (hexapod preset, reference L3, transient 100 +
   window 200) on a small grid, ``--vbar`` speeds x ``--ics`` seeded initial states, exact
   (one Python event loop per run) against the Euler engine at dt = 0.01 (JAX, after a
   compiling call). Prints wall times, runs/s and the instants (events) per run.
2. ``--fig2 OUT.jsonl``: the Fig. 2 protocol with 100 ICs at vbar 0.3 / 0.6 / 0.9 and at the
   Fig. 2 grid's speeds in [0.7, 0.95], one speed at a time (a line of JSON per speed, so a
   partial run is usable): median phase per leg and the number of clusters per leg, exact
   and Euler (dt = 0.01), plus chatter / zeno counts.

Usage::

    python benchmarks/bench_exact_network.py                      # speed, 3 vbar x 4 ICs
    python benchmarks/bench_exact_network.py --fig2 results/fig2_exact.jsonl
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

from legjax import config, sweep
from legjax.engine import exact_network, simulate

FIG2 = {"network": {"preset": "hexapod", "reference": "L3"},
        "integrate": {"transient": 100.0, "window": 200.0},
        "reduce": {"bin_width": 0.0075, "cluster_tol": 0.02, "cluster_min_size": 2}}  # fmt: skip


def cfg_for(vbar, ics, method, dt=0.01):
    d = json.loads(json.dumps(FIG2))
    d["sweep"] = {"vbar": [float(v) for v in vbar], "ic": {"num": ics, "seed": 0}}
    d["integrate"].update(method=method, dt=dt)
    return config.from_dict(d)


def speed(vbars, ics) -> None:
    ex = cfg_for(vbars, ics, "exact")
    args, _, static = exact_network.network_grid(ex)
    t0 = time.perf_counter()
    out = exact_network.run_batch(*args, static=static)
    t_ex = time.perf_counter() - t0
    eu = cfg_for(vbars, ics, "euler")
    state, params, _ = simulate.network_grid(eu)
    fn = simulate.compiled_batch(eu.n_transient, eu.n_window, eu.network.ref)
    t0 = time.perf_counter()
    np.asarray(fn(state, params).phase)
    t_first = time.perf_counter() - t0
    t0 = time.perf_counter()
    np.asarray(fn(state, params).phase)
    t_eu = time.perf_counter() - t0
    runs = len(args[2])
    print(f"{runs} runs (vbar {vbars}, {ics} ICs), Fig. 2 protocol (300 time units)")
    print(
        f"exact: {t_ex:.2f} s ({runs / t_ex:.1f} runs/s), instants per run: median "
        f"{np.median(out.events):.0f}, {t_ex / out.events.sum() * 1e6:.0f} us per instant"
    )
    print(f"euler dt=0.01: {t_eu:.3f} s after compiling (first call {t_first:.2f} s)")
    print(f"exact / euler: {t_ex / t_eu:.1f}x slower")


def summary(cube) -> dict:
    legs = [str(v) for v in cube.leg.values]
    med = cube.phase.isel(alpha=0, vbar=0).median("ic").values
    cl = cube.clusters_leg.isel(alpha=0, vbar=0).values
    return {"median": dict(zip(legs, np.round(med, 4).tolist(), strict=True)),
            "clusters": int(cube.clusters.isel(alpha=0, vbar=0)),
            "clusters_leg": dict(zip(legs, cl.tolist(), strict=True)),
            "chatter_runs": int((cube.chatter.isel(alpha=0, vbar=0) > 0).sum())}  # fmt: skip


def fig2(path: str, ics: int) -> None:
    grid = np.linspace(0.1, 1.0, 50)
    vbars = [0.3, 0.6, 0.9, *grid[(grid >= 0.7) & (grid <= 0.95)]]
    with open(path, "a") as f:
        for v in vbars:
            row = {"vbar": round(float(v), 4)}
            for method in ("euler", "exact"):
                t0 = time.perf_counter()
                row[method] = summary(sweep.run_sweep(cfg_for([v], ics, method)))
                row[method]["wall_s"] = round(time.perf_counter() - t0, 2)
            f.write(json.dumps(row) + "\n")
            f.flush()


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--vbar", type=float, nargs="+", default=[0.3, 0.6, 0.9])
    ap.add_argument("--ics", type=int, default=4)
    ap.add_argument("--fig2", metavar="OUT.jsonl", help="Fig. 2 medians and clusters")
    a = ap.parse_args(argv)
    if a.fig2:
        fig2(a.fig2, 100 if a.ics == 4 else a.ics)
    else:
        speed(a.vbar, a.ics)


if __name__ == "__main__":
    main()
