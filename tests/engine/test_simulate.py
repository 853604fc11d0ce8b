"""The JAX Euler engine against the independent numpy baseline, and its exact invariants."""

import jax
import numpy as np
import pytest
from conftest import ref_pair_inputs, small_cfg
from hypothesis import given, settings
from hypothesis import strategies as st

from legjax.cube import reduce
from legjax.engine import reference, simulate
from legjax.engine.model import LegState, StepParams


@pytest.mark.parametrize("mechanism, alpha", [(1, -0.6), (2, 0.25), (3, 0.5), (2, 2.5), (3, 1.9)])
def test_onset_steps_equal_numpy_baseline(mechanism, alpha):
    """float64 onset step indices of every leg equal the numpy baseline's, run by run, the
    baseline building its own inputs from the config (``reference.pair_grid_inputs``): catches
    a step or a grid-building bug on either side.

    (2, 2.5) chatters (PEP above AEP), (3, 1.9) lies in M3's complex regions II/III."""
    cfg = small_cfg(
        network={"mechanism": mechanism},
        sweep={"vbar": [0.15, 0.5, 0.95], "alpha": [alpha], "ic": {"num": 11}},
        integrate={"transient": 40.0, "window": 40.0},
    )
    state, params, _ = simulate.pair_grid(cfg)
    n = cfg.n_transient + cfg.n_window
    ours = simulate.onset_steps(state, params, n, max_onsets=400)
    ref = reference.run(
        **ref_pair_inputs(cfg), n_transient=cfg.n_transient, n_window=cfg.n_window,
        record_onsets=400,
    )  # fmt: skip
    assert (ours >= 0).sum() > 100 * len(ours) // 10  # the runs really step
    np.testing.assert_array_equal(ours, ref["onsets"])


@pytest.mark.parametrize("mechanism, alpha", [(1, -0.6), (2, 0.25), (3, 0.5), (2, 2.5), (3, 1.9)])
def test_streamed_statistics_equal_numpy_baseline(mechanism, alpha):
    """The production scan's streamed statistics (bit-history decoding) equal the baseline's
    (on the baseline's own inputs)."""
    cfg = small_cfg(
        network={"mechanism": mechanism},
        sweep={"vbar": [0.12, 0.4, 0.7, 1.0], "alpha": [alpha], "ic": {"num": 13}},
        integrate={"transient": 33.0, "window": 77.77},
    )
    state, params, _ = simulate.pair_grid(cfg)
    kw = dict(n_transient=cfg.n_transient, n_window=cfg.n_window)
    ours = simulate.run_chunks(state, params, chunk_size=10**6, **kw)
    ref = reference.run(**ref_pair_inputs(cfg), record_onsets=2000, **kw)
    for name in ("cycles", "undefined", "chatter"):
        np.testing.assert_array_equal(ours[name], ref[name], err_msg=name)
    np.testing.assert_allclose(ours["phase"], ref["phase"], atol=1e-12, equal_nan=True)
    np.testing.assert_allclose(ours["resultant"], ref["resultant"], atol=1e-12, equal_nan=True)
    in_window = ref["onsets"] >= cfg.n_transient
    np.testing.assert_array_equal(ours["onsets"], in_window.sum(-1))
    last = np.where(in_window.any(-1), np.where(in_window, ref["onsets"], -1).max(-1), -1)
    np.testing.assert_array_equal(ours["last_onset"], last)
    np.testing.assert_array_equal(ours["x"], ref["x"])
    assert np.all(ours["overflow"] == 0)
    if alpha == 2.5:
        assert ours["chatter"].sum() > 0


def _euler_period_errors(vbar, x0, protracting, dt, cycles=8):
    """|Euler period - (D/v_p + D/|v_r|)| of every complete cycle of both legs (alpha = 0)."""
    period = 2.0 + 2.0 / vbar
    window = round(cycles * period / dt) * dt
    cfg = small_cfg(
        sweep={"vbar": [vbar], "alpha": [0.0], "ic": {"num": 1}},
        integrate={"dt": dt, "transient": 0.0, "window": window},
    )
    state, params, _ = simulate.pair_grid(cfg)
    state = LegState(state.x.copy(), state.prot.copy())
    state.x[:, 1], state.prot[:, 1] = x0, protracting
    on = simulate.onset_steps(state, params, cfg.n_window, 4 * cycles)[0]
    errs = []
    for leg in (0, 1):
        steps = on[leg][on[leg] >= 0]
        assert len(steps) >= cycles - 2
        errs.append(np.abs(np.diff(steps) * dt - period))
    return np.concatenate(errs)


@settings(max_examples=10, deadline=None)
@given(
    vbar=st.floats(0.1, 1.0),
    x0=st.floats(-1.0, 1.0),
    protracting=st.booleans(),
    dt=st.sampled_from([0.01, 0.005, 0.0025]),
)
def test_uncoupled_euler_period_error_bounded(vbar, x0, protracting, dt):
    """Every Euler period of an uncoupled leg is within (2 + vbar + 1/vbar) dt of
    D/v_p + D/|v_r|: each switch overshoots its threshold by less than one step of its old
    velocity, and the overshoot is covered at the next half-cycle's speed."""
    err = _euler_period_errors(vbar, x0, protracting, dt)
    assert err.max() < (2 + vbar + 1 / vbar) * dt


def test_uncoupled_euler_period_error_shrinks_linearly_with_dt():
    """Averaged over speeds and starts (a single run can be exact by luck), the period error
    scales like dt: quartering dt at least halves it, and err / dt stays bounded."""
    rng = np.random.default_rng(0)
    cases = [(v, rng.uniform(-1, 1), bool(rng.integers(2))) for v in np.linspace(0.13, 0.97, 12)]
    mean = {
        dt: np.mean([_euler_period_errors(v, x, p, dt).mean() for v, x, p in cases])
        for dt in (0.01, 0.0025)
    }
    assert mean[0.01] > 0
    assert mean[0.0025] <= 0.5 * mean[0.01]
    assert mean[0.0025] / 0.0025 < 3 * mean[0.01] / 0.01


@pytest.mark.parametrize("s", [2.3, 5.3])
@pytest.mark.parametrize("mechanism, alpha", [(1, -0.6), (2, 0.25), (3, 0.5)])
def test_time_rescaling_moves_phases_by_less_than_a_step(s, mechanism, alpha):
    """v_p -> s v_p with dt, transient, window -> /s is a change of time unit, so the model's
    phases are unchanged; Euler's are not exactly, because dxr = (-vbar s v_p)(dt / s) is a
    different float (s is chosen so that it differs in every run: asserted). A threshold
    within rounding of the step lattice can then be crossed one step earlier or later, which
    moves each of a cycle's three onset steps (L1's two, L2's one) by at most one step:
    phi = a / b with |da|, |db| <= 2 changes by at most 4 / (b - 2), and b >= N - 1 steps,
    N = floor(T1 / dt). The circular mean of unit vectors each turned by at most e turns by at
    most e / R (R the resultant). Catches a rescaling bug (dt, vp or step counts used
    inconsistently), which moves phases by many steps."""
    base = dict(network={"mechanism": mechanism}, sweep={"alpha": [alpha]})
    a = small_cfg(**base)
    b = small_cfg(
        model={"vp": s},
        integrate={"dt": 0.01 / s, "transient": 30.0 / s, "window": 60.0 / s},
        **base,
    )
    assert (a.n_transient, a.n_window) == (b.n_transient, b.n_window)
    sa, pa, shape = simulate.pair_grid(a)
    sb, pb, _ = simulate.pair_grid(b)
    assert np.all(pa.dxr != pb.dxr)  # the rescaled run really has other floats
    kw = dict(n_transient=a.n_transient, n_window=a.n_window, chunk_size=4096)
    ra, rb = simulate.run_chunks(sa, pa, **kw), simulate.run_chunks(sb, pb, **kw)
    vbar = np.broadcast_to(np.asarray(a.vbar)[None, None, :, None], shape).reshape(-1, 1)
    n_cycle = np.floor((a.D / a.vp + a.D / (vbar * a.vp)) / a.dt)
    bound = 4 / ((n_cycle - 3) * ra["resultant"])
    assert np.all(np.isfinite(ra["phase"]))
    assert np.all(np.abs(reduce.circ_distance(ra["phase"], rb["phase"])) <= bound)
    assert np.all(np.abs(ra["cycles"] - rb["cycles"]) <= 1)


@pytest.mark.parametrize("mechanism", [1, 2, 3])
def test_zero_coupling_leaves_legs_uncoupled(mechanism):
    """alpha = 0 through a mechanism gives exactly the onsets of a receiver with no sender."""
    cfg = small_cfg(network={"mechanism": mechanism}, sweep={"alpha": [0.0]})
    state, params, _ = simulate.pair_grid(cfg)
    free = StepParams(dxp=params.dxp, dxr=params.dxr, alpha=params.alpha, pattern=())
    n = cfg.n_transient + cfg.n_window
    np.testing.assert_array_equal(
        simulate.onset_steps(state, params, n, 64), simulate.onset_steps(state, free, n, 64)
    )


@pytest.mark.usefixtures("x64")  # calls the engine's jax building blocks directly
def test_vmap_equals_loop_and_chunked_equals_unchunked(pair_runs):
    state, params, _ = pair_runs
    kw = dict(n_transient=500, n_window=1500)
    whole = simulate.run_chunks(state, params, chunk_size=10**6, **kw)
    chunked = simulate.run_chunks(state, params, chunk_size=7, **kw)
    for f in whole:
        np.testing.assert_array_equal(whole[f], chunked[f], err_msg=f)
    for r in (0, 13, len(state.x) - 1):
        one = jax.tree_util.tree_map(lambda a, r=r: a[r], (state, params))
        res = simulate.run_one(*one, **kw)
        np.testing.assert_array_equal(np.asarray(res.phase), whole["phase"][r])
        np.testing.assert_array_equal(np.asarray(res.cycles), whole["cycles"][r])
