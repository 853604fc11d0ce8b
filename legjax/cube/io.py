"""Density cubes as labelled xarray Datasets, written atomically as NetCDF4 (h5netcdf).

Schema (``docs/cube.md``), shared with later network cubes, which add a ``leg`` dim:

- coords ``start`` ("retraction", "protraction"), ``alpha``, ``vbar``, ``ic`` with ``x0(ic)``,
  ``phi`` (bin centres) with ``phi_bounds(phi, bound)``;
- per run ``phase``, ``resultant``, ``cycles``, ``undefined``, ``chatter``, ``status``
  over ``(start, alpha, vbar, ic)``;
- ``density(start, alpha, vbar, phi)`` with ``sum * bin_width = 1`` per slice, and
  ``binned(start, alpha, vbar)``, the runs that entered it;
- attributes: the resolved config as TOML and its hash, mechanism, method, dt, dtype,
  versions, backend and device, creation time.
"""

from __future__ import annotations

import contextlib
import datetime
import math
import os
import platform
import secrets
from collections.abc import Iterator
from pathlib import Path
from typing import NamedTuple

import numpy as np
import xarray as xr

from legjax.cube import cf, reduce

ENGINE = "h5netcdf"
SLICE_BATCH_BYTES = 64 * 2**20  # densities assembled per batch of slices of at most this


class Layout(NamedTuple):
    """Where a sweep's variables live (``docs/cube.md``).

    shape: the run grid, (start, alpha, vbar, ic) for a pair, (alpha, vbar, ic) for a
        network; runs are flat in C order over it, so each slice's ``n_ic`` runs are
        contiguous. run_dims: its dim names. pdims: dims of the per-leg per-run variables
        (run_dims, plus "leg" for a network). slice_dims: dims of one density slice's
        labels (the run dims but ic, plus "leg" for a network). phased: legs with a phase.
    """

    shape: tuple[int, ...]
    run_dims: tuple[str, ...]
    pdims: tuple[str, ...]
    slice_dims: tuple[str, ...]
    phased: int

    @property
    def n_ic(self) -> int:
        return self.shape[-1]


def layout(cfg) -> Layout:
    """The ``Layout`` of ``cfg``'s cube."""
    if cfg.network is None:  # per-run and per-leg variables share (start, alpha, vbar, ic)
        run_dims = ("start", "alpha", "vbar", "ic")
        return Layout(cfg.grid_shape, run_dims, run_dims, ("start", "alpha", "vbar"), 1)
    run_dims = ("alpha", "vbar", "ic")
    phased = len(cfg.network.phased)
    return Layout(cfg.grid_shape, run_dims, (*run_dims, "leg"), ("alpha", "vbar", "leg"), phased)


# Per-run variables: name -> (over pdims, else run_dims; dtype; attrs). The phase's long name
# is filled in per cube.
def _run_vars(cfg) -> dict[str, tuple[bool, str, dict]]:
    rel = "L2 to L1" if cfg.network is None else f"each leg to {cfg.network.reference}"
    flags = {"flag_values": np.arange(len(reduce.STATUS), dtype="i1"),
             "flag_meanings": " ".join(reduce.STATUS)}  # fmt: skip
    return {
        "phase": (True, cfg.dtype, {"long_name": f"circular mean relative phase of {rel}",
                                    "units": "cycle", "valid_range": [0.0, 1.0]}),
        "resultant": (True, cfg.dtype, {"long_name": "mean resultant length"}),
        "cycles": (True, "int32", {"long_name": "reference cycles with phase defined"}),
        "undefined": (True, "int32",
                      {"long_name": "reference cycles with 0 or >= 2 onsets of the leg"}),
        "chatter": (False, "int32",
                    {"long_name": "onsets with PEP above AEP in the window (any leg)"}),
        "status": (True, "int8", flags),
    }  # fmt: skip


def per_run(cfg, results: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """The per-run variables of ``_run_vars`` from engine ``results`` for some flat rows:
    arrays of (rows,) (pair, and ``chatter``) or (rows, phased) (network); the phase is NaN
    where the final state is not finite."""
    pair = cfg.network is None

    def leg(name):
        a = results[name]
        return (a[:, 0] if a.ndim == 2 else a) if pair else a

    cycles = leg("cycles")
    chatter = results["chatter"]  # one count per run, any leg
    finite = np.isfinite(results["x"]).all(axis=1)
    bcast = (lambda a: a) if pair else (lambda a: a[:, None])
    status = reduce.status(cycles, bcast(chatter), bcast(finite))
    phase = np.where(status == reduce.NON_FINITE, np.nan, leg("phase"))
    return {"phase": phase, "resultant": leg("resultant"), "cycles": cycles,
            "undefined": leg("undefined"), "chatter": chatter, "status": status}  # fmt: skip


def slice_stats(cfg, phase: np.ndarray) -> dict[str, np.ndarray]:
    """Densities (and, for networks, cluster counts) of whole slices.

    phase: (m, n_ic) (pair) or (m, n_ic, phased) (network), the per-run phases of ``m``
    consecutive slices. Returns ``density`` (m, [phased,] bins), ``binned`` (m, [phased]),
    and for networks ``clusters`` (m,), ``clusters_leg`` (m, phased)."""
    if cfg.network is None:
        dens, binned = reduce.density(phase, cfg.bin_width)
        return {"density": dens, "binned": binned}
    dens, binned = reduce.density(np.moveaxis(phase, 1, -1), cfg.bin_width)
    tol, least = cfg.cluster_tol, cfg.cluster_min_size
    by_leg = np.moveaxis(phase, 1, -1)[..., None]
    return {"density": dens, "binned": binned, "clusters": reduce.clusters(phase, tol, least),
            "clusters_leg": reduce.clusters(by_leg, tol, least)}  # fmt: skip


def _slice_vars(cfg, lay: Layout) -> dict[str, tuple[tuple[str, ...], str, dict]]:
    """The slice variables of ``slice_stats``: name -> (dims, dtype, attrs)."""
    out = {
        "density": ((*lay.slice_dims, "phi"), "float64",
                    {"long_name": "asymptotic relative phase density p(phi*)",
                     "normalisation": "sum(density) * bin_width = 1 per slice"}),
        "binned": (lay.slice_dims, "int64",
                   {"long_name": "runs with a defined phase, binned into density"}),
    }  # fmt: skip
    if cfg.network is not None:
        how = (f"single-linkage clusters of per-run mean phases, linked within "
               f"{cfg.cluster_tol:g} cycles on the circle; clusters of fewer than "
               f"{cfg.cluster_min_size} runs not counted")  # fmt: skip
        out["clusters"] = (("alpha", "vbar"), "int64",
                           {"long_name": "distinct asymptotic phase states (all phased legs "
                            "jointly, max norm on the torus)", "method": how})  # fmt: skip
        out["clusters_leg"] = (("alpha", "vbar", "leg"), "int64",
                               {"long_name": "distinct asymptotic phases of each leg",
                                "method": how})  # fmt: skip
    return out


def _coords(cfg) -> dict:
    """Coordinates: alpha, vbar, phi, and start, ic, x0 (pair) or ic, leg (network)."""
    net = cfg.network
    coords = {
        "alpha": ("alpha", cfg.alpha, {"long_name": f"alpha_{cfg.mechanism}"}),
        "vbar": ("vbar", cfg.vbar, {"long_name": "normalized speed -v_r/v_p"}),
        "phi": ("phi", reduce.bin_centres(cfg.bin_width),
                {"long_name": "relative phase (bin centre)", "bounds": "phi_bounds"}),
    }  # fmt: skip
    if net is None:
        coords["start"] = ("start", np.array(cfg.starts, dtype=object))
        coords["ic"] = ("ic", np.arange(len(cfg.x0)))
        coords["x0"] = ("ic", cfg.x0, {"long_name": "initial position of L2"})
        return coords
    groups = ", ".join(net.scaled)
    coords["alpha"] = ("alpha", cfg.alpha,
                       {"long_name": f"scale factor of coupling group(s) {groups}"})  # fmt: skip
    coords["ic"] = ("ic", np.arange(net.n_ic))
    coords["leg"] = ("leg", np.array(net.phased, dtype=object),
                     {"long_name": f"phased leg (phase relative to {net.reference})"})  # fmt: skip
    return coords


def _static_vars(cfg) -> dict:
    """Variables that do not depend on the runs: ``phi_bounds``, and for networks the initial
    states ``x0``, ``v0`` (over (ic, leg), so ``.sel(leg=...)`` works on every leg variable)
    with the reference leg's beside them."""
    edges = reduce.bin_edges(cfg.bin_width)
    data = {"phi_bounds": (("phi", "bound"), np.stack([edges[:-1], edges[1:]], 1))}
    net = cfg.network
    if net is None:
        return data
    x0, prot0 = net.initial_states(cfg.ipep, cfg.iaep)
    sign = np.where(prot0, 1, -1).astype("i1")
    v_attrs = {
        "long_name": "initial velocity: +1 protraction (v_p), -1 retraction (v_r = -vbar v_p)",
        "flag_values": np.array([-1, 1], "i1"),
        "flag_meanings": "retraction protraction",
    }
    idx = [net.legs.index(leg) for leg in net.phased]
    data["x0"] = (("ic", "leg"), x0[:, idx], {"long_name": "initial position"})
    data["v0"] = (("ic", "leg"), sign[:, idx], v_attrs)
    data["x0_reference"] = ("ic", x0[:, net.ref],
                            {"long_name": f"initial position of {net.reference}"})  # fmt: skip
    data["v0_reference"] = ("ic", sign[:, net.ref], v_attrs)
    return data


def _attrs(cfg, extra_attrs) -> dict:
    """Provenance: the resolved config and its hash, method, numerics, versions, device."""
    import jax

    from legjax._version import __version__, build_id

    net = cfg.network
    attrs = {"network": cfg.preset}
    if net is None:
        attrs["seed"] = -1  # no random draws: equally spaced x0 (networks: sweep.ic.seed)
        attrs["mechanism"] = cfg.mechanism
    else:
        import tomli_w

        attrs.update({"reference_leg": net.reference,
                      "network_toml": tomli_w.dumps({"network": net.data()}),
                      "seed": net.seed, "scaled_groups": ", ".join(net.scaled)})  # fmt: skip
    dev = jax.local_devices()
    return {
        "title": "legjax asymptotic relative-phase density cube",
        "config": cfg.toml(), "config_hash": cfg.hash(), **attrs,
        "method": cfg.method, "dt": cfg.dt, "transient": cfg.transient, "window": cfg.window,
        "bin_width": cfg.bin_width, "dtype": cfg.dtype,
        "time_units": "config units (v_p = 1 by default, so v_r = -vbar)",
        "legjax_version": __version__, "legjax_build": build_id(),
        "jax_version": jax.__version__,
        "jaxlib_version": getattr(jax.lib, "__version__", jax.__version__),
        "numpy_version": np.__version__, "xarray_version": xr.__version__,
        "python_version": platform.python_version(), "platform": platform.platform(terse=True),
        "backend": jax.default_backend(), "device_kind": dev[0].device_kind,
        "device_count": len(dev),
        "created": datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"),
        **(extra_attrs or {}),
    }  # fmt: skip


def make_cube(cfg, results: dict[str, np.ndarray], shape: tuple[int, ...], extra_attrs=None):
    """Label flat per-run ``results`` (from ``simulate.run_chunks``) as a cube, in memory
    (``write_store_cube`` writes the same cube from a sweep directory region by region).

    results: RunResult fields with a leading run axis in C order over ``shape`` =
        (start, alpha, vbar, ic) for a pair, (alpha, vbar, ic) for a network; per phased-leg
        fields have a trailing axis (length 1 for a pair, one per phased leg for a network).
    """
    lay = layout(cfg)
    assert tuple(shape) == lay.shape, (shape, lay.shape)
    runs = per_run(cfg, results)
    tail = () if cfg.network is None else (lay.phased,)
    data = {}
    for name, (legwise, _, attrs) in _run_vars(cfg).items():
        dims = lay.pdims if legwise else lay.run_dims
        data[name] = (dims, runs[name].reshape(*shape, *(tail if legwise else ())), attrs)
    n_slices = math.prod(shape[:-1])
    stats = slice_stats(cfg, runs["phase"].reshape(n_slices, lay.n_ic, *tail))
    for name, (dims, _, attrs) in _slice_vars(cfg, lay).items():
        a = stats[name]
        data[name] = (dims, a.reshape(*shape[:-1], *a.shape[1:]), attrs)
    ds = xr.Dataset({**data, **_static_vars(cfg)}, coords=_coords(cfg))
    ds.attrs.update(_attrs(cfg, extra_attrs))
    return ds


def slabs(shape: tuple[int, ...], lo: int, hi: int):
    """Hyperslabs covering the flat C-order rows ``lo:hi`` of an array of ``shape``:
    yields ``(index, a, b)`` where ``index`` (ints and slices) selects rows ``a:b``, in
    order, so a flat range of rows can be written into an N-d variable."""
    if lo >= hi:
        return
    if len(shape) == 1:
        yield (slice(lo, hi),), lo, hi
        return
    stride = math.prod(shape[1:])
    a0, r0 = divmod(lo, stride)
    a1, r1 = divmod(hi, stride)
    if a0 == a1:
        for idx, a, b in slabs(shape[1:], r0, r1):
            yield (a0, *idx), a0 * stride + a, a0 * stride + b
        return
    if r0:
        for idx, a, b in slabs(shape[1:], r0, stride):
            yield (a0, *idx), a0 * stride + a, a0 * stride + b
        a0 += 1
    if a1 > a0:
        yield (slice(a0, a1),), a0 * stride, a1 * stride
    if r1:
        for idx, a, b in slabs(shape[1:], 0, r1):
            yield (a1, *idx), a1 * stride + a, a1 * stride + b


def _write_rows(var, shape: tuple[int, ...], lo: int, rows: np.ndarray) -> None:
    """Write flat rows ``lo:lo + len(rows)`` (over ``shape``, trailing axes kept) to ``var``."""
    tail = rows.shape[1:]
    for idx, a, b in slabs(shape, lo, lo + len(rows)):
        part = rows[a - lo : b - lo]
        sub = [len(range(*i.indices(n))) for i, n in zip(idx, shape, strict=False)
               if isinstance(i, slice)]  # fmt: skip
        full = shape[len(idx) :]
        var[idx] = part.reshape(*sub, *full, *tail)


def temp_path(path: Path) -> Path:
    """A new, empty file beside ``path`` (hidden, ``.tmp``) created with mode 0o666 minus
    the umask, for a result written completely before it is renamed over ``path``."""
    while True:
        tmp = path.with_name(f".{path.name}.{secrets.token_hex(4)}.tmp")
        try:
            os.close(os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666))
            return tmp
        except FileExistsError:  # pragma: no cover  (a 32-bit name collision)
            continue


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike) -> Iterator[Path]:
    """A fresh temporary path beside ``path`` to write to (``temp_path``); renamed over
    ``path`` when the block completes, deleted when it raises (any exception,
    KeyboardInterrupt included), so a reader or a kill never sees a partial file. The one
    place legjax creates result files (cubes, charts, chunk files, manifests).

    The file is created with ``open(..., 0o666)`` and so honours the umask (0644 under umask
    022, like any file the user writes), not ``mkstemp``'s 0600: results stay readable by
    whoever may read the folder. ``O_EXCL`` on a random name keeps concurrent writers apart.
    """
    path = Path(path)
    tmp = temp_path(path)
    try:
        yield tmp
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def write_store_cube(
    cfg, store, path: str | os.PathLike, extra_attrs=None, check=None, *, argv=None
) -> tuple[Path, np.ndarray]:
    """Write the cube of a finished sweep directory (``legjax.cube.store.SweepStore``) to
    ``path`` region by region: one chunk's runs at a time (plus the runs of the one slice
    that straddles two chunks), so memory is bounded by the chunk size, never the cube. The
    file is assembled under a temporary name and renamed over ``path`` once complete
    (HDF5 files are not crash safe; the sweep directory stays the record until then). Equal
    to ``write_cube(make_cube(...))`` in every value and coordinate. Returns the path and the
    count of each run status (``reduce.STATUS``) over every (run, leg). ``check()``, if
    given, is called after each region (it may raise, e.g. ``KeyboardInterrupt`` to stop at
    a safe point; the temporary file is then removed). The file gets the CF-1.11 metadata of
    ``legjax.cube.cf``, its ``history`` naming ``argv`` (default ``sys.argv``)."""
    import h5netcdf

    path = Path(path)
    store.check_complete()
    lay = layout(cfg)
    skeleton = xr.Dataset(_static_vars(cfg), coords=_coords(cfg))
    skeleton.attrs.update(_attrs(cfg, extra_attrs))
    skeleton = cf.annotate(skeleton, argv)
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_path(path) as tmp:
        skeleton.to_netcdf(tmp, engine=ENGINE, invalid_netcdf=False, encoding=cf.encoding(skeleton))
        with h5netcdf.File(tmp, "a") as f:
            counts = _fill(f, cfg, lay, store, check or (lambda: None))
    return path, counts


def _fill(f, cfg, lay: Layout, store, check) -> np.ndarray:
    """Create and fill the per-run and slice variables of an open h5netcdf file; returns the
    count of each run status (``reduce.STATUS``) over all (run, leg)."""
    tail = () if cfg.network is None else (lay.phased,)
    var = {}
    for name, (legwise, dtype, attrs) in _run_vars(cfg).items():
        var[name] = _create(f, name, lay.pdims if legwise else lay.run_dims, dtype, attrs)
    slice_vars = _slice_vars(cfg, lay)
    for name, (dims, dtype, attrs) in slice_vars.items():
        var[name] = _create(f, name, dims, dtype, attrs)
    bins = len(reduce.bin_centres(cfg.bin_width))
    batch = max(1, SLICE_BATCH_BYTES // (8 * bins * lay.phased))  # slices per density batch
    n_ic, pending, pend_lo = lay.n_ic, None, 0
    counts = np.zeros(len(reduce.STATUS), np.int64)
    for k in range(store.n_chunks):
        lo, _ = store.bounds(k)
        runs = per_run(cfg, store.read(k))
        for name in _run_vars(cfg):
            _write_rows(var[name], lay.shape, lo, runs[name])
        counts += np.bincount(runs["status"].ravel(), minlength=len(reduce.STATUS))
        # densities need a slice's runs together: carry the runs of an unfinished slice
        phase = runs["phase"] if pending is None else np.concatenate([pending, runs["phase"]])
        m = len(phase) // n_ic
        for j in range(0, m, batch):
            n = min(batch, m - j)
            part = phase[j * n_ic : (j + n) * n_ic].reshape(n, n_ic, *tail)
            stats = slice_stats(cfg, part)
            for name in slice_vars:
                _write_rows(var[name], lay.shape[:-1], pend_lo // n_ic + j, stats[name])
        pending, pend_lo = phase[m * n_ic :], pend_lo + m * n_ic
        check()
    return counts


def _create(f, name: str, dims: tuple[str, ...], dtype: str, attrs: dict):
    """A new variable (NaN fill for floats, as xarray writes them) with ``attrs`` and the
    CF attributes ``legjax.cube.cf`` gives it."""
    fill = np.nan if np.dtype(dtype).kind == "f" else None
    v = f.create_variable(name, dims, dtype, fillvalue=fill)
    for key, value in cf.variable_attrs(name, np.dtype(dtype), attrs).items():
        v.attrs[key] = value
    return v


def write_cube(ds: xr.Dataset, path: str | os.PathLike, *, argv: list[str] | None = None) -> Path:
    """Write ``ds`` to ``path`` atomically (``atomic_path``: a temporary file in the same
    directory, renamed over ``path`` only once complete, so an interrupted write never leaves a
    partial cube; the file honours the umask).

    The file gets the CF-1.11 metadata of ``legjax.cube.cf`` and a ``history`` line naming
    ``argv`` (default ``sys.argv``: the command that made it). A ``.zarr`` path writes a zarr
    store instead (``legjax.cube.zarrstore.write_zarr``; needs the zarr extra)."""
    path = Path(path)
    if path.suffix.lower() == ".zarr":
        from legjax.cube import zarrstore

        return zarrstore.write_zarr(ds, path, argv=argv)
    path.parent.mkdir(parents=True, exist_ok=True)
    ds = cf.annotate(ds, argv)
    with atomic_path(path) as tmp:
        ds.to_netcdf(tmp, engine=ENGINE, invalid_netcdf=False, encoding=cf.encoding(ds))
    return path


class CubeError(ValueError):
    """A file that cannot be read as a legjax cube."""


def open_lazy(path: str | os.PathLike) -> xr.Dataset:
    """Open a cube (NetCDF4, or a zarr store for a ``.zarr`` path) lazily: nothing is read
    until used; close it (``with``) when done. ``open_cube`` loads it instead."""
    path = Path(path)
    zarr = path.suffix.lower() == ".zarr"
    if not (path.is_dir() if zarr else path.is_file()):
        raise FileNotFoundError(f"no such cube: {path}")
    try:
        if zarr:
            from legjax.cube import zarrstore

            return zarrstore.open_zarr(path)
        return xr.open_dataset(path, engine=ENGINE)
    except CubeError:
        raise
    except (OSError, ValueError, KeyError, RuntimeError) as e:  # h5py: RuntimeError too
        kind = "zarr store" if zarr else "NetCDF4 cube"
        raise CubeError(f"{path} is not a readable {kind} ({type(e).__name__}: {e})") from e


def open_cube(path: str | os.PathLike) -> xr.Dataset:
    """Open a cube (or any legjax NetCDF file, or a ``.zarr`` store: its suffix decides) as an
    ``xarray.Dataset``, loaded into memory so the file is not held open. A zarr sweep store
    that is still growing opens too: ``done`` marks its finished chunks (``docs/cube.md``)."""
    with open_lazy(path) as ds:
        try:
            return ds.load()
        except (OSError, ValueError, KeyError, RuntimeError) as e:
            raise CubeError(f"{path} is not a readable cube ({type(e).__name__}: {e})") from e
