"""The exact engine's periodic-orbit shortcut (``legjax.engine.exact``, ``max_period``):
replaying a period of the float loop once L2's state at a cycle start repeats bit for bit,
and ending an uncoupled cycle in its exact start state, must leave every result of the event
loop as it was. The reference is the event loop itself (``max_period = 0``, which
``tests/engine/test_exact.py`` checks against closed forms and the symbolic maps of
``legjax.theory``); the diagnostic ``exact.settled_batch`` shows where the shortcut was
taken, so that no comparison here passes vacuously."""

import functools

import jax
import numpy as np
import pytest

from legjax import config
from legjax.cube import reduce
from legjax.engine import exact

# Per mechanism: couplings spanning the paper's charts, from weak (slow convergence) to
# beyond the AEP (M2 chatter, M3's Zeno cascade, which spends max_events every cycle).
ALPHAS = {
    1: [-2.0, -1.1, -0.6, -0.2, -2 / 256, 0.0],
    2: [0.05, 0.25, 0.6, 1.0, 2.5],
    3: [0.05, 0.3, 0.5, 1.2, 1.9, 2.5],  # 0.05, 0.3: M3's slow regions; 1.2: region III
}


def cfg_for(mechanism: int, alpha, vbar=(0.1, 0.3, 0.55, 0.8, 1.0)) -> config.Config:
    """A small exact config from t = 0 (window 60), both starts, ICs equally spaced over
    [IPEP, IAEP] (the end points included: the knife edges of ``docs/exact.md``)."""
    return config.from_dict(
        {
            "network": {"mechanism": mechanism},
            "sweep": {
                "vbar": list(vbar),
                "alpha": [float(a) for a in alpha],
                "ic": {"num": 9, "start": ["retraction", "protraction"]},
            },
            "integrate": {"method": "exact", "transient": 0.0, "window": 60.0},
        }
    )


@functools.cache
def _settled_fn(n_cycles: int, max_period: int):
    return jax.jit(lambda *a: exact.settled_batch(*a, n_cycles=n_cycles, max_period=max_period))


def with_shortcut(args, n_cycles: int, max_period: int = exact.MAX_PERIOD):
    """``(results, settled)`` of ``exact.settled_batch`` as numpy (float64)."""
    with jax.enable_x64(True):
        res, settled = _settled_fn(n_cycles, max_period)(*args)
        return {f: np.asarray(getattr(res, f)) for f in res._fields}, np.asarray(settled)


def assert_same(on, off):
    """Counts and end modes exact; phases (circularly), resultants and end positions to
    1e-12."""
    for f in ("cycles", "undefined", "onsets", "chatter", "prot"):
        np.testing.assert_array_equal(on[f], off[f], err_msg=f)
    for f in ("phase", "resultant"):
        np.testing.assert_array_equal(np.isnan(on[f]), np.isnan(off[f]), err_msg=f)
    d = reduce.circ_distance(on["phase"], off["phase"])
    assert np.nanmax(np.abs(d), initial=0) <= 1e-12
    np.testing.assert_allclose(on["resultant"], off["resultant"], rtol=0, atol=1e-12)
    np.testing.assert_allclose(on["x"], off["x"], rtol=0, atol=1e-12)


@pytest.mark.parametrize("mechanism", [1, 2, 3])
def test_shortcut_leaves_the_event_loop_results_unchanged(mechanism):
    """M1-M3 over weak to beyond-the-AEP couplings, both starts, ICs at the IPEP and IAEP:
    the shortcut (through ``run_chunks``, the sweep's path) must give the event loop's cube.
    Catches a replay of the wrong stored cycle, a state that moves after the window, and a
    snapped "uncoupled" cycle that was not one (alpha = 0 from the IPEP, where rounding puts
    a second onset just before T1: snapping it made every window cycle undefined). The
    shortcut must also be taken, inside the window, for most runs (M3: some)."""
    cfg = cfg_for(mechanism, ALPHAS[mechanism])
    args, _, n_cycles = exact.pair_grid(cfg)
    off = exact.run_chunks(args, n_cycles, chunk_size=4096, max_period=0)
    on = exact.run_chunks(args, n_cycles, chunk_size=4096)
    assert_same(on, off)
    _, settled = with_shortcut(args, n_cycles)
    k_lo, k_hi = args[3], args[4]
    inside = (settled >= k_lo) & (settled <= k_hi)
    assert inside.mean() > (0.15 if mechanism == 3 else 0.6)


def test_replay_counted_from_the_right_cycle():
    """M1 runs settle after 1-5 cycles; the window's first cycle k_lo is swept over 1..8
    (same runs, k_hi = k_lo + 6): each window starts before, at or after the settling
    cycle. A replay that began a cycle early or late, or replayed the cycle before the
    repeating one (an off-by-one in the stored period), shifts the phases or counts of the
    windows that start next to the settling cycle."""
    cfg = cfg_for(1, [-1.6, -0.6, -0.2, -0.05], vbar=(0.8, 1.0))
    args, _, n_cycles = exact.pair_grid(cfg)
    reps = 8
    k_lo = np.repeat(np.arange(1, reps + 1, dtype=np.int32), len(args[0]))
    rows = jax.tree_util.tree_map(lambda a: np.concatenate([a] * reps), args[:3])
    args = (*rows, k_lo, k_lo + 6)
    n_cycles = reps + 7
    off = exact.run_chunks(args, n_cycles, chunk_size=4096, max_period=0)
    on, settled = with_shortcut(args, n_cycles)
    assert_same(on, off)
    assert (settled == k_lo).any() and (settled == k_lo + 1).any() and (settled < k_lo).any()


def test_replay_picks_the_matching_entry():
    """``exact._replay`` on a hand-made store of four past cycles (most recent first): a
    start state equal to entry j's (j = 0..3, period j + 1) returns entry j's cycle; one
    that differs from every entry by one ulp, or only in the mode, returns no hit. Catches an
    off-by-one in the stored period and a float compare that is not bit for bit (-0.0 vs
    0.0)."""
    with jax.enable_x64(True):
        xs = np.array([0.25, -0.0, 0.75, -0.5])
        prots = np.array([False, True, False, True])

        def entry(j):
            return exact._Past(exact._bits(jax.numpy.asarray(xs[j])), prots[j], 10.0 + j,
                               False, j, 0, True, float(j), 0.0)  # fmt: skip

        past = tuple(entry(j) for j in range(4))
        for j in range(4):
            hit, old = exact._replay(jax.numpy.asarray(xs[j]), prots[j], past)
            assert bool(hit) and int(old.onsets) == j and float(old.x_end) == 10.0 + j
        for x, prot in [(np.nextafter(0.25, 1), False), (0.25, True), (0.0, True)]:
            hit, _ = exact._replay(jax.numpy.asarray(x), prot, past)
            assert not bool(hit)
