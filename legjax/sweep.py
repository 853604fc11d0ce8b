"""One sweep, end to end: validated config -> Euler or exact runs -> labelled cube (not yet
written)."""

from __future__ import annotations

import time
from collections.abc import Callable

from legjax.config import Config
from legjax.cube import io
from legjax.engine import exact, exact_network, simulate
from legjax.engine.backend import float64


@float64
def run_sweep(
    cfg: Config, progress: Callable[[int, int], None] | None = None, *, store=None, executor=None
):
    """Simulate every run of ``cfg`` with ``cfg.method`` and return the density cube (an
    ``xarray.Dataset``).

    progress(done_runs, total_runs) is called after each chunk. store: a
    ``legjax.cube.store.SweepStore`` to resume from and save every finished chunk to (the CLI
    gives one; None computes in memory). executor: None for ``cfg.executor`` ("local": this
    process; "dask": ``legjax.cluster``), or an executor object.
    """
    t0 = time.perf_counter()
    if executor is None and cfg.executor == "dask":
        from legjax import cluster

        executor = cluster.DaskExecutor(cfg.address, cfg.workers)
    kw = {"store": store, "executor": executor}
    if cfg.method == "exact":
        engine = exact if cfg.network is None else exact_network
        results, shape = engine.run_sweep_results(cfg, progress=progress, **kw)
        # No time step: dt is recorded as NaN (the key stays, so every cube has the same
        # attributes); max_events bounds the switches per cycle.
        extra = {"dt": float("nan"), "max_events": cfg.max_events}
    else:
        grid = simulate.pair_grid if cfg.network is None else simulate.network_grid
        state, params, shape = grid(cfg)
        ref = 0 if cfg.network is None else cfg.network.ref
        results = simulate.run_chunks(
            state, params, n_transient=cfg.n_transient, n_window=cfg.n_window,
            chunk_size=cfg.chunk_size, ref=ref, progress=progress, **kw,
        )  # fmt: skip
        extra = {}
    wall = time.perf_counter() - t0
    extra["executor"] = cfg.executor
    if store is not None:
        extra["resumed_chunks"] = len(store.done_before)
    return io.make_cube(cfg, results, shape, {**extra, "wall_time_s": round(wall, 3)})
