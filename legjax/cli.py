"""``legjax`` command line: sweep, theory, plot, info, compare, figure.

Conventions (README, "Units and conventions"):

- Bad input (missing file, malformed TOML, an unknown key, a bad value) prints one line on
  stderr and exits with status 2, never a traceback. ``legjax`` with no arguments prints the
  help on stderr and exits with status 2 (no verb is a usage error); ``legjax --version``.
- Results (the "wrote ..." summary, ``info``, ``compare``'s table) go to stdout; status and
  warnings go to stderr through the ``legjax`` logger: ``-q`` keeps only warnings and errors,
  ``-v`` adds debug detail, on every verb. The progress bar is drawn only when stderr is a
  terminal (and not with ``-q``).
- Output cut short by a closed pipe (``legjax info CUBE | head -1``) ends quietly, status 141
  (128 + SIGPIPE, as a shell reports a command killed by it).
- This process gets one XLA CPU device per core (``engine.backend.use_cpu_devices``;
  ``LEGJAX_CPU_DEVICES`` overrides); importing legjax alone never changes that.
"""

from __future__ import annotations

import argparse
import contextlib
import logging
import math
import os
import re
import signal
import sys
import threading
import time
import warnings
from pathlib import Path

EXIT_BAD_INPUT = 2
EXIT_BROKEN_PIPE = 141  # 128 + SIGPIPE
log = logging.getLogger("legjax")
EULER_RATE = 1.4e9  # leg-steps/s of the Euler engine on 2 CPU cores (docs/performance.md)


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # argparse's own usage errors: same one-line contract
        self.exit(EXIT_BAD_INPUT, f"legjax: error: {message}\n")


def _verbosity(parser: argparse.ArgumentParser, default=argparse.SUPPRESS) -> None:
    """-q / -v, accepted before the verb and after it (a verb's own flags leave an earlier
    ``legjax -v VERB`` alone: SUPPRESS keeps them out of the namespace unless given)."""
    g = parser.add_argument_group("output")
    g.add_argument("-q", "--quiet", action="count", default=default,
                   help="only warnings and errors on stderr, no progress bar")  # fmt: skip
    g.add_argument("-v", "--verbose", action="count", default=default,
                   help="debug detail on stderr (repeatable)")  # fmt: skip


class _Sub(_Parser):
    """Every verb (and figure name) takes -q / -v."""

    def __init__(self, *a, **kw):
        super().__init__(*a, **kw)
        _verbosity(self)


def _parser() -> argparse.ArgumentParser:
    from legjax._version import __version__

    p = _Parser(prog="legjax", description="Sweeps of Cruse-style leg coordination models.")
    p.add_argument("--version", action="version", version=f"legjax {__version__}")
    _verbosity(p, default=0)
    sub = p.add_subparsers(dest="verb", required=True, parser_class=_Sub)
    sw = _config_verb(sub, "sweep", "run a config-driven sweep and write a density cube "
                      "(rerunning an interrupted sweep resumes it)",
                      "cube path (overrides output.path)")  # fmt: skip
    sw.add_argument("--overwrite", action="store_true",
                    help="recompute, even over OUT or OUT.parts/ of another config")  # fmt: skip
    sw.add_argument("--keep-chunks", action="store_true",
                    help="keep the sweep directory OUT.parts/ after writing the cube")  # fmt: skip
    sw.add_argument("--dry-run", action="store_true",
                    help="print the sweep's disk and memory estimates; write nothing")  # fmt: skip
    pl = sub.add_parser("plot", help="draw a cube (Figs. 2, 4B1) or a chart (Figs. 4A-6A)",
                        description="Draw a cube: one panel per alpha (columns) and start or "
                        "leg (rows) with one grey scale, or a chart (Figs. 4A-6A). The "
                        "selection options take comma-separated values.")  # fmt: skip
    pl.add_argument("cube")
    pl.add_argument("-o", "--output", help="image path, .png/.pdf/.svg/... (default: the "
                    "cube's path with .png)")  # fmt: skip
    pl.add_argument("--alpha", type=_values(float), help="alpha(s) to show, nearest grid value "
                    "(default: all, one panel each)")  # fmt: skip
    pl.add_argument("--vbar", type=_values(float), help="speed(s): draw p(phi) at up to 3 "
                    "speeds instead of the vbar-phi image (default: all)")  # fmt: skip
    pl.add_argument("--leg", type=_values(str), help="leg(s) of a network cube (default: all)")
    pl.add_argument("--start", type=_values(str), help="start family/families of a pair cube: "
                    "retraction, protraction (default: both)")  # fmt: skip
    pl._negative_number_matcher = re.compile(r"^-\.?\d")  # "--alpha -0.6,-1.5" (see fig3)
    th = _config_verb(sub, "theory", "theoretical densities p(phi*) with a sweep's schema",
                      "cube path (default: output.path with -theory.nc)")  # fmt: skip
    ch = _config_verb(sub, "chart", "parameter chart over (vbar, alpha) from the exact return "
                      "maps (Figs. 4A, 5A, 6A)", "chart path (default: output.path)")  # fmt: skip
    for v in (th, ch):
        v.add_argument("--overwrite", action="store_true",
                       help="recompute, even over an OUT of another kind or config")  # fmt: skip
    r = sub.add_parser("reproduce", help="every figure panel of the paper, as PNGs",
                       description="Every figure panel of the paper as PNGs, into "
                       "results/reproduce unless -o. The full run (the shipped configs) "
                       "takes an estimated 1.5 to 2.5 hours on 2 cores, most of it the "
                       "400 x 400 M3 chart (docs/reproduction.md); --quick about 1 minute. "
                       "An interrupted run resumes its charts where it stopped. "
                       "Ends with a table of wall times per figure.")  # fmt: skip
    r.add_argument("--quick", action="store_true", help="reduced grids: about 1 minute on 2 "
                   "cores (run in CI)")  # fmt: skip
    r.add_argument("--gallery", action="store_true", help="only the README's gallery images, "
                   "into docs/img/ unless -o (charts 100 x 100: about 3 minutes; with --quick "
                   "about 25 s)")  # fmt: skip
    r.add_argument("--beyond", action="store_true", help="instead, the panels of "
                   "docs/beyond.md: combined mechanisms on a pair, Fig. 2's and two-way "
                   "pairs' phase states (about 7 minutes; with --quick about 15 s)")  # fmt: skip
    r.add_argument("-o", "--output", help="folder for the PNGs (default: results/reproduce, "
                   "with --gallery docs/img, with --beyond results/beyond)")  # fmt: skip
    i = sub.add_parser("info", help="print what a cube holds")
    i.add_argument("cube")
    c = sub.add_parser("compare", help="distances between two cubes' densities (W1, L1, ...)")
    c.add_argument("a", metavar="A.nc")
    c.add_argument("b", metavar="B.nc")
    c.add_argument("-o", "--output", help="also write a Fig. 4 B1|B2-style PNG (default: none)")
    c.add_argument("--start", help="start family of the figure (default: the first common)")
    c.add_argument("--alpha", type=float, help="alpha of the figure (default: the first common)")
    _add_figure(sub)
    _add_states(sub)
    return p


def _add_states(sub) -> None:
    """``legjax states CONFIG --vbar V``: phase states of a network's return map."""
    st = _config_verb(sub, "states", "phase states of a network's return map at the "
                      "reference leg's onsets (legjax.theory.netmap)", "also write the states "
                      "over every --vbar and --alpha to this netCDF file")  # fmt: skip
    st.add_argument("--vbar", type=_values(float), required=True, help="speed(s), comma-separated")
    st.add_argument("--alpha", type=_values(float), help="sweep.alpha value(s) (scale factors "
                    "of a network's swept groups; default: the config's first)")  # fmt: skip
    st.add_argument("--starts", type=int, default=50, help="random starts (default 50)")
    st.add_argument("--seed", type=int, help="seed of the starts (default: sweep.ic.seed)")
    st._negative_number_matcher = re.compile(r"^-\.?\d")  # "--alpha -0.5" (as plot)


def _states(args) -> int:
    import numpy as np

    import legjax
    from legjax.theory import netmap

    cfg = _config(args)
    vbar, alpha = args.vbar, args.alpha or [float(cfg.alpha[0])]
    if not vbar or min(vbar) <= 0:
        raise legjax.ConfigError(f"--vbar must be > 0, got {args.vbar}")
    if args.starts < 1:
        raise legjax.ConfigError(f"--starts must be >= 1, got {args.starts}")
    if args.seed is not None and not 0 <= args.seed < 2**63:  # as sweep.ic.seed
        raise legjax.ConfigError(f"--seed must be an integer in [0, 2^63), got {args.seed}")
    out = _states_output(Path(args.output)) if args.output else None  # before the work
    bar, progress = _bar(args, len(vbar) * len(alpha), "slice", "states")
    try:
        ds = netmap.sweep(cfg, vbar, alpha, starts=args.starts, seed=args.seed, progress=progress)
    finally:
        if bar is not None:
            bar.close()
    for a in range(ds.sizes["alpha"]):
        for v in range(ds.sizes["vbar"]):
            d = ds.isel(alpha=a, vbar=v)
            print(f"vbar {float(d.vbar):.4g} alpha {float(d.alpha):.4g} (reference "
                  f"{ds.attrs['reference']}, {ds.attrs['starts']} starts): "
                  f"{int(d.n_attracting)} attracting, {int(d.n_stable)} stable, "
                  f"{int(d.n_half_stable)} half-stable, {int(d.n_neutral)} neutral, "
                  f"{int(d.n_unstable)} unstable; unresolved {float(d.unresolved):.2f}"
                  )  # fmt: skip
            for k in np.flatnonzero(d.classification.values != ""):
                s = d.isel(state=k)
                ph = " ".join(
                    f"{leg} {p:.4f}" for leg, p in zip(ds.leg.values, s.phase.values, strict=True)
                )
                print(f"  {str(s.classification.values):<11} basin {float(s.basin):.2f} "
                      f"period {int(s.period)} rho {float(s.rho):.4f}  {ph}")  # fmt: skip
    if out is not None:
        from legjax.cube.io import atomic_path

        with atomic_path(out) as tmp:  # a kill mid-write leaves the old file, or none
            ds.to_netcdf(tmp, engine="h5netcdf")
        print(f"wrote {out}")
    return 0


def _states_output(out: Path) -> Path:
    """``legjax states -o OUT``, checked before the (possibly long) work: not a folder, and
    if it exists, a file that an earlier ``legjax states`` wrote (replaced as before); any
    other file (a cube, a chart, the config itself) is refused in one line, untouched."""
    from legjax.config import ConfigError
    from legjax.cube import io

    if out.is_dir():
        raise ConfigError(f"output path {out} is a directory")
    if out.exists():
        try:
            with io.open_lazy(out) as ds:
                kind = ds.attrs.get("legjax_kind")
        except (OSError, ValueError):
            kind = None
        if kind != "netmap-states":
            raise ConfigError(f"{out} exists and holds no legjax states (a cube, a chart, a "
                              "config, ...): remove it or choose another -o")  # fmt: skip
    out.parent.mkdir(parents=True, exist_ok=True)
    io.temp_path(out).unlink()  # the folder takes files: else refused now, not after the work
    return out


def _config_verb(sub, name: str, help: str, out_help: str) -> argparse.ArgumentParser:
    """A verb that reads a config: CONFIG, -o, --set KEY=VALUE (and -q / -v, as every verb)."""
    v = sub.add_parser(name, help=help)
    v.add_argument("config", help="TOML config (see docs/config.md)")
    v.add_argument("-o", "--output", help=out_help)
    v.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="override a config key, value read as TOML (repeatable)")  # fmt: skip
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


def _values(kind):
    """argparse type: "0.5,1" -> [0.5, 1.0] (a selection of coordinate values): at least one
    value, numbers finite (NaN matched no coordinate and silently selected the first)."""

    def parse(text: str):
        try:
            vals = [kind(v.strip()) for v in text.split(",") if v.strip()]
        except ValueError:
            raise argparse.ArgumentTypeError(f"not a comma-separated list: {text!r}") from None
        if not vals:
            raise argparse.ArgumentTypeError(f"no value given: {text!r}")
        if kind is float and not all(math.isfinite(v) for v in vals):
            raise argparse.ArgumentTypeError(f"not finite: {text!r}")
        return vals

    return parse


def _add_figure(sub) -> None:
    """``legjax figure NAME ...``: one sub-command per paper figure drawn from the theory."""
    f = sub.add_parser("figure", help="draw a figure: fig3 (theory), gait (footfall plot)")
    figs = f.add_subparsers(dest="figure", required=True, metavar="NAME", parser_class=_Sub)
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

    cfg = _config(args)
    out = _output(Path(args.output or default_out(Path(cfg.path))), legjax.ConfigError,
                  args.config)  # fmt: skip
    return cfg, out


def _output(out: Path, error, config=None) -> Path:
    """``out``, checked: a ``.zarr`` path (a store: a folder) needs the zarr extra (one line
    if it is missing, before any work); any other path must not be a folder, nor the
    ``config`` file itself (refused even with ``--overwrite``: never the intent)."""
    from legjax.cube import zarrstore

    if config is not None and out.exists() and os.path.samefile(out, config):
        raise error(f"output path {out} is the config {config}: choose another -o")
    if zarrstore.is_zarr(out):
        zarrstore.require_zarr()
    elif out.is_dir():
        raise error(f"output path {out} is a directory")
    return out


def _config(args):
    """``legjax.load_config(args.config, args.overrides)`` with its warnings logged as one
    line each (``legjax: warning: ...``), not Python's file:line warning format."""
    import legjax

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        cfg = legjax.load_config(args.config, args.overrides)
    for w in caught:
        log.warning("%s", w.message)
    log.debug("config %s: hash %s, %d runs", args.config, cfg.hash()[:12], cfg.n_runs)
    return cfg


def _bar(args, total: int, unit: str, desc: str):
    """(bar, progress): a tqdm bar on stderr and the ``progress(done, total)`` callback the
    engines call; both None with -q. When stderr is not a terminal (a log file or a pipe
    would collect every redraw) there is no bar and ``progress`` logs one line at most every
    ``progress.EVERY_S`` seconds (``legjax.progress.throttled``)."""
    if args.quiet:
        return None, None
    if not sys.stderr.isatty():
        from legjax import progress

        return None, progress.throttled(unit, desc)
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
        legjax.write_cube(ds, out, argv=args.command_line)
    print(f"wrote {out}: {ds.sizes['vbar'] * ds.sizes['alpha'] * ds.sizes['start']} slices "
          f"in {time.perf_counter() - t0:.1f} s")  # fmt: skip
    return 0


def _chart(args) -> int:
    from legjax.cube.io import write_cube
    from legjax.cube.store import output_lock, remove_stale_temp
    from legjax.theory import chart

    cfg = chart.load_chart_config(args.config, args.overrides)
    out = _output(Path(args.output or cfg.path), chart.ConfigError, args.config)
    args.out_path = out  # for the interrupt message
    with output_lock(out):
        remove_stale_temp(out)
        if _up_to_date(out, ("chart", "chart", cfg.hash()), args.overwrite):
            return 0
        store = chart.chart_store(out, cfg, overwrite=args.overwrite)
        if store.done_before:
            log.info("resuming %s: %d of %d rows already done", store.dir,
                     len(store.done_before), store.n_chunks)  # fmt: skip
        bar, progress = _bar(args, len(cfg.vbar), "row", "chart")
        t0 = time.perf_counter()
        try:
            ds = chart.run_chart(cfg, progress=progress, store=store)
        finally:
            if bar is not None:
                bar.close()
        write_cube(ds, out, argv=args.command_line)
        store.remove()
    n = ds.sizes["vbar"] * ds.sizes["alpha"]
    print(f"wrote {out}: {n} points, {ds.sizes['region']} regions (signatures) in "
          f"{time.perf_counter() - t0:.1f} s")  # fmt: skip
    return 0


def _identity(path: Path) -> tuple[str, str, str] | None:
    """``(kind, method, config hash)`` of the legjax file at ``path`` (kind "sweep",
    "theory" or "chart"), None if it is no readable legjax cube or chart."""
    from legjax.cube import io

    try:
        with io.open_lazy(path) as ds:
            attrs = dict(ds.attrs)
    except (OSError, ValueError):
        return None
    if attrs.get("kind") == "chart":
        from legjax.theory import chart

        return ("chart", "chart", chart.config_hash(str(attrs.get("config", ""))))
    if "config_hash" not in attrs:
        return None
    method = str(attrs.get("method", "?"))
    if method == "theory" and not str(attrs.get("arithmetic", "")).startswith("guarded"):
        method = "theory (float walk)"  # tolerance-based branches: never kept as up to date
    return ("theory" if method.startswith("theory") else "sweep", method,
            str(attrs["config_hash"]))  # fmt: skip


def _up_to_date(out: Path, mine: tuple[str, str, str], overwrite: bool) -> bool:
    """True if ``out`` already holds this verb's result (same kind, method and config hash);
    False if there is nothing to keep (no file, or ``overwrite``) or ``out`` is a partial zarr
    sweep store of this config (to resume); raises ``ConfigError`` (one line naming
    ``--overwrite``, the file untouched) for anything else."""
    from legjax.config import ConfigError
    from legjax.cube import zarrstore

    if overwrite or not out.exists():
        return False
    theirs = _identity(out)
    if theirs == mine and zarrstore.is_zarr(out) and zarrstore.is_partial(out):
        return False  # a zarr sweep killed or stopped part way: resume it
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

    if args.gallery and args.beyond:
        print("legjax reproduce: --gallery and --beyond exclude each other", file=sys.stderr)
        return 2
    todo = (reproduce.gallery_panels if args.gallery else
            reproduce.beyond_panels if args.beyond else reproduce.panels)(args.quick)  # fmt: skip
    bar, _ = _bar(args, len(todo), "figure", "reproduce")
    t0 = time.perf_counter()

    def progress(done, total, name):
        if bar is not None:
            bar.set_postfix_str(name)
            bar.update(done - bar.n)

    out = args.output or (reproduce.DOCS_IMG if args.gallery else
                          "results/beyond" if args.beyond else "results/reproduce")  # fmt: skip
    args.out_path = "" if args.gallery else out  # for the interrupt message
    if Path(out).exists() and not Path(out).is_dir():  # before any work (was a traceback)
        from legjax.config import ConfigError

        raise ConfigError(f"output folder {out} is a file: choose another -o")
    try:
        if args.gallery:
            n = len(reproduce.gallery(out, quick=args.quick, progress=progress))
        else:
            written = reproduce.reproduce(out, quick=args.quick, progress=progress,
                                          beyond=args.beyond)  # fmt: skip
            n = sum(len(v) for v in written.values())
    finally:
        if bar is not None:
            bar.close()
    what = "gallery images" if args.gallery else "panels"
    if not args.gallery:
        print(reproduce.timing_table(out))
    print(f"wrote {n} {what} to {out} in {time.perf_counter() - t0:.0f} s "
          f"({'quick' if args.quick else 'full'} grids"
          f"{'' if args.gallery else '; timings.txt per figure'})")  # fmt: skip
    return 0


def _sweep(args) -> int:
    from legjax.cube import io, reduce, zarrstore
    from legjax.cube.store import SweepStore, output_lock, remove_stale_temp
    from legjax.engine import simulate
    from legjax.sweep import write_sweep

    cfg, out = _load(args)
    args.out_path = out  # for the interrupt message
    if args.dry_run:
        return _dry_run(cfg, out, overwrite=args.overwrite)
    with output_lock(out):
        remove_stale_temp(out)  # of a killed run: we hold the lock, nobody else writes them
        if _up_to_date(out, ("sweep", cfg.method, cfg.hash()), args.overwrite):
            return 0
        kind = zarrstore.ZarrSweepStore if zarrstore.is_zarr(out) else SweepStore
        # balanced: every chunk is padded to one size, so 20,000 runs in chunks of 16,384
        # would compute 32,768 lanes; 2 x 10,000 compute none in vain (an existing
        # directory keeps its own chunk size)
        chunk = simulate.balanced_chunk(cfg.n_runs, cfg.chunk_size)
        store = kind(out, cfg, cfg.n_runs, chunk, overwrite=args.overwrite)
        _check_disk(cfg, out, store)
        if store.done_before:
            note = (f" (chunk size {store.chunk_size} from the sweep directory, not "
                    f"{store.resumed_from})" if store.resumed_from else "")  # fmt: skip
            log.info("resuming %s: %d of %d chunks already done%s", store.dir,
                     len(store.done_before), store.n_chunks, note)  # fmt: skip
        runs = cfg.n_runs
        resumed = sum(hi - lo for lo, hi in map(store.bounds, store.done_before))
        legs = 2 if cfg.network is None else len(cfg.network.legs)
        steps = cfg.n_transient + cfg.n_window
        bar, progress = _bar(args, runs, "run", "sweep")
        t0 = time.perf_counter()
        try:
            with _sigint_at_safe_points() as check:
                timed = _timed(progress, store, t0, check)
                _, counts = write_sweep(
                    cfg, out, store, progress=timed, check=check, argv=args.command_line
                )
        finally:
            if bar is not None:
                bar.close()
        if not args.keep_chunks:
            store.remove()
    wall = time.perf_counter() - t0
    shown = ", ".join(f"{n} {c}" for n, c in zip(reduce.STATUS, counts, strict=True) if c)
    what = "run statuses" if cfg.network is None else "(run, leg) statuses"
    # the rate of the runs computed here: resumed chunks cost nothing (they inflated it)
    work = legs * (runs - resumed) * steps
    rate = "" if cfg.method == "exact" or runs == resumed else (
        f", {work / wall:.3g} leg-steps/s incl. compilation")  # fmt: skip
    print(f"wrote {out}: {runs} runs x {legs} legs x {steps} steps ({what}: {shown}) "
          f"in {wall:.1f} s{rate}")  # fmt: skip
    with io.open_lazy(out) as ds:  # lazily: only clusters is read
        for line in multistable(ds):
            print(line)
    return 0


def multistable(ds) -> list[str]:
    """The report of a network cube's multistable slices: one line per combination of the
    non-vbar dims of ``clusters`` (alpha, and any other) that has a slice with more than one
    phase cluster, listing ``vbar V: N`` for those slices; [] for a cube without
    ``clusters`` (pairs, theory) or without multistability.

    Example (one alpha): ``multistable slices (distinct phase clusters): vbar 0.78: 3, ...``;
    with several alphas each line names its alpha: ``... at alpha 2: vbar 0.82: 2``.
    """
    import numpy as np

    if "clusters" not in ds:
        return []
    n = ds["clusters"].transpose(..., "vbar")
    others = n.dims[:-1]
    vbar = n["vbar"].values
    lines = []
    for idx in np.ndindex(*n.shape[:-1]):
        parts = [f"vbar {float(v):.3g}: {int(k)}"
                 for v, k in zip(vbar, n.values[idx], strict=True) if k > 1]  # fmt: skip
        if not parts:
            continue
        # a dim of length 1 (the usual lone alpha) needs no label
        where = ", ".join(f"{d} {_label(ds, d, i)}" for d, i in zip(others, idx, strict=True)
                          if ds.sizes[d] > 1)  # fmt: skip
        at = f" at {where}" if where else ""
        lines.append(f"multistable slices (distinct phase clusters){at}: " + ", ".join(parts))
    return lines


def _label(ds, dim: str, i: int) -> str:
    """Position ``i`` along ``dim`` as text: its coordinate (``%g`` for numbers), else ``i``."""
    if dim not in ds.coords:
        return str(i)
    v = ds[dim].values[i]
    return f"{float(v):g}" if ds[dim].dtype.kind in "iuf" else str(v)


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
    start = sum(store.bounds(k)[1] - store.bounds(k)[0] for k in store.done_before)
    said = False

    def call(done: int, total: int) -> None:
        nonlocal said
        if progress is not None:
            progress(done, total)
        if not said and start < done < total:  # none after the last chunk: nothing left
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
    from legjax.cube.store import SweepStore
    from legjax.sweep import estimate

    est = estimate(cfg)
    left = 1 - len(store.done_before) / max(store.n_chunks, 1)
    if not isinstance(store, SweepStore):  # a zarr store: no chunk files, the cube grows
        est = est._replace(cube=int(est.cube * left), chunks=0)
    need, free = est.cube + int(est.chunks * left), _free_disk(out)
    if need > free:
        raise ConfigError(
            f"{out} needs {_size(need)} of disk (cube {_size(est.cube)} + chunk files "
            f"{_size(est.chunks * left)}) but {_size(free)} is free there; reduce the grid "
            "or write elsewhere (-o)"
        )


def _other_build(out: Path) -> bool:
    """The zarr store ``out`` was started by another legjax build (``store.check_build``
    would refuse to resume it); read only, as a dry run must."""
    from legjax.cube import zarrstore
    from legjax.cube.store import StoreError, check_build

    with zarrstore.open_zarr(out) as ds:
        try:
            check_build(ds.attrs, out)
        except StoreError:
            return True
    return False


def _dry_run(cfg, out: Path, overwrite: bool = False) -> int:
    """``legjax sweep --dry-run``: the plan, disk and memory estimates; nothing written."""
    from legjax.cube import zarrstore
    from legjax.sweep import estimate

    est = estimate(cfg)
    free = _free_disk(out)
    zarr = zarrstore.is_zarr(out)
    need = est.cube + (0 if zarr else est.chunks)
    fits = "fits" if need <= free else "does NOT fit: the sweep would be refused"
    print(f"{out}: {est.runs:,} runs ({' x '.join(map(str, cfg.grid_shape))}) in "
          f"{est.n_chunks:,} chunks of {est.chunk_size:,}")  # fmt: skip
    if zarr:  # the store is the cube, written in place (uncompressed size: an upper bound)
        print(f"disk: store {_size(est.cube)} (no chunk files); free {_size(free)}: {fits}")
    else:
        print(f"disk: cube {_size(est.cube)} + chunk files {_size(est.chunks)} (removed once "
              f"the cube is written) = {_size(need)}; free {_size(free)}: {fits}")  # fmt: skip
    print(f"memory: peak about {_size(est.memory)} (run.max_memory "
          f"{cfg.max_memory / 2**20:.0f} MiB sizes the chunks)")  # fmt: skip
    if cfg.method == "euler":
        legs = 2 if cfg.network is None else len(cfg.network.legs)
        work = est.runs * legs * (cfg.n_transient + cfg.n_window)
        print(f"time: {work:.3g} leg-steps, about {_duration(work / EULER_RATE)} at "
              f"{EULER_RATE:.1e} leg-steps/s (2 CPU cores, docs/performance.md; the sweep "
              "logs its own estimate after its first chunk)")  # fmt: skip
    if out.exists() and overwrite:
        print(f"output: {out} exists: --overwrite would recompute it")
    elif out.exists():
        same = _identity(out) == ("sweep", cfg.method, cfg.hash())
        if same and zarr and zarrstore.is_partial(out) and _other_build(out):
            print(f"output: {out} holds this sweep part way, from another legjax build: the "
                  "sweep would be refused without --overwrite")  # fmt: skip
        elif same and zarr and zarrstore.is_partial(out):
            print(f"output: {out} holds this sweep part way: the sweep would resume it")
        elif same:
            print(f"output: {out} holds this sweep already: it is up to date")
        else:
            print(f"output: {out} holds something else: the sweep would be refused without "
                  "--overwrite")  # fmt: skip
    print("dry run: nothing was written")
    return 0


def _plot(args) -> int:
    import legjax
    from legjax.cube.io import CubeError
    from legjax.plot import plot_cube
    from legjax.plot.density import select

    out = _image_path(args.output or Path(args.cube).with_suffix(".png"))
    ds = legjax.open_cube(args.cube)
    picks = dict(alpha=args.alpha, vbar=args.vbar, leg=args.leg, start=args.start)
    if ds.attrs.get("kind") == "chart":
        if any(v is not None for v in picks.values()):
            raise CubeError("--alpha, --vbar, --leg, --start select slices of a cube, not of "
                            f"a chart ({args.cube})")  # fmt: skip
        from legjax.plot.chart import plot_chart

        print(f"wrote {plot_chart(ds, out)}")
        return 0
    if "density" not in ds:
        raise CubeError(f"{args.cube} holds no density variable: not a legjax cube or chart")
    from legjax.cube import zarrstore

    status = zarrstore.status_line(ds)
    if status and int(ds["done"].values.sum()) < ds.sizes["chunk"]:  # a store still growing
        log.warning("%s: %s; its unfinished slices (density NaN) are drawn empty, as "
                    "slices with no defined phase are", args.cube, status)  # fmt: skip
    if args.vbar is not None and len(args.vbar) > 3:
        raise CubeError(f"--vbar takes at most 3 speeds (got {len(args.vbar)}); leave it out "
                        "for the vbar-phi image")  # fmt: skip
    print(f"wrote {plot_cube(select(ds, **picks), out)}")
    return 0


def _image_path(out) -> Path:
    """``out`` as a Path, checked before any work: its suffix must be an image format that
    matplotlib writes (else it refuses, or, with no suffix, writes ``out.png`` while the
    command would report ``out``)."""
    from legjax.config import ConfigError
    from legjax.plot.density import image_formats

    out = Path(out)
    if out.suffix.lstrip(".").lower() not in image_formats():
        raise ConfigError(f"output {out} is not an image: use one of "
                          f".{', .'.join(image_formats())} (-o x.png)")  # fmt: skip
    if out.is_dir():
        raise ConfigError(f"output path {out} is a directory")
    return out


def _info(args) -> int:
    """What a cube (or chart) holds: dims, the swept coordinates, variables, status counts
    (by the variable's own ``flag_meanings``), multistable slices, attributes, the config.
    Works for any number of starts, alphas, legs (a coordinate of length 0 included)."""
    import legjax

    ds = legjax.open_cube(args.cube)
    print(f"{args.cube}")
    print("dims: " + ", ".join(f"{d}={n}" for d, n in ds.sizes.items()))
    for name in ("start", "alpha", "vbar", "leg"):
        if name in ds.coords:
            print(f"  {name}: {_dim_values(ds, name)}")
    print("variables: " + ", ".join(f"{k}{tuple(ds[k].dims)}" for k in ds.data_vars))
    from legjax.cube import zarrstore

    status = ds["status"] if "status" in ds else None
    if zarrstore.status_line(ds):
        print(zarrstore.status_line(ds))
        status = status.where(zarrstore.run_mask(ds))  # runs not done yet are not counted
    if status is not None:
        print("status: " + _status_counts(status))
    for line in multistable(ds):
        print(line)
    for k, v in ds.attrs.items():
        if k not in ("config", "network_toml"):
            print(f"  {k}: {v}")
    if "config" in ds.attrs:
        print("config:\n" + "\n".join("  " + line for line in ds.attrs["config"].splitlines()))
    return 0


def _dim_values(ds, name: str, show: int = 8) -> str:
    """``N values: a, b, c`` (all of them up to ``show``), else ``N values, first .. last``."""
    n = ds.sizes[name]
    labels = [_label(ds, name, i) for i in (range(n) if n <= show else (0, n - 1))]
    if n <= show:
        return f"{n} values" + (": " + ", ".join(labels) if n else "")
    return f"{n} values, {labels[0]} .. {labels[1]}"


def _status_counts(status) -> str:
    """``name count, ...`` over the flags of a status variable (``flag_meanings`` /
    ``flag_values`` when it has them, else the sweep's ``reduce.STATUS``)."""
    import numpy as np

    from legjax.cube import reduce

    names = str(status.attrs.get("flag_meanings", "")).split() or list(reduce.STATUS)
    values = status.attrs.get("flag_values", np.arange(len(names)))
    v = status.values
    return ", ".join(f"{n} {int((v == k).sum())}" for k, n in zip(values, names, strict=False))


def _compare(args) -> int:
    import legjax
    from legjax.cube import compare
    from legjax.plot.compare import plot_side_by_side

    if args.output:
        _image_path(args.output)  # before the table: a bad -o is refused up front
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

    for note in _config_sign_notes(args.mechanism, args.alpha):
        log.warning("%s", note)
    name = f"fig3_M{tag(args.mechanism)}_vbar{args.vbar:g}_alpha{tag(args.alpha)}_{args.start}"
    out = _image_path(args.output or f"{name}.png")
    try:  # theory rejects bad parameters with ValueError: bad input, not a crash
        out = figures.fig3(args.mechanism, args.vbar, args.alpha, args.start, out=out)
    except ValueError as e:
        print(f"legjax: error: {e}", file=sys.stderr)
        return EXIT_BAD_INPUT
    print(f"wrote {out}")
    return 0


def _config_sign_notes(mechanism, alpha) -> list[str]:
    """``--alpha`` values of the sign the paper does not take, as ``sweep`` warns
    (``config.alpha_sign_note``); none for parameters the theory will refuse (an unknown
    mechanism, a length mismatch), so a refusal stays one line."""
    from legjax.config import alpha_sign_note

    ms = mechanism if isinstance(mechanism, tuple) else (mechanism,)
    al = alpha if isinstance(alpha, tuple) else (alpha,)
    if len(ms) != len(al) or not set(ms) <= {1, 2, 3}:
        return []
    notes = (alpha_sign_note("--alpha", m, [a]) for m, a in zip(ms, al, strict=True))
    return [n for n in notes if n]


def _gait(args) -> int:
    from legjax.plot import gait

    cfg = _config(args)
    out = _image_path(args.output or f"gait_{cfg.preset}_vbar{args.vbar:g}_ic{args.ic}.png")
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


class _Format(logging.Formatter):
    """``legjax: warning: ...`` for warnings (the one-line style of errors), the bare message
    for status, ``legjax: debug: ...`` with -v."""

    def format(self, record: logging.LogRecord) -> str:
        msg = record.getMessage()
        if record.levelno == logging.INFO:
            return msg
        return f"legjax: {record.levelname.lower()}: {msg}"


def _setup_logging(verbosity: int) -> None:
    """The ``legjax`` logger to this call's stderr: INFO by default, WARNING with -q, DEBUG
    with -v (``verbosity`` = number of -v minus number of -q)."""
    handler = logging.StreamHandler(sys.stderr)
    handler.setFormatter(_Format())
    log.handlers[:] = [handler]
    log.propagate = False
    log.setLevel(logging.WARNING if verbosity < 0 else logging.DEBUG if verbosity else logging.INFO)


def main(argv: list[str] | None = None) -> int:
    """The ``legjax`` command; returns the exit status. Output cut short by a closed pipe
    ends quietly with ``EXIT_BROKEN_PIPE`` (the recipe of Python's ``signal`` docs: stdout
    pointed at devnull, so the interpreter's final flush cannot raise again)."""
    argv = sys.argv[1:] if argv is None else list(argv)
    saved = log.handlers[:], log.propagate, log.level  # main() called from Python: restored
    try:
        rc = _main(argv)
        sys.stdout.flush()
    except BrokenPipeError:
        try:
            devnull = os.open(os.devnull, os.O_WRONLY)
            os.dup2(devnull, sys.stdout.fileno())
        except (OSError, ValueError):  # stdout without a file descriptor (a test's capture)
            pass
        return EXIT_BROKEN_PIPE
    finally:
        log.handlers[:], log.propagate = saved[0], saved[1]
        log.setLevel(saved[2])
    return rc


def _main(argv: list[str]) -> int:
    parser = _parser()
    if not argv:
        parser.print_help(sys.stderr)
        return EXIT_BAD_INPUT
    args = parser.parse_args(argv)
    args.command_line = ["legjax", *argv]  # recorded in each written file's history
    args.quiet, args.verbose = args.quiet or 0, args.verbose or 0
    _setup_logging(args.verbose - args.quiet)
    try:
        from legjax.config import ConfigError
        from legjax.cube.io import CubeError
        from legjax.engine.backend import use_cpu_devices

        n = use_cpu_devices()  # this process only: the command owns it
        log.debug("XLA CPU devices: %s", n or "unchanged")
        verbs = {"sweep": _sweep, "plot": _plot, "info": _info, "compare": _compare,
                 "theory": _theory, "figure": _figure, "chart": _chart,
                 "reproduce": _reproduce, "states": _states}  # fmt: skip
        return verbs[args.verb](args)
    except (ConfigError, CubeError, FileNotFoundError, IsADirectoryError, PermissionError) as e:
        print(f"legjax: error: {e}", file=sys.stderr)
    except OSError as e:  # any other about a named path: -o under a file, a read-only disk
        if e.filename is None:  # not about a path the user named (a broken pipe: main())
            raise
        print(f"legjax: error: {e}", file=sys.stderr)
    except KeyboardInterrupt:
        out = str(getattr(args, "out_path", ""))
        if args.verb == "reproduce" and out:
            print(f"legjax: interrupted; the finished rows of its charts are kept in "
                  f"{out}/.chart-*.nc.parts/: rerun the same command to resume",
                  file=sys.stderr)  # fmt: skip
            return 130
        unit = {"sweep": "chunks", "chart": "rows"}.get(args.verb)
        kept = (f" (finished {unit} are kept in OUT.parts/: rerun the same command to resume)"
                if unit else "")  # fmt: skip
        if args.verb == "sweep" and out.lower().endswith(".zarr"):
            print(f"legjax: interrupted; {out} holds the finished chunks (done = 1): rerun "
                  "the same command to resume", file=sys.stderr)  # fmt: skip
            return 130
        print(f"legjax: interrupted; no cube was written{kept}", file=sys.stderr)
        return 130
    return EXIT_BAD_INPUT


if __name__ == "__main__":
    sys.exit(main())
