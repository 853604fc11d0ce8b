"""The exact engine's run queue (``exact._queue``, ``lanes``: what ``exact.run_chunks`` uses)
and the periodicity test at the end of a cycle (``exact._step``).

The queue feeds a batch's runs through a fixed buffer of lanes, each lane at its own cycle,
retiring a run once it is periodic or its window is over and refilling the lane with the next
run. The per-run arithmetic is the full-width loop's, cycle for cycle, so the reference is the
full-width loop itself (``lanes = 0``), bit for bit; the settling cycle is checked against a
brute-force iteration of one run's cycles (``exact._cycle``) in Python. The rows the queue
is fed (``exact.pair_rows``) are checked against the Euler grid's runs."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import exact_pair_cfg

from legjax import config
from legjax.engine import exact, simulate

# Weak (slow settling) to beyond-the-AEP couplings (M3 2.5: the Zeno cascade, chatter).
ALPHAS = {1: [-2.0, -0.6, -2 / 256, 0.0], 3: [0.05, 0.3, 1.2, 2.5]}


def results(args, n_cycles: int, max_period: int, lanes: int):
    """``exact.settled_batch`` as numpy, float64: ``(fields, settled)``."""
    with jax.enable_x64(True):
        kw = {"n_cycles": n_cycles, "max_period": max_period, "lanes": lanes}
        fn = jax.jit(lambda *a: exact.settled_batch(*a, **kw))
        res, settled = fn(*args)
        return {f: np.asarray(getattr(res, f)) for f in res._fields}, np.asarray(settled)


def test_queue_equals_the_full_width_loop_bit_for_bit():
    """M1 and M3 runs in one batch (weak to beyond-the-AEP couplings: fast and slow settling,
    M3's Zeno cascade with chatter every cycle), both starts, 2 x 108 runs through 24 lanes
    (not a divisor: the last refill is partial), with max_period 4 and 0. Every field and the
    settling cycle must equal the full-width loop's exactly. Catches a lane refilled with the
    wrong run or not reset (cycle counter, sums, stored cycles), a result scattered to the
    wrong run, a run retired twice or with its periodic rest (``_fill``) added twice or
    never, and a queue that stops before its last runs."""
    grids = [
        exact.pair_grid(exact_pair_cfg(m, ALPHAS[m], vbar=(0.3, 0.55, 1.0), window=40.0))
        for m in (1, 3)
    ]
    assert grids[0][2] == grids[1][2]  # the same speeds: one static cycle count
    args = jax.tree_util.tree_map(lambda *a: np.concatenate(a), grids[0][0], grids[1][0])
    n_cycles = grids[0][2]
    for max_period in (4, 0):
        ref, s_ref = results(args, n_cycles, max_period, 0)
        got, s_got = results(args, n_cycles, max_period, 24)
        for f in ref:
            np.testing.assert_array_equal(got[f], ref[f], err_msg=f"{f}, {max_period}")
        np.testing.assert_array_equal(s_got, s_ref)
        if max_period:  # the periodic rest of many runs' windows is filled in
            assert ((s_ref >= 0) & (s_ref < np.asarray(args[4]))).mean() > 0.2


def test_settling_cycle_is_the_first_repeated_start_state():
    """M1, max_period 1: ``settled`` must be the first cycle ``K`` whose start state equals,
    bit for bit, the start state of cycle ``K - 1``, with ``K <= k_hi``, as a brute-force
    iteration of ``exact._cycle`` run by run finds it (an uncoupled cycle ending in its exact
    start state, ``exact._events``' snapping, mirrored here). Catches an off-by-one in the test
    made at the end of each cycle (settling a cycle early or late, or past ``k_hi``)."""
    cfg = exact_pair_cfg(1, [-1.2, -0.3, -2 / 256], vbar=(0.3, 1.0), window=40.0)
    args, _, n_cycles = exact.pair_grid(cfg)
    pick = np.arange(0, len(args[0]), 5)
    args = jax.tree_util.tree_map(lambda a: np.asarray(a)[pick], args)
    _, settled = results(args, n_cycles, 1, 8)
    x0, prot0, p, k_lo, k_hi = args
    expect = []
    with jax.enable_x64(True):
        cyc = jax.jit(lambda x, pr, q: exact._cycle(x, pr, q, exact._segments(q, x.dtype), True))
        for r in range(len(x0)):
            q = jax.tree_util.tree_map(lambda a, r=r: a[r], p)
            x, pr, k_set = jnp.asarray(x0[r]), jnp.asarray(prot0[r]), -1
            for k in range(min(int(k_hi[r]), n_cycles - 1)):
                c, free = cyc(x, pr, q)
                nx = jnp.where(free & (c.prot == pr), x, c.x)  # the exact end state
                if exact._bits(nx) == exact._bits(x) and bool(c.prot == pr):
                    k_set = k + 1
                    break
                x, pr = nx, c.prot
            expect.append(k_set)
    np.testing.assert_array_equal(settled, expect)
    assert (settled > 1).any() and (settled == -1).any()


@pytest.mark.parametrize("dtype", ["float64", "float32"])
def test_rows_are_the_euler_grids_runs(dtype):
    """``exact.pair_rows`` builds each chunk from the grid axes directly: its rows must be the
    Euler grid's runs (``simulate.pair_grid``: L2's start, its mode, the coupling
    ``alpha[:, k, 0, 1]``, ``u_r = vbar v_p`` in the engine's dtype) and its window cycles
    ``window_cycles`` of each run's own period, for whole grids and a chunk that starts and
    ends inside an axis. Catches a permuted axis, a value cast before (not after) the
    product, and per-speed quantities indexed by the wrong axis."""
    cfg = config.from_dict(
        {
            "network": {"mechanism": 2},
            "sweep": {
                "vbar": {"start": 0.2, "stop": 1.0, "num": 5},
                "alpha": [0.1, 0.7, 1.3],
                "ic": {"num": 7, "start": ["retraction", "protraction"]},
            },
            "integrate": {"method": "exact", "transient": 15.0, "window": 60.0,
                          "dtype": dtype},
        }
    )  # fmt: skip
    state, sp, shape = simulate.pair_grid(cfg)
    rows, shape_x, n_cycles = exact.pair_rows(cfg)
    assert shape_x == shape and rows.n == state.x.shape[0]
    vbar = np.asarray(cfg.vbar, np.float64)[np.unravel_index(np.arange(rows.n), shape)[2]]
    k_lo, k_hi = exact.window_cycles(exact.period(vbar, cfg.vp, cfg.iaep, cfg.ipep),
                                     cfg.transient, cfg.window)  # fmt: skip
    assert n_cycles == k_hi.max() + 1
    for lo, hi in ((0, rows.n), (11, 96)):
        x, prot, p, klo, khi = rows(lo, hi)
        np.testing.assert_array_equal(x, state.x[lo:hi, 1])
        np.testing.assert_array_equal(prot, state.prot[lo:hi, 1])
        np.testing.assert_array_equal(p.a, sp.alpha[lo:hi, :, 0, 1])
        np.testing.assert_array_equal(p.ur, (vbar[lo:hi] * cfg.vp).astype(dtype))
        assert x.dtype == p.ur.dtype == p.a.dtype == np.dtype(dtype)
        np.testing.assert_array_equal(klo, k_lo[lo:hi])
        np.testing.assert_array_equal(khi, k_hi[lo:hi])
