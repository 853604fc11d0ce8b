"""Cubes as zarr stores (``-o OUT.zarr``): a sweep written into its store chunk by chunk.

``legjax sweep -o OUT.zarr`` creates the store before the first run with the full schema of
the NetCDF cube (the variables, dims, attributes and CF metadata of ``legjax.cube.io`` and
``legjax.cube.cf``), densities NaN and a per-chunk mask ``done(chunk)`` all 0. Each finished
chunk's per-run rows are written into their region, then the densities of every slice whose
runs are now all finished, then ``done[k] = 1``: so any reader (``xarray.open_zarr``) sees,
at any time, whole results for the chunks marked done and NaN densities for slices not yet
finished. Rerunning the same command resumes: chunks marked done are skipped. A kill at any
instant loses at most the chunk being written: zarr (>= 3.1.3) writes each of its chunk files to
a temporary name and renames it, and a chunk is marked done only after all its writes, so it
is simply redone. The store is zarr format 2 with consolidated metadata (the format every
zarr reader understands).

Memory stays bounded by the chunk size, as for NetCDF sweeps: nothing is assembled at the end,
the store is the cube. zarr (and dask, for the lazy schema) come with ``pip install
'legjax[zarr]'``; NetCDF cubes never need them.
"""

from __future__ import annotations

import contextlib
import os
import shutil
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import xarray as xr

from legjax.config import ConfigError
from legjax.cube import cf, io, reduce

SUFFIX = ".zarr"
ZARR_FORMAT = 2
DONE_CHUNK = 4096  # done-mask entries per zarr chunk


class ZarrMissingError(io.CubeError, ConfigError):
    """A ``.zarr`` path was asked for without the optional zarr extra installed."""


def is_zarr(path: str | os.PathLike) -> bool:
    """True for a path that names a zarr store (suffix ``.zarr``, any case)."""
    return Path(path).suffix.lower() == SUFFIX


def require_zarr() -> None:
    """Raise ``ZarrMissingError`` (one line naming the extra) unless zarr and dask import."""
    try:
        import dask.array  # noqa: F401
        import zarr  # noqa: F401
    except ImportError as e:
        raise ZarrMissingError(
            f".zarr output needs the optional zarr extra ({e.name} is not installed): "
            "pip install 'legjax[zarr]', or write NetCDF (-o OUT.nc)"
        ) from None


def open_zarr(path: str | os.PathLike) -> xr.Dataset:
    """The store at ``path`` as a lazy ``xarray.Dataset``; string labels as Python ``str``
    objects (zarr reads numpy ``StringDType``), as the NetCDF reader gives them."""
    require_zarr()
    ds = xr.open_zarr(path, consolidated=True)
    for name in list(ds.variables):
        if ds[name].dtype.kind == "T":
            ds[name] = ds[name].astype(object)
    return ds


def is_partial(path: str | os.PathLike) -> bool:
    """True for a zarr sweep store with chunks not yet done (``done`` not all 1)."""
    with open_zarr(path) as ds:
        return "done" in ds and not bool(ds["done"].values.all())


@contextlib.contextmanager
def atomic_dir(path: Path) -> Iterator[Path]:
    """A fresh temporary folder beside ``path`` (``.NAME.HEX.tmp``, removed by
    ``store.remove_stale_temp`` after a kill) that replaces ``path`` when the block
    completes. An existing ``path`` is moved aside first and removed after the rename, so a
    reader sees the old store or the new one (or, for that instant, none), never a mix."""
    tmp = io.temp_path(path)
    tmp.unlink()
    try:
        yield tmp
        if path.exists():
            old = io.temp_path(path)
            old.unlink()
            os.replace(path, old)
            os.replace(tmp, path)
            shutil.rmtree(old)
        else:
            os.replace(tmp, path)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise


def _encoding(ds: xr.Dataset, chunks: dict[str, tuple[int, ...]]) -> dict[str, dict]:
    """zarr encoding: the CF ``_FillValue`` choices of ``cf.encoding`` (none on coordinates
    and bounds), strings as zarr's own variable-length strings (no NetCDF char arrays), and
    the zarr chunks of the sweep's variables."""
    enc = {name: {k: v for k, v in e.items() if k == "_FillValue"}
           for name, e in cf.encoding(ds).items()}  # fmt: skip
    for name, c in chunks.items():
        enc.setdefault(name, {})["chunks"] = c
    return enc


def write_zarr(ds: xr.Dataset, path: str | os.PathLike, *, argv: list[str] | None = None) -> Path:
    """Write an in-memory cube (theory, chart, ``run_sweep``'s) to a zarr store at ``path``
    with the CF metadata of ``io.write_cube``, atomically (``atomic_dir``)."""
    require_zarr()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    ds = cf.annotate(ds, argv)
    with atomic_dir(path) as tmp:
        ds.to_zarr(tmp, mode="w-", zarr_format=ZARR_FORMAT, consolidated=True,
                   encoding=_encoding(ds, {}))  # fmt: skip
    return path


def zarr_chunks(cfg, chunk_size: int) -> dict[str, tuple[int, ...]]:
    """zarr chunk shape of each per-run, slice and mask variable: whole slices (all ``ic``,
    ``leg``, ``phi``) of ``s`` consecutive speeds, ``s`` the speeds one sweep chunk holds
    (at least 1, at most all), so a chunk's writes touch few zarr chunks."""
    lay = io.layout(cfg)
    s = min(max(1, chunk_size // lay.n_ic), cfg.grid_shape[-2])
    size = dict(zip(lay.run_dims, lay.shape, strict=True))
    size.update(leg=lay.phased, phi=len(reduce.bin_centres(cfg.bin_width)))

    def shape(dims):
        return tuple(s if d == "vbar" else size[d] if d in ("ic", "leg", "phi") else 1
                     for d in dims)  # fmt: skip

    out = {name: shape(lay.pdims if legwise else lay.run_dims)
           for name, (legwise, _, _) in io._run_vars(cfg).items()}  # fmt: skip
    out.update({name: shape(dims) for name, (dims, _, _) in io._slice_vars(cfg, lay).items()})
    return out


def _skeleton(cfg, n_chunks: int, chunk_size: int, extra_attrs, argv) -> xr.Dataset:
    """The whole cube as a lazy dataset: per-run and slice variables as dask arrays of their
    fill (NaN for floats, 0 for integers: ``done`` says what is finished), the static
    variables and coordinates in memory, and the ``done`` mask, with every attribute."""
    import dask.array as da

    lay = io.layout(cfg)
    chunks = zarr_chunks(cfg, chunk_size)
    size = dict(zip(lay.run_dims, lay.shape, strict=True))
    size.update(leg=lay.phased, phi=len(reduce.bin_centres(cfg.bin_width)))
    spec = {name: (lay.pdims if legwise else lay.run_dims, dtype, attrs)
            for name, (legwise, dtype, attrs) in io._run_vars(cfg).items()}  # fmt: skip
    spec.update(io._slice_vars(cfg, lay))
    data = {}
    for name, (dims, dtype, attrs) in spec.items():
        fill = np.nan if np.dtype(dtype).kind == "f" else 0
        arr = da.full(tuple(size[d] for d in dims), fill, dtype=dtype, chunks=chunks[name])
        data[name] = (dims, arr, attrs)
    done_attrs = {
        "long_name": "chunk of runs finished and written",
        "flag_values": np.array([0, 1], "i1"), "flag_meanings": "pending done",
        "chunk_size": chunk_size, "n_runs": cfg.n_runs,
        "comment": "chunk k holds the runs [k * chunk_size, min((k + 1) * chunk_size, "
                   f"n_runs)), flat in C order over ({', '.join(lay.run_dims)})",
    }  # fmt: skip
    data["done"] = ("chunk", da.zeros(n_chunks, dtype="i1", chunks=min(n_chunks, DONE_CHUNK)),
                    done_attrs)  # fmt: skip
    ds = xr.Dataset({**data, **io._static_vars(cfg)}, coords=io._coords(cfg))
    ds.attrs.update(io._attrs(cfg, extra_attrs))
    return cf.annotate(ds, argv)


def _read_rows(arr, shape: tuple[int, ...], lo: int, hi: int) -> np.ndarray:
    """Flat C-order rows ``lo:hi`` over ``shape`` of the zarr array ``arr`` (trailing axes
    kept): the inverse of ``io._write_rows``."""
    tail = arr.shape[len(shape) :]
    parts = [np.asarray(arr[idx]).reshape(b - a, *tail) for idx, a, b in io.slabs(shape, lo, hi)]
    return np.concatenate(parts) if parts else np.empty((0, *tail), arr.dtype)


class ZarrSweepStore:
    """The chunks of one sweep of ``cfg`` written into the zarr store ``out`` as they finish
    (the same interface as ``legjax.cube.store.SweepStore``, for ``simulate.map_chunks``).

    n_runs, chunk_size: the plan. An existing store keeps its own chunk size (``done``'s
    ``chunk_size`` attribute), so a resumed sweep's chunks line up with the finished ones;
    one of another config (hash) or grid is refused unless ``overwrite`` (which deletes it).
    ``create`` makes a new store (the whole schema, nothing done) before the first run.
    """

    def __init__(self, out, cfg, n_runs: int, chunk_size: int, *, overwrite=False):
        from legjax.cube.store import StoreError, check_build

        require_zarr()
        self.path = self.dir = Path(out)
        self.cfg, self.hash, self.n_runs = cfg, cfg.hash(), n_runs
        self.lay = io.layout(cfg)
        if overwrite and self.path.is_dir():
            shutil.rmtree(self.path)
        elif overwrite and self.path.exists():
            self.path.unlink()
        self.chunk_size, self.resumed_from, self._done = int(chunk_size), None, set()
        if self.path.exists():
            with open_zarr(self.path) as ds:
                theirs = str(ds.attrs.get("config_hash", "?"))
                mask = ds["done"] if "done" in ds else None
                if theirs != self.hash or mask is None or mask.attrs.get("n_runs") != n_runs:
                    raise StoreError(
                        f"{self.path} holds a sweep of another config (hash {theirs[:12]}, "
                        f"this config {self.hash[:12]}); rerun with --overwrite to discard "
                        "it, or write to another -o"
                    )
                check_build(ds.attrs, self.path)
                self.chunk_size = int(mask.attrs["chunk_size"])
                self._done = set(np.flatnonzero(mask.values).tolist())
            if self.chunk_size != chunk_size:
                self.resumed_from = chunk_size
            for tmp in self.path.rglob("*.partial"):  # zarr's temporary files of a kill
                tmp.unlink(missing_ok=True)
        self.n_chunks = -(-n_runs // self.chunk_size)
        self.done_before = sorted(self._done)
        self._group = None

    def create(self, extra_attrs: dict | None = None, argv: list[str] | None = None) -> None:
        """Write the store's schema (``_skeleton``), unless it exists: the whole store is
        built in a temporary folder and renamed into place, so it is never half made."""
        if self.path.exists():
            return
        ds = _skeleton(self.cfg, self.n_chunks, self.chunk_size, extra_attrs, argv)
        chunks = {**zarr_chunks(self.cfg, self.chunk_size), "done": ds["done"].data.chunksize}
        self.path.parent.mkdir(parents=True, exist_ok=True)
        with atomic_dir(self.path) as tmp:
            ds.to_zarr(tmp, mode="w-", compute=False, zarr_format=ZARR_FORMAT,
                       consolidated=True, encoding=_encoding(ds, chunks))  # fmt: skip

    def _arrays(self):
        if self._group is None:
            import zarr

            self._group = zarr.open_group(self.path, mode="r+", zarr_format=ZARR_FORMAT)
        return self._group

    def bounds(self, k: int) -> tuple[int, int]:
        return k * self.chunk_size, min((k + 1) * self.chunk_size, self.n_runs)

    def done(self) -> set[int]:
        return set(self._done)

    def write(self, k: int, results: dict[str, np.ndarray]) -> None:
        """Write chunk ``k``'s per-run rows into their region, then the densities of the
        slices it completes, then mark it done (in that order: ``done`` is the proof)."""
        lo, hi = self.bounds(k)
        self.create()
        g, runs = self._arrays(), io.per_run(self.cfg, results)
        for name, a in runs.items():
            if len(a) != hi - lo:
                raise ValueError(f"chunk {k}: {name} has {len(a)} rows, expected {hi - lo}")
            io._write_rows(g[name], self.lay.shape, lo, a)
        self._write_slices(k, lo, hi, runs["phase"])
        g["done"][k] = 1
        self._done.add(k)

    def _complete(self, j: int, k: int) -> bool:
        """True if every chunk holding runs of slice ``j`` is done (counting ``k``)."""
        n_ic, m = self.lay.n_ic, self.chunk_size
        return all(c in self._done or c == k
                   for c in range(j * n_ic // m, ((j + 1) * n_ic - 1) // m + 1))  # fmt: skip

    def _write_slices(self, k: int, lo: int, hi: int, phase: np.ndarray) -> None:
        """Densities (and clusters) of the slices chunk ``k`` completes: those inside it,
        and a slice it shares with a neighbour once that one is done (its runs read back)."""
        n_ic, g = self.lay.n_ic, self._arrays()
        ja, jb = lo // n_ic, -(-hi // n_ic)
        ja += not self._complete(ja, k)
        jb -= jb > ja and not self._complete(jb - 1, k)
        if jb <= ja:
            return
        r0, r1 = ja * n_ic, jb * n_ic
        parts = [_read_rows(g["phase"], self.lay.shape, r0, lo)] if r0 < lo else []
        parts.append(phase[max(r0, lo) - lo : min(r1, hi) - lo])
        if r1 > hi:
            parts.append(_read_rows(g["phase"], self.lay.shape, hi, r1))
        phase = np.concatenate(parts)
        tail = () if self.cfg.network is None else (self.lay.phased,)
        bins = len(reduce.bin_centres(self.cfg.bin_width))
        batch = max(1, io.SLICE_BATCH_BYTES // (8 * bins * self.lay.phased))
        for j in range(0, jb - ja, batch):
            n = min(batch, jb - ja - j)
            part = phase[j * n_ic : (j + n) * n_ic].reshape(n, n_ic, *tail)
            stats = io.slice_stats(self.cfg, part)
            for name, a in stats.items():
                io._write_rows(g[name], self.lay.shape[:-1], ja + j, a)

    def check_complete(self) -> None:
        from legjax.cube.store import StoreError

        missing = sorted(set(range(self.n_chunks)) - self._done)
        if missing:
            raise StoreError(f"{self.path}: chunks {missing[:5]} not done yet")

    def finish(self, extra_attrs: dict, argv=None) -> tuple[Path, np.ndarray]:
        """After the last chunk: record this run's ``extra_attrs`` (wall time, resumed
        chunks) and, for a resumed sweep, its command in ``history``; returns the path and
        the count of each run status (``reduce.STATUS``) over every (run, leg)."""
        import zarr

        self.check_complete()
        self.create(extra_attrs, argv)  # a sweep of no chunks still gets its store
        g = self._arrays()
        attrs = {k: v.item() if isinstance(v, np.generic) else v for k, v in extra_attrs.items()}
        if self.done_before:
            attrs["history"] = f"{cf.history_line(argv)}\n{g.attrs.get('history', '')}".strip()
        g.attrs.update(attrs)
        zarr.consolidate_metadata(self.path, zarr_format=ZARR_FORMAT)
        counts = np.zeros(len(reduce.STATUS), np.int64)
        for idx in np.ndindex(*self.lay.shape[:-2]):  # one (vbar, ic[, leg]) block at a time
            v = np.asarray(g["status"][idx]).ravel()
            counts += np.bincount(v, minlength=len(reduce.STATUS))
        return self.path, counts

    def assemble(self):
        """Not available: the store holds the cube's variables, not the engine's per-run
        results (``sweep.run_sweep`` with a store needs a ``SweepStore``)."""
        raise TypeError(f"{self.path} is a zarr cube, not a chunk store: use sweep.write_sweep")

    def remove(self) -> None:
        """Nothing to remove: the store is the cube (``SweepStore.remove`` deletes chunks)."""


def run_mask(ds: xr.Dataset) -> xr.DataArray:
    """True for the runs of the chunks marked done, over the run dims (those of ``chatter``),
    for a zarr sweep store opened with ``open_zarr`` / ``open_cube``."""
    done = ds["done"]
    m, n = int(done.attrs["chunk_size"]), int(done.attrs["n_runs"])
    flat = np.repeat(done.values.astype(bool), m)[:n]
    return xr.DataArray(flat.reshape(ds["chatter"].shape), dims=ds["chatter"].dims)


def status_line(ds: xr.Dataset) -> str | None:
    """``chunks done: K of N ...`` for a zarr sweep store (None for any other cube)."""
    if "done" not in ds:
        return None
    done, n = int(ds["done"].values.sum()), ds.sizes["chunk"]
    state = "complete" if done == n else "partial: rerun the sweep to finish it"
    return f"chunks done: {done} of {n} ({state})"
