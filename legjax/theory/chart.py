"""Parameter charts (Figs. 4A, 5A, 6A) computed from the exact return maps, over (vbar, alpha).

Each chart point is classified by ``classify`` from ``theory.first_return`` and
``theory.asymptotic`` of both start families: the pieces of Sigma_r and Sigma_p and their
sequences of intersections (the *signature*: two points lie in the same region of the paper's
charts exactly when their signatures match), the iterations to reach Sigma*, the pieces of
Sigma*, multiple stepping, what happens where no finite iteration count exists (limit,
periodic orbit, none, chatter), and the phase compression (the fraction of start positions
whose phi* falls in the main band, the one following vbar/(vbar+1)). ``run_chart`` maps it over
a grid in worker processes (pure Python: one task per vbar row) and returns an
``xarray.Dataset``; ``legjax chart CONFIG`` writes it.

Chart configs are TOML with ``[chart] mechanism, vbar, alpha, nx, n_max, band, workers``, the
sweep's ``[model]`` keys and ``[output] path`` (``docs/chart.md``).
"""

from __future__ import annotations

import concurrent.futures as cf
import copy
import dataclasses
import datetime
import logging
import math
import multiprocessing
import os
import tomllib
import zipfile
from collections.abc import Callable
from dataclasses import dataclass, field
from fractions import Fraction
from pathlib import Path
from typing import Any

import numpy as np

from legjax import config as _config
from legjax.config import ConfigError
from legjax.theory.cycle import _SAFETY, Fl, Undecided, _root
from legjax.theory.returnmap import onset_phase

log = logging.getLogger("legjax")

STARTS = ("retraction", "protraction")
STATUS = ("finite", "limit", "periodic", "none", "chatter")  # later = reported over earlier
DEFAULTS = {
    "model": dict(_config.DEFAULTS["model"]),
    "chart": {"mechanism": 1, "vbar": {"start": 0.01, "stop": 1.0, "num": 100},
              "alpha": {"start": -2.0, "stop": 0.0, "num": 100}, "nx": 2001, "n_max": 60,
              "band": 0.05, "workers": 0},
    "output": {"path": "results/chart.nc"},
}  # fmt: skip


@dataclass(frozen=True)
class ChartConfig:
    """A validated chart config. workers: processes (0 = one per core)."""

    mechanism: int
    vbar: np.ndarray
    alpha: np.ndarray
    nx: int
    n_max: int
    band: float
    workers: int
    path: str
    geom: dict
    data: dict = field(repr=False, compare=False)

    def toml(self) -> str:
        import tomli_w

        return tomli_w.dumps(self.data)

    def hash(self) -> str:
        """``config_hash`` of this config: the key of its file and of its row store."""
        return config_hash(self.toml())


def config_hash(text: str) -> str:
    """sha256 of a chart config's TOML minus ``output.path`` and ``chart.workers`` (where
    and with how many processes a chart is computed do not change it)."""
    import hashlib

    import tomli_w

    data = tomllib.loads(text)
    data.get("output", {}).pop("path", None)
    data.get("chart", {}).pop("workers", None)
    return hashlib.sha256(tomli_w.dumps(data).encode()).hexdigest()


def load_chart_config(path, overrides=()) -> ChartConfig:
    """Read, override (``--set``) and validate a chart config."""
    data = _config.read_toml(Path(path))
    _check_chart_keys(data)
    full = copy.deepcopy(DEFAULTS)
    for section, values in data.items():
        full[section].update(values)
    for assignment in overrides:
        _config.apply_override(full, assignment)
    return chart_from_dict(full)


def _check_chart_keys(data: dict) -> None:
    """Refuse (one line) a section or key a chart config does not have: in the file, or
    added by ``--set`` (a misspelt ``--set chart.nmax=100`` would otherwise be ignored)."""
    for section, values in data.items():
        if section not in DEFAULTS:
            raise ConfigError(f"unknown section [{section}] in a chart config; allowed: "
                              f"{', '.join(DEFAULTS)}")  # fmt: skip
        if not isinstance(values, dict):
            raise ConfigError(f"[{section}] must be a table, got {values!r}")
        for key in values:
            if key not in DEFAULTS[section]:
                raise ConfigError(f"unknown key {section}.{key}; allowed in {section}: "
                                  f"{', '.join(sorted(DEFAULTS[section]))}")  # fmt: skip


def chart_from_dict(full: dict) -> ChartConfig:
    _check_chart_keys(full)
    m, ch = full["model"], full["chart"]
    sweep_like = _config.from_dict({"model": m, "sweep": {"vbar": [0.5]}})  # model checks
    mech = ch["mechanism"]
    if isinstance(mech, bool) or mech not in (1, 2, 3):
        raise ConfigError(f"chart.mechanism must be 1, 2 or 3, got {mech!r}")
    mech = int(mech)  # 1.0 reads as 1, as network.mechanism does (it indexed lists)
    vbar = _config._grid("chart.vbar", ch["vbar"])
    if np.any(vbar <= 0):
        raise ConfigError(f"chart.vbar must be > 0, got min {vbar.min()}")
    alpha = _config._grid("chart.alpha", ch["alpha"])
    ints = {"nx": 3, "n_max": 1, "workers": 0}  # nx: linspace(IPEP, IAEP, nx) less its ends
    for key, lo in ints.items():
        v = ch[key]
        if isinstance(v, bool) or not isinstance(v, int) or v < lo:
            raise ConfigError(f"chart.{key} must be an integer >= {lo}, got {v!r}")
    band = _config._num("chart.band", ch["band"])
    if not 0 < band < 0.5:
        raise ConfigError(f"chart.band must lie in (0, 0.5) cycles, got {band}")
    path = full["output"]["path"]
    if not isinstance(path, str) or not path:
        raise ConfigError(f"output.path must be a non-empty string, got {path!r}")
    geom = dict(iaep=sweep_like.iaep, ipep=sweep_like.ipep, c=sweep_like.c, vp=sweep_like.vp)
    return ChartConfig(mechanism=mech, vbar=vbar, alpha=alpha, nx=ch["nx"], n_max=ch["n_max"],
                       band=band, workers=ch["workers"], path=path, geom=geom,
                       data=full)  # fmt: skip


def signature(pm) -> str:
    """The sequence-of-intersections signature of a first-return map: one token per piece,
    ``s0`` the IAEP and ``s1..`` the PEP pieces hit, cycles joined by ``/``, pieces by ``|``,
    the image's color appended (``r`` / ``p``)."""
    return "|".join(
        "/".join(",".join(c) for c in p.sequence) + (":p" if p.protracting else ":r")
        for p in pm.pieces
    )


def classify(mechanism, vbar, alpha, *, nx=2001, n_max=60, band=0.05, **geom) -> dict[str, Any]:
    """Every chart field at one (vbar, alpha); see the module docstring.

    Returns a dict: ``signature`` (str, both starts, ``" || "``-joined), ``pieces_first`` and
    ``pieces_asymptotic`` ((2,) int: retraction, protraction), ``iterations`` (int, max over
    ``nx`` start positions of both families, -1 if some has none), ``status`` (index into
    ``STATUS``: the latest that occurs), ``period`` (largest period of a periodic piece, 0 if
    none), ``multiple_stepping`` (some piece of Sigma_r or Sigma_p has >= 2 onsets of L2 in a
    cycle without chatter), ``compression`` (fraction of the start positions of both families
    whose phi* lies within ``band`` of vbar/(vbar+1)), ``exact_fallback`` (the cell was
    recomputed in rationals).

    Float inputs give the answer of exact arithmetic on the same (dyadic) floats: the cell is
    computed in guarded floats (``cycle.Fl``), and recomputed with ``Fraction(float)`` inputs,
    geometry keywords included, when any comparison is too close to call (``docs/chart.md``).
    ``Fraction`` inputs compute exactly (float geometry keywords then read as decimals).
    """
    kw = dict(nx=nx, n_max=n_max, band=band)
    if isinstance(vbar, Fraction) or isinstance(alpha, Fraction):
        return {**_classify(mechanism, vbar, alpha, **kw, **geom), "exact_fallback": False}
    try:
        g = {k: Fl(float(v)) for k, v in geom.items()}
        r = _classify(mechanism, Fl(float(vbar)), Fl(float(alpha)), **kw, **g)
        return {**r, "exact_fallback": False}
    except Undecided:
        g = {k: Fraction(float(v)) for k, v in geom.items()}
        r = _classify(mechanism, Fraction(float(vbar)), Fraction(float(alpha)), **kw, **g)
        return {**r, "exact_fallback": True}


def _exact_breakpoints(pm, x: np.ndarray):
    """``pm`` with every guarded breakpoint that lies within its error bound of a start
    position replaced by its exact value rounded to float, which is how an exact map's
    ``PiecewiseMap.index`` reads it (the exact root of the form that ended the piece before)."""
    pieces = list(pm.pieces)
    for i, p in enumerate(pieces):
        lo = p.lo
        if type(lo) is Fl and lo.e > 0:
            m = _SAFETY * lo.e + 2 * math.ulp(lo.v)
            # fl(|x - lo|) is monotone in x on each side of lo, so (x increasing) only the
            # two starts around lo can be within m: the test of all of them, on those two
            j = int(np.searchsorted(x, lo.v))
            near = x[max(j - 1, 0) : j + 1]
            if np.any(np.abs(near - lo.v) <= m):
                pieces[i] = dataclasses.replace(p, lo=Fl(float(_root(p.lo_form))))
    return type(pm)(tuple(pieces), pm.geometry, pm.start, pm.n)


# A band test whose phase lies this close to a band edge is redone on the exact coefficients
# (guarded ones are within about 1e-15 of them; far above that, nothing can flip)
_EDGE = 1e-9


def _band_distance(phi: np.ndarray, target: float) -> np.ndarray:
    """|phi - target| around the circle (cycles), as the exact computation rounds it."""
    return np.abs(np.mod(phi - target + 0.5, 1.0) - 0.5)


def _in_band(a, x: np.ndarray, idx: np.ndarray, phi: np.ndarray, target: float,
             band: float) -> np.ndarray:  # fmt: skip
    """(x.shape) bool: phi* within ``band`` of ``target`` (the compression field).

    The exact computation rounds each piece's exact onset-time coefficients and T1 to floats
    and decides in floats; guarded coefficients can be an ulp off those roundings, which
    flips the test for a start whose phase sits on a band edge (M2 at (3, 1e-6): phi* = 0.7
    against 0.75 +- 0.05 in rationals). Starts within ``_EDGE`` of an edge, on pieces with
    inexact guarded coefficients, get the phase of the rounded exact ones."""
    dist = _band_distance(phi, target)
    near = np.abs(dist - band) <= _EDGE
    if type(a.geometry.vbar) is Fl and near.any():
        T1 = float(a.geometry.exact().T1)
        for k in np.unique(idx[near]):  # a near phase is a number: idx >= 0
            p = a.pieces[k]
            if not p.phase_defined or p.exact is None:
                continue
            t = p.exact()[2]
            sel = near & (idx == k)
            phi_k = onset_phase(float(t.a), float(t.b), x[sel], T1)
            dist[sel] = _band_distance(phi_k, target)
    return dist <= band


def _chatters(p) -> bool:
    """The piece's last cycle chatters: an onset with the PEP above the AEP (``p.chatter``),
    or the cycle ran out of ``max_events``, whose rest is chatter (``docs/exact-spec.md``; the
    walk labels it "chatter" in the sequence, as ``m3dyn`` and ``combined`` read it)."""
    return p.chatter or bool(p.sequence) and "chatter" in p.sequence[-1]


def _classify(mechanism, vbar, alpha, *, nx, n_max, band, **geom) -> dict[str, Any]:
    """``classify`` in the arithmetic of its inputs (float, Fraction or Fl)."""
    from legjax import theory

    x = np.linspace(float(geom.get("ipep", -1.0)), float(geom.get("iaep", 1.0)), nx)[1:-1]
    sig, first, asym_pieces, iters, status, period, multi, comp = [], [], [], [], 0, 0, False, []
    v = Fraction(float(vbar)) if type(vbar) is Fl else Fraction(vbar)
    target = float(v / (v + 1))  # the float an exact target is compared as
    for start in STARTS:
        fr = theory.first_return(mechanism, vbar, alpha, start, **geom)
        sig.append(signature(fr))
        first.append(len(fr.pieces))
        multi |= any(p.onsets >= 2 and not _chatters(p) for p in fr.pieces)
        a = theory.asymptotic(mechanism, vbar, alpha, start, n_max=n_max, **geom)
        asym_pieces.append(len(a.pieces))
        a = _exact_breakpoints(a, x)
        idx = a.index(x)  # one piece lookup for both fields
        it, phi = a.iterations(x, idx), a.phi_star(x, idx)
        iters.append(-1 if np.any(it < 0) else int(it.max()))
        for p in a.pieces:
            s = "chatter" if _chatters(p) else p.status
            status = max(status, STATUS.index(s))
            if p.status == "periodic":
                period = max(period, int(p.l))
        comp.append(_in_band(a, x, idx, phi, target, band))
    return {
        "signature": " || ".join(sig),
        "pieces_first": np.array(first),
        "pieces_asymptotic": np.array(asym_pieces),
        "iterations": -1 if min(iters) < 0 else max(iters),
        "status": status,
        "period": period,
        "multiple_stepping": multi,
        "compression": float(np.mean(np.concatenate(comp))),
    }


ROW_FIELDS = ("signature", "pieces_first", "pieces_asymptotic", "iterations", "status",
              "period", "multiple_stepping", "compression", "exact_fallback")  # fmt: skip


def _row(args) -> dict[str, np.ndarray]:
    """One vbar row of the chart: ``classify``'s fields over the alphas, as arrays with a
    leading alpha axis (the signature as a unicode array: a row store needs no pickles)."""
    mechanism, vbar, alphas, kw = args
    cells = [_cell(mechanism, float(vbar), float(a), kw) for a in alphas]
    return {f: np.array([c[f] for c in cells]) for f in ROW_FIELDS}


class ChartCellError(RuntimeError):
    """A chart cell whose classification failed: a bug, named by its cell so that it can be
    rerun alone (``classify``) and reported."""


def _cell(mechanism: int, vbar: float, alpha: float, kw: dict) -> dict[str, Any]:
    try:
        return classify(mechanism, vbar, alpha, **kw)
    except Exception as e:
        args = ", ".join(f"{k}={v!r}" for k, v in kw.items())
        raise ChartCellError(f"the M{mechanism} chart cell (vbar, alpha) = ({vbar!r}, "
                             f"{alpha!r}) failed: {type(e).__name__}: {e}; rerun it alone "
                             f"with legjax.theory.chart.classify({mechanism}, {vbar!r}, "
                             f"{alpha!r}, {args})") from e  # fmt: skip


def _rows(cfg: ChartConfig, progress, store) -> list[dict[str, np.ndarray]]:
    """Every row of the chart: read from ``store`` where it has them, else computed (in
    ``cfg.workers`` processes) and written to it as each finishes."""
    nv = len(cfg.vbar)
    kw = dict(nx=cfg.nx, n_max=cfg.n_max, band=cfg.band, **cfg.geom)
    rows: list = [None] * nv
    for i in store.done() if store is not None else ():
        rows[i] = _read_row(store, i, len(cfg.alpha))
    todo = [i for i in range(nv) if rows[i] is None]
    done = nv - len(todo)
    if progress and done:
        progress(done, nv)

    def finish(i: int, row: dict) -> None:
        nonlocal done
        rows[i] = row
        if store is not None:
            store.write(i, row)
        done += 1
        if progress:
            progress(done, nv)

    tasks = {i: (cfg.mechanism, cfg.vbar[i], cfg.alpha, kw) for i in todo}
    workers = min(cfg.workers or os.cpu_count() or 1, max(len(todo), 1))
    if workers == 1:
        for i, t in tasks.items():
            finish(i, _row(t))
    else:
        ctx = multiprocessing.get_context("spawn")  # no fork of a process that runs jax
        with cf.ProcessPoolExecutor(workers, mp_context=ctx, initializer=_exit_with_parent,
                                    initargs=(os.getpid(),)) as pool:  # fmt: skip
            futures = {pool.submit(_row, t): i for i, t in tasks.items()}
            try:
                for f in cf.as_completed(futures):
                    finish(futures[f], f.result())
            except BaseException:
                # report now, not after every queued row has run (their results unkept): a
                # failed cell, a Ctrl-C or kill -INT of this process alone (the workers run
                # on), a row that cannot be stored; the ``with`` then waits for running rows
                pool.shutdown(wait=False, cancel_futures=True)
                raise
    return rows


def _exit_with_parent(parent: int, every_s: float = 0.5) -> None:
    """Pool initializer: a daemon thread ends this worker (``os._exit``) once ``parent``, the
    process that started it, is gone. A ``legjax chart`` killed without cleanup (SIGKILL,
    SIGTERM) otherwise left its workers blocked on the pool's queue for ever: running their
    rows for nothing, then idle, holding the terminal's or a pipe's output open (so
    ``legjax chart ... | tee log`` never returned)."""
    import threading
    import time

    def watch() -> None:
        while os.getppid() == parent:
            time.sleep(every_s)
        os._exit(1)

    threading.Thread(target=watch, name="legjax-parent-watch", daemon=True).start()


def _read_row(store, i: int, n_alpha: int) -> dict[str, np.ndarray] | None:
    """Row ``i`` from the store, or None (to compute it again) when its file cannot be read
    or lacks a field (truncated by a power loss, or from another build)."""
    try:
        row = store.read(i)
    except (OSError, ValueError, EOFError, zipfile.BadZipFile):
        row = None
    if row is None or any(f not in row or len(row[f]) != n_alpha for f in ROW_FIELDS):
        log.warning("%s: row %d unreadable, computed again", store.dir, i)
        return None
    return row


def run_chart(cfg: ChartConfig, progress: Callable[[int, int], None] | None = None,
              store=None):  # fmt: skip
    """The chart Dataset over (vbar, alpha) (``docs/chart.md``); rows of vbar in parallel
    worker processes (``cfg.workers``, 0 = one per core). ``progress(done_rows, rows)``.

    store: a ``legjax.cube.store.SweepStore`` of this config with one chunk per vbar row
    (``chunk_size = len(cfg.alpha)``, ``chart_store``): its finished rows are read instead of
    computed and every new one is saved as soon as it is done, so an interrupted chart
    resumes where it stopped (each cell is computed alone: the result is the same)."""
    import xarray as xr

    t0 = datetime.datetime.now(datetime.UTC)
    rows = _rows(cfg, progress, store)
    workers = cfg.workers or os.cpu_count() or 1

    def grid(name, dtype):
        return np.stack([row[name] for row in rows]).astype(dtype)

    sigs = grid("signature", str)
    names = sorted(set(sigs.ravel().tolist()))
    labels = np.vectorize({s: k for k, s in enumerate(names)}.get, otypes=[np.int32])(sigs)
    first = grid("pieces_first", np.int64)
    asym = grid("pieces_asymptotic", np.int64)
    dims = ("vbar", "alpha")
    ds = xr.Dataset(
        {
            "iterations": (dims, grid("iterations", np.int32),
                           {"long_name": "max over start positions and both starts of the "
                            "smallest n with Sigma^(n+1) = Sigma^n; -1 where none"}),
            "pieces_first": ((*dims, "start"), first.astype(np.int32),
                             {"long_name": "pieces of Sigma_r / Sigma_p"}),
            "pieces_asymptotic": ((*dims, "start"), asym.astype(np.int32),
                                  {"long_name": "pieces of Sigma_r* / Sigma_p*"}),
            "status": (dims, grid("status", np.int8),
                       {"flag_values": np.arange(len(STATUS), dtype="i1"),
                        "flag_meanings": " ".join(STATUS),
                        "long_name": "latest of finite < limit < periodic < none < chatter "
                        "over the pieces of both starts"}),
            "multiple_stepping": (dims, grid("multiple_stepping", bool),
                                  {"long_name": "some cycle of Sigma has >= 2 onsets of L2"}),
            "exact_fallback": (dims, grid("exact_fallback", bool),
                               {"long_name": "cell recomputed in rationals (a float "
                                "comparison too close to call)"}),
            "period": (dims, grid("period", np.int32),
                       {"long_name": "period (L1 cycles) of a periodic orbit; 0 where none"}),
            "compression": (dims, grid("compression", float),
                            {"long_name": "fraction of start positions (both starts) with "
                             f"phi* within {cfg.band:g} of vbar/(vbar+1)"}),
            "signature": (dims, labels, {"long_name": "region: index into signatures"}),
            "signatures": (("region",), np.array(names, dtype=object),
                           {"long_name": "sequence-of-intersections signature of Sigma_r || "
                            "Sigma_p, pieces separated by |"}),
        },
        coords={"vbar": ("vbar", cfg.vbar), "alpha": ("alpha", cfg.alpha,
                {"long_name": f"alpha_{cfg.mechanism}"}),
                "start": ("start", np.array(STARTS, dtype=object))},
    )  # fmt: skip
    from legjax._version import __version__, build_id

    ds.attrs.update({
        "title": f"legjax parameter chart of M{cfg.mechanism}",
        "kind": "chart", "mechanism": cfg.mechanism, "config": cfg.toml(), "nx": cfg.nx,
        "n_max": cfg.n_max, "band": cfg.band, "legjax_version": __version__,
        "legjax_build": build_id(),
        "created": t0.isoformat(timespec="seconds"), "workers": workers,
        "wall_time_s": round((datetime.datetime.now(datetime.UTC) - t0).total_seconds(), 3),
        **{k: float(v) for k, v in cfg.geom.items()},
    })  # fmt: skip
    return ds


def chart_store(out, cfg: ChartConfig, *, overwrite: bool = False):
    """The row store of ``cfg``'s chart written to ``out``: ``OUT.parts/`` with one chunk
    file per finished vbar row (``legjax.cube.store.SweepStore``; another config's is
    refused unless ``overwrite``)."""
    from legjax.cube.store import SweepStore

    na = len(cfg.alpha)
    return SweepStore(out, _RowKey(cfg), len(cfg.vbar) * na, na, overwrite=overwrite)


@dataclass(frozen=True)
class _RowKey:
    """A row store's key: the chart config and the row fields (the store itself refuses the
    rows of another legjax build: ``store.check_build``)."""

    cfg: ChartConfig

    def hash(self) -> str:
        import hashlib

        text = f"{self.cfg.hash()} rows {','.join(ROW_FIELDS)}"
        return hashlib.sha256(text.encode()).hexdigest()

    def toml(self) -> str:
        return self.cfg.toml()
