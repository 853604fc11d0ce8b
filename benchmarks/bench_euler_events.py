"""By-hand benchmark of the Euler pair engine on the Fig. 4B protocol against the C reference
(``shared/bench/ref.c``, workload a), all in this one script. Not run in CI.

Fig. 4B protocol: M1, alpha1 = -0.6, 50 vbar in [0.1, 1] x 200 ICs x 2 starts = 20,000 runs,
5,000 transient + 10,000 window steps of dt = 0.01, float64, with the phase statistics. Rows:

- the engine before this change (``BASE_REV``'s ``simulate.py`` and ``model.py``, loaded from
  git into this process): every chunk padded to ``run.chunk_size`` (20,000 runs in chunks of
  16,384 computed 32,768 lanes), x and the history word copied every step;
- the scan now (balanced chunks, ``simulate.balanced_chunk``: 2 x 10,000; updates in place),
  unroll 1 and 4;
- the event-to-event path (``legjax.engine.euler_events``);
- ``ref a -t N -r 1`` (N usable cores) once per round of repeats, best kept, built with
  ``shared/bench/README.md``'s line; its workload has the retraction starts only (10,000
  runs), so compare leg-steps/s.

Every legjax row is the best of ``--repeats`` calls after a compiling one; the rows are
interleaved repeat by repeat, so a change of the machine's load hits them alike. The event
path's results are compared with the scan's, field by field (they must be identical).

Usage::

    python benchmarks/bench_euler_events.py              # a few minutes on 2 cores
    python benchmarks/bench_euler_events.py --quick      # 10 vbar x 40 ICs, C on 1/25
"""

from __future__ import annotations

import os
import sys
import tempfile
import time
from collections.abc import Sequence
from pathlib import Path

import numpy as np

import legjax
from legjax.engine import simulate

legjax.use_cpu_devices()

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import common  # noqa: E402
from bench_euler import FULL_GRID, QUICK_GRID, make_config  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
BASE_REV = "799b5e1"  # main before this change
TARGET = 1.8e9  # issue 16 item 4: leg-steps/s in float64, and >= 1/3 of the C reference


def base_engine(rev: str):
    """``legjax/engine/simulate.py`` and ``model.py`` as of git ``rev``, imported as modules of
    their own (None if git or the revision is missing), so that the engine before this change
    runs in this same process."""
    if common.module_at(rev, "legjax/engine/model.py", "euler_base_model") is None:
        return None
    imports = {"from legjax.engine.model import": "from euler_base_model import"}
    return common.module_at(rev, "legjax/engine/simulate.py", "euler_base_simulate", imports)


def cases(cfg, args):
    """The legjax rows: name -> a call over the whole grid."""
    nt, nw, chunk = cfg.n_transient, cfg.n_window, cfg.chunk_size

    def balanced(unroll: int, events: bool):
        fn = simulate.Kernel("legjax.engine.simulate", "compiled_batch",
                             (nt, nw, 0, unroll, events))  # fmt: skip
        return lambda: simulate.map_chunks(fn, args, chunk_size=chunk)

    out = {}
    base = base_engine(BASE_REV)
    if base is not None:  # its map_chunks pads every chunk to ``chunk`` rows
        fn = base.compiled_batch(nt, nw, 0)
        out[f"scan before ({BASE_REV})"] = lambda: base.map_chunks(fn, args, chunk_size=chunk)
    out["scan now"] = balanced(1, False)
    out["scan now, unroll 4"] = balanced(4, False)
    out["event to event"] = balanced(1, True)
    return out


def main(argv: Sequence[str] | None = None) -> None:
    args = common.parse_args(argv, __doc__, quick_help="10 vbar x 40 ICs", repeats=3,
                             markdown=False)  # fmt: skip
    grid = QUICK_GRID if args.quick else FULL_GRID
    cfg = make_config(grid, mechanism=1, alpha=-0.6, dtype="float64")
    threads = common.usable_cores()
    t_start = time.perf_counter()
    print("# Euler pair engine on the Fig. 4B protocol against the C reference\n")
    print(common.host_note())
    state, params, _ = simulate.pair_grid(cfg)
    runs = state.x.shape[0]
    leg_steps = 2 * runs * (cfg.n_transient + cfg.n_window)
    calls = cases(cfg, (state, params))
    first, best, outs = {}, dict.fromkeys(calls, float("inf")), {}
    for name, call in calls.items():
        print(f"  compiling: {name} ...", file=sys.stderr, flush=True)
        t0 = time.perf_counter()
        outs[name] = call()
        first[name] = time.perf_counter() - t0
    c_rate, c_line = float("nan"), ""
    with tempfile.TemporaryDirectory() as tmp:
        exe = common.build_reference(tmp)
        for rep in range(args.repeats):
            print(f"  repeat {rep + 1} of {args.repeats} ...", file=sys.stderr, flush=True)
            for name, call in calls.items():
                t0 = time.perf_counter()
                call()
                best[name] = min(best[name], time.perf_counter() - t0)
            _, rate, line = common.run_reference(exe, "a", threads, 400 if args.quick else None)
            if not rate <= c_rate:  # the best C run (NaN-safe)
                c_rate, c_line = rate, line
    before = best[next(iter(calls))]
    rows = [
        [name, f"{best[name]:.3f}", f"{first[name]:.2f}", f"{leg_steps / best[name]:.3g}",
         f"{before / best[name]:.2f}x", f"{leg_steps / best[name] / c_rate:.2f}"]
        for name in calls
    ]  # fmt: skip
    rows.append([f"C reference ref.c a, {threads} threads", "-", "-",
                 f"{c_rate:.3g}", "-", "1.00"])  # fmt: skip
    scan, ev = outs["scan now"], outs["event to event"]
    same = all(np.array_equal(scan[f], ev[f], equal_nan=True) for f in scan)
    before_same = all(
        np.array_equal(outs[next(iter(calls))][f], scan[f], equal_nan=True) for f in scan
    )
    note = (
        f"Grid {grid[0]} vbar x {grid[1]} ICs x 2 starts = {runs:,} runs, "
        f"{cfg.n_transient + cfg.n_window:,} steps, {leg_steps:.3g} leg-steps, float64, "
        f"chunk {cfg.chunk_size:,}. Best of {args.repeats} after the first (compiling) call, "
        "rows interleaved, one C run (best kept) after each round. "
        f"Target: {TARGET:.2g} leg-steps/s and >= 1/3 of C. "
        f"Results: event path == scan now in every field: {same}; scan now == before: "
        f"{before_same}. C: `{c_line}`"
    )
    header = ["engine", "wall [s]", "first call [s]", "leg-steps/s", "vs before", "vs C"]
    print(common.render("Fig. 4B protocol (M1, alpha1 = -0.6)", header, rows, note))
    print(f"Total benchmark time: {time.perf_counter() - t_start:.1f} s")


if __name__ == "__main__":
    main()
