"""The disk cache of compiled programs (``legjax.engine.progcache``): a later process loads
the executable instead of compiling, never gets another program's, and a broken cache costs
a compile, never a result. "A later process" is a fresh ``CachedJit`` (its in-memory table
empty) with ``Lowered.compile`` made to fail, so a test passes only if the disk served it."""

import logging
import os

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from legjax.engine import exact, progcache, simulate
from tests.conftest import exact_pair_cfg


@pytest.fixture
def cache(tmp_path, monkeypatch):
    monkeypatch.setenv("LEGJAX_PROGRAM_CACHE", str(tmp_path / "programs"))
    return tmp_path / "programs"


@pytest.fixture
def no_compile(monkeypatch):
    """Make every compilation fail from here on (what a cache hit must not need)."""

    def fail(self, *a, **k):
        raise AssertionError("compiled although the program was on disk")

    return lambda: monkeypatch.setattr(jax.stages.Lowered, "compile", fail)


def _poly(k):
    return progcache.CachedJit(jax.jit(lambda x: x * k + 1.0))


def test_a_later_process_loads_the_program_instead_of_compiling(cache, no_compile):
    """Bug caught: a key that changes between processes (an object id, a path) or a store
    that never lands, so every process compiles again. Expected: 3 x + 1 in numpy."""
    x = np.arange(-4.0, 4.0)  # exact in float32 too (jax outside the x64 scope)
    np.testing.assert_array_equal(_poly(3.0)(x), 3.0 * x + 1.0)
    assert len(list(cache.glob("*" + progcache.SUFFIX))) == 1
    no_compile()
    np.testing.assert_array_equal(_poly(3.0)(x), 3.0 * x + 1.0)


def test_another_program_or_dtype_is_never_served_a_cached_one(cache):
    """Bug caught: a key too coarse (the signature alone, not the program), which would hand
    x * 5 the executable of x * 3 with the same shapes, or a float32 call the float64 one.
    Expected values from numpy."""
    x = np.arange(-4.0, 4.0)  # exact in float32 too (jax outside the x64 scope)
    _poly(3.0)(x)
    np.testing.assert_array_equal(_poly(5.0)(x), 5.0 * x + 1.0)
    with jax.enable_x64(True):
        y = _poly(3.0)(x)
        z = _poly(3.0)(x.astype(np.float32))
    assert y.dtype == np.float64 and z.dtype == np.float32
    np.testing.assert_array_equal(y, 3.0 * x + 1.0)
    # four programs: the JAX configuration is part of the key, so even x * 3 in float32
    # inside the x64 scope (the same StableHLO as outside) is an entry of its own
    assert len(list(cache.glob("*" + progcache.SUFFIX))) == 4


def test_a_corrupt_entry_is_compiled_again_and_replaced(cache, no_compile):
    """Bug caught: a truncated entry (a crash mid-write elsewhere, a full disk) raising in the
    user's sweep, or staying broken so that every later process recompiles."""
    x = np.arange(5.0)
    _poly(2.0)(x)
    (entry,) = cache.glob("*" + progcache.SUFFIX)
    entry.write_bytes(b"not a pickled executable")
    np.testing.assert_array_equal(_poly(2.0)(x), 2.0 * x + 1.0)
    no_compile()
    np.testing.assert_array_equal(_poly(2.0)(x), 2.0 * x + 1.0)


@pytest.mark.parametrize("setting", ["off", "0", ""])
def test_turned_off_nothing_is_written(tmp_path, monkeypatch, setting):
    """Bug caught: the opt-out ignored, writing under the user's cache directory anyway."""
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    monkeypatch.setenv("LEGJAX_PROGRAM_CACHE", setting)
    assert progcache.cache_dir() is None
    np.testing.assert_array_equal(_poly(4.0)(np.ones(3)), np.full(3, 5.0))
    assert list(tmp_path.iterdir()) == []


def test_an_unusable_cache_directory_still_computes(tmp_path, monkeypatch):
    """Bug caught: an OSError from a cache path that cannot be a directory (here a file)
    failing the sweep instead of costing a compile."""
    blocker = tmp_path / "file"
    blocker.write_text("")
    monkeypatch.setenv("LEGJAX_PROGRAM_CACHE", str(blocker / "programs"))
    np.testing.assert_array_equal(_poly(4.0)(np.ones(3)), np.full(3, 5.0))


def test_eviction_removes_the_least_recently_used_first(tmp_path):
    """Bug caught: eviction by name or newest first, or past the cap. Expected: by hand, six
    100-byte entries with mtimes 1..6 and a 250-byte cap keep the two newest."""
    for k in range(1, 7):
        p = tmp_path / f"e{k}{progcache.SUFFIX}"
        p.write_bytes(b"x" * 100)
        os.utime(p, (k, k))
    (tmp_path / "other.txt").write_bytes(b"y" * 1000)  # not an entry: never deleted
    progcache._evict(tmp_path, 250)
    assert sorted(p.name for p in tmp_path.iterdir()) == [
        f"e5{progcache.SUFFIX}", f"e6{progcache.SUFFIX}", "other.txt"]  # fmt: skip


def test_the_exact_engine_gives_identical_runs_from_a_cached_program(cache, no_compile,
                                                                      monkeypatch):  # fmt: skip
    """Bug caught: a deserialised executable that differs from the compiled one (another
    sharding over the devices, lost outputs). Expected: the same engine compiled in this
    process, every field bit for bit."""
    cfg = exact_pair_cfg(1, [-0.5], vbar=(0.4, 0.8))
    args, _, n_cycles = exact.pair_grid(cfg)

    def fresh_process():  # no kernel in memory (an earlier test may have compiled it)
        monkeypatch.setattr(exact, "_CACHE", {})
        simulate._kernel_fn.cache_clear()

    fresh_process()
    first = exact.run_chunks(args, n_cycles, chunk_size=64)
    fresh_process()
    no_compile()
    again = exact.run_chunks(args, n_cycles, chunk_size=64)
    assert first.keys() == again.keys()
    for k in first:
        np.testing.assert_array_equal(first[k], again[k], err_msg=k)


def test_a_call_inside_the_x64_scope_is_keyed_apart_from_one_outside(cache):
    """Bug caught: the thread's jax_enable_x64 missing from the in-memory key, so a float64
    call after a float32 one reuses the float32 executable (inputs silently truncated)."""
    f = progcache.CachedJit(jax.jit(lambda x: jnp.sum(x)))
    x = np.array([1.0, 2.0**-30, -1.0])
    assert f(x).dtype == np.float32
    with jax.enable_x64(True):
        assert f(x) == 2.0**-30


def _run_in_fresh_process(tmp_path, env_extra: dict) -> dict:
    """A child process calling one cached program: its result and how often it compiled."""
    import json
    import subprocess
    import sys

    script = """
import json, sys
import jax, jax.numpy as jnp, numpy as np
from legjax.engine import progcache
n = [0]
real = jax.stages.Lowered.compile
def counting(self, *a, **k):
    n[0] += 1
    return real(self, *a, **k)
jax.stages.Lowered.compile = counting
y = np.linspace(0, 1, 64, dtype=np.float32) + np.float32(1e-3)
f = progcache.CachedJit(jax.jit(lambda y: jnp.sum(y * 1e7) - jnp.sum(y) * 1e7))
print(json.dumps({"value": float(f(y)), "compiles": n[0]}))
"""
    env = {**os.environ, "LEGJAX_PROGRAM_CACHE": str(tmp_path / "programs"), **env_extra}
    r = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, env=env,
                       check=True)  # fmt: skip
    return json.loads(r.stdout.strip().splitlines()[-1])


def test_compiler_flags_are_part_of_the_key(tmp_path):
    """Bug caught (found in review): XLA_FLAGS missing from the disk key, so a program
    compiled with fast math in one process was loaded by a process without it and gave
    another sum. Expected: the second process without flags compiles its own program and
    gets what a third, cache-free process gets."""
    fast = {"XLA_FLAGS": "--xla_cpu_enable_fast_math=true"}
    assert _run_in_fresh_process(tmp_path, fast)["compiles"] == 1
    plain = _run_in_fresh_process(tmp_path, {"XLA_FLAGS": ""})
    ref = _run_in_fresh_process(tmp_path, {"XLA_FLAGS": "", "LEGJAX_PROGRAM_CACHE": "off"})
    assert plain["compiles"] == 1 and plain["value"] == ref["value"]


def test_a_weak_scalar_and_a_strong_one_are_keyed_apart(cache):
    """Bug caught (found in review): weak types missing from the in-memory key, so a
    strongly typed float32 scalar reused the program traced for a weak one and the result
    took the array's float16. Expected dtypes: JAX's promotion rules."""
    f = progcache.CachedJit(jax.jit(lambda a, b: a * b))
    h = np.ones(3, np.float16)
    assert f(jnp.asarray(2.0), h).dtype == np.float16  # weak scalar: the array's type
    assert f(jnp.asarray(2.0, dtype=np.float32), h).dtype == np.float32


def test_under_a_transformation_the_call_goes_to_jit(cache):
    """Bug caught (found in review): a CachedJit inside jax.jit, vmap or grad (or under
    disable_jit) raising, where the jax.jit it stands for composes. Expected: d/dx 3x^2 + 1
    = 6x, by hand."""
    f = progcache.CachedJit(jax.jit(lambda x: 3.0 * x * x + 1.0))
    assert float(jax.grad(f)(2.0)) == 12.0
    np.testing.assert_array_equal(jax.vmap(f)(np.arange(3.0)), 3.0 * np.arange(3.0) ** 2 + 1)
    with jax.disable_jit():
        assert float(f(1.0)) == 4.0


def test_a_read_only_cache_still_serves_its_entries(cache, no_compile, monkeypatch):
    """Bug caught (found in review): the access-time update raising on a read-only cache
    and the loaded program thrown away, so every process compiled again."""
    x = np.arange(4.0)
    _poly(7.0)(x)

    def read_only(*a, **k):
        raise OSError(30, "Read-only file system")

    monkeypatch.setattr(os, "utime", read_only)
    no_compile()
    np.testing.assert_array_equal(_poly(7.0)(x), 7.0 * x + 1.0)


def test_a_directory_others_may_write_to_is_not_used(tmp_path, monkeypatch):
    """Bug caught: unpickling entries from a directory another user could have written
    (code execution in the user's process). Expected: a warning, nothing read or written."""
    shared = tmp_path / "shared"
    shared.mkdir(mode=0o777)
    shared.chmod(0o777)
    monkeypatch.setenv("LEGJAX_PROGRAM_CACHE", str(shared))
    seen: list[str] = []
    catch = logging.Handler()
    catch.emit = lambda record: seen.append(record.getMessage())
    logger = logging.getLogger("legjax")
    logger.addHandler(catch)
    try:
        np.testing.assert_array_equal(_poly(3.0)(np.ones(2)), np.full(2, 4.0))
    finally:
        logger.removeHandler(catch)
    assert list(shared.iterdir()) == []
    assert any("writable by others" in m for m in seen)
