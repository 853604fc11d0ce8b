"""``legjax`` command line: sweep, theory, plot, info, compare, figure.

Bad input (missing file, malformed TOML, an unknown key, a bad value) prints one line on
stderr and exits with status 2, never a traceback.
"""

from __future__ import annotations

import argparse
import contextlib
import re
import signal
import sys
import threading
import time
import warnings
from pathlib import Path

EXIT_BAD_INPUT = 2
EULER_RATE = 1.4e9  # leg-steps/s of the Euler engine on 2 CPU cores (docs/performance.md)


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # argparse's own usage errors: same one-line contract
        self.exit(EXIT_BAD_INPUT, f"legjax: error: {message}\n")


def _parser() -> argparse.ArgumentParser:
    p = _Parser(prog="legjax", description="Sweeps of Cruse-style leg coordination models.")
    sub = p.add_subparsers(dest="verb", required=True, parser_class=_Parser)
    sw = _config_verb(sub, "sweep", "run a config-driven sweep and write a density cube "
                      "(rerunning an interrupted sweep resumes it)",
                      "cube path (overrides output.path)")  # fmt: skip
    sw.add_argument("--overwrite", action="store_true",
                    help="recompute, even over OUT or OUT.parts/ of another config")  # fmt: skip
    sw.add_argument("--keep-chunks", action="store_true",
                    help="keep the sweep directory OUT.parts/ after writing the cube")  # fmt: skip
    sw.add_argument("--dry-run", action="store_true",
                    help="print the sweep's disk and memory estimates; write nothing")  # fmt: skip
    pl = sub.add_parser("plot", help="draw a cube (Figs. 2, 4B1) or a chart (Figs. 4A-6A)")
    pl.add_argument("cube")
    pl.add_argument("-o", "--output", help="PNG path (default: the cube's path with .png)")
    th = _config_verb(sub, "theory", "theoretical densities p(phi*) with a sweep's schema",
                      "cube path (default: output.path with -theory.nc)")  # fmt: skip
    ch = _config_verb(sub, "chart", "parameter chart over (vbar, alpha) from the exact return "
                      "maps (Figs. 4A, 5A, 6A)", "chart path (default: output.path)")  # fmt: skip
    for v in (th, ch):
        v.add_argument("--overwrite", action="store_true",
                       help="recompute, even over an OUT of another kind or config")  # fmt: skip
    r = sub.add_parser("reproduce", help="every figure panel of the paper, as PNGs")
    r.add_argument("--quick", action="store_true", help="reduced grids (minutes; run in CI)")
    r.add_argument("-o", "--output", default="results/reproduce", help="folder for the PNGs")
    r.add_argument("-q", "--quiet", action="store_true", help="no progress bar")
    i = sub.add_parser("info", help="print what a cube holds")
    i.add_argument("cube")
    c = sub.add_parser("compare", help="distances between two cubes' densities (W1, L1, ...)")
    c.add_argument("a", metavar="A.nc")
    c.add_argument("b", metavar="B.nc")
    c.add_argument("-o", "--output", help="also write a Fig. 4 B1|B2-style PNG (default: none)")
    c.add_argument("--start", help="start family of the figure (default: the first common)")
    c.add_argument("--alpha", type=float, help="alpha of the figure (default: the first common)")
    _add_figure(sub)
    return p


def _config_verb(sub, name: str, help: str, out_help: str) -> argparse.ArgumentParser:
    """A verb that reads a config: CONFIG, -o, --set KEY=VALUE, -q."""
    v = sub.add_parser(name, help=help)
    v.add_argument("config", help="TOML config (see docs/config.md)")
    v.add_argument("-o", "--output", help=out_help)
    v.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="override a config key, value read as TOML (repeatable)")  # fmt: skip
    v.add_argument("-q", "--quiet", action="store_true", help="no progress bar")
    return v


def _numbers(kind):
    """argparse type: "1" -> 1, "1,2" -> (1, 2) (a combination of mechanisms / strengths)."""

    what = {int: "an integer", float: "a number"}[kind]

    def parse(text: str):
        try:
            vals = tuple(kind(v) for v in text.split(","))
        except ValueError:
            msg = f"not {what} or a comma-separated list of them: {text!r}"
            raise argparse.ArgumentTypeError(msg) from None
        return vals[0] if len(vals) == 1 else vals

    return parse


def _add_figure(sub) -> None:
    """``legjax figure NAME ...``: one sub-command per paper figure drawn from the theory."""
    f = sub.add_parser("figure", help="draw a figure: fig3 (theory), gait (footfall plot)")
    figs = f.add_subparsers(dest="figure", required=True, metavar="NAME")
    f3 = figs.add_parser("fig3", help="Fig. 3 A-E: trajectories, Sigma, Sigma*, phi*, p(phi*)")
    f3.add_argument("--mechanism", type=_numbers(int), default=1,
                    help="1, 2, 3 or a combination such as 1,2 (default: 1)")  # fmt: skip
    f3.add_argument("--vbar", type=float, default=0.9, help="normalized speed (default: 0.9)")
    f3.add_argument("--alpha", type=_numbers(float), default=-0.5,
                    help="one strength per mechanism, e.g. -0.5,0.25 (default: -0.5)")  # fmt: skip
    f3.add_argument("--start", choices=("retraction", "protraction"), default="retraction")
    f3.add_argument("-o", "--output", help="PNG path (default: fig3_<parameters>.png)")
    # argparse < 3.13 takes "-0.5,0.25" for an option (not a negative number by its regex);
    # read anything that starts with "-digit" or "-.digit" as a value, as 3.13 does
    f3._negative_number_matcher = re.compile(r"^-\.?\d")
    g = figs.add_parser("gait", help="footfall plot of one run of a config's network")
    g.add_argument("config", help="TOML config (any preset; see docs/config.md)")
    g.add_argument("--vbar", type=float, required=True, help="normalized speed of the run")
    g.add_argument("--ic", type=int, default=0, help="initial-state index (default: 0)")
    g.add_argument("--alpha-index", type=int, default=0, help="index into sweep.alpha")
    g.add_argument("--t-start", type=float, help="first time shown (default: the transient)")
    g.add_argument("--duration", type=float, help="time shown (default: 5 uncoupled periods)")
    g.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="override a config key, value read as TOML (repeatable)")  # fmt: skip
    g.add_argument("-o", "--output", help="PNG path (default: gait_<preset>_vbar<v>_ic<i>.png)")


def _load(args, default_out=lambda p: p):
    """The validated config (warnings printed as one line each) and the output path."""
    import legjax

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        cfg = legjax.load_config(args.config, args.overrides)
    for w in caught:
        print(f"legjax: warning: {w.message}", file=sys.stderr)
    out = Path(args.output or default_out(Path(cfg.path)))
    if out.is_dir():
        raise legjax.ConfigError(f"output path {out} is a directory")
    return cfg, out


def _bar(args, total: int, unit: str, desc: str):
    """(bar, progress): a tqdm bar on stderr (None with -q) and the ``progress(done, total)``
    callback the engines call (None with -q)."""
    if args.quiet:
        return None, None
    from tqdm import tqdm

    bar = tqdm(total=total, unit=unit, desc=desc, file=sys.stderr, smoothing=0)
    return bar, lambda done, _total: bar.update(done - bar.n)


def _theory(args) -> int:
    import legjax
    from legjax.cube.store import output_lock, remove_stale_temp
    from legjax.theory.cube import run_theory

    cfg, out = _load(args, lambda p: p.with_name(p.stem + "-theory.nc"))
    with output_lock(out):
        remove_stale_temp(out)
        if _up_to_date(out, ("theory", "theory", cfg.hash()), args.overwrite):
            return 0
        n = len(cfg.starts) * len(cfg.alpha) * len(cfg.vbar)
        bar, progress = _bar(args, n, "slice", "theory")
        t0 = time.perf_counter()
        try:
            ds = run_theory(cfg, progress=progress)
        finally:
            if bar is not None:
                bar.close()
        legjax.write_cube(ds, out)
    print(f"wrote {out}: {ds.sizes['vbar'] * ds.sizes['alpha'] * ds.sizes['start']} slices "
          f"in {time.perf_counter() - t0:.1f} s")  # fmt: skip
    return 0


def _chart(args) -> int:
    from legjax.cube.io import write_cube
    from legjax.cube.store import output_lock, remove_stale_temp
    from legjax.theory import chart

    cfg = chart.load_chart_config(args.config, args.overrides)
    out = Path(args.output or cfg.path)
    if out.is_dir():
        raise chart.ConfigError(f"output path {out} is a directory")
    with output_lock(out):
        remove_stale_temp(out)
        if _up_to_date(out, ("chart", "chart", _chart_hash(cfg.toml())), args.overwrite):
            return 0
        bar, progress = _bar(args, len(cfg.vbar), "row", "chart")
        t0 = time.perf_counter()
        try:
            ds = chart.run_chart(cfg, progress=progress)
        finally:
            if bar is not None:
                bar.close()
        write_cube(ds, out)
    n = ds.sizes["vbar"] * ds.sizes["alpha"]
    print(f"wrote {out}: {n} points, {ds.sizes['region']} regions (signatures) in "
          f"{time.perf_counter() - t0:.1f} s")  # fmt: skip
    return 0


def _chart_hash(text: str) -> str:
    """sha256 of a chart config's TOML minus ``output.path`` and ``chart.workers`` (where
    and with how many processes a chart is computed do not change it)."""
    import hashlib
    import tomllib

    import tomli_w

    data = tomllib.loads(text)
    data.get("output", {}).pop("path", None)
    data.get("chart", {}).pop("workers", None)
    return hashlib.sha256(tomli_w.dumps(data).encode()).hexdigest()


def _identity(path: Path) -> tuple[str, str, str] | None:
    """``(kind, method, config hash)`` of the legjax file at ``path`` (kind "sweep",
    "theory" or "chart"), None if it is no readable legjax cube or chart."""
    import xarray as xr

    try:
        with xr.open_dataset(path, engine="h5netcdf") as ds:
            attrs = dict(ds.attrs)
    except (OSError, ValueError):
        return None
    if attrs.get("kind") == "chart":
        return ("chart", "chart", _chart_hash(str(attrs.get("config", ""))))
    if "config_hash" not in attrs:
        return None
    method = str(attrs.get("method", "?"))
    return ("theory" if method == "theory" else "sweep", method, str(attrs["config_hash"]))


def _up_to_date(out: Path, mine: tuple[str, str, str], overwrite: bool) -> bool:
    """True if ``out`` already holds this verb's result (same kind, method and config hash);
    False if there is nothing to keep (no file, or ``overwrite``); raises ``ConfigError``
    (one line naming ``--overwrite``, the file untouched) for anything else."""
    from legjax.config import ConfigError

    if overwrite or not out.exists():
        return False
    theirs = _identity(out)
    if theirs == mine:
        print(f"{out} is up to date (it holds this config's {mine[0]} ({mine[1]}), hash "
              f"{mine[2][:12]}); --overwrite recomputes it")  # fmt: skip
        return True
    if theirs is None:
        what = f"a file that is no legjax cube, not this config's {mine[0]}"
    elif theirs[:2] == mine[:2]:
        what = (f"a {mine[0]} ({mine[1]}) of another config (hash {theirs[2][:12]}, this "
                f"config {mine[2][:12]})")  # fmt: skip
    else:
        what = (f"a {theirs[0]} ({theirs[1]}, hash {theirs[2][:12]}), not this config's "
                f"{mine[0]} ({mine[1]}, hash {mine[2][:12]})")  # fmt: skip
    raise ConfigError(f"{out} holds {what}; use --overwrite to replace it, or another -o")


def _reproduce(args) -> int:
    from legjax import reproduce

    bar, _ = _bar(args, len(reproduce.panels(args.quick)), "figure", "reproduce")
    t0 = time.perf_counter()

    def progress(done, total, name):
        if bar is not None:
            bar.set_postfix_str(name)
            bar.update(done - bar.n)

    try:
        written = reproduce.reproduce(args.output, quick=args.quick, progress=progress)
    finally:
        if bar is not None:
            bar.close()
    n = sum(len(v) for v in written.values())
    print(f"wrote {n} panels to {args.output} in {time.perf_counter() - t0:.0f} s "
          f"({'quick' if args.quick else 'full'} grids; timings.txt per figure)")  # fmt: skip
    return 0


def _sweep(args) -> int:
    from legjax.cube import reduce
    from legjax.cube.store import SweepStore, output_lock, remove_stale_temp
    from legjax.sweep import write_sweep

    cfg, out = _load(args)
    if args.dry_run:
        return _dry_run(cfg, out)
    with output_lock(out):
        remove_stale_temp(out)  # of a killed run: we hold the lock, nobody else writes them
        if _up_to_date(out, ("sweep", cfg.method, cfg.hash()), args.overwrite):
            return 0
        store = SweepStore(out, cfg, cfg.n_runs, cfg.chunk_size, overwrite=args.overwrite)
        _check_disk(cfg, out, store)
        if store.done_before:
            note = (f" (chunk size {store.chunk_size} from the sweep directory, not "
                    f"{store.resumed_from})" if store.resumed_from else "")  # fmt: skip
            print(f"resuming {store.dir}: {len(store.done_before)} of {store.n_chunks} chunks "
                  f"already done{note}", file=sys.stderr)  # fmt: skip
        runs = cfg.n_runs
        legs = 2 if cfg.network is None else len(cfg.network.legs)
        steps = cfg.n_transient + cfg.n_window
        bar, progress = _bar(args, runs, "run", "sweep")
        t0 = time.perf_counter()
        try:
            with _sigint_at_safe_points() as check:
                timed = _timed(progress, store, t0, check)
                _, counts = write_sweep(cfg, out, store, progress=timed, check=check)
        finally:
            if bar is not None:
                bar.close()
        if not args.keep_chunks:
            store.remove()
    wall = time.perf_counter() - t0
    shown = ", ".join(f"{n} {c}" for n, c in zip(reduce.STATUS, counts, strict=True) if c)
    what = "run statuses" if cfg.network is None else "(run, leg) statuses"
    rate = "" if cfg.method == "exact" else (
        f", {legs * runs * steps / wall:.3g} leg-steps/s incl. compilation")  # fmt: skip
    print(f"wrote {out}: {runs} runs x {legs} legs x {steps} steps ({what}: {shown}) "
          f"in {wall:.1f} s{rate}")  # fmt: skip
    import xarray as xr

    with xr.open_dataset(out, engine="h5netcdf") as ds:  # lazily: only clusters is read
        _report_clusters(ds)
    return 0


def _report_clusters(ds) -> None:
    if "clusters" in ds:
        many = ds["clusters"].where(ds["clusters"] > 1, drop=True)
        if many.size:
            parts = [f"vbar {float(v):.3g}: {int(n)}" for v, n in
                     zip(many["vbar"].values, many.values.max(axis=0), strict=True)]  # fmt: skip
            print("multistable slices (distinct phase clusters): " + ", ".join(parts))


@contextlib.contextmanager
def _sigint_at_safe_points():
    """Ctrl-C during a sweep stops it at the next safe point (after the chunk being computed,
    or between regions of the cube's assembly) by raising ``KeyboardInterrupt`` from the
    ``check()`` this yields; a second Ctrl-C raises at once. A ``KeyboardInterrupt`` raised
    anywhere inside XLA or h5py can be swallowed by a callback or crash the process."""
    if threading.current_thread() is not threading.main_thread():
        yield lambda: None
        return
    hit = []

    def handler(signum, frame):
        if hit:
            raise KeyboardInterrupt
        hit.append(signum)
        print("legjax: stopping after the current chunk (Ctrl-C again to stop at once)",
              file=sys.stderr)  # fmt: skip

    def check():
        if hit:
            raise KeyboardInterrupt

    old = signal.signal(signal.SIGINT, handler)
    try:
        yield check
    finally:
        signal.signal(signal.SIGINT, old)


def _timed(progress, store, t0: float, check=lambda: None):
    """``progress`` that also logs, after the first chunk computed here, how long the rest
    should take (at that chunk's rate, compilation included: an upper estimate), then calls
    ``check()`` (a safe point to stop at)."""
    import logging

    log = logging.getLogger("legjax")
    start = sum(store.bounds(k)[1] - store.bounds(k)[0] for k in store.done_before)
    said = False

    def call(done: int, total: int) -> None:
        nonlocal said
        if progress is not None:
            progress(done, total)
        if not said and done > start:
            said = True
            wall = time.perf_counter() - t0
            rest = wall / (done - start) * (total - done)
            log.info(f"first chunk: {done - start} runs in {wall:.1f} s (compilation "
                     f"included); estimated {_duration(rest)} for the other {total - done} "
                     "runs")  # fmt: skip
        check()

    return call


def _duration(seconds: float) -> str:
    if seconds < 120:
        return f"{seconds:.0f} s"
    if seconds < 7200:
        return f"{seconds / 60:.0f} min"
    return f"{seconds / 3600:.1f} h"


def _size(n: float) -> str:
    for unit in ("B", "KB", "MB", "GB", "TB"):
        if n < 1000 or unit == "TB":
            return f"{n:.0f} {unit}" if unit == "B" else f"{n:.1f} {unit}"
        n /= 1000
    return f"{n:.1f} PB"


def _free_disk(out: Path) -> int:
    """Free bytes on the file system that will hold ``out`` (its nearest existing folder)."""
    import shutil

    d = out.absolute().parent
    while not d.exists():
        d = d.parent
    return shutil.disk_usage(d).free


def _check_disk(cfg, out: Path, store) -> None:
    """Refuse (one line, with the figures) a sweep whose chunk files and cube cannot fit on
    the free disk; finished chunks of a resumed sweep are already paid for."""
    from legjax.config import ConfigError
    from legjax.sweep import estimate

    est = estimate(cfg)
    left = 1 - len(store.done_before) / max(store.n_chunks, 1)
    need, free = est.cube + int(est.chunks * left), _free_disk(out)
    if need > free:
        raise ConfigError(
            f"{out} needs {_size(need)} of disk (cube {_size(est.cube)} + chunk files "
            f"{_size(est.chunks * left)}) but {_size(free)} is free there; reduce the grid "
            "or write elsewhere (-o)"
        )


def _dry_run(cfg, out: Path) -> int:
    """``legjax sweep --dry-run``: the plan, disk and memory estimates; nothing written."""
    from legjax.sweep import estimate

    est = estimate(cfg)
    free = _free_disk(out)
    need = est.cube + est.chunks
    fits = "fits" if need <= free else "does NOT fit: the sweep would be refused"
    print(f"{out}: {est.runs:,} runs ({' x '.join(map(str, cfg.grid_shape))}) in "
          f"{est.n_chunks:,} chunks of {est.chunk_size:,}")  # fmt: skip
    print(f"disk: cube {_size(est.cube)} + chunk files {_size(est.chunks)} (removed once the "
          f"cube is written) = {_size(need)}; free {_size(free)}: {fits}")  # fmt: skip
    print(f"memory: peak about {_size(est.memory)} (run.max_memory "
          f"{cfg.max_memory / 2**20:.0f} MiB sizes the chunks)")  # fmt: skip
    if cfg.method == "euler":
        legs = 2 if cfg.network is None else len(cfg.network.legs)
        work = est.runs * legs * (cfg.n_transient + cfg.n_window)
        print(f"time: {work:.3g} leg-steps, about {_duration(work / EULER_RATE)} at "
              f"{EULER_RATE:.1e} leg-steps/s (2 CPU cores, docs/performance.md; the sweep "
              "logs its own estimate after its first chunk)")  # fmt: skip
    if out.exists():
        same = _identity(out) == ("sweep", cfg.method, cfg.hash())
        print(f"output: {out} " + ("holds this sweep already: it is up to date" if same else
              "holds something else: the sweep would be refused without --overwrite"))  # fmt: skip
    print("dry run: nothing was written")
    return 0


def _plot(args) -> int:
    import legjax
    from legjax.cube.io import CubeError
    from legjax.plot import plot_cube

    ds = legjax.open_cube(args.cube)
    if ds.attrs.get("kind") == "chart":
        from legjax.plot.chart import plot_chart

        out = plot_chart(ds, args.output or Path(args.cube).with_suffix(".png"))
        print(f"wrote {out}")
        return 0
    if "density" not in ds:
        raise CubeError(f"{args.cube} holds no density variable: not a legjax cube or chart")
    out = plot_cube(ds, args.output or Path(args.cube).with_suffix(".png"))
    print(f"wrote {out}")
    return 0


def _info(args) -> int:
    import legjax
    from legjax.cube import reduce

    ds = legjax.open_cube(args.cube)
    print(f"{args.cube}")
    print("dims: " + ", ".join(f"{d}={n}" for d, n in ds.sizes.items()))
    for name in ("start", "alpha", "vbar", "leg"):
        if name in ds.coords:
            v = ds[name].values
            print(f"  {name}: {len(v)} values" + (f", {v[0]} .. {v[-1]}" if len(v) else ""))
    print("variables: " + ", ".join(f"{k}{tuple(ds[k].dims)}" for k in ds.data_vars))
    if "status" in ds:
        st = ds["status"].values
        print("status: " + ", ".join(f"{n} {int((st == k).sum())}"
                                     for k, n in enumerate(reduce.STATUS)))  # fmt: skip
    for k, v in ds.attrs.items():
        if k not in ("config", "network_toml"):
            print(f"  {k}: {v}")
    if "config" in ds.attrs:
        print("config:\n" + "\n".join("  " + line for line in ds.attrs["config"].splitlines()))
    return 0


def _compare(args) -> int:
    import legjax
    from legjax.cube import compare
    from legjax.plot.compare import plot_side_by_side

    a, b = legjax.open_cube(args.a), legjax.open_cube(args.b)
    print(compare.table(compare.distances(a, b)))
    if args.output:
        out = plot_side_by_side(a, b, args.output, start=args.start, alpha=args.alpha)
        print(f"wrote {out}")
    return 0


def _figure(args) -> int:
    from legjax.plot import figures

    if args.figure == "gait":
        return _gait(args)

    def tag(v):
        return "+".join(f"{x:g}" for x in (v if isinstance(v, tuple) else (v,)))

    name = f"fig3_M{tag(args.mechanism)}_vbar{args.vbar:g}_alpha{tag(args.alpha)}_{args.start}"
    try:  # theory rejects bad parameters with ValueError: bad input, not a crash
        out = figures.fig3(args.mechanism, args.vbar, args.alpha, args.start,
                           out=args.output or f"{name}.png")  # fmt: skip
    except ValueError as e:
        print(f"legjax: error: {e}", file=sys.stderr)
        return EXIT_BAD_INPUT
    print(f"wrote {out}")
    return 0


def _gait(args) -> int:
    import legjax
    from legjax.plot import gait

    cfg = legjax.load_config(args.config, args.overrides)
    out = args.output or f"gait_{cfg.preset}_vbar{args.vbar:g}_ic{args.ic}.png"
    try:  # out-of-range ic, alpha index, times: bad input, not a crash
        data = gait.gait_data(cfg, args.vbar, ic=args.ic, alpha_index=args.alpha_index,
                              t_start=args.t_start, duration=args.duration)  # fmt: skip
    except ValueError as e:
        print(f"legjax: error: {e}", file=sys.stderr)
        return EXIT_BAD_INPUT
    path = gait.plot_gait(data, out)
    shown = ", ".join(f"{leg} {m:.3f}" for leg, m in zip(data.legs, data.measured, strict=True))
    print(f"wrote {path}: duty factor 1/(vbar+1) = {data.duty_factor:.3f}; measured {shown}")
    return 0


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    try:
        from legjax.config import ConfigError
        from legjax.cube.io import CubeError

        verbs = {"sweep": _sweep, "plot": _plot, "info": _info, "compare": _compare,
                 "theory": _theory, "figure": _figure, "chart": _chart,
                 "reproduce": _reproduce}  # fmt: skip
        return verbs[args.verb](args)
    except (ConfigError, CubeError, FileNotFoundError, IsADirectoryError, PermissionError) as e:
        print(f"legjax: error: {e}", file=sys.stderr)
    except KeyboardInterrupt:
        kept = " (finished chunks are kept in OUT.parts/: rerun the same command to resume)"
        print(f"legjax: interrupted; no cube was written{kept if args.verb == 'sweep' else ''}",
              file=sys.stderr)  # fmt: skip
        return 130
    return EXIT_BAD_INPUT


if __name__ == "__main__":
    sys.exit(main())
