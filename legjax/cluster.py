"""Sweeps on a Dask cluster (``run.executor = "dask"``, ``docs/cluster.md``).

``DaskExecutor`` is an executor for ``simulate.map_chunks``: every chunk still to compute
becomes one task that receives only its chunk's rows, runs the engine's ``Kernel`` on a
worker (``run_chunk``, padded to a multiple of the *worker's* device count) and sends the
per-run results back. The client calls ``finish`` for each chunk as it arrives, so chunk files
(``legjax.cube.store``) and progress are written on the client: workers need no shared filesystem.
A run's arithmetic does not depend on which chunk or process computed it, so the cube equals
the local executor's bit for bit (same backend and dtype on every worker).

``distributed`` is imported lazily: the rest of legjax does not need it.
"""

from __future__ import annotations

import contextlib
import os
import uuid

import numpy as np

from legjax.config import ConfigError
from legjax.engine import simulate

INFLIGHT_PER_THREAD = 2  # tasks in flight per worker thread: bounded memory, no idle worker
_MISSING = 'run.executor = "dask" needs dask.distributed: pip install "dask[distributed]"'


def _distributed():
    try:
        import distributed
    except ImportError as e:
        raise ConfigError(_MISSING) from e
    return distributed


def _rows(args: tuple, lo: int, hi: int) -> tuple:
    """Rows ``lo:hi`` of every leaf, as numpy arrays (a view for numpy leaves: nothing is
    copied or compiled on the client before serialisation)."""
    import jax

    return jax.tree_util.tree_map(np.asarray, simulate.rows(args, lo, hi))


def _run_task(fn, part: tuple, n: int, size: int) -> dict[str, np.ndarray]:
    """One chunk on a worker: ``fn`` on the ``n`` rows of ``part`` padded to ``size`` rows,
    rounded up to a multiple of this process's device count (so it shards evenly whatever
    the client's count). float64 is scoped to this call in the worker's thread by
    ``simulate.run_chunk`` (importing legjax sets nothing); the worker's devices are its own
    (``_local_cluster_env`` for the clusters legjax starts, the job's ``XLA_FLAGS`` else)."""
    import jax

    ndev = len(jax.local_devices())
    return simulate.run_chunk(fn, part, 0, n, -(-size // ndev) * ndev)


def _worker_build() -> str:
    """The legjax build (``_version.build_id``) of the process this runs in: a worker's own."""
    from legjax._version import build_id

    return build_id()


def _check_workers(client) -> None:
    """Refuse (``ConfigError``, one line) a cluster whose workers run another legjax build
    than this client: the cube and the chunk store record the client's build, so the numbers
    must be its code's (workers that join later are not asked)."""
    from legjax._version import build_id

    mine = build_id()
    other = {w: b for w, b in client.run(_worker_build).items() if b != mine}
    if other:
        names = ", ".join(sorted(other)[:3]) + (" ..." if len(other) > 3 else "")
        raise ConfigError(f"Dask workers {names} run another legjax (build "
                          f"{sorted(set(other.values()))[0]}; this client is build {mine}): "
                          "install the client's legjax on the workers")  # fmt: skip


def _local_cluster_env() -> dict[str, str]:
    """Environment of the worker processes of a LocalCluster legjax starts (its own processes,
    so they may be configured): one XLA host device per core, as the ``legjax`` command has
    (``LEGJAX_CPU_DEVICES`` overrides, 1 disables), unless ``XLA_FLAGS`` already sets a count."""
    flags = os.environ.get("XLA_FLAGS", "")
    n = os.environ.get("LEGJAX_CPU_DEVICES") or str(os.cpu_count() or 1)
    if "host_platform_device_count" in flags or n == "1":
        return {}
    return {"XLA_FLAGS": f"{flags} --xla_force_host_platform_device_count={n}".strip()}


class DaskExecutor:
    """Run ``map_chunks``' chunks as tasks on a Dask cluster.

    address: a scheduler address ("tcp://host:8786"), or "" to start a ``LocalCluster`` of
        ``workers`` single-threaded worker processes on this machine for each ``map`` (closed
        again when it returns or fails). A remote cluster is only connected to, never closed.
    client: an existing ``distributed.Client`` to use instead (left open; ``address`` and
        ``workers`` are then ignored).
    Raises ``ConfigError`` when dask.distributed is not installed.
    """

    def __init__(self, address: str = "", workers: int = 2, *, client=None):
        _distributed()
        self.address = address
        self.workers = int(workers)
        self.client = client

    def __repr__(self) -> str:
        where = "client" if self.client is not None else (self.address or "LocalCluster")
        return f"DaskExecutor({where!r}, workers={self.workers})"

    @contextlib.contextmanager
    def _connect(self):
        """The client to submit to, with whatever this call started closed afterwards."""
        if self.client is not None:
            yield self.client
            return
        distributed = _distributed()
        with contextlib.ExitStack() as stack:
            if self.address:
                client = stack.enter_context(distributed.Client(self.address, set_as_default=False))
            else:
                cluster = stack.enter_context(
                    distributed.LocalCluster(
                        n_workers=self.workers, threads_per_worker=1, processes=True,
                        env=_local_cluster_env(),
                    )
                )  # fmt: skip
                client = stack.enter_context(distributed.Client(cluster, set_as_default=False))
            yield client

    def map(self, fn, args: tuple, bounds, todo, size: int, finish) -> None:
        """Compute chunks ``todo`` of ``args`` (rows ``bounds[k]``, padded to ``size``) with
        ``fn`` on the cluster; ``finish(k, results)`` is called here, in the client, for each
        chunk as it completes (in any order). At most ``INFLIGHT_PER_THREAD`` tasks per worker
        thread are submitted at a time (at least 2), so only those chunks' rows and results
        are held anywhere. A failed task re-raises here; on any exception (KeyboardInterrupt
        included) the outstanding tasks are cancelled."""
        import dask

        distributed = _distributed()
        queue = list(todo)[::-1]
        if not queue:
            return
        tag = uuid.uuid4().hex[:8]
        chunk_of: dict = {}  # future -> chunk index, for the tasks in flight

        def submit_more(client, done) -> None:
            limit = max(2, INFLIGHT_PER_THREAD * sum(client.nthreads().values()))
            while queue and len(chunk_of) < limit:
                k = queue.pop()
                lo, hi = bounds[k]
                part = _rows(args, lo, hi)
                fut = client.submit(
                    _run_task, fn, part, hi - lo, size, key=f"legjax-chunk-{tag}-{k}", pure=False
                )
                chunk_of[fut] = k
                done.add(fut)

        # A chunk's rows travel inside its task; they are bounded by run.chunk_size, so the
        # large-graph warning would only repeat for every chunk.
        with (
            self._connect() as client,
            dask.config.set({"distributed.admin.large-graph-warning-threshold": "2GiB"}),
        ):
            try:
                _check_workers(client)
                done = distributed.as_completed(loop=client.loop)
                submit_more(client, done)
                for fut in done:
                    out = fut.result()  # a failed task stays in chunk_of: cancelled below
                    k = chunk_of.pop(fut)
                    fut.release()
                    finish(k, out)
                    submit_more(client, done)
            finally:
                if chunk_of:
                    with contextlib.suppress(Exception):
                        client.cancel(list(chunk_of))
