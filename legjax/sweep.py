"""One sweep, end to end: validated config -> Euler or exact runs -> labelled cube (in memory,
``run_sweep``) or a cube file assembled from a sweep directory (``write_sweep``)."""

from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path
from typing import NamedTuple

import numpy as np

from legjax import config
from legjax.config import Config
from legjax.cube import io, reduce
from legjax.engine import exact, exact_network, simulate
from legjax.engine.backend import float64


def _executor(cfg: Config, executor):
    if executor is None and cfg.executor == "dask":
        from legjax import cluster

        return cluster.DaskExecutor(cfg.address, cfg.workers)
    return executor


def run_results(cfg: Config, progress=None, **kw):
    """Every run of ``cfg`` through its engine, chunk by chunk, without building a cube
    (``kw``: ``map_chunks``' store, executor, collect): ``(results or None, grid_shape,
    engine attributes)``; results are the per-run fields as numpy arrays."""
    attrs = engine_attrs(cfg)
    if cfg.method == "exact":
        if cfg.network is not None:
            return (*exact_network.run_sweep_results(cfg, progress=progress, **kw), attrs)
        grid, shape, n_cycles = exact.pair_rows(cfg)
        results = exact.run_chunks(grid, n_cycles, chunk_size=cfg.chunk_size, progress=progress,
                                   **kw)  # fmt: skip
        return results, shape, attrs
    rows = simulate.pair_rows if cfg.network is None else simulate.network_rows
    grid, shape = rows(cfg)
    ref = 0 if cfg.network is None else cfg.network.ref
    results = simulate.run_rows(
        grid, n_transient=cfg.n_transient, n_window=cfg.n_window, chunk_size=cfg.chunk_size,
        ref=ref, progress=progress, events=simulate.events_pay(cfg), **kw,
    )  # fmt: skip
    return results, shape, attrs


def engine_attrs(cfg: Config) -> dict:
    """The cube attributes the engine adds: for exact sweeps, ``dt`` recorded as NaN (no
    time step; the key stays, so every cube has the same attributes) and ``max_events``
    (the bound on switches per cycle); none for Euler."""
    if cfg.method == "exact":
        return {"dt": float("nan"), "max_events": cfg.max_events}
    return {}


@float64
def run_sweep(
    cfg: Config, progress: Callable[[int, int], None] | None = None, *, store=None, executor=None
):
    """Simulate every run of ``cfg`` with ``cfg.method`` and return the density cube (an
    ``xarray.Dataset``, held in memory: ``write_sweep`` writes large sweeps instead).

    progress(done_runs, total_runs) is called after each chunk. store: a
    ``legjax.cube.store.SweepStore`` to resume from and save every finished chunk to (None
    computes in memory). executor: None for ``cfg.executor`` ("local": this process; "dask":
    ``legjax.cluster``), or an executor object.
    """
    t0 = time.perf_counter()
    kw = {"store": store, "executor": _executor(cfg, executor)}
    results, shape, extra = run_results(cfg, progress, **kw)
    extra["executor"] = cfg.executor
    if store is not None:
        extra["resumed_chunks"] = len(store.done_before)
    wall = time.perf_counter() - t0
    return io.make_cube(cfg, results, shape, {**extra, "wall_time_s": round(wall, 3)})


@float64
def write_sweep(
    cfg: Config,
    out,
    store,
    progress: Callable[[int, int], None] | None = None,
    *,
    executor=None,
    check: Callable[[], None] | None = None,
    argv: list[str] | None = None,
) -> tuple[Path, np.ndarray]:
    """Run (or resume) the sweep ``cfg`` into the sweep directory ``store`` and write its cube
    to ``out`` region by region (``io.write_store_cube``): memory stays bounded by the chunk
    size whatever the grid. Returns the path written and the count of each run status
    (``reduce.STATUS``) over every (run, leg). ``check()`` is called between regions of
    the assembly (``io.write_store_cube``). ``argv``: the command for the file's history.

    A ``legjax.cube.zarrstore.ZarrSweepStore`` is the cube itself: it is created (the whole
    schema) before the first run, each chunk lands in its region as it finishes, and nothing
    is assembled at the end (``out`` is its path)."""
    t0 = time.perf_counter()
    kw = {"store": store, "executor": _executor(cfg, executor), "collect": False}
    grows = hasattr(store, "finish")  # a zarr store: written in place
    if grows:
        store.create({**engine_attrs(cfg), "executor": cfg.executor,
                      "resumed_chunks": len(store.done_before), "wall_time_s": float("nan")},
                     argv=argv)  # fmt: skip
    _, _, extra = run_results(cfg, progress, **kw)
    extra.update({"executor": cfg.executor, "resumed_chunks": len(store.done_before),
                  "wall_time_s": round(time.perf_counter() - t0, 3)})  # fmt: skip
    if grows:
        return store.finish(extra, argv=argv)
    return io.write_store_cube(cfg, store, out, extra, check=check, argv=argv)


BASE_MEMORY = 400 * 2**20  # JAX, XLA's compiled kernels and the interpreter (measured ~300 MiB)


class Estimate(NamedTuple):
    """What a sweep will need (bytes; ``legjax sweep --dry-run`` prints it).

    runs, chunk_size, n_chunks: the plan. cube: the final cube file. chunks: the sweep
    directory's chunk files (all chunks). memory: peak resident memory, ``BASE_MEMORY`` plus
    the largest of one chunk's working set (``config.bytes_per_run``) and the assembly's
    (one chunk's results and cube rows, plus one batch of density slices and, for networks,
    the pairwise distances ``reduce.clusters`` takes over one slice's ``n_ic`` runs).
    """

    runs: int
    chunk_size: int
    n_chunks: int
    cube: int
    chunks: int
    memory: int


def _result_bytes(cfg: Config) -> int:
    """Bytes of one run's engine results in a chunk file (``simulate.RunResult`` or
    ``exact.ExactResult`` fields)."""
    db = np.dtype(cfg.dtype).itemsize
    legs = 2 if cfg.network is None else len(cfg.network.legs)
    phased = legs - 1
    if cfg.method == "exact":  # phase, resultant, cycles, undefined, onsets, chatter, x, prot
        return 2 * db + 8 + 8 + 4 + 2 * db + 2
    # phase, resultant, cycles, undefined; onsets, last_onset; chatter, overflow; x; prot
    return phased * (2 * db + 8) + legs * 8 + 8 + legs * db + legs


def estimate(cfg: Config) -> Estimate:
    """Sizes of ``cfg``'s sweep, computed from the config alone (nothing is allocated)."""
    lay = io.layout(cfg)
    runs, n_ic, phased = cfg.n_runs, lay.n_ic, lay.phased
    db = np.dtype(cfg.dtype).itemsize
    bins = len(reduce.bin_centres(cfg.bin_width))
    n_slices = runs // n_ic
    per_slice = phased * (8 * bins + 8) + (0 if cfg.network is None else 8 + 8 * phased)
    per_run_cube = phased * (2 * db + 9) + 4
    static = 0 if cfg.network is None else n_ic * (phased * 9 + 9)
    cube = runs * per_run_cube + n_slices * per_slice + static + 64 * 2**10
    chunk_size = simulate.balanced_chunk(runs, cfg.chunk_size)  # as the sweep's store
    n_chunks = -(-runs // chunk_size)
    chunks = runs * _result_bytes(cfg) + n_chunks * 4 * 2**10  # + zip headers per chunk
    legs = 2 if cfg.network is None else len(cfg.network.legs)
    work = chunk_size * config.bytes_per_run(legs, 3 if cfg.network is None else 5)
    assembly = chunk_size * (_result_bytes(cfg) + 2 * per_run_cube) + 2 * io.SLICE_BATCH_BYTES
    if cfg.network is not None:  # circ_distance over (n_ic, n_ic, phased), then its max
        assembly += n_ic * n_ic * 8 * (phased + 2) + n_ic * phased * 8
    return Estimate(runs, chunk_size, n_chunks, cube, chunks,
                    BASE_MEMORY + max(work, assembly))  # fmt: skip
