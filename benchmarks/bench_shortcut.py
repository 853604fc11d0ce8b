"""By-hand benchmark of the exact engine on the dense M1 sweep (``exact.run_chunks``: the run
queue and the periodic-orbit shortcut, ``docs/exact.md``) against the hand-vectorised C Euler
reference (``shared/bench/ref.c``, workload c), all in this one script, on the same grid. Not
run in CI.

Dense sweep: 256 vbar in [0.1, 1] x 256 alpha1 = -2 (m + 1) / 256 x 64 ICs equally spaced in
[IPEP, IAEP], retraction start, transient 50 + window 100 (``ref.c``'s workload c, whose
Euler protocol has the same 15,000 steps of 0.01). Each legjax row is a fresh process (what a
``legjax sweep`` pays): it builds the grid's inputs, then calls ``run_chunks`` on the whole grid
twice; the first call includes every compilation, the second reuses it. The C reference is run
before and after the legjax rows (``ref c -t N``, N the usable cores, built with
``shared/bench/README.md``'s line); the ratios use the mean of its two walls. Rows: this engine
(default; chunk 65,536 too; no shortcut), the engine before the run queue (git ``QUEUE_REV``,
lane compaction by batch sizes) and the engine before the shortcut (git ``BASE_REV``), each
loaded from git into its child. Every row's results are compared with the default row's
(counts exact, phases to 1e-12). Then the share of runs (and of their window cycles) that the
shortcut replays (``exact.settled_batch``), per alpha too.

Usage::

    python benchmarks/bench_shortcut.py            # the dense grid (minutes on 2 cores)
    python benchmarks/bench_shortcut.py --quick    # 64 x 64 x 16 runs; C on as many runs
"""

from __future__ import annotations

import json
import os
import sys
import tempfile
import time
from collections.abc import Sequence
from pathlib import Path

import numpy as np

import legjax
from legjax import config
from legjax.engine import exact

legjax.use_cpu_devices()

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import common  # noqa: E402
from common import render  # noqa: E402

BASE_REV = "9299454"  # the engine before the shortcut (main when it was started)
QUEUE_REV = "799b5e1"  # the engine before the run queue (lane compaction by batch sizes)

ROOT = Path(__file__).resolve().parents[1]
DENSE = (256, 256, 64)
QUICK = (64, 64, 16)
TARGET_RATIO = 10.0  # issue 16: the dense exact sweep >= 10x faster than the C Euler


def make_config(grid: tuple[int, int, int]) -> config.Config:
    """The dense M1 protocol on ``(n_vbar, n_alpha, n_ic)``; alpha as ``ref.c`` has it."""
    n_vbar, n_alpha, n_ic = grid
    alpha = [-2.0 * (m + 1) / n_alpha for m in range(n_alpha)]
    return config.from_dict(
        {
            "network": {"mechanism": 1},
            "sweep": {
                "vbar": {"start": 0.1, "stop": 1.0, "num": n_vbar},
                "alpha": alpha,
                "ic": {"num": n_ic, "start": ["retraction"]},
            },  # fmt: skip
            "integrate": {"method": "exact", "transient": 50.0, "window": 100.0},
        }
    )


def c_reference(n_runs: int, threads: int) -> tuple[float, str]:
    """Wall of ``ref c`` on its first ``n_runs`` runs (seconds; NaN if it cannot be built)."""
    with tempfile.TemporaryDirectory() as tmp:
        wall, _, line = common.run_reference(common.build_reference(tmp), "c", threads, n_runs)
    return wall, line


def base_engine(rev: str):
    """``legjax/engine/exact.py`` as of git ``rev``, imported as a module of its own (None if
    git or the revision is missing), so that the engine before the shortcut is timed in this
    same process. Its name is its program-cache key too: the old engine's programs are never
    served to this one."""
    names = {'"legjax.engine.exact"': '"exact_base"'}
    return common.module_at(rev, "legjax/engine/exact.py", "exact_base", names)


def child_main(spec: dict) -> None:
    """One row in a fresh process: build the grid's inputs (``pair_grid`` of that engine),
    then ``run_chunks`` on all of it twice (the first call compiles); saves the results to
    ``spec["out"]`` and prints the walls."""
    engine = exact if spec["rev"] is None else base_engine(spec["rev"])
    t0 = time.perf_counter()
    args, _, n_cycles = engine.pair_grid(make_config(tuple(spec["grid"])))  # its own inputs
    build = time.perf_counter() - t0
    kw = {} if spec["max_period"] is None else {"max_period": spec["max_period"]}
    walls = []
    for _ in range(2):
        t0 = time.perf_counter()
        out = engine.run_chunks(args, n_cycles, chunk_size=spec["chunk"], **kw)
        walls.append(time.perf_counter() - t0)
    np.savez(spec["out"], **{f: out[f] for f in COMPARED})
    print(json.dumps({"build": build, "first": walls[0], "second": walls[1]}))


def legjax_rows(grid, auto: int) -> list[tuple[str, int, dict, str]]:
    """``(name, chunk, walls, agreement with the first row)`` of each legjax row, each in a
    fresh process."""
    cases = [("exact (default), compiled (cold program cache)", auto, None, None),
             ("exact (default), program from the cache", auto, None, None),
             ("exact, chunk 65,536", 65536, None, None),
             ("exact, no shortcut (max_period 0)", auto, 0, None),
             (f"exact before the run queue ({QUEUE_REV})", auto, None, QUEUE_REV),
             (f"exact before the shortcut ({BASE_REV})", 4096, None, BASE_REV)]  # fmt: skip
    rows, ref = [], None
    with tempfile.TemporaryDirectory() as tmp:
        programs = os.path.join(tmp, "programs")  # the first two rows' program cache
        for i, (name, chunk, mp, rev) in enumerate(cases):
            print(f"  {name}, chunk {chunk} ...", file=sys.stderr, flush=True)
            out = os.path.join(tmp, f"{i}.npz")
            spec = {"grid": list(grid), "chunk": chunk, "max_period": mp, "rev": rev, "out": out}
            walls = common.run_child(__file__, spec, programs if i < 2 else None)
            with np.load(out) as z:
                res = {f: z[f] for f in z.files}
            os.remove(out)
            ref = res if ref is None else ref
            rows.append((name, chunk, walls, "-" if res is ref else compare(res, ref)))
    return rows


def settled(args, n_cycles: int, chunk: int, max_period: int) -> np.ndarray:
    """``exact.settled_batch`` over the grid, chunk by chunk: (runs,) first replayed cycle."""
    import jax

    fn = jax.jit(lambda *a: exact.settled_batch(*a, n_cycles=n_cycles, max_period=max_period,
                                                lanes=exact.LANES))  # fmt: skip
    n = len(args[0])
    out = []
    with jax.enable_x64(True):
        for lo in range(0, n, chunk):
            part = jax.tree_util.tree_map(lambda a, lo=lo: a[lo : lo + chunk], args)
            out.append(np.asarray(fn(*part)[1]))
    return np.concatenate(out)


def share_rows(s: np.ndarray, args, shape, chunk: int) -> tuple[list[list[str]], str]:
    """Rows: runs replayed, window cycles replayed, event-loop cycles per chunk (lanes
    waiting), per alpha."""
    k_lo, k_hi = np.asarray(args[3]), np.asarray(args[4])
    hit = s >= 0
    need = np.where(hit, s, k_hi + 1)  # cycles a run needs the event loop for
    win = np.maximum(k_hi - k_lo + 1, 0)
    win_rep = np.clip(k_hi + 1 - np.maximum(s, k_lo), 0, win)
    pad = -len(need) % chunk
    per_chunk = np.pad(need, (0, pad), mode="edge").reshape(-1, chunk)
    used = per_chunk.max(axis=1).sum() * chunk
    n_all = np.sum(k_hi + 1)
    alpha_hit = hit.reshape(shape)[0].mean(axis=(1, 2))  # (alpha,) share of runs
    rows = [
        ["runs replayed before their window ends", f"{100 * hit.mean():.2f}%"],
        ["window cycles replayed", f"{100 * np.sum(np.where(hit, win_rep, 0)) / win.sum():.2f}%"],
        ["all cycles replayed", f"{100 * (1 - need.sum() / n_all):.2f}%"],
        ["alphas with every run replayed", f"{100 * np.mean(alpha_hit == 1):.1f}%"],
        ["weakest alpha: runs replayed", f"{100 * alpha_hit[0]:.1f}%"],
        [
            f"lane waiting without compaction: event-loop cycles of chunks of {chunk} / needed",
            f"{used / need.sum():.2f}",
        ],  # fmt: skip
        ["median / max first replayed cycle", f"{np.median(s[hit]):.0f} / {s[hit].max()}"],
    ]
    note = (
        "Cycles are L1 cycles of the whole run (transient included). The last row but one is "
        "the lane waiting: a chunk's event loop runs in a cycle while any of its runs needs it."
    )
    return rows, note


COMPARED = ("phase", "cycles", "undefined", "onsets", "chatter", "prot")


def compare(on: dict, off: dict) -> str:
    counts = all(np.array_equal(on[f], off[f]) for f in ("cycles", "undefined", "onsets",
                                                          "chatter", "prot"))  # fmt: skip
    d = np.abs(np.mod(on["phase"] - off["phase"] + 0.5, 1.0) - 0.5)
    nan_same = np.array_equal(np.isnan(on["phase"]), np.isnan(off["phase"]))
    return (f"counts equal: {counts}, NaN pattern equal: {nan_same}, "
            f"max |dphi| {np.nanmax(d, initial=0):.1e}")  # fmt: skip


def main(argv: Sequence[str] | None = None) -> None:
    args = common.parse_args(argv, __doc__, quick_help="64 x 64 x 16 grid", repeats=1,
                             markdown=False)  # fmt: skip
    if args.child:
        return child_main(json.loads(args.child))
    grid = QUICK if args.quick else DENSE
    cfg = make_config(grid)
    threads = common.usable_cores()
    t_start = time.perf_counter()
    print(f"# Exact engine on the dense M1 sweep{' (--quick)' if args.quick else ''}\n")
    print(common.host_note())
    n = int(np.prod(grid))
    print(f"  C reference, {threads} threads ...", file=sys.stderr, flush=True)
    c_before, c_line = c_reference(n, threads)
    rows_l = legjax_rows(grid, cfg.chunk_size)
    print("  C reference again ...", file=sys.stderr, flush=True)
    c_after, _ = c_reference(n, threads)
    c_wall = (c_before + c_after) / 2
    rows = [
        [name, f"{chunk:,}", f"{w['build']:.2f}", f"{w['first']:.2f}", f"{w['second']:.2f}",
         f"{c_wall / w['first']:.2f}x", f"{c_wall / w['second']:.2f}x", agree]
        for name, chunk, w, agree in rows_l
    ]  # fmt: skip
    rows.append([f"C Euler dt 0.01, {threads} threads (ref.c c), before / after", "-", "-",
                 f"{c_before:.2f} / {c_after:.2f}", "-", "1.00x", "1.00x", "-"])  # fmt: skip
    note = (
        f"Grid {grid[0]} x {grid[1]} x {grid[2]} = {n:,} runs. Each legjax row is a fresh "
        "process: inputs built (not in the calls), then two calls of run_chunks over the whole "
        "grid, the first with every compilation, except in the second row, whose process "
        "loads the program the first row's compiled from legjax's disk cache "
        "(legjax.engine.progcache; what every later `legjax sweep` of this grid gets). Ratios "
        "against the mean C wall "
        f"({c_wall:.2f} s). Target: first call >= {TARGET_RATIO:g}x the C reference. "
        f"C: `{c_line}`"
    )
    header = ["engine", "chunk", "inputs [s]", "first call [s]", "second call [s]",
              "vs C (first)", "vs C (second)", "results vs default"]  # fmt: skip
    print(render("1. Dense M1 sweep, fresh process per row", header, rows, note))
    print("  share (settled_batch) ...", file=sys.stderr, flush=True)
    run_args, shape, n_cycles = exact.pair_grid(cfg)
    share = {}
    for mp in (4, 1):
        share[mp], note = share_rows(settled(run_args, n_cycles, 65536, mp), run_args, shape,
                                     cfg.chunk_size)  # fmt: skip
    rows = [[a[0], a[1], b[1]] for a, b in zip(share[4], share[1], strict=True)]
    header = ["quantity", "max_period 4", "max_period 1"]
    print(render("2. Runs the shortcut helps", header, rows, note))
    print(f"Total benchmark time: {time.perf_counter() - t_start:.1f} s")


if __name__ == "__main__":
    main()
