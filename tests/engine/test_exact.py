"""The exact event-driven pair engine
(``legjax.engine.exact``, ``docs/exact-spec.md``): closed forms,
invariants, convergence of Euler to it, chatter, precision, the sweep/CLI path, and the
symbolic return maps of ``legjax.theory`` as an independent oracle."""

import math
import tomllib
from fractions import Fraction as F
from pathlib import Path

import jax
import numpy as np
import pytest

import legjax
from legjax import cli, config, theory
from legjax.cube import io, reduce
from legjax.engine import exact, simulate

ROOT = Path(__file__).resolve().parents[2]
MECHS = [(1, -0.6), (2, 0.25), (3, 0.5)]  # the paper's Figs. 4B, 5, 6


def exact_cfg(**sections) -> config.Config:
    """A small exact-method Config (both starts), overridden per section."""
    base = {
        "sweep": {"vbar": [0.3, 0.6, 0.9], "alpha": [-0.6], "ic": {"num": 9}},
        "integrate": {"method": "exact", "transient": 30.0, "window": 60.0},
    }
    for sec, vals in sections.items():
        base.setdefault(sec, {}).update(vals)
    return config.from_dict(base)


def run_exact(cfg, x0=None, chunk_size=10**6):
    """``(results, shape)`` of every run of ``cfg``; ``x0 (ic,)`` replaces the IC grid."""
    args, shape, n_cycles = exact.pair_grid(cfg)
    if x0 is not None:
        x = np.broadcast_to(np.asarray(x0, args[0].dtype), shape).ravel().copy()
        args = (x, *args[1:])
    return exact.run_chunks(args, n_cycles, chunk_size=chunk_size), shape


def grid_of(shape, cfg, x0):
    """(start_is_protraction, vbar, x0) broadcast to ``shape`` = (start, alpha, vbar, ic)."""
    prot = np.array([s == "protraction" for s in cfg.starts])[:, None, None, None]
    vbar = np.asarray(cfg.vbar)[None, None, :, None]
    return [np.broadcast_to(a, shape) for a in (prot, vbar, np.asarray(x0)[None, None, None])]


# ---------------------------------------------------------------------------------------------
# closed forms and invariants


@pytest.mark.parametrize("geom", [{}, {"iaep": 1.5, "ipep": -0.25, "vp": 1.3, "c": 0.2}])
@pytest.mark.parametrize("mechanism", [1, 2, 3])
def test_uncoupled_phase_is_the_analytic_value(mechanism, geom):
    """alpha = 0: both legs have the period T1, so L2's onset has one local time every cycle:
    ``(x0 - IPEP) / u_r`` from retraction, ``(IAEP - x0) / v_p + D / u_r`` from protraction
    (reduced mod T1), and the phase is that time over T1 in every window cycle."""
    rng = np.random.default_rng(mechanism)
    cfg = exact_cfg(
        model=geom,
        network={"mechanism": mechanism},
        sweep={"vbar": [0.13, 0.42, 0.77, 1.0], "alpha": [0.0], "ic": {"num": 15}},
    )
    x0 = rng.uniform(cfg.ipep, cfg.iaep, 15)
    res, shape = run_exact(cfg, x0)
    prot, vbar, x = grid_of(shape, cfg, x0)
    ur = vbar * cfg.vp
    t1 = cfg.D / cfg.vp + cfg.D / ur
    s = np.where(prot, (cfg.iaep - x) / cfg.vp + cfg.D / ur, (x - cfg.ipep) / ur)
    want = np.mod(s, t1) / t1
    got = res["phase"][:, 0].reshape(shape)
    assert np.abs(reduce.circ_distance(got, want)).max() <= 1e-12
    lo, hi = exact.window_cycles(t1, cfg.transient, cfg.window)
    np.testing.assert_array_equal(res["cycles"][:, 0].reshape(shape), hi - lo + 1)
    assert res["undefined"].sum() == 0 and res["chatter"].sum() == 0
    np.testing.assert_allclose(res["resultant"], 1.0, atol=1e-12)


@pytest.mark.parametrize("s", [2.0, 0.5, 1.7])
@pytest.mark.parametrize("mechanism, alpha", MECHS)
def test_time_rescaling_leaves_phases_unchanged(s, mechanism, alpha):
    """v_p -> s v_p (so v_r -> s v_r) with transient and window -> / s is a change of time
    unit: every phase and cycle count is unchanged (exactly, for s a power of two)."""
    x0 = np.random.default_rng(7).uniform(-0.99, 0.99, 12)
    base = dict(network={"mechanism": mechanism}, sweep={"alpha": [alpha], "ic": {"num": 12}})
    a, _ = run_exact(exact_cfg(**base), x0)
    b, _ = run_exact(
        exact_cfg(model={"vp": s}, integrate={"transient": 30.0 / s, "window": 60.0 / s}, **base),
        x0,
    )
    np.testing.assert_array_equal(a["cycles"], b["cycles"])
    assert np.all(np.isfinite(a["phase"]))
    assert np.abs(reduce.circ_distance(a["phase"], b["phase"])).max() <= 1e-12


def test_window_rule_at_exact_boundaries():
    """Cycle k counts iff k >= 1, k T1 >= transient and (k + 1) T1 < transient + window; the
    boundary cases are decided by the products themselves (T1 = 4: 8 is in, 20 is out)."""
    lo, hi = exact.window_cycles(np.array([4.0, 4.0, 4.0, 3.0]), 8.0, 12.0)
    np.testing.assert_array_equal(lo, [2, 2, 2, 3])
    np.testing.assert_array_equal(hi, [3, 3, 3, 5])
    lo, hi = exact.window_cycles(np.array([0.1 * 3]), 0.0, 0.3 * 4)  # 0.1 * 3 != 0.3
    assert lo[0] == 1 and (hi[0] + 1) * (0.1 * 3) < 1.2 <= (hi[0] + 2) * (0.1 * 3)


@pytest.mark.usefixtures("x64")  # calls the engine's jax building blocks directly
def test_chunked_equals_unchunked_and_batch_equals_one_run():
    cfg = exact_cfg(network={"mechanism": 3}, sweep={"alpha": [0.5], "ic": {"num": 7}})
    whole, _ = run_exact(cfg)
    chunked, _ = run_exact(cfg, chunk_size=5)
    for f in whole:
        np.testing.assert_array_equal(whole[f], chunked[f], err_msg=f)
    args, _, n_cycles = exact.pair_grid(cfg)
    for r in (0, 17, len(args[0]) - 1):
        one = jax.tree_util.tree_map(lambda a, r=r: a[r], args)
        res = exact.run_one(*one, n_cycles=n_cycles)
        np.testing.assert_array_equal(np.asarray(res.phase), whole["phase"][r])
        np.testing.assert_array_equal(np.asarray(res.cycles), whole["cycles"][r])


# ---------------------------------------------------------------------------------------------
# Euler converges to the exact engine


def _euler_phase(cfg, x0):
    state, params, shape = simulate.pair_grid(cfg)
    state.x[:, 1] = np.broadcast_to(x0, shape).ravel()
    kw = dict(n_transient=cfg.n_transient, n_window=cfg.n_window, chunk_size=10**6)
    return simulate.run_chunks(state, params, **kw)["phase"][:, 0]


@pytest.mark.parametrize("mechanism, alpha", MECHS)
def test_euler_converges_to_exact_linearly_in_dt(mechanism, alpha):
    """Per-run |phase(Euler, dt) - phase(exact)|: the median falls linearly with dt.

    The return maps are discontinuous (M2 and M3 shadowing, the pieces of sect. 3), so a run
    whose start lies within the Euler error of a discontinuity may converge late or land on
    the other side: starts are kept only where the exact phase changes by less than
    2 * 0.02 under x0 -> x0 +- 0.02 (a property of the exact solution, not of Euler).
    """
    rng = np.random.default_rng(0)
    x0 = rng.uniform(-0.95, 0.95, 20)
    sec = dict(network={"mechanism": mechanism}, sweep={"vbar": [0.35, 0.55, 0.85],
               "alpha": [alpha], "ic": {"num": 20}})  # fmt: skip
    ex = run_exact(exact_cfg(**sec), x0)[0]["phase"][:, 0]
    d = 0.02
    jump = np.maximum(
        *(np.abs(reduce.circ_distance(run_exact(exact_cfg(**sec), x0 + e)[0]["phase"][:, 0], ex))
          for e in (d, -d))
    )  # fmt: skip
    keep = np.isfinite(ex) & (jump < 2 * d)
    assert keep.sum() >= 100  # of 120: knife edges are rare
    med, worst = {}, {}
    for dt in (0.004, 0.002, 0.001):
        euler = exact_cfg(**sec, integrate={"method": "euler", "dt": dt})
        err = np.abs(reduce.circ_distance(_euler_phase(euler, x0), ex))[keep]
        med[dt], worst[dt] = np.median(err), err.max()
    # The observed order over dt = 0.004 .. 0.001 is ~1, and every halving helps (a single
    # halving is noisy: L1 sits on the step lattice, D / (v_p dt) being whole).
    order = math.log(med[0.004] / med[0.001]) / math.log(4)
    assert 0.66 <= order <= 1.34, med
    assert med[0.004] > 1.3 * med[0.002] > 1.3**2 * med[0.001], med
    for dt in med:
        assert 0.05 * dt <= med[dt] <= dt, med  # O(dt), not a constant offset
    assert worst[0.001] < 2e-3, worst  # a quarter of a 0.0075 bin


# ---------------------------------------------------------------------------------------------
# chatter


@pytest.mark.usefixtures("x64")  # calls the engine's jax building blocks directly
def test_m2_above_the_aep_chatters_and_is_pinned():
    """M2 with alpha2 = 2.5 lifts the PEP to 1.5 > IAEP while L1 is in the window: a retracting
    L2 switches at the window's rising edge (s = Tp) with chatter, is pinned at (IAEP,
    retracting) until the window closes at Tp + w, and then retracts, so at T1 it is at
    IAEP - u_r (T1 - Tp - w) = IPEP + c IAEP."""
    vbar = 0.5
    p = exact.params(vbar, [0.0, 2.5, 0.0])
    c = exact.one_cycle(0.5, False, p)
    assert int(c.chatter) == 1 and int(c.onsets) == 1 and not bool(c.defined)
    assert float(c.first) == pytest.approx(2.0, abs=1e-12)
    assert not bool(c.prot) and float(c.x) == pytest.approx(-1.0 + 0.1, abs=1e-12)


@pytest.mark.usefixtures("x64")  # calls the engine's jax building blocks directly
def test_m2_chatter_is_reported_in_counted_cycles():
    """A sweep at alpha2 = 2.5 terminates, and every run that chatters in a counted cycle has
    status chatter: against the runs predicted from the geometry (k_lo = 0) and against a
    hand loop over ``one_cycle`` (the spec's window); catches a status reduction that drops or
    invents chatter. Counting cycle 0 too (k_lo = 0), the chattering runs are predicted: L2
    retracts through the window's rising edge (protraction starts, and retraction starts
    with x0 > IPEP + u_r Tp), or it reaches the IAEP inside the window (retraction starts with
    x0 < IPEP + c IAEP). (From cycle 1 on, L2 reaches the IAEP exactly when the window closes,
    a tie the engine decides as the spec does, ``exact.TIE_ULPS``: the spec's window sees no
    chatter, as the exact maps say: test_chart.py::test_m2_above_d_chatter_is_transient.)"""
    cfg = exact_cfg(
        network={"mechanism": 2},
        sweep={"vbar": [0.3, 0.6], "alpha": [2.5], "ic": {"num": 41}},
        integrate={"transient": 0.0, "window": 40.0},
    )
    args, shape, n_cycles = exact.pair_grid(cfg)
    args = (*args[:3], np.zeros_like(args[3]), args[4])
    res = exact.run_chunks(args, n_cycles, chunk_size=4096)
    ds = io.make_cube(cfg, res, shape)
    prot, vbar, x = grid_of(shape, cfg, cfg.x0)
    edge = cfg.ipep + vbar * cfg.D  # where L2 is at time Tp = D / v_p: u_r Tp = vbar D
    low = cfg.ipep + cfg.c * cfg.iaep
    want = prot | (x > edge) | (x < low)
    away = prot | ((np.abs(x - edge) > 1e-9) & (np.abs(x - low) > 1e-9))
    chat = ds["chatter"].values > 0
    np.testing.assert_array_equal(chat[away], want[away])
    status = ds["status"].values  # the cube's status, against the prediction (not the count)
    np.testing.assert_array_equal(status[away] == reduce.CHATTER, want[away])
    assert np.isfinite(res["x"]).all() and want.sum() > 20
    # The spec's own window (k >= 1): the sweep terminates, and its status is chatter exactly
    # where a plain Python loop over ``one_cycle`` finds a chattering cycle in the window.
    full = legjax.run_sweep(cfg)
    x, prot, p, k_lo, k_hi = exact.pair_grid(cfg)[0]
    cyc = jax.jit(jax.vmap(exact.one_cycle, in_axes=(0, 0, 0)))
    chatters = np.zeros(len(x), bool)
    for k in range(int(k_hi.max()) + 1):
        c = cyc(x, prot, p)
        chatters |= (k >= k_lo) & (k <= k_hi) & (np.asarray(c.chatter) > 0)
        x, prot = c.x, c.prot
    got = full["status"].values == reduce.CHATTER
    # Not at the ties themselves (``away``): from x0 = IPEP + c IAEP every cycle is the tie,
    # an uncoupled cycle in exact arithmetic (Sigma maps x0 to itself, ``theory.iterate``),
    # which the engine's shortcut keeps at x0 while the plain float loop drifts by an ulp
    # and then chatters (``docs/exact.md``, "Periodic-orbit shortcut").
    np.testing.assert_array_equal(got[away], chatters.reshape(got.shape)[away])
    # exactly, every start settles in cycle 0 on that tie orbit (rationals: the test named in
    # the docstring), so no window cycle chatters; rounding once decided it, either way
    assert got.sum() == 0


@pytest.mark.parametrize("vbar", [0.24, 0.3, 0.58, 0.6, 0.82, 0.9])
def test_m1_above_d_chatters_every_cycle_whatever_the_rounding(vbar):
    """M1 with alpha1 = 2.5 > D: the PEP is above the AEP while L1 protracts, so L2 is pinned
    at the IAEP until Tp, retracts with L1 and reaches the IPEP exactly at T1: an event that
    belongs to the next cycle, whose onset at s = 0 chatters again (docs/exact-spec.md). So
    every cycle chatters and none is defined. The oracle is the exact (rational) return map:
    Sigma sends every start to (IPEP, retracting) with one chattering onset. The engine once
    left the tie at T1 to rounding and, at some speeds (0.24, 0.58, 0.6, 0.82 here), locked L2
    to L1 with phase 0 in every window cycle, status ok."""
    a = F(5, 2)
    for start in theory.STARTS:
        m = theory.first_return(1, F(str(vbar)), a, start)
        for p in m.pieces:
            assert p.chatter and p.onsets == 1 and not p.protracting
            assert p.slope == 0 and p.intercept == -1
    cfg = exact_cfg(
        network={"mechanism": 1}, sweep={"vbar": [vbar], "alpha": [2.5], "ic": {"num": 9}}
    )
    res, shape = run_exact(cfg)
    assert np.all(res["cycles"] == 0) and np.all(res["undefined"] > 0)
    np.testing.assert_array_equal(res["chatter"], res["undefined"][:, 0])
    assert np.all(np.isnan(res["phase"]))


@pytest.mark.usefixtures("x64")  # calls the engine's jax building blocks directly
@pytest.mark.parametrize("max_events", [8, 64])
def test_zeno_switching_stops_at_max_events(max_events):
    """M3 with alpha3 = 2.5: the rising PEP crosses the IAEP inside the cycle, so L2 switches
    ever faster (a Zeno sequence accumulating where PEP = IAEP); the cycle stops after
    max_events switches and the rest is handled as chatter, in every run."""
    p = exact.params(0.5, [0.0, 0.0, 2.5], max_events=max_events)
    c = exact.one_cycle(0.3, False, p)
    assert int(c.events) == max_events and int(c.chatter) >= 1 and not bool(c.defined)
    cfg = exact_cfg(
        network={"mechanism": 3},
        sweep={"vbar": [0.15, 0.5, 0.95], "alpha": [2.5], "ic": {"num": 11}},
        integrate={"max_events": max_events},
    )
    ds = legjax.run_sweep(cfg)
    assert np.all(ds["status"].values == reduce.CHATTER)
    assert ds.attrs["max_events"] == max_events


# ---------------------------------------------------------------------------------------------
# precision, config, sweep and CLI


def test_float32_agrees_with_float64():
    """No steps, so no lattice knife edge (cf. docs/numerics.md for Euler): float32 phases
    agree with float64 to the rounding of a few dozen events."""
    x0 = np.random.default_rng(3).uniform(-0.99, 0.99, 30)
    for mechanism, alpha in MECHS:
        sweep = {"vbar": [0.2, 0.45, 0.7, 0.95], "alpha": [alpha], "ic": {"num": 30}}
        sec = dict(network={"mechanism": mechanism}, sweep=sweep)
        r64, _ = run_exact(exact_cfg(**sec), x0)
        r32, _ = run_exact(exact_cfg(**sec, integrate={"dtype": "float32"}), x0)
        assert r32["phase"].dtype == np.float32 and r32["x"].dtype == np.float32
        d = np.abs(reduce.circ_distance(r32["phase"].astype(float), r64["phase"]))
        assert np.quantile(d, 0.99) < 1e-5 and np.median(d) < 1e-6, (mechanism, d.max())
        assert np.mean(r32["cycles"] == r64["cycles"]) >= 0.99


def test_config_for_exact_ignores_step_constraints():
    """Durations need not be whole steps and the M2 dt bound does not apply; max_events is
    validated, recorded for exact configs and absent from Euler configs (whose hashes are
    unchanged by the key's existence)."""
    cfg = exact_cfg(
        network={"mechanism": 2},
        sweep={"alpha": [0.25]},
        integrate={"dt": 0.1, "transient": 33.333, "window": 77.7771},
    )
    assert cfg.method == "exact" and cfg.max_events == 64 and cfg.transient == 33.333
    assert tomllib.loads(cfg.toml())["integrate"]["max_events"] == 64
    assert "max_events" not in tomllib.loads(config.from_dict({}).toml())["integrate"]
    assert config.from_dict({"integrate": {"max_events": 9}}).max_events == 9
    for bad in (0, -3, 2.5, True, "64"):
        with pytest.raises(config.ConfigError, match=r"integrate\.max_events"):
            exact_cfg(integrate={"max_events": bad})
    with pytest.raises(config.ConfigError, match=r"integrate\.window"):
        exact_cfg(integrate={"window": 5.0})  # shorter than a cycle: still an error


def test_cli_exact_cube_has_the_euler_schema(tmp_path, capsys):
    outs = {}
    for method in ("euler", "exact"):
        outs[method] = tmp_path / f"{method}.nc"
        rc = cli.main(["sweep", str(ROOT / "configs/quickstart.toml"), "-o", str(outs[method]),
                       "-q", "--set", f'integrate.method="{method}"', "--set", "sweep.vbar.num=3",
                       "--set", "sweep.ic.num=5"])  # fmt: skip
        assert rc == 0, capsys.readouterr().err
    eu, ex = (legjax.open_cube(outs[m]) for m in ("euler", "exact"))
    assert set(ex.data_vars) == set(eu.data_vars) and set(ex.coords) == set(eu.coords)
    for name in [*eu.data_vars, *eu.coords]:
        assert ex[name].dims == eu[name].dims and ex[name].shape == eu[name].shape, name
        assert ex[name].dtype == eu[name].dtype, name
    for name in eu.coords:
        np.testing.assert_array_equal(ex[name].values, eu[name].values)
    assert set(eu.attrs) <= set(ex.attrs)
    assert ex.attrs["method"] == "exact" and math.isnan(ex.attrs["dt"])
    assert ex.attrs["max_events"] == 64
    assert tomllib.loads(ex.attrs["config"])["integrate"]["method"] == "exact"
    np.testing.assert_allclose(ex["density"].sum("phi") * ex.attrs["bin_width"], 1.0)
    # The same runs, the same physics: Euler at dt = 0.01 is within a bin or two of exact.
    d = np.abs(reduce.circ_distance(ex["phase"].values, eu["phase"].values))
    assert np.median(d) < 0.0075


# ---------------------------------------------------------------------------------------------
# the symbolic return maps as an independent oracle


@pytest.mark.usefixtures("x64")  # calls the engine's jax building blocks directly
@pytest.mark.parametrize(
    "mechanism, alpha",
    [(1, -0.6), (1, -1.5), (2, 0.25), (2, 1.5), (3, 0.5), (3, 1.9), (2, 2.5), (3, 2.5)],
)
def test_one_cycle_equals_theory_first_return(mechanism, alpha):
    """One exact cycle from random x equals Sigma_p / Sigma_r of ``theory.first_return``
    (a separate, symbolic implementation of the same spec) away from its breakpoints,
    including the chattering (2, 2.5) and Zeno (3, 2.5) cases; and three cycles equal
    Sigma^3 (``theory.iterate``)."""
    rng = np.random.default_rng(mechanism)
    cyc = jax.jit(jax.vmap(exact.one_cycle, in_axes=(0, 0, None)))
    a = np.zeros(3)
    a[mechanism - 1] = alpha
    for vbar in (0.2, 0.5, 0.9):
        p = exact.params(vbar, a)
        for start in theory.STARTS:
            maps = [theory.iterate(mechanism, vbar, alpha, start, n) for n in (1, 3)]
            x = rng.uniform(-1, 1, 200)
            bp = np.concatenate([m.breakpoints for m in maps])
            x = x[np.min(np.abs(x[:, None] - bp[None]), axis=1) > 1e-6]
            prot = np.full(x.shape, start == "protraction")
            xs, ps = [], []
            state = (x, prot)
            for _ in range(3):
                c = cyc(*state, p)
                state = (np.asarray(c.x), np.asarray(c.prot))
                xs.append(state[0])
                ps.append(state[1])
            for m, i in zip(maps, (0, 2), strict=True):
                x1, col = m(x)
                np.testing.assert_array_equal(ps[i], col, err_msg=f"{vbar} {start} {m}")
                np.testing.assert_allclose(xs[i], x1, rtol=0, atol=1e-9, err_msg=f"{vbar} {start}")
