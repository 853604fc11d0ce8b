"""Sweeps on a Dask cluster (``legjax.cluster``): the same cube as the local executor, bit for
bit, with chunk files written by the client.

One LocalCluster of two single-threaded worker processes serves the module. Its workers run
three XLA host devices each (the test process has one per core), so every chunk is padded
and sharded differently on the workers than here: the cubes must still be identical.
"""

import sys
import time

import distributed
import numpy as np
import pytest

import legjax
from legjax import cluster, config, sweep
from legjax.cube import store
from legjax.engine import simulate

WORKER_DEVICES = 3
PAIR = {
    "sweep": {"vbar": [0.3, 0.6, 0.9], "ic": {"num": 20}},
    "integrate": {"transient": 50.0, "window": 60.0},
    "run": {"chunk_size": 16},
}
NETWORK = {
    "network": {"preset": "hexapod"},
    "sweep": {"vbar": [0.5, 0.8], "ic": {"num": 10, "seed": 1}},
    "integrate": {"transient": 30.0, "window": 40.0},
    "run": {"chunk_size": 7},
}
# A kernel that compiles nothing: fn(x) is the namedtuple R(x=x).
IDENTITY = simulate.Kernel("collections", "namedtuple", ("R", ("x",)))


def _cfg(d, **run):
    return config.from_dict({**d, "run": {**d["run"], **run}})


def _same_data(a, b):
    assert set(a.data_vars) == set(b.data_vars)
    for name in a.data_vars:
        np.testing.assert_array_equal(a[name].values, b[name].values, err_msg=name)


def _chunk_tasks(client, wait=5.0):
    """Keys of the chunk tasks the scheduler still holds once cancellations (sent on the
    client's batched stream) have arrived, or after ``wait`` seconds."""
    end = time.monotonic() + wait
    while True:
        keys = client.run_on_scheduler(
            lambda dask_scheduler: [k for k in dask_scheduler.tasks if "legjax-chunk" in str(k)]
        )
        if not keys or time.monotonic() > end:
            return keys
        time.sleep(0.05)


@pytest.fixture(scope="module")
def client():
    flags = f"--xla_force_host_platform_device_count={WORKER_DEVICES}"
    with (
        distributed.LocalCluster(
            n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None,
            env={"XLA_FLAGS": flags},
        ) as lc,
        distributed.Client(lc) as c,
    ):  # fmt: skip
        yield c


@pytest.fixture(scope="module")
def local_pair():
    return sweep.run_sweep(_cfg(PAIR))


def test_worker_devices(client):
    def devices():  # legjax before jax, as in a chunk task (XLA flags, x64)
        from legjax.engine import simulate as sim

        return len(sim.jax.local_devices())

    counts = client.run(devices)
    assert len(counts) == 2 and set(counts.values()) == {WORKER_DEVICES}


def test_pair_sweep_via_address(client, local_pair):
    """run.executor = "dask" with run.address: sweep builds the executor, connects to the
    running scheduler and leaves the cluster up."""
    cfg = _cfg(PAIR, executor="dask", address=client.scheduler.address)
    calls = []
    cube = sweep.run_sweep(cfg, lambda done, total: calls.append((done, total)))
    _same_data(cube, local_pair)
    n_chunks = -(-cfg.n_runs // 16)
    assert n_chunks >= 2 and len(calls) == n_chunks
    assert sorted(calls)[-1] == (cfg.n_runs, cfg.n_runs)
    assert cube.attrs["executor"] == "dask"
    assert len(client.nthreads()) == 2  # the remote cluster was not closed


def test_store_chunks_and_resume(client, local_pair, tmp_path):
    cfg = _cfg(PAIR, executor="dask")
    ex = cluster.DaskExecutor(client=client)
    out = tmp_path / "c.nc"
    s = store.SweepStore(out, cfg, cfg.n_runs, cfg.chunk_size)
    _same_data(sweep.run_sweep(cfg, store=s, executor=ex), local_pair)
    assert s.n_chunks >= 2 and s.done() == set(range(s.n_chunks))
    assert all(s.path(k).is_file() for k in range(s.n_chunks))

    for k in (0, s.n_chunks - 1):  # lose two chunks: only they are recomputed
        s.path(k).unlink()
    again = store.SweepStore(out, cfg, cfg.n_runs, cfg.chunk_size)
    calls = []
    cube = sweep.run_sweep(cfg, lambda d, t: calls.append(d), store=again, executor=ex)
    _same_data(cube, local_pair)
    assert len(calls) == 3 and cube.attrs["resumed_chunks"] == s.n_chunks - 2


def test_network_sweep(client):
    cfg = _cfg(NETWORK)
    cube = sweep.run_sweep(cfg, executor=cluster.DaskExecutor(client=client))
    _same_data(cube, sweep.run_sweep(cfg))
    assert -(-cfg.n_runs // 7) >= 2


def test_failed_task_raises_and_cancels(client):
    bad = simulate.Kernel("legjax.no_such_module", "compiled_batch", ())
    args = (np.arange(40.0),)
    bounds = [(lo, lo + 4) for lo in range(0, 40, 4)]
    finished = []
    with pytest.raises(ModuleNotFoundError, match="no_such_module"):
        cluster.DaskExecutor(client=client).map(
            bad, args, bounds, range(10), 4, lambda k, r: finished.append(k)
        )
    assert finished == []
    assert _chunk_tasks(client) == []
    assert len(client.nthreads()) == 2  # a given client stays open


def test_interrupt_cancels_outstanding_tasks(client):
    def finish(k, r):
        raise KeyboardInterrupt

    bounds = [(lo, lo + 4) for lo in range(0, 40, 4)]
    with pytest.raises(KeyboardInterrupt):
        cluster.DaskExecutor(client=client).map(
            IDENTITY, (np.arange(40.0),), bounds, range(10), 4, finish
        )
    assert _chunk_tasks(client) == []


@pytest.mark.filterwarnings("ignore:Port .* is already in use")
def test_own_local_cluster(monkeypatch):
    """address "": a LocalCluster for the call, closed afterwards; results in any order."""
    made = []

    def spy(cls):
        return lambda *a, **kw: made.append(cls(*a, **kw)) or made[-1]

    monkeypatch.setattr(distributed, "LocalCluster", spy(distributed.LocalCluster))
    monkeypatch.setattr(distributed, "Client", spy(distributed.Client))
    ex = cluster.DaskExecutor("", workers=1)
    x = np.arange(10.0) ** 2
    bounds = [(0, 4), (4, 8), (8, 10)]
    got = {}
    ex.map(IDENTITY, (x,), bounds, [0, 2], 4, lambda k, r: got.setdefault(k, r))
    assert sorted(got) == [0, 2]
    np.testing.assert_array_equal(got[0]["x"], x[0:4])
    np.testing.assert_array_equal(got[2]["x"], x[8:10])
    lc, c = made
    assert len(lc.workers) == 0 and lc.status.name == "closed" and c.status == "closed"


def test_task_pads_to_the_workers_device_count(monkeypatch):
    import jax

    seen = []
    monkeypatch.setattr(jax, "local_devices", lambda: [None] * 3)
    monkeypatch.setattr(simulate, "run_chunk", lambda fn, a, lo, hi, size: seen.append(size))
    cluster._run_task(IDENTITY, (np.zeros(5),), 5, 8)
    cluster._run_task(IDENTITY, (np.zeros(5),), 5, 9)
    assert seen == [9, 9]


def test_missing_distributed_is_a_config_error(monkeypatch):
    monkeypatch.setitem(sys.modules, "distributed", None)
    with pytest.raises(legjax.ConfigError, match=r'pip install "dask\[distributed\]"'):
        cluster.DaskExecutor()


def test_workers_of_another_legjax_build_are_refused(client, monkeypatch):
    """Bug caught: a cluster whose workers run other legjax code than the client (another
    install on the cluster's machines) computed the chunks while the store and the cube
    recorded the client's build, so a resumed store could mix two codes' chunks unnoticed.
    The client pretends to be build "aaaa"; the workers (their own processes) compute their
    true build: refused in one line before any task, and the same builds run (tests above)."""
    from legjax import _version

    monkeypatch.setattr(_version, "build_id", lambda: "aaaa")
    finished = []
    with pytest.raises(legjax.ConfigError, match=r"another legjax \(build [0-9a-f]{16}; this "
                       r"client is build aaaa\)") as e:  # fmt: skip
        cluster.DaskExecutor(client=client).map(
            IDENTITY, (np.arange(8.0),), [(0, 4), (4, 8)], range(2), 4,
            lambda k, r: finished.append(k),
        )  # fmt: skip
    assert finished == [] and "\n" not in str(e.value)
    assert _chunk_tasks(client) == []
