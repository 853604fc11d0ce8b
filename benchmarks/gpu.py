"""GPU benchmark and CPU-equality check in one run (``benchmarks/gpu.sh`` calls this).

Times the Fig. 4B, Fig. 2 and dense workloads of ``../shared/bench/README.md`` (Euler f64 and
f32, the exact engine f64) on the default JAX backend and prints one table (runs, leg-steps,
first-call wall including compilation, warm wall, warm leg-steps/s). Then runs a reduced grid
of each workload on the default backend and, in a child process with ``JAX_PLATFORMS=cpu``, on
the CPU, and counts the runs whose per-run results (phase, cycles, undefined, chatter) differ:
f64 should give none; f32 differences are reported with their largest phase difference.

Needs legjax's dependencies except matplotlib and tqdm (``import legjax`` loads xarray and
h5netcdf): it checks for them first and stops in one line naming what is missing.

Usage::

    bash benchmarks/gpu.sh                     # on the GPU machine, about 3 minutes
    JAX_PLATFORMS=cpu python benchmarks/gpu.py --scale 0.01 --check-scale 0.01   # CPU smoke
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
REQUIRED = ("numpy", "jax", "xarray", "h5netcdf", "h5py", "tomli_w", "scipy")
FIELDS = ("phase", "cycles", "undefined", "chatter")
# name -> (config, --set overrides, (n_vbar, n_alpha, n_ic) at scale 1); shared/bench/README.md
WORKLOADS = {
    "fig4b": ("configs/fig4b.toml", ['sweep.ic.start=["retraction"]'], (50, 1, 200)),
    "fig2": ("configs/fig2.toml", [], (50, 1, 100)),
    "dense": ("configs/fig4b.toml", ['sweep.ic.start=["retraction"]'], (256, 256, 64)),
}
VARIANTS = (("euler", "float64"), ("euler", "float32"), ("exact", "float64"))


def _grid_sets(name: str, scale: float) -> list[str]:
    """``--set`` lines for workload ``name`` with every axis scaled by ``scale**(1/3)``."""
    nv, na, ni = WORKLOADS[name][2]
    f = scale ** (1 / 3)
    nv, na, ni = (max(1, round(n * f)) for n in (nv, na, ni))
    sets = [f"sweep.vbar={{start = 0.1, stop = 1.0, num = {nv}}}", f"sweep.ic.num={ni}"]
    if name == "dense":  # alpha1 = -2 (m + 1) / 256, m = 0..255, thinned to na values
        step = 256 / na
        sets.append(f"sweep.alpha={[-2 * (int(m * step) + 1) / 256 for m in range(na)]}")
    return sets


def _config(name: str, method: str, dtype: str, scale: float):
    from legjax import config

    path, sets, _ = WORKLOADS[name]
    extra = [f'integrate.method="{method}"', f'integrate.dtype="{dtype}"']
    return config.load(ROOT / path, [*sets, *_grid_sets(name, scale), *extra])


def results(cfg) -> dict[str, np.ndarray]:
    """Per-run result fields of ``cfg`` as numpy arrays, without building a cube (the
    sweep's own engine dispatch, ``legjax.sweep.run_results``)."""
    from legjax.sweep import run_results

    return run_results(cfg)[0]


def _leg_steps(cfg) -> float:
    legs = 2 if cfg.network is None else len(cfg.network.legs)
    return float(cfg.n_runs) * legs * (cfg.n_transient + cfg.n_window)


def time_one(name: str, method: str, dtype: str, scale: float) -> dict:
    """First call (with compilation) and a warm second call of one workload variant."""
    import jax

    cfg = _config(name, method, dtype, scale)
    walls = []
    for _ in range(2):
        t0 = time.perf_counter()
        jax.block_until_ready(results(cfg))
        walls.append(time.perf_counter() - t0)
    n = _leg_steps(cfg)
    return dict(workload=name, method=method, dtype=dtype, runs=cfg.n_runs, leg_steps=n,
                first_s=walls[0], warm_s=walls[1], rate=n / walls[1])  # fmt: skip


def table(rows: list[dict]) -> str:
    head = (
        "| workload | method | dtype | runs | leg-steps | first call (s) | warm (s) | leg-steps/s |"
    )
    out = [head, "|---|---|---|---|---|---|---|---|"]
    for r in rows:
        out.append(
            f"| {r['workload']} | {r['method']} | {r['dtype']} | {r['runs']:,} | "
            f"{r['leg_steps']:.2e} | {r['first_s']:.2f} | {r['warm_s']:.2f} | {r['rate']:.2e} |"
        )
    return "\n".join(out)


def _save_check(scale: float, out: Path) -> None:
    """Results of every checked variant at ``scale``, into one .npz (run in each backend)."""
    arrays = {}
    for name in WORKLOADS:
        for method, dtype in VARIANTS:
            if method == "exact" and name == "fig2":
                continue  # the exact engine is for pairs
            res = results(_config(name, method, dtype, scale))
            arrays |= {f"{name}/{method}/{dtype}/{f}": np.asarray(res[f]) for f in FIELDS}
    np.savez(out, **arrays)


def compare(a: dict, b: dict) -> list[str]:
    """One line per checked variant: runs whose results differ between the two backends."""
    lines = []
    for key in sorted({k.rsplit("/", 1)[0] for k in a}):
        pa, pb = a[f"{key}/phase"], b[f"{key}/phase"]
        same = np.ones(pa.shape[0], bool)
        for f in FIELDS:
            x, y = a[f"{key}/{f}"].reshape(len(same), -1), b[f"{key}/{f}"].reshape(len(same), -1)
            eq = (x == y) | (np.isnan(x) & np.isnan(y)) if x.dtype.kind == "f" else x == y
            same &= eq.all(1)
        d = np.abs(np.where(np.isnan(pa), 0, pa) - np.where(np.isnan(pb), 0, pb))
        lines.append(f"{key}: {int((~same).sum())} of {len(same)} runs differ "
                     f"(max |phase difference| {np.max(d, initial=0):.3g})")  # fmt: skip
    return lines


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--scale", type=float, default=1.0, help="grid fraction of the timed runs")
    ap.add_argument("--check-scale", type=float, default=0.002, help="grid fraction checked")
    ap.add_argument("--json", type=Path, help="also write the rows as JSON")
    ap.add_argument("--save-check", type=Path, help=argparse.SUPPRESS)  # the CPU child
    args = ap.parse_args(argv)
    if args.save_check:
        _save_check(args.check_scale, args.save_check)
        return 0
    missing = [m for m in REQUIRED if importlib.util.find_spec(m) is None]
    if missing:
        print(f"gpu.py: missing packages legjax needs: {', '.join(missing)}", file=sys.stderr)
        return 2
    import jax

    print(f"backend {jax.default_backend()}, devices {jax.devices()}")
    rows = [time_one(n, m, d, args.scale) for n in WORKLOADS for m, d in VARIANTS
            if not (m == "exact" and n == "fig2")]  # fmt: skip
    print(table(rows))
    with tempfile.TemporaryDirectory() as tmp:
        here, cpu = Path(tmp) / "here.npz", Path(tmp) / "cpu.npz"
        _save_check(args.check_scale, here)
        env = {**os.environ, "JAX_PLATFORMS": "cpu"}
        cmd = [sys.executable, __file__, "--save-check", str(cpu),
               "--check-scale", str(args.check_scale)]  # fmt: skip
        subprocess.run(cmd, check=True, env=env)
        print(f"check at grid fraction {args.check_scale}, {jax.default_backend()} vs cpu:")
        print("\n".join(compare(dict(np.load(here)), dict(np.load(cpu)))))
    if args.json:
        args.json.write_text(json.dumps(rows, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
