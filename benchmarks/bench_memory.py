"""Peak resident memory of `legjax sweep` against grid size (issue 12; run by hand, not in CI).

Each case is a real `python -m legjax sweep` child with `run.max_memory = 1GiB` (so chunks of
`config.AUTO_CHUNK_MAX` = 16,384 runs); its peak RSS is the child's own ``ru_maxrss`` from
``os.wait4``. The largest case is stopped with SIGINT once ``--chunks`` chunk files exist (it
would take days on two cores): what it measures is that neither the grid's inputs nor its
results are ever held whole, so memory does not grow with the grid. A pair sweep, vbar in
[0.5, 1], 1,000 steps per run (window 10, no transient).

    python benchmarks/bench_memory.py            # 1e4, 1e6, 1e8 runs
    python benchmarks/bench_memory.py --runs 1e6 --chunk-size 466033   # chunks of 1 GiB
"""

from __future__ import annotations

import argparse
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
CONFIG = """
[sweep]
vbar = { start = 0.5, stop = 1.0, num = NV }
alpha = [-0.6]
ic = { num = NI, start = ["retraction", "protraction"] }
[integrate]
transient = 0.0
window = 10.0
[run]
max_memory = "1GiB"
"""
# runs -> (vbar num, ic num); 2 starts each
GRIDS = {10**4: (50, 100), 10**6: (500, 1000), 10**8: (10000, 5000)}


def measure(runs: int, chunks: int, folder: Path, chunk_size: str = "auto") -> dict:
    """Run one sweep child; stop it with SIGINT after ``chunks`` chunk files if the grid
    has more than ``10 * chunks`` chunks. Returns peak RSS (MiB), wall (s) and how it ended."""
    nv, ni = GRIDS[runs]
    cfg = folder / f"mem{runs}.toml"
    text = CONFIG.replace("NV", str(nv)).replace("NI", str(ni))
    cfg.write_text(
        text + f"chunk_size = {chunk_size if chunk_size.isdigit() else repr(chunk_size)}\n"
    )
    out = folder / f"mem{runs}.nc"
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    cmd = [sys.executable, "-m", "legjax", "sweep", str(cfg), "-o", str(out), "-q"]
    dry = subprocess.run([*cmd, "--dry-run"], env=env, capture_output=True, text=True)
    t0 = time.perf_counter()
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    parts = out.with_name(out.name + ".parts")
    stop = runs > 10**7  # only the largest case (over 1000 chunks) is stopped
    while stop and proc.poll() is None:
        if len(list(parts.glob("chunk-*.npz"))) >= chunks:
            proc.send_signal(signal.SIGINT)
            break
        time.sleep(0.05)
    _, status, usage = os.wait4(proc.pid, 0)
    wall = time.perf_counter() - t0
    done = len(list(parts.glob("chunk-*.npz")))
    rc = os.waitstatus_to_exitcode(status)
    how = f"stopped after {done} chunks (exit {rc})" if stop else f"complete (exit {rc})"
    estimate = [line for line in dry.stdout.splitlines() if line.startswith("memory")]
    return {"runs": runs, "rss_mib": usage.ru_maxrss / 1024, "wall_s": wall, "how": how,
            "estimate": estimate[0] if estimate else dry.stdout.strip()}  # fmt: skip


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", nargs="+", type=float, default=[1e4, 1e6, 1e8])
    ap.add_argument("--chunks", type=int, default=3, help="chunks before the big case stops")
    ap.add_argument("--chunk-size", default="auto",
                    help='run.chunk_size (default "auto": 16,384 runs at 1 GiB)')  # fmt: skip
    args = ap.parse_args()
    print("| runs | grid (start x alpha x vbar x ic) | peak RSS [MiB] | wall [s] | run | "
          "dry-run estimate |")  # fmt: skip
    print("|---|---|---|---|---|---|")
    with tempfile.TemporaryDirectory(prefix="legjax-mem-") as d:
        for runs in args.runs:
            r = measure(int(runs), args.chunks, Path(d), args.chunk_size)
            nv, ni = GRIDS[int(runs)]
            print(f"| {r['runs']:.0e} | 2 x 1 x {nv} x {ni} | {r['rss_mib']:.0f} | "
                  f"{r['wall_s']:.1f} | {r['how']} | {r['estimate']} |", flush=True)  # fmt: skip


if __name__ == "__main__":
    main()
