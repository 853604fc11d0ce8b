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
from conftest import exact_pair_cfg

from legjax import config
from legjax.cube import reduce
from legjax.engine import exact

# Per mechanism: couplings spanning the paper's charts, from weak (slow convergence) to
# beyond the AEP (M2 chatter, M3's Zeno cascade, which spends max_events every cycle).
ALPHAS = {
    1: [-2.0, -1.1, -0.6, -0.2, -2 / 256, 0.0],
    # not 1.9 = D - c IAEP: see test_shortcut_keeps_the_exact_branch_at_a_tie
    2: [0.05, 0.25, 0.6, 1.0, 1.5, 2.5],
    3: [0.05, 0.3, 0.5, 1.2, 1.9, 2.5],  # 0.05, 0.3: M3's slow regions; 1.2: region III
}


@functools.cache
def _settled_fn(n_cycles: int, max_period: int):
    return jax.jit(lambda *a: exact.settled_batch(*a, n_cycles=n_cycles, max_period=max_period))


def with_shortcut(args, n_cycles: int, max_period: int = 4):
    """``(results, settled)`` of ``exact.settled_batch`` as numpy (float64)."""
    with jax.enable_x64(True):
        res, settled = _settled_fn(n_cycles, max_period)(*args)
        return {f: np.asarray(getattr(res, f)) for f in res._fields}, np.asarray(settled)


def cycle_position(x, prot, ipep: float = -1.0, iaep: float = 1.0):
    """L2's state as a point of an uncoupled leg's cycle, in [0, 2): protracting from the IPEP
    (0) to the IAEP (1), then retracting back (2 = 0). (IPEP, retracting) and (IPEP,
    protracting) are the same point, the onset instant."""
    d = iaep - ipep
    return np.mod(np.where(prot, (x - ipep) / d, 1 + (iaep - x) / d), 2.0)


def assert_same(on, off):
    """Counts exact; phases (circularly), resultants and end states to 1e-12, the end state
    as a point of the cycle (at the IPEP the two modes are the same point: which one a run
    ends in is decided by rounding there, with or without the shortcut)."""
    for f in ("cycles", "undefined", "onsets", "chatter"):
        np.testing.assert_array_equal(on[f], off[f], err_msg=f)
    for f in ("phase", "resultant"):
        np.testing.assert_array_equal(np.isnan(on[f]), np.isnan(off[f]), err_msg=f)
    d = reduce.circ_distance(on["phase"], off["phase"])
    assert np.nanmax(np.abs(d), initial=0) <= 1e-12
    np.testing.assert_allclose(on["resultant"], off["resultant"], rtol=0, atol=1e-12)
    u_on, u_off = (cycle_position(r["x"][:, 1], r["prot"][:, 1]) for r in (on, off))
    assert np.abs(np.mod(u_on - u_off + 1.0, 2.0) - 1.0).max() <= 1e-12


@pytest.mark.parametrize("mechanism", [1, 2, 3])
def test_shortcut_leaves_the_event_loop_results_unchanged(mechanism):
    """M1-M3 over weak to beyond-the-AEP couplings, both starts, ICs at the IPEP and IAEP:
    the shortcut must give the event loop's cube.
    Catches a replay of the wrong stored cycle, a state that moves after the window, and a
    snapped "uncoupled" cycle that was not one (alpha = 0 from the IPEP, where rounding puts
    a second onset just before T1: snapping it made every window cycle undefined). The
    shortcut must also be taken, inside the window, for most runs (M3: some)."""
    cfg = exact_pair_cfg(mechanism, ALPHAS[mechanism])
    args, _, n_cycles = exact.pair_grid(cfg)
    off = exact.run_chunks(args, n_cycles, chunk_size=4096, max_period=0)
    on, settled = with_shortcut(args, n_cycles)
    assert_same(on, off)
    k_lo, k_hi = args[3], args[4]
    inside = (settled >= k_lo) & (settled <= k_hi)
    assert inside.mean() > (0.15 if mechanism == 3 else 0.6)


def test_replay_counted_from_the_right_cycle():
    """M1 runs settle after 1-5 cycles; the window's first cycle k_lo is swept over 1..8
    (same runs, k_hi = k_lo + 6): each window starts before, at or after the settling
    cycle. A replay that began a cycle early or late, or replayed the cycle before the
    repeating one (an off-by-one in the stored period), shifts the phases or counts of the
    windows that start next to the settling cycle."""
    cfg = exact_pair_cfg(1, [-1.6, -0.6, -0.2, -0.05], vbar=(0.8, 1.0))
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


def test_replay_finds_the_period_bit_for_bit():
    """``exact._replay`` on a hand-made store of four past cycles per run (slot j: j + 1
    cycles back): a start state equal to slot j's has period j + 1 (the most recent slot
    when several match); one that differs from every slot by one ulp, or only in the mode,
    or is -0.0 against a stored 0.0, has none. Catches an off-by-one in the period (which
    ``_fill`` would turn into the wrong stored cycle) and a float compare that is not bit
    for bit."""
    with jax.enable_x64(True):
        jnp = jax.numpy
        xs = jnp.asarray([0.25, 0.0, 0.75, 0.25])
        prots = jnp.asarray([False, True, False, False])
        past = exact._Past(exact._bits(xs)[None], prots[None], None)
        x = jnp.asarray([0.25, 0.0, 0.75, np.nextafter(0.25, 1), 0.25, -0.0])
        prot = jnp.asarray([False, True, False, False, True, True])
        got = exact._replay(
            x,
            prot,
            past._replace(xbits=jnp.tile(past.xbits, (6, 1)), prot=jnp.tile(past.prot, (6, 1))),
        )
        np.testing.assert_array_equal(np.asarray(got), [1, 2, 3, 0, 0, 0])


def test_compacted_event_loop_equals_the_full_width_one():
    """A batch of 2,048 runs with lane compaction goes through ``exact._cascade``'s
    compacted batch (256 lanes) once few runs still need the event loop; without it, never.
    Both must give the same results, bit for bit (the same arithmetic per run), with the
    shortcut: catches a gather or scatter of the wrong lanes, filler lanes that run or are
    written back, and a cycle counter that does not carry across levels."""
    cfg = config.from_dict(
        {
            "network": {"mechanism": 1},
            "sweep": {
                "vbar": {"start": 0.1, "stop": 1.0, "num": 8},
                "alpha": [-1.5, -0.4, -0.1, -0.02],
                "ic": {"num": 32, "start": ["retraction", "protraction"]},
            },  # fmt: skip
            "integrate": {"method": "exact", "transient": 0.0, "window": 60.0},
        }
    )
    args, _, n_cycles = exact.pair_grid(cfg)
    assert len(args[0]) == 2048 and exact._levels(2048) == [256]
    with jax.enable_x64(True):
        out = {}
        for compact in (True, False):
            fn = jax.jit(lambda *a, c=compact: exact.settled_batch(
                *a, n_cycles=n_cycles, max_period=4, compact=c))  # fmt: skip
            res, settled = fn(*args)
            out[compact] = {f: np.asarray(getattr(res, f)) for f in res._fields}
    for f in out[True]:
        np.testing.assert_array_equal(out[True][f], out[False][f], err_msg=f)
    assert (np.asarray(settled) > 2).any()  # runs left for the compacted batch


def test_shortcut_keeps_the_exact_branch_at_a_tie():
    """M2, alpha2 = 1.9 = D - c IAEP, vbar = 0.1, L2 starting as L1 (IPEP, protracting): L2
    moves as L1 and every event is a tie that the spec decides (``docs/exact-spec.md``: an
    event at a segment end belongs to the next segment, one at T1 to the next cycle). Exactly,
    L2 reaches the IAEP at Tp, retracts to the window's PEP 0.9 just as the window closes (no
    onset), and switches at the IPEP at T1: every window cycle has its one onset at s = 0,
    phase 0, resultant 1 (closed form). The float loop ends cycle 0 four ulps off and takes
    another branch in cycle 1 (phase 0.136); the shortcut, which ends that uncoupled cycle in
    its exact start state, must give the exact answer."""
    cfg = exact_pair_cfg(2, [1.9], vbar=[0.1], window=200.0)
    args, shape, n_cycles = exact.pair_grid(cfg)
    on, _ = with_shortcut(args, n_cycles)
    i = int(np.ravel_multi_index((1, 0, 0, 0), shape))  # protraction start, x0 = IPEP
    assert args[0][i] == cfg.ipep and args[1][i]
    want = args[4][i] - args[3][i] + 1
    assert on["cycles"][i, 0] == want and on["undefined"][i, 0] == 0 and want > 3
    assert abs(reduce.circ_distance(on["phase"][i, 0], 0.0)) <= 1e-12
    assert abs(on["resultant"][i, 0] - 1.0) <= 1e-12


def test_fill_counts_each_residue_of_the_period():
    """``exact._fill`` against a plain Python loop over the window cycles (an independent
    count): runs frozen at cycle K with period p = 1..4, windows starting before and after K,
    stored cycles with distinct onsets, chatter, cos/sin and one undefined. Cycle k >= K
    repeats the stored cycle K - p + ((k - K) mod p), i.e. slot p - 1 - ((k - K) mod p); the
    end state is that of the cycle repeated at k_hi. Catches a fill off by one cycle (a
    residue shifted, a window cycle counted twice or missed) and the wrong end state."""
    rng = np.random.default_rng(16)
    cases = [
        (K, per, lo, hi)
        for K in (1, 3, 6)
        for per in (1, 2, 3, 4)
        for lo, hi in ((1, 9), (4, 12), (7, 7), (2, 5))  # fmt: skip
        if K <= hi
    ]
    n, slots = len(cases), 4
    K, per, k_lo, k_hi = (np.array(c, np.int32) for c in zip(*cases, strict=True))
    defined = rng.random((n, slots)) < 0.8
    stored = exact._Out(
        x_end=rng.uniform(-1, 1, (n, slots)), prot_end=rng.random((n, slots)) < 0.5,
        onsets=rng.integers(0, 3, (n, slots)).astype(np.int32),
        chatter=rng.integers(0, 2, (n, slots)).astype(np.int32), defined=defined,
        cos=rng.uniform(-1, 1, (n, slots)), sin=rng.uniform(-1, 1, (n, slots)),
    )  # fmt: skip
    past = exact._Past(np.zeros((n, slots), np.int64), np.zeros((n, slots), bool), stored)
    acc0 = (rng.uniform(-3, 3, n), rng.uniform(-3, 3, n), *(np.full(n, 2, np.int32),) * 5)
    ln = exact._Lanes(np.zeros(n), np.zeros(n, bool), acc0, past, K, per)
    with jax.enable_x64(True):
        out = exact._fill(jax.tree_util.tree_map(jax.numpy.asarray, ln), k_lo, k_hi, slots)
    got = [np.asarray(a) for a in out.acc]
    for r in range(n):
        want = [float(acc0[0][r]), float(acc0[1][r]), 2, 2, 2, 2, 2]
        x_end = None
        for k in range(K[r], k_hi[r] + 1):
            j = per[r] - 1 - (k - K[r]) % per[r]
            x_end = (stored.x_end[r, j], stored.prot_end[r, j])
            if k < k_lo[r]:
                continue
            if stored.defined[r, j]:
                want[0] += stored.cos[r, j]
                want[1] += stored.sin[r, j]
                want[2] += 1
            else:
                want[3] += 1
            want[4] += 1
            want[5] += stored.onsets[r, j]
            want[6] += stored.chatter[r, j]
        np.testing.assert_allclose([g[r] for g in got[:2]], want[:2], rtol=0, atol=1e-12)
        assert [int(g[r]) for g in got[2:]] == want[2:], cases[r]
        assert (float(out.x[r]), bool(out.prot[r])) == x_end, cases[r]


@pytest.mark.parametrize(
    "vbar, a", [(2.0, (-3.0, 0.0, 0.0)), (3.0, (-4.0, 0.0, 0.0)), (2.0, (-3.0, 0.0, -1.0))]
)
def test_a_cycle_from_below_the_ipep_is_not_snapped_as_uncoupled(vbar, a):
    """M1 under -D/vbar: L2 can end a cycle protracting far below the IPEP, and spend the whole
    next cycle protracting, with no switch at all. That cycle is not the identity (an
    uncoupled leg returns to its start only from its own cycle, in [IPEP, IAEP]); snapping it
    to its start made the shortcut replay it forever: NaN phases in every window cycle, the
    default settings' result for most of these runs. The event loop (max_period = 0) is the
    reference; one run is checked against the rational computation by hand: from
    (0.27392337, retracting) at (2, -3) the cycles end at -2.72607663 (protracting: the IPEP
    + a1 ramp), then -2.72607663 + v_p T1 = 0.27392337 (protraction only), then settle on
    -0.54784674 with onset phase 0.84928224666... (ratsim in /tmp, Fractions)."""
    x0 = np.concatenate([np.linspace(-0.95, 0.95, 9), [0.27392337]])
    n = len(x0)
    t1 = exact.period(vbar, 1.0, 1.0, -1.0)
    lo, hi = exact.window_cycles(np.array([t1]), 10 * t1, 20 * t1)
    args = (np.tile(x0, 2), np.repeat([False, True], n),
            exact.params(np.full(2 * n, vbar), np.tile(a, (2 * n, 1))),
            np.full(2 * n, lo[0]), np.full(2 * n, hi[0]))  # fmt: skip
    n_cycles = int(hi[0]) + 1
    off = exact.run_chunks(args, n_cycles, chunk_size=4096, max_period=0)
    on, _ = with_shortcut(args, n_cycles, max_period=1)
    assert_same(on, off)
    assert np.isfinite(off["phase"]).mean() > 0.5
    if a == (-3.0, 0.0, 0.0):
        assert abs(reduce.circ_distance(on["phase"][n - 1, 0], 0.8492822466666666)) < 1e-12
