"""The scaffolding the benchmark scripts share, so that each script states only its workload:
argument parsing, timed calls, measurements in a fresh child process (peak memory), host
notes and markdown tables, and the report a script prints (and optionally writes).

A script imports this module after ``legjax`` (jax itself is only imported inside functions
here, so a script's own ``legjax.engine.backend.use_cpu_devices`` call still takes effect)::

    sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
    import common

Code of another git revision, to time it in the same process as this checkout's:
``module_at(rev, path, name)`` (one source file, imported as a module of its own) and
``package_at(rev, name)`` (the whole package, its imports renamed).

Child processes: ``run_child(script, spec)`` runs ``script --child JSON`` and returns the JSON
dict its last stdout line holds; the script's ``child_main(spec)`` prints it, usually via
``child_measure``.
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

import legjax

# Compile times are part of what the benchmarks measure ("first call"), so compiled programs
# are not loaded from legjax's disk cache (legjax.engine.progcache) here or in the children;
# a child that measures the cache is given a directory of its own (run_child's
# ``program_cache``, passed on as LEGJAX_BENCH_PROGRAM_CACHE).
os.environ["LEGJAX_PROGRAM_CACHE"] = os.environ.get("LEGJAX_BENCH_PROGRAM_CACHE", "off")

# ---------------------------------------------------------------------------------------------
# arguments


def parse_args(
    argv: Sequence[str] | None,
    doc: str,
    *,
    quick_help: str,
    repeats: int,
    repeats_help: str | None = None,
    markdown: bool = True,
) -> argparse.Namespace:
    """``--quick``, ``--repeats`` (>= 1), ``--markdown PATH`` and the hidden ``--child JSON``
    (a fresh-process measurement, ``run_child``); the description is ``doc``'s first
    paragraph. Bad values exit 2 with argparse's one-line message."""
    ap = argparse.ArgumentParser(description=doc.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help=quick_help)
    ap.add_argument("--repeats", type=int, default=repeats,
                    help=repeats_help or f"timed repeats, best kept ({repeats})")  # fmt: skip
    if markdown:
        ap.add_argument("--markdown", type=Path, metavar="PATH", help="also write tables here")
    ap.add_argument("--child", metavar="JSON", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.repeats < 1:
        ap.error("--repeats must be >= 1")
    return args


# ---------------------------------------------------------------------------------------------
# timed calls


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


def measure(case, repeats: int, *, warmup: bool) -> Timing:
    """Best wall time of ``repeats`` calls of ``case`` (a callable, or an object with a
    ``call``). With ``warmup`` (JAX) the first call, which compiles (the jitted function is
    cached in ``simulate._CACHE``), is extra and not among them."""
    call = getattr(case, "call", case)
    first, out = timed(call)
    walls = [] if warmup else [first]
    while len(walls) < repeats:
        walls.append(timed(call)[0])
    return Timing(min(walls), first, out)


# ---------------------------------------------------------------------------------------------
# code of another revision

ROOT = Path(__file__).resolve().parents[1]


def module_at(rev: str, path: str, name: str, replace: dict[str, str] | None = None):
    """The file ``path`` (relative to the repository) as of git ``rev``, each key of
    ``replace`` replaced by its value (its imports of this checkout's modules, names it
    registers under), imported as the module ``name``; None if git or the revision is
    missing."""
    import importlib.util
    import tempfile

    try:
        src = subprocess.run(["git", "-C", str(ROOT), "show", f"{rev}:{path}"],
                             capture_output=True, text=True, check=True).stdout  # fmt: skip
    except (OSError, subprocess.CalledProcessError):
        return None
    for old, new in (replace or {}).items():
        src = src.replace(old, new)
    file = Path(tempfile.mkdtemp(prefix="legjax-rev-")) / f"{name}.py"
    file.write_text(src)
    spec = importlib.util.spec_from_file_location(name, file)
    mod = importlib.util.module_from_spec(spec)
    sys.modules[name] = mod
    spec.loader.exec_module(mod)
    return mod


def package_at(rev: str, name: str) -> str:
    """The ``legjax`` package as of git ``rev``, importable beside this one as ``name``
    (``git archive`` into a temporary directory, every ``import legjax`` / ``from legjax``
    renamed); returns the directory put on ``sys.path``, which lives as long as the process."""
    import re
    import tempfile

    tmp = tempfile.mkdtemp(prefix="legjax-rev-")
    tar = subprocess.run(["git", "-C", str(ROOT), "archive", rev, "legjax"],
                         capture_output=True, check=True).stdout  # fmt: skip
    subprocess.run(["tar", "-x", "-C", tmp], input=tar, check=True)
    pkg = Path(tmp) / name
    (Path(tmp) / "legjax").rename(pkg)
    for file in pkg.rglob("*.py"):
        src = re.sub(r"\b(from|import) legjax\b", rf"\1 {name}", file.read_text())
        file.write_text(src)
    sys.path.insert(0, tmp)
    return tmp


# ---------------------------------------------------------------------------------------------
# child processes and memory


def run_child(script: str, spec: dict, program_cache: str | None = None) -> dict:
    """Run ``script --child JSON(spec)`` in a fresh process (``program_cache``: a directory
    for its compiled programs, else none); the JSON of its last stdout line."""
    cmd = [sys.executable, str(Path(script).resolve()), "--child", json.dumps(spec)]
    env = {k: v for k, v in os.environ.items() if k != "LEGJAX_BENCH_PROGRAM_CACHE"}
    if program_cache is not None:
        env["LEGJAX_BENCH_PROGRAM_CACHE"] = program_cache
    proc = subprocess.run(cmd, capture_output=True, text=True, check=False, env=env)
    if proc.returncode != 0:
        raise RuntimeError(f"child {cmd} failed ({proc.returncode}):\n{proc.stderr}")
    return json.loads(proc.stdout.strip().splitlines()[-1])


# ---------------------------------------------------------------------------------------------
# the hand-vectorised C reference (shared/bench/ref.c)


def reference_source() -> Path | None:
    """``shared/bench/ref.c`` beside the repository (main checkout or a worktree under it)."""
    for up in Path(__file__).resolve().parents[1].parents:
        cand = up / "shared" / "bench" / "ref.c"
        if cand.is_file():
            return cand
    return None


def build_reference(tmp: str) -> str | None:
    """``ref.c`` compiled into ``tmp`` with ``shared/bench/README.md``'s line; None if that
    is impossible (no source, no gcc, the build fails)."""
    import shutil

    src, cc = reference_source(), shutil.which("gcc")
    if src is None or cc is None:
        return None
    exe = os.path.join(tmp, "ref")
    build = [cc, "-O3", "-march=native", "-ffp-contract=off", "-fopenmp", str(src), "-o", exe,
             "-lm"]  # fmt: skip
    return exe if subprocess.run(build, capture_output=True, check=False).returncode == 0 else None


def run_reference(exe: str | None, workload: str, threads: int, n_runs: int | None = None
                  ) -> tuple[float, float, str]:  # fmt: skip
    """One run of ``ref WORKLOAD``: ``(time_s, leg_steps_per_s, its output line)``; NaNs
    and a reason without a built reference."""
    import re

    if exe is None:
        return float("nan"), float("nan"), "ref.c, gcc or the build missing"
    cmd = [exe, workload, "-t", str(threads), "-r", "1"]
    cmd += ["-n", str(n_runs)] if n_runs else []
    line = subprocess.run(cmd, capture_output=True, text=True, check=True).stdout.strip()
    line = line.splitlines()[-1]

    def field(name: str) -> float:
        m = re.search(rf"{name}=([0-9.e+-]+)", line)
        return float(m.group(1)) if m else float("nan")

    return field("time_s"), field("leg_steps_per_s"), line


def usable_cores() -> int:
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1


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


def rss_fields(setup: tuple[float, float | None], after: tuple[float, float | None]) -> dict:
    """The memory fields of a child's report from ``peak_rss_mib`` after setup and at the end:
    the child's own high-water mark where the OS gives one, else ru_maxrss."""
    (setup_maxrss, setup_hwm), (maxrss, hwm) = setup, after
    return {
        "setup_maxrss_mib": setup_maxrss,
        "maxrss_mib": maxrss,
        "setup_mib": setup_hwm if setup_hwm is not None else setup_maxrss,
        "peak_mib": hwm if hwm is not None else maxrss,
        "peak_source": "VmHWM" if hwm is not None else "ru_maxrss",
    }


def child_measure(call: Callable[[], dict], steps: int) -> None:
    """A child's one timed ``call`` (JAX: compile + run) after its setup, printed as JSON with
    the peak memory (``rss_fields``)."""
    setup = peak_rss_mib()
    wall, _ = timed(call)
    print(json.dumps({"steps": steps, "wall": wall, **rss_fields(setup, peak_rss_mib())}))


def memory_table(
    script: str,
    spec: Callable[[str, float], dict],
    windows: Sequence[float],
    title: str,
    note: str,
    *,
    maxrss: bool = False,
) -> str:
    """Peak memory against the number of steps: one fresh child (``run_child(script,
    spec(engine, window))``) per engine (JAX, numpy) and window; ``note`` is formatted with
    ``{source}``, the memory source the children reported. ``maxrss`` adds the inherited
    ru_maxrss column."""
    rows, source = [], "ru_maxrss"
    for engine in ("jax", "numpy"):
        for window in windows:
            print(f"  memory {engine:5s} window {window:g} ...", file=sys.stderr, flush=True)
            r = run_child(script, spec(engine, window))
            source = str(r["peak_source"])
            rows.append(
                ["JAX" if engine == "jax" else "numpy", f"{window:g}", f"{int(r['steps']):,}",
                 f"{r['setup_mib']:.0f}", f"{r['peak_mib']:.0f}",
                 f"{r['peak_mib'] - r['setup_mib']:+.0f}"]
                + ([f"{r['maxrss_mib']:.0f}"] if maxrss else []) + [fmt_s(r["wall"])]
            )  # fmt: skip
    header = ["engine", "window", "steps", "after setup [MiB]", "peak [MiB]", "run adds [MiB]"]
    header += (["ru_maxrss [MiB]"] if maxrss else []) + ["wall [s]"]
    return render(title, header, rows, note.format(source=source))


# ---------------------------------------------------------------------------------------------
# agreement, tables and host notes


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


def host_note() -> str:
    usable = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    load = " / ".join(f"{v:.2f}" for v in os.getloadavg()) if hasattr(os, "getloadavg") else "?"
    return (
        f"Note: timed on a {usable}-core machine that may be shared with other jobs (load "
        f"average 1/5/15 min at start: {load}); walls are best-of-N to damp interference, "
        "but absolute numbers can still vary between runs.\n"
    )


class Report:
    """The text a benchmark prints section by section and, with ``--markdown``, writes."""

    def __init__(self) -> None:
        self.parts: list[str] = []
        self.t0 = time.perf_counter()

    def emit(self, text: str) -> None:
        self.parts.append(text)
        print(text, flush=True)

    def total(self, suffix: str = "") -> None:
        self.emit(f"Total benchmark time: {time.perf_counter() - self.t0:.1f} s{suffix}\n")

    def write(self, path: Path | None) -> None:
        if path:
            path.parent.mkdir(parents=True, exist_ok=True)
            path.write_text("\n".join(self.parts))
            print(f"wrote {path}", flush=True)
