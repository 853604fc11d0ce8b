"""By-hand benchmark of the Euler sweep engine (``legjax.engine.simulate``) against the vectorised
numpy baseline (``legjax.engine.reference``). Not run in CI.

Every ratio is taken against a baseline measured in the same process, on the same grid:

1. The Fig. 4B protocol (50 vbar x 200 ICs x 2 starts = 20,000 runs, 5,000 transient + 10,000
   window steps, M1 alpha = -0.6): JAX and numpy, float64 and float32. Wall time is the best of
   ``--repeats`` runs after compilation; JAX compile time ~= first call - best call.
2. The three mechanisms (M1 alpha = -0.6, M2 alpha = 0.25, M3 alpha = 0.5) at float64.
3. Peak RSS of a fresh child process (this script in its hidden ``--child`` mode) at two window
   lengths on the same grid, to show that memory does not grow with the number of steps.

Usage::

    python benchmarks/bench_euler.py                  # full protocol (a few minutes)
    python benchmarks/bench_euler.py --quick          # smoke test, 10 vbar x 40 ICs
    python benchmarks/bench_euler.py --markdown results/bench_euler.md
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import subprocess
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

# One XLA CPU device per core, as the legjax command has: importing legjax changes nothing,
# so ask for them before jax first computes (float64 is scoped to legjax's own calls).
import legjax
from legjax import config
from legjax.engine import reference, simulate

legjax.use_cpu_devices()

FULL_GRID = (50, 200)  # (vbar, ICs per start), the Fig. 4 caption
QUICK_GRID = (10, 40)
MECHANISMS: tuple[tuple[int, float], ...] = ((1, -0.6), (2, 0.25), (3, 0.5))
MEMORY_WINDOWS = (100.0, 400.0)
TRANSIENT = 50.0
DT = 0.01


# ---------------------------------------------------------------------------------------------
# setup and timed calls


def make_config(
    grid: tuple[int, int], *, mechanism: int, alpha: float, dtype: str, window: float = 100.0
) -> config.Config:
    """A validated pair-sweep config: ``grid = (n_vbar, n_ic)``, both starts."""
    n_vbar, n_ic = grid
    return config.from_dict(
        {
            "network": {"mechanism": mechanism},
            "sweep": {
                "vbar": {"start": 0.1, "stop": 1.0, "num": n_vbar},
                "alpha": [alpha],
                "ic": {"num": n_ic, "start": ["retraction", "protraction"]},
            },
            "integrate": {"dt": DT, "transient": TRANSIENT, "window": window, "dtype": dtype},
        }
    )


@dataclass
class Case:
    """One engine run of one config; ``call()`` integrates every run and returns the results."""

    cfg: config.Config
    runs: int
    legs: int
    call: Callable[[], dict[str, np.ndarray]]

    @property
    def leg_steps(self) -> int:
        return self.legs * self.runs * (self.cfg.n_transient + self.cfg.n_window)


def jax_case(cfg: config.Config) -> Case:
    state, params, _ = simulate.pair_grid(cfg)

    def call() -> dict[str, np.ndarray]:
        return simulate.run_chunks(
            state,
            params,
            n_transient=cfg.n_transient,
            n_window=cfg.n_window,
            chunk_size=cfg.chunk_size,
        )

    return Case(cfg, state.x.shape[0], state.x.shape[1], call)


def numpy_case(cfg: config.Config) -> Case:
    state, params, _ = simulate.pair_grid(cfg)

    def call() -> dict[str, np.ndarray]:
        return reference.run(
            state.x,
            state.prot,
            params.dxp,
            params.dxr,
            params.alpha,
            iaep=params.iaep,
            ipep=params.ipep,
            c=params.c,
            n_transient=cfg.n_transient,
            n_window=cfg.n_window,
            dtype=cfg.dtype,
        )

    return Case(cfg, state.x.shape[0], state.x.shape[1], call)


@dataclass
class Timing:
    wall: float  # best of the timed repeats (after compilation for JAX), seconds
    first: float  # first call (compile + run for JAX), seconds
    results: dict[str, np.ndarray]

    @property
    def compile(self) -> float:
        return max(self.first - self.wall, 0.0)


def timed(fn: Callable[[], dict[str, np.ndarray]]) -> tuple[float, dict[str, np.ndarray]]:
    t0 = time.perf_counter()
    out = fn()
    return time.perf_counter() - t0, out


def measure(case: Case, repeats: int, *, warmup: bool) -> Timing:
    """Best wall time of ``repeats`` calls. With ``warmup`` (JAX) the first call, which compiles
    (the jitted function is cached in ``simulate._CACHE``), is extra and not among them."""
    first, out = timed(case.call)
    walls = [] if warmup else [first]
    while len(walls) < repeats:
        walls.append(timed(case.call)[0])
    return Timing(min(walls), first, out)


def agreement(a: dict[str, np.ndarray], b: dict[str, np.ndarray]) -> str:
    """Cycles equal (fraction of run x leg entries) and the max circular phase difference."""
    same = float(np.mean(np.asarray(a["cycles"]) == np.asarray(b["cycles"])))
    pa, pb = np.asarray(a["phase"], np.float64), np.asarray(b["phase"], np.float64)
    both = np.isfinite(pa) & np.isfinite(pb)
    nan_mismatch = int(np.sum(np.isnan(pa) != np.isnan(pb)))
    d = np.abs(np.mod(pa[both] - pb[both] + 0.5, 1.0) - 0.5)
    dmax = float(d.max()) if d.size else 0.0
    text = f"cycles equal {100 * same:.2f}%, max dphi {dmax:.1e}"
    return text + (f", NaN mismatch {nan_mismatch}" if nan_mismatch else "")


# ---------------------------------------------------------------------------------------------
# tables


def render(title: str, header: Sequence[str], rows: Sequence[Sequence[str]], note: str) -> str:
    """A padded markdown table (readable as plain text too), with a title and a note."""
    cols = list(zip(header, *rows, strict=True))
    widths = [max(len(c) for c in col) for col in cols]

    def line(cells: Sequence[str]) -> str:
        return "| " + " | ".join(c.ljust(w) for c, w in zip(cells, widths, strict=True)) + " |"

    sep = "|" + "|".join("-" * (w + 2) for w in widths) + "|"
    body = [line(header), sep, *(line(r) for r in rows)]
    parts = [f"### {title}", "", *body]
    if note:
        parts += ["", note]
    return "\n".join(parts) + "\n"


def fmt_s(seconds: float) -> str:
    return f"{seconds:.3f}"


def fmt_rate(rate: float) -> str:
    return f"{rate:.3g}"


def fmt_ratio(r: float) -> str:
    return f"{r:.2f}x"


def grid_text(grid: tuple[int, int], case: Case) -> str:
    nt, nw = case.cfg.n_transient, case.cfg.n_window
    return (
        f"{grid[0]} vbar x {grid[1]} ICs x 2 starts = {case.runs:,} runs, "
        f"{nt:,} + {nw:,} = {nt + nw:,} steps, {case.leg_steps:.3g} leg-steps ({case.legs} legs)"
    )


def machine_info() -> str:
    import jax

    model = platform.processor() or platform.machine()
    try:
        for text in Path("/proc/cpuinfo").read_text().splitlines():
            if text.startswith("model name"):
                model = text.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    usable = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else "?"
    return "\n".join(
        [
            "## Machine",
            "",
            f"- cpu: {model}; os.cpu_count() = {os.cpu_count()}, usable = {usable}",
            f"- python {platform.python_version()}, numpy {np.__version__}, "
            f"jax {jax.__version__}, legjax {legjax.__version__}",
            f"- jax devices: {', '.join(str(d) for d in jax.devices())}",
            f"- XLA_FLAGS = {os.environ.get('XLA_FLAGS', '')!r}, x64 = {jax.config.jax_enable_x64}",
            "",
        ]
    )


# ---------------------------------------------------------------------------------------------
# the three sections


def bench_fig4b(grid: tuple[int, int], repeats: int) -> tuple[str, dict[str, Timing]]:
    """Section 1; returns the table and the timings keyed ``"{engine}-{dtype}"``."""
    timings: dict[str, Timing] = {}
    cases: dict[str, Case] = {}
    for dtype in ("float64", "float32"):
        cfg = make_config(grid, mechanism=1, alpha=-0.6, dtype=dtype)
        for engine, make, warmup in (("numpy", numpy_case, False), ("jax", jax_case, True)):
            print(f"  fig4b {engine:5s} {dtype} ...", file=sys.stderr, flush=True)
            key = f"{engine}-{dtype}"
            cases[key] = make(cfg)
            timings[key] = measure(cases[key], repeats, warmup=warmup)
    base = timings["numpy-float64"].wall
    table = []
    for engine, dtype in (
        ("jax", "float64"),
        ("jax", "float32"),
        ("numpy", "float64"),
        ("numpy", "float32"),
    ):
        t, case = timings[f"{engine}-{dtype}"], cases[f"{engine}-{dtype}"]
        is_jax = engine == "jax"
        table.append(
            [
                "JAX" if is_jax else "numpy",
                dtype,
                fmt_s(t.wall),
                fmt_s(t.compile) if is_jax else "-",
                fmt_rate(case.leg_steps / t.wall),
                fmt_ratio(base / t.wall),
                agreement(t.results, timings[f"numpy-{dtype}"].results) if is_jax else "(baseline)",
            ]
        )
    case = cases["numpy-float64"]
    text = render(
        "1. Fig. 4B protocol (M1, alpha = -0.6)",
        [
            "engine",
            "dtype",
            "wall [s]",
            "compile [s]",
            "leg-steps/s",
            "speedup vs numpy f64",
            "vs numpy, same dtype",
        ],
        table,
        f"Grid: {grid_text(grid, case)}. Wall: best of {repeats} after compilation. "
        "Compile ~= first call - best call. Speedup = numpy float64 wall / wall.",
    )
    return text, timings


def bench_mechanisms(grid: tuple[int, int], repeats: int, m1: dict[str, Timing]) -> str:
    table = []
    for mechanism, alpha in MECHANISMS:
        cfg = make_config(grid, mechanism=mechanism, alpha=alpha, dtype="float64")
        jcase = jax_case(cfg)
        if mechanism == 1:  # the same grid and settings as section 1: reuse its measurements
            nt, jt = m1["numpy-float64"], m1["jax-float64"]
        else:
            print(f"  mechanisms M{mechanism} ...", file=sys.stderr, flush=True)
            nt = measure(numpy_case(cfg), repeats, warmup=False)
            jt = measure(jcase, repeats, warmup=True)
        table.append(
            [
                f"M{mechanism}",
                f"{alpha:g}",
                fmt_s(nt.wall),
                fmt_s(jt.wall),
                fmt_s(jt.compile),
                fmt_rate(jcase.leg_steps / jt.wall),
                fmt_ratio(nt.wall / jt.wall),
                agreement(jt.results, nt.results),
            ]
        )
    return render(
        "2. Mechanisms, float64",
        [
            "mechanism",
            "alpha",
            "numpy [s]",
            "JAX [s]",
            "JAX compile [s]",
            "JAX leg-steps/s",
            "JAX speedup",
            "JAX vs numpy",
        ],
        table,
        f"Same grid as section 1; best of {repeats}; speedup = numpy wall / JAX wall, "
        "both measured in this process (M1 reuses the section-1 measurements).",
    )


def run_child(
    engine: str, grid: tuple[int, int], window: float, script: str | None = None
) -> dict[str, float]:
    """Run ``script`` (default: this file) in its ``--child`` mode in a fresh process and
    return the JSON its last stdout line holds (the other benchmarks reuse this)."""
    cmd = [
        sys.executable,
        str(Path(script or __file__).resolve()),
        "--child",
        engine,
        "--child-grid",
        str(grid[0]),
        str(grid[1]),
        "--child-window",
        repr(window),
    ]
    proc = subprocess.run(cmd, capture_output=True, text=True, check=False)
    if proc.returncode != 0:
        raise RuntimeError(f"child {cmd} failed ({proc.returncode}):\n{proc.stderr}")
    return json.loads(proc.stdout.strip().splitlines()[-1])


def bench_memory(grid: tuple[int, int]) -> str:
    table = []
    source = "ru_maxrss"
    for engine in ("jax", "numpy"):
        for window in MEMORY_WINDOWS:
            print(f"  memory {engine:5s} window {window:g} ...", file=sys.stderr, flush=True)
            r = run_child(engine, grid, window)
            source = str(r["peak_source"])
            table.append(
                [
                    "JAX" if engine == "jax" else "numpy",
                    f"{window:g}",
                    f"{int(r['steps']):,}",
                    f"{r['setup_mib']:.0f}",
                    f"{r['peak_mib']:.0f}",
                    f"{r['peak_mib'] - r['setup_mib']:+.0f}",
                    f"{r['maxrss_mib']:.0f}",
                    fmt_s(r["wall"]),
                ]
            )
    return render(
        "3. Peak memory vs number of steps (float64, M1)",
        [
            "engine",
            "window",
            "steps",
            "after setup [MiB]",
            "peak [MiB]",
            "run adds [MiB]",
            "ru_maxrss [MiB]",
            "wall [s]",
        ],
        table,
        f"Each row is a fresh child process (`{Path(__file__).name} --child ...`, same grid as "
        f"section 1, transient {TRANSIENT:g}) making one call (JAX: compile + run). Peak and "
        f"setup (after imports and grid construction) are the child's {source}. ru_maxrss is "
        "shown as well, but on Linux it is inherited across fork + execve, so in a child it "
        "cannot drop below the parent's peak at spawn time and does not isolate the child.",
    )


def peak_rss_mib() -> tuple[float, float | None]:
    """``(ru_maxrss, VmHWM)`` of this process in MiB; VmHWM is None where /proc is missing.

    On Linux ``ru_maxrss`` is carried across fork + execve, so a child's value is never below
    its parent's peak at the time of the spawn (here: a parent holding JAX and the section-1
    results). ``VmHWM`` belongs to the child's own address space (reset by execve), so it is the
    child's true peak; both are reported.
    """
    kib = 1024.0 if sys.platform != "darwin" else 1024.0 * 1024.0  # ru_maxrss unit
    maxrss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / kib
    try:
        for text in Path("/proc/self/status").read_text().splitlines():
            if text.startswith("VmHWM:"):
                return maxrss, float(text.split()[1]) / 1024.0
    except OSError:
        pass
    return maxrss, None


def child_main(engine: str, grid: tuple[int, int], window: float) -> None:
    """Hidden mode: one run in this (fresh) process, then print its peak RSS as JSON."""
    cfg = make_config(grid, mechanism=1, alpha=-0.6, dtype="float64", window=window)
    case = jax_case(cfg) if engine == "jax" else numpy_case(cfg)
    setup_maxrss, setup_hwm = peak_rss_mib()
    wall, _ = timed(case.call)
    maxrss, hwm = peak_rss_mib()
    out = {
        "steps": cfg.n_transient + cfg.n_window,
        "wall": wall,
        "setup_maxrss_mib": setup_maxrss,
        "maxrss_mib": maxrss,
        # the child's own high-water mark where the OS gives one, else ru_maxrss
        "setup_mib": setup_hwm if setup_hwm is not None else setup_maxrss,
        "peak_mib": hwm if hwm is not None else maxrss,
        "peak_source": "VmHWM" if hwm is not None else "ru_maxrss",
    }
    print(json.dumps(out))


# ---------------------------------------------------------------------------------------------


def parse_args(argv: Sequence[str] | None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="small grid (10 vbar x 40 ICs)")
    ap.add_argument("--repeats", type=int, default=3, help="timed repeats, best kept (3)")
    ap.add_argument("--markdown", type=Path, metavar="PATH", help="also write tables here")
    ap.add_argument("--child", choices=("jax", "numpy"), help=argparse.SUPPRESS)
    ap.add_argument("--child-grid", type=int, nargs=2, default=FULL_GRID, help=argparse.SUPPRESS)
    ap.add_argument("--child-window", type=float, default=100.0, help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.repeats < 1:
        ap.error("--repeats must be >= 1")
    return args


def main(argv: Sequence[str] | None = None) -> None:
    args = parse_args(argv)
    if args.child:
        child_main(args.child, tuple(args.child_grid), args.child_window)
        return
    grid = QUICK_GRID if args.quick else FULL_GRID
    t0 = time.perf_counter()
    parts: list[str] = []

    def emit(text: str) -> None:
        parts.append(text)
        print(text, flush=True)

    emit("# Euler engine benchmark" + (" (--quick)" if args.quick else "") + "\n")
    emit(machine_info())
    fig4b, m1 = bench_fig4b(grid, args.repeats)
    emit(fig4b)
    emit(bench_mechanisms(grid, args.repeats, m1))
    emit(bench_memory(grid))
    emit(f"Total benchmark time: {time.perf_counter() - t0:.1f} s\n")
    if args.markdown:
        args.markdown.parent.mkdir(parents=True, exist_ok=True)
        args.markdown.write_text("\n".join(parts))
        print(f"wrote {args.markdown}", flush=True)


if __name__ == "__main__":
    main()
