"""The event-to-event Euler path (``legjax.engine.euler_events``) against the numpy baseline
(``legjax.engine.reference``, the expected values: it steps every step) and the step-by-step
scan, run by run: onsets, cycles, last onsets, chatter and final states must be identical.

The increments are chosen so that the knife edges of the closed-form jump are really crossed:
positions landing exactly on 0, on powers of two (binade edges) and on the thresholds, and
an increment that is a rounding tie in one binade."""

import numpy as np
import pytest
from conftest import small_cfg

from legjax.engine import euler_events, reference, simulate
from legjax.engine.model import LegState, StepParams

COUNTS = ("cycles", "undefined", "chatter", "x", "prot")


def _runs(x0, prot0, dxp, dxr, alpha, mechanism, n_transient, n_window, dtype="float64",
          scan=False):  # fmt: skip
    """(events, scan or None, baseline) results of one set of pair runs: leg 0 from (IPEP,
    True), leg 1 from (x0, prot0); dxp, dxr, alpha (runs,)."""
    x0, prot0, dxp, dxr, alpha = np.broadcast_arrays(*(np.asarray(a) for a in
                                                     (x0, prot0, dxp, dxr, alpha)))  # fmt: skip
    runs = len(x0)
    x = np.stack([np.full(runs, -1.0), x0], axis=1).astype(dtype)
    prot = np.stack([np.ones(runs, bool), prot0.astype(bool)], axis=1)
    a = np.zeros((runs, 3, 2, 2), dtype)
    a[:, mechanism - 1, 0, 1] = alpha
    params = StepParams(dxp=dxp.astype(dtype), dxr=dxr.astype(dtype), alpha=a,
                        pattern=((mechanism - 1, 0, 1),))  # fmt: skip
    kw = dict(n_transient=n_transient, n_window=n_window)
    out = []
    for events in (True, False)[: 1 + scan]:
        fn = simulate.Kernel("legjax.engine.simulate", "compiled_batch",
                             (n_transient, n_window, 0, 1, events))  # fmt: skip
        out.append(simulate.map_chunks(fn, (LegState(x, prot), params), chunk_size=runs))
    ref = reference.run(x, prot, dxp, dxr, a, record_onsets=4000, dtype=dtype, **kw)
    return out[0], out[1] if scan else None, ref


def _assert_same(ev, scan, ref, n_transient, atol=1e-12):
    """events == scan exactly (every field, when given); events == baseline in every count,
    last onset and final state exactly, phases to the baseline's own cos / sin rounding."""
    for name in ev if scan is not None else ():
        np.testing.assert_array_equal(ev[name], scan[name], err_msg=f"events vs scan: {name}")
    for name in COUNTS:
        np.testing.assert_array_equal(ev[name], ref[name], err_msg=f"events vs baseline: {name}")
    in_window = ref["onsets"] >= n_transient
    np.testing.assert_array_equal(ev["onsets"], in_window.sum(-1))
    last = np.where(in_window.any(-1), np.where(in_window, ref["onsets"], -1).max(-1), -1)
    np.testing.assert_array_equal(ev["last_onset"], last)
    np.testing.assert_allclose(ev["phase"], ref["phase"], atol=atol, equal_nan=True)


def test_fig4b_like_grid_equals_baseline_run_by_run():
    """M1 (alpha1 = -0.6) and M2 (0.25, and 2.5, where the PEP rises above the AEP and the
    receiver chatters) on a small grid of the pair sweep: catches a jump that skips a switch
    or stops at the wrong step (any onset off by one step changes a count or a final x)."""
    for mechanism, alpha in ((1, -0.6), (2, 0.25), (2, 2.5)):
        cfg = small_cfg(network={"mechanism": mechanism},
                        sweep={"vbar": [0.13, 0.5, 0.77, 1.0], "alpha": [alpha],
                               "ic": {"num": 7, "start": ["retraction", "protraction"]}},
                        integrate={"transient": 20.0, "window": 47.77})  # fmt: skip
        state, params, _ = simulate.pair_grid(cfg)
        out = _runs(state.x[:, 1], state.prot[:, 1], params.dxp, params.dxr,
                    params.alpha[:, mechanism - 1, 0, 1], mechanism, cfg.n_transient,
                    cfg.n_window, scan=True)  # fmt: skip
        _assert_same(*out, cfg.n_transient)
        assert out[2]["cycles"].sum() > 100  # the runs really cycle
        assert (alpha != 2.5) or out[2]["chatter"].sum() > 0


def test_exact_landings_on_zero_binade_edges_and_thresholds():
    """Increments 2^-7 and 2^-8 are exact in every binade the legs visit, so positions land
    exactly on 0, on +-2^-k (the edges of the binades) and on the thresholds IAEP = 1 and
    IPEP = -1 (a landing switches at that very step). Starts on edges and on 0. Catches a
    binade of 0 or of an edge taken as a jump's range, and a floor / ceil off by one at a
    landing (the baseline switches there)."""
    starts = np.array([0.0, -0.5, 0.5, 0.25, -(2.0**-10), 2.0**-30, -1.0, 1.0, 0.9, -0.0])
    x0 = np.tile(starts, 4)
    prot0 = np.repeat([False, True, False, True], len(starts))
    dxr = np.repeat([-(2.0**-8), -(2.0**-8), -(2.0**-7), -0.3 * 2.0**-7], len(starts))
    for mechanism, alpha in ((1, -0.6), (2, 0.25)):
        out = _runs(x0, prot0, 2.0**-7, dxr, alpha, mechanism, 1000, 2345, scan=True)
        _assert_same(*out, 1000)
    # the sender really lands on 0 and on IAEP: -1 + k 2^-7 is exact
    assert -1.0 + 128 * 2.0**-7 == 0.0 and -1.0 + 256 * 2.0**-7 == 1.0


def test_rounding_tie_increment():
    """dxp is an odd multiple of 2^-54, so in the binade [0.5, 1) (ulp 2^-53) every protraction
    step is a tie: ties-to-even makes the first increment depend on the parity of x / ulp,
    after which it is constant (the module docstring). Catches a jump that assumes the first
    increment for the whole binade (positions an ulp off, then different onsets)."""
    dxp = (2 * round(0.01 * 2.0**53) + 1) * 2.0**-54
    assert (dxp * 2.0**53) % 1 == 0.5  # a tie in [0.5, 1), checked in exact binary arithmetic
    x0 = np.linspace(-1, 1, 16) + 2.0**-40
    out = _runs(x0, np.arange(16) % 2 == 0, dxp, -0.0061, -0.6, 1, 700, 3000, scan=True)
    _assert_same(*out, 700)
    # what the tie does step by step: two successive increments from an odd multiple differ
    x = 0.5 + 2.0**-53
    d1 = (x + dxp) - x
    d2 = ((x + dxp) + dxp) - (x + dxp)
    assert d1 != d2


def test_float32_and_window_from_step_0():
    """float32 (the same argument with a 24-bit mantissa) and a window that starts at step 0:
    equal to the scan and the baseline run by run."""
    x0 = np.linspace(-1, 1, 12)
    dxr = np.repeat([-0.0025, -0.0071, -0.01], 4).astype(np.float32)
    out = _runs(
        x0, np.arange(12) % 2 == 1, np.float32(0.01), dxr, -0.6, 1, 0, 2500, "float32", scan=True
    )
    _assert_same(*out, 0, atol=1e-6)  # float32 phases: the baseline's float32 cos / sin


@pytest.mark.parametrize("pattern, legs, ref, ok", [
    (((0, 0, 1),), 2, 0, True), (((1, 0, 1),), 2, 0, True), (((2, 0, 1),), 2, 0, False),
    (((0, 0, 1),), 2, 1, False), (((0, 1, 0),), 2, 0, False), (((0, 0, 1),), 3, 0, False),
])  # fmt: skip
def test_applies_only_to_pairs_it_is_exact_for(pattern, legs, ref, ok):
    """M3 (its PEP changes at every step), a coupled reference leg and networks keep the
    scan: catches the event path being picked where its constant-PEP jumps are wrong."""
    state = LegState(np.zeros((legs, 1)), np.zeros((legs, 1), bool))
    p = StepParams(dxp=np.zeros(1), dxr=np.zeros(1), alpha=np.zeros((3, legs, legs, 1)),
                   pattern=pattern)  # fmt: skip
    assert euler_events.applies(state, p, ref) is ok


def test_small_dt_sweeps_go_from_event_to_event_with_the_scans_results(monkeypatch):
    """Bug class: the sweep's choice of path. At dt 0.001 (6,074 steps per sender cycle at the
    speeds below, 2 (1 + mean(1/vbar)) / dt; the event path measured 3.9x the scan there) a
    pair sweep must take the event path, at the paper's dt 0.01 (607 steps) the scan; either
    way its cube is the scan's, run by run (expected values: ``simulate.run_chunks``, the
    step-by-step scan). ``run_pair`` is wrapped to see which path was traced; the window is
    unusual so that no kernel compiled by another test is reused."""
    from legjax import sweep

    seen = []
    real = euler_events.run_pair
    monkeypatch.setattr(euler_events, "run_pair", lambda *a, **k: seen.append(1) or real(*a, **k))
    for dt, chosen in ((0.001, True), (0.01, False)):
        cfg = small_cfg(integrate={"dt": dt, "transient": 10.0, "window": 23.7})
        assert simulate.events_pay(cfg) is chosen
        seen.clear()
        got, _, _ = sweep.run_results(cfg)
        assert bool(seen) is chosen, dt
        state, params, _ = simulate.pair_grid(cfg)
        want = simulate.run_chunks(state, params, n_transient=cfg.n_transient,
                                   n_window=cfg.n_window, chunk_size=cfg.chunk_size)  # fmt: skip
        for name in want:
            np.testing.assert_array_equal(got[name], want[name], err_msg=f"{dt}: {name}")
