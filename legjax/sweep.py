"""One sweep, end to end: validated config -> Euler runs -> labelled cube (not yet written)."""

from __future__ import annotations

import time
from collections.abc import Callable

from legjax import io, simulate
from legjax.config import Config


def run_sweep(cfg: Config, progress: Callable[[int, int], None] | None = None):
    """Simulate every run of ``cfg`` and return the density cube (an ``xarray.Dataset``).

    progress(done_runs, total_runs) is called after each chunk.
    """
    state, params, shape = simulate.pair_grid(cfg)
    t0 = time.perf_counter()
    results = simulate.run_chunks(
        state, params, n_transient=cfg.n_transient, n_window=cfg.n_window,
        chunk_size=cfg.chunk_size, progress=progress,
    )  # fmt: skip
    wall = time.perf_counter() - t0
    return io.make_cube(cfg, results, shape, {"wall_time_s": round(wall, 3)})
