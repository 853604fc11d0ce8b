"""By-hand benchmark of the exact engine's periodic-orbit shortcut (``exact.run_chunks``'s
``max_period``, ``docs/exact.md``) on the dense M1 sweep, against the event loop without it
and against the hand-vectorised C Euler reference (``shared/bench/ref.c``, workload c), all in
this one script, on the same grid. Not run in CI.

Dense sweep: 256 vbar in [0.1, 1] x 256 alpha1 = -2 (m + 1) / 256 x 64 ICs equally spaced in
[IPEP, IAEP], retraction start, transient 50 + window 100 (``ref.c``'s workload c, whose
Euler protocol has the same 15,000 steps of 0.01). Each legjax row is one timed call over the
whole grid after a compiling call on its first chunk; the C row is one run of ``ref c -t N``
with N the usable cores, built with ``shared/bench/README.md``'s line. The shortcut's results
are compared with the event loop's (counts exact, phases to 1e-12), and the share of runs
(and of their window cycles) that the shortcut replays is measured with
``exact.settled_batch``, per alpha too. Lane waiting: a chunk runs the event loop in a cycle
as long as any of its runs needs it; "event-loop cycles" counts those chunk cycles against the
cycles the runs themselves need.

Usage::

    python benchmarks/bench_shortcut.py            # the dense grid (minutes on 2 cores)
    python benchmarks/bench_shortcut.py --quick    # 64 x 64 x 16 runs; C on as many runs
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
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


def reference_source() -> Path | None:
    """``shared/bench/ref.c`` beside the repository (main checkout or a worktree under it)."""
    for up in ROOT.parents:
        cand = up / "shared" / "bench" / "ref.c"
        if cand.is_file():
            return cand
    return None


def c_reference(n_runs: int, threads: int) -> tuple[float, str]:
    """Wall of ``ref c`` on its first ``n_runs`` runs (seconds; NaN if it cannot be built)."""
    src, cc = reference_source(), shutil.which("gcc")
    if src is None or cc is None:
        return float("nan"), "ref.c or gcc not found"
    with tempfile.TemporaryDirectory() as tmp:
        exe = os.path.join(tmp, "ref")
        build = [cc, "-O3", "-march=native", "-ffp-contract=off", "-fopenmp", str(src), "-o",
                 exe, "-lm"]  # fmt: skip
        if subprocess.run(build, capture_output=True, check=False).returncode != 0:
            return float("nan"), "build failed"
        cmd = [exe, "c", "-t", str(threads), "-r", "1", "-n", str(n_runs)]
        out = subprocess.run(cmd, capture_output=True, text=True, check=True).stdout
    m = re.search(r"time_s=([0-9.]+)", out)
    return (float(m.group(1)) if m else float("nan")), out.strip()


def base_engine(rev: str):
    """``legjax/engine/exact.py`` as of git ``rev``, imported as a module of its own (None if
    git or the revision is missing), so that the engine before the shortcut is timed in this
    same process."""
    import importlib.util

    try:
        src = subprocess.run(["git", "-C", str(ROOT), "show", f"{rev}:legjax/engine/exact.py"],
                             capture_output=True, text=True, check=True).stdout  # fmt: skip
    except (OSError, subprocess.CalledProcessError):
        return None
    tmp = Path(tempfile.mkdtemp()) / "exact_base.py"
    tmp.write_text(src.replace('"legjax.engine.exact"', '"exact_base"'))
    spec = importlib.util.spec_from_file_location("exact_base", tmp)
    mod = importlib.util.module_from_spec(spec)
    sys.modules["exact_base"] = mod
    spec.loader.exec_module(mod)
    return mod


def timed_sweep(args, n_cycles: int, chunk: int, max_period, engine=exact) -> tuple[float, dict]:
    """One call over the whole grid after a compiling call on its first chunk
    (``max_period`` None: the engine's own default, for the base engine)."""
    import jax

    kw = {} if max_period is None else {"max_period": max_period}
    first = jax.tree_util.tree_map(lambda a: a[:chunk], args)
    engine.run_chunks(first, n_cycles, chunk_size=chunk, **kw)
    t0 = time.perf_counter()
    out = engine.run_chunks(args, n_cycles, chunk_size=chunk, **kw)
    return time.perf_counter() - t0, out


def warm_rows(args, n_cycles: int, c_wall: float, chunks=(4096, 8192, 16384)) -> list[list[str]]:
    """Rows: the shortcut (default max_period) over the whole grid twice per chunk size, in
    this process. The first call compiles, besides the first chunk's loop, every compacted
    batch size (lane compaction, up to tens of seconds); the second reuses them all, as a
    second sweep in one session, or a cluster worker's later chunks, does."""
    n = len(args[0])
    rows = []
    for chunk in chunks:
        print(f"  warm calls, chunk {chunk} ...", file=sys.stderr, flush=True)
        first, _ = timed_sweep(args, n_cycles, chunk, None)
        t0 = time.perf_counter()
        exact.run_chunks(args, n_cycles, chunk_size=chunk)
        warm = time.perf_counter() - t0
        rows.append([f"{chunk:,}", f"{first:.2f}", f"{warm:.2f}", f"{n / warm:.3g}",
                     f"{c_wall / first:.2f}x", f"{c_wall / warm:.2f}x"])  # fmt: skip
    return rows


def settled(args, n_cycles: int, chunk: int, max_period: int) -> np.ndarray:
    """``exact.settled_batch`` over the grid, chunk by chunk: (runs,) first replayed cycle."""
    import jax

    fn = jax.jit(lambda *a: exact.settled_batch(*a, n_cycles=n_cycles, max_period=max_period))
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
    grid = QUICK if args.quick else DENSE
    cfg = make_config(grid)
    threads = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else 2
    t_start = time.perf_counter()
    print(f"# Periodic-orbit shortcut benchmark{' (--quick)' if args.quick else ''}\n")
    print(common.host_note())
    run_args, shape, n_cycles = exact.pair_grid(cfg)
    n = len(run_args[0])
    auto = cfg.chunk_size
    base = base_engine(BASE_REV)
    cases = [("exact, shortcut (max_period 4)", auto, 4, exact),
             ("exact, shortcut (max_period 1, default)", auto, 1, exact),
             ("exact, no shortcut", auto, 0, exact)]  # fmt: skip
    if base is not None:
        cases += [(f"exact before ({BASE_REV})", 4096, None, base),
                  (f"exact before ({BASE_REV})", auto, None, base)]  # fmt: skip
    walls, outs = [], []
    for name, chunk, mp, engine in cases:
        print(f"  {name}, chunk {chunk} ...", file=sys.stderr, flush=True)
        w, out = timed_sweep(run_args, n_cycles, chunk, mp, engine)
        walls.append(w)
        outs.append(out)
    print(f"  C reference, {threads} threads ...", file=sys.stderr, flush=True)
    c_wall, c_line = c_reference(n, threads)
    ref = walls[3] if base is not None else walls[2]  # the engine before, chunk 4096
    rows = [
        [name, f"{chunk:,}", f"{w:.2f}", f"{n / w:.3g}", f"{ref / w:.2f}x",
         f"{c_wall / w:.2f}x"]
        for (name, chunk, _, _), w in zip(cases, walls, strict=True)
    ]  # fmt: skip
    rows.append([f"C Euler dt 0.01, {threads} threads (ref.c c)", "-", f"{c_wall:.2f}",
                 f"{n / c_wall:.3g}", f"{ref / c_wall:.2f}x", "1.00x"])  # fmt: skip
    note = (
        f"Grid {grid[0]} x {grid[1]} x {grid[2]} = {n:,} runs, {n_cycles} cycles static, lane "
        f"compaction {'on' if n >= exact.COMPACT_MIN_RUNS else 'off'} (>= 2^18 runs). "
        f"Shortcut vs no shortcut: {compare(outs[0], outs[2])}; max_period 1: "
        f"{compare(outs[1], outs[2])}"
        + (f"; no shortcut vs before: {compare(outs[2], outs[3])}" if base is not None else "")
        + f". Target: >= {TARGET_RATIO:g}x the C reference. "
        f"C: `{c_line}`"
    )
    header = ["engine", "chunk", "wall [s]", "runs/s", "vs before (chunk 4096)", "vs C Euler"]
    print(render("1. Dense M1 sweep", header, rows, note))
    header = ["chunk", "first call [s]", "second call [s]", "runs/s (second)",
              "vs C (first)", "vs C (second)"]  # fmt: skip
    note = (
        "Shortcut, default max_period, the same grid; the C wall is the one above. The "
        "first call's wall includes compiling the compacted batch sizes."
    )
    print(
        render(
            "1b. Compiled once, called twice", header, warm_rows(run_args, n_cycles, c_wall), note
        )
    )
    print("  share (settled_batch) ...", file=sys.stderr, flush=True)
    share = {}
    for mp in (4, 1):
        share[mp], note = share_rows(settled(run_args, n_cycles, auto, mp), run_args, shape, auto)
    rows = [[a[0], a[1], b[1]] for a, b in zip(share[4], share[1], strict=True)]
    header = ["quantity", "max_period 4", "max_period 1"]
    print(render("2. Runs the shortcut helps", header, rows, note))
    print(f"Total benchmark time: {time.perf_counter() - t_start:.1f} s")


if __name__ == "__main__":
    main()
