"""Interrupts at random moments (issue 12, "Classes, not cases"): a real `legjax sweep`
SIGKILLed at five seeded random points and SIGINTed at one, each followed by a rerun, ends
with the cube of an uninterrupted run, for the Euler and exact methods and a network.

A point is "after k chunk files exist, plus d seconds" with k and d drawn from a seeded
generator, so kills land before the first chunk, between chunks, inside a chunk write and
inside the cube's assembly. The reference is the in-memory ``sweep.run_sweep`` (one process,
never interrupted, assembled by ``io.make_cube`` rather than the streamed writer).
"""

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
from conftest import pair_sweep_toml

import legjax
from legjax import cli, config, sweep
from legjax.cube import store

ROOT = Path(__file__).resolve().parents[1]


NETWORK = """
[network]
preset = "custom"
legs = ["front", "middle", "hind"]
reference = "hind"
couplings = [
    { mechanism = 1, from = "hind", to = "middle", alpha = -0.6 },
    { mechanism = 2, from = "middle", to = "front", alpha = 0.25 },
    { mechanism = 3, from = "front", to = "middle", alpha = 0.5, group = "backward" },
]
[sweep]
vbar = [0.6, 0.9]
group = "backward"
alpha = [0.0, 1.0]
ic = { num = 6, seed = 3 }
[integrate]
transient = 20.0
window = 200.0
[run]
chunk_size = 4
"""

# (config, signals): five SIGKILLs and one SIGINT in all
CASES = [
    (pair_sweep_toml("euler", 400.0), [signal.SIGKILL, signal.SIGKILL]),
    (pair_sweep_toml("exact", 400.0), [signal.SIGKILL, signal.SIGKILL]),
    (NETWORK, [signal.SIGKILL, signal.SIGINT]),
]


def _start(cfg_path: Path, out: Path) -> subprocess.Popen:
    # a persistent compilation cache shared by the runs of one test: each process after the
    # first loads its kernel instead of compiling it (time only; results are the same)
    cache = out.parent.parent / "jax-cache"
    env = {**os.environ, "PYTHONPATH": str(ROOT), "JAX_COMPILATION_CACHE_DIR": str(cache),
           "JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS": "0",
           "JAX_PERSISTENT_CACHE_MIN_ENTRY_SIZE_BYTES": "0"}  # fmt: skip
    return subprocess.Popen(
        [sys.executable, "-m", "legjax", "sweep", str(cfg_path), "-o", str(out), "-q"],
        stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, env=env, cwd=ROOT,
    )  # fmt: skip


def _interrupt(proc, out: Path, n_chunks: int, sig, rng) -> None:
    """Send ``sig`` once ``k`` chunk files exist (k random in 0..n_chunks), ``d`` random
    seconds later; the process may also finish first. SIGINT waits until the process holds
    the output lock and then for ``k`` chunks of its own: a Ctrl-C during Python's start-up
    interrupts the interpreter's imports (jaxlib can crash there), not legjax."""
    parts, lock = store.parts_dir(out), store.lock_path(out)
    count = lambda: len(list(parts.glob("chunk-*.npz")))  # noqa: E731
    deadline = time.monotonic() + 120

    def wait(pred):
        while proc.poll() is None and not pred():
            assert time.monotonic() < deadline, "no progress in 120 s"
            time.sleep(0.005)

    base = 0
    if sig == signal.SIGINT:
        wait(lambda: lock.exists() and lock.read_text().strip() == str(proc.pid))
        base = count()
    k = base + int(rng.integers(0, n_chunks - base + 1))
    d = float(rng.uniform(0, 0.3))
    wait(lambda: count() >= k)
    time.sleep(d)
    if proc.poll() is None:
        proc.send_signal(sig)
    _, err = proc.communicate(timeout=120)
    rc = proc.returncode
    if sig == signal.SIGINT:  # one line, exit 130 (or it had finished: 0)
        assert rc in (130, 0), err
        assert rc == 0 or "interrupted" in err.decode()
        assert "Traceback" not in err.decode() and "Exception" not in err.decode(), err
    else:
        assert rc in (-signal.SIGKILL, 0), err
    if out.exists():  # a cube, if there is one, is always whole
        legjax.open_cube(out)


def _same(a, b) -> None:
    assert set(a.variables) == set(b.variables)
    for name in a.variables:
        assert a[name].dims == b[name].dims, name
        np.testing.assert_array_equal(a[name].values, b[name].values, err_msg=name)


def test_random_kills_and_an_interrupt_then_rerun_give_the_uninterrupted_cube(tmp_path, capsys):
    """Bug class: a kill at an unlucky moment (mid chunk write, mid cube assembly, before
    the first chunk) losing or corrupting results, or a rerun that then trusts a partial
    file. Each config is interrupted, rerun, interrupted again, and finally rerun to the
    end; its cube must equal the uninterrupted in-memory run in every value and coordinate,
    with no lock, temporary file or sweep directory left."""
    rng = np.random.default_rng(12)
    for i, (text, signals) in enumerate(CASES):
        cfg_path = tmp_path / f"c{i}.toml"
        cfg_path.write_text(text)
        out = tmp_path / f"c{i}" / "cube.nc"
        cfg = config.load(cfg_path)
        n_chunks = -(-cfg.n_runs // cfg.chunk_size)
        assert n_chunks >= 6
        for sig in signals:
            _interrupt(_start(cfg_path, out), out, n_chunks, sig, rng)
        assert cli.main(["sweep", str(cfg_path), "-o", str(out), "-q"]) == 0
        _same(legjax.open_cube(out), sweep.run_sweep(cfg))
        assert sorted(p.name for p in out.parent.iterdir()) == ["cube.nc"]
