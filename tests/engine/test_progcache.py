"""The disk cache of compiled programs (``legjax.engine.progcache``): a later process loads
the executable instead of compiling, never gets another program's, and a broken cache costs
a compile, never a result. "A later process" is a fresh ``CachedJit`` (its in-memory table
empty) with ``Lowered.compile`` made to fail, so a test passes only if the disk served it."""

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
    # x * 3 in float32 is one program in or out of the x64 scope (the same StableHLO): it
    # is shared on disk, as it should be; x * 5 and the float64 x * 3 are entries of their own
    assert len(list(cache.glob("*" + progcache.SUFFIX))) == 3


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
    first = exact.run_chunks(args, n_cycles, chunk_size=64)
    monkeypatch.setattr(exact, "_CACHE", {})  # a fresh process: no kernel in memory
    simulate._kernel_fn.cache_clear()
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
