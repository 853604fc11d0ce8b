"""The exact event-driven network engine (``legjax.engine.exact_network``,
``docs/exact-network-spec.md``) against independent oracles: today's exact pair engine, a
rational-arithmetic reference written here from the spec, the closed-form uncoupled period and
Euler's first-order convergence."""

from fractions import Fraction as F

import jax
import numpy as np
import pytest
from conftest import CHAIN

from legjax import config
from legjax.engine import exact, simulate
from legjax.engine import exact_network as en

TWO_WAY = [  # L1 <-> L2 with several mechanisms each way
    {"mechanism": 1, "from": "A", "to": "B", "alpha": -0.6},
    {"mechanism": 2, "from": "A", "to": "B", "alpha": 0.25},
    {"mechanism": 3, "from": "B", "to": "A", "alpha": 0.5},
    {"mechanism": 3, "from": "A", "to": "B", "alpha": 0.25},
]


def net_cfg(legs, couplings, ref, vbar, num, **integ):
    return config.from_dict({
        "network": {"preset": "custom", "legs": legs, "couplings": couplings, "reference": ref},
        "sweep": {"vbar": vbar, "ic": {"num": num, "seed": 3}},
        "integrate": {"method": "exact", "transient": 0.0, "window": 40.0, **integ},
    })  # fmt: skip


# ---- rational reference (M1, M2 position window, M3; no chatter) ---------------------------


def rational_events(x0, prot0, vbar, alpha, t_end, *, vp=F(1), iaep=F(1), ipep=F(-1), c=F(1, 10)):
    """Every switch ``(t, leg, kind, x)`` (kind 1 onset, 0 to retraction) up to ``t_end`` in exact
    arithmetic, straight from the spec's prose: simultaneous rounds on thresholds from the
    round's start state; M2 on while retracting with ``lo < x <= hi``; the next event is the
    first threshold meeting or window crossing. Raises on chatter (tests avoid it)."""
    L = len(x0)
    x, prot, t = list(x0), list(prot0), F(0)
    D, ur, lo, hi = iaep - ipep, vbar * vp, (1 - c) * iaep, iaep
    a = [[[F(alpha[k][j][i]) for i in range(L)] for j in range(L)] for k in range(3)]

    def pep(i):
        p = ipep
        for j in range(L):
            if prot[j]:
                p += a[0][j][i]
            else:
                p += a[1][j][i] * (1 if lo < x[j] <= hi else 0) + a[2][j][i] * (iaep - x[j]) / D
        return p

    out = []
    while True:
        done = set()
        while True:
            peps = [pep(i) for i in range(L)]
            due = [i for i in range(L) if (x[i] >= iaep if prot[i] else x[i] <= peps[i])]
            if not due:
                break
            for i in due:
                if i in done or (not prot[i] and peps[i] > iaep):
                    raise RuntimeError("chatter")
                out.append((t, i, 0 if prot[i] else 1, x[i]))
                done.add(i)
            for i in due:
                prot[i] = not prot[i]
        cands = []
        for i in range(L):
            if prot[i]:
                cands.append((iaep - x[i]) / vp)
                continue
            close = ur + sum(a[2][j][i] * ur / D for j in range(L) if not prot[j])
            if close > 0:
                cands.append((x[i] - pep(i)) / close)
            if any(a[1][i]):
                cands += [(x[i] - e) / ur for e in (hi, lo) if x[i] > e]
        tau = min(cands)
        if t + tau >= t_end:
            return out
        x = [xi + (vp if p else -ur) * tau for xi, p in zip(x, prot, strict=True)]
        t += tau


@pytest.mark.parametrize("name", ["two_way", "chain"])
def test_rational_reference_event_sequences(name):
    """Catches any departure of the float engine from the spec's event order (round order,
    window pieces, M3 ramp slopes, snapping): identical (leg, kind) sequences and times to
    1e-9 against exact rational arithmetic, on tie-free seeded initial states."""
    legs, coup = (["A", "B"], TWO_WAY) if name == "two_way" else (
        ["front", "middle", "hind"], CHAIN)  # fmt: skip
    cfg = net_cfg(legs, coup, legs[-1], [0.55, 0.8], 3)
    (x, prot, vbar, alpha), _, s = en.network_grid(cfg)
    for n in range(len(vbar)):
        tr = en.trace(x[n], prot[n], vbar[n], alpha[n], s)
        ref = rational_events(
            [F(v) for v in x[n]], list(prot[n]), F(vbar[n]), alpha[n][:3].tolist(), F(40)
        )
        assert [(e[1], e[2]) for e in ref] == list(zip(tr.leg, tr.kind, strict=True))
        np.testing.assert_allclose([float(e[3]) for e in ref], tr.x, atol=1e-9, rtol=0)
        assert np.allclose([float(e[0]) for e in ref], tr.time, atol=1e-9, rtol=0)
        assert len(ref) > 20


# ---- pairs: the exact pair engine -----------------------------------------------------------

V3 = [0.33, 0.61, 0.87]


@pytest.mark.parametrize(
    "mech, alpha, vbar",
    [(1, -0.6, V3), (2, 0.25, V3), (3, 0.5, V3), (3, 1.5, V3), (3, 2.5, [0.61])],
)
def test_pair_equals_exact_pair_engine(mech, alpha, vbar, x64):
    """Catches a network engine that is not ``docs/exact-spec.md`` on a one-way pair: per-cycle
    onset counts and first-onset times against ``exact.one_cycle`` iterated (to 1e-12), and
    cycles / undefined / onsets / chatter / phases of whole runs against ``exact.run_chunks``.
    alpha3 = 2.5 > D is the Zeno case (the budget). Seeded starts avoid the ties (x0 = IPEP:
    L2 is L1) at which the two specs' same-instant rules differ by design."""
    cfg = config.from_dict({
        "network": {"mechanism": mech},
        "sweep": {"vbar": vbar, "alpha": [alpha], "ic": {"num": 3}},
        "integrate": {"method": "exact", "transient": 30.0, "window": 60.0},
    })  # fmt: skip
    args, _, n_cycles = exact.pair_grid(cfg)
    # Seeded starts instead of the equally spaced grid, whose x0 = IPEP and x0 = IPEP + alpha3
    # are ties (L2 meets its threshold at the instant of L1's onset).
    args = (np.random.default_rng(7).uniform(-0.99, 0.99, len(args[0])), *args[1:])
    keep = np.ones(len(args[0]), bool)
    pair = exact.run_chunks(args, n_cycles, chunk_size=10**6)
    one_cycle = jax.jit(exact.one_cycle)
    x2, p2, prm = args[0], args[1], args[2]
    runs = len(x2)
    x = np.stack([np.full(runs, cfg.ipep), x2], 1)
    prot = np.stack([np.ones(runs, bool), p2], 1)
    a = np.zeros((runs, 5, 2, 2))
    a[:, :3, 0, 1] = np.asarray(prm.a)
    vbar = np.asarray(prm.ur) / cfg.vp
    s = en.Static(ref=0, transient=30.0, window=60.0, max_events=cfg.max_events)
    out = en.run_batch(x, prot, vbar, a, static=s)
    for f in ("cycles", "undefined"):
        np.testing.assert_array_equal(np.asarray(pair[f])[keep], getattr(out, f)[keep], f)
    # In a Zeno cycle the onset count before the chatter is not pinned by either spec (the
    # pair engine stops at its budget, this one when two bounces fall within tie_tol).
    calm = np.asarray(pair["chatter"]) == 0
    np.testing.assert_array_equal(np.asarray(pair["onsets"])[calm], out.onsets[calm])
    np.testing.assert_array_equal(np.asarray(pair["chatter"])[keep], out.chatter[keep])
    np.testing.assert_allclose(pair["phase"][keep], out.phase[keep], atol=1e-12, rtol=0)
    for n in np.flatnonzero(keep)[::4]:  # onset times cycle by cycle
        p1 = exact.params(vbar[n], np.asarray(prm.a)[n])
        t1 = float(exact.period(vbar[n], 1.0, 1.0, -1.0))
        tr = en.trace(x[n], prot[n], vbar[n], a[n], en.Static(ref=0, transient=0.0, window=60.0))
        on = (tr.leg == 1) & (tr.kind >= 1)
        xs, ps = x2[n], p2[n]
        for k in range(int(60.0 / t1) - 1):
            cyc = one_cycle(xs, ps, p1)
            xs, ps = cyc.x, cyc.prot
            mine = tr.time[on & (tr.time >= k * t1 - 1e-9) & (tr.time < (k + 1) * t1 - 1e-9)]
            if int(cyc.chatter) == 0:
                assert len(mine) == int(cyc.onsets)
                if len(mine):
                    assert abs(mine[0] - (k * t1 + float(cyc.first))) < 1e-12


# ---- invariants -----------------------------------------------------------------------------


def test_uncoupled_period_is_closed_form():
    """Catches a wrong advance or switch rule: with alpha = 0 every leg of a 6-leg network
    switches at exactly D/v_p + D/(vbar v_p) intervals (closed form), from random starts."""
    cfg = config.from_dict({
        "network": {"preset": "hexapod"}, "sweep": {"vbar": [0.37, 0.9], "alpha": [0.0],
                                                    "ic": {"num": 2}},
        "integrate": {"method": "exact", "transient": 0.0, "window": 60.0},
    })  # fmt: skip
    (x, prot, vbar, alpha), _, s = en.network_grid(cfg)
    assert not alpha.any()
    for n in range(len(vbar)):
        tr = en.trace(x[n], prot[n], vbar[n], alpha[n], s)
        period = 2.0 / 1.0 + 2.0 / (vbar[n] * 1.0)
        for leg in range(6):
            on = tr.time[(tr.leg == leg) & (tr.kind == 1)]
            assert len(on) >= 3
            np.testing.assert_allclose(np.diff(on), period, atol=1e-12, rtol=0)


# ---- Euler converges at first order ---------------------------------------------------------


@pytest.mark.usefixtures("x64")  # calls the engine's jax building blocks directly
def test_euler_converges_at_first_order_on_the_hexapod():
    """Catches an exact engine that is not the dt -> 0 limit of ``model.step`` (a wrong round
    order, a wrong mechanism piece): the median (over runs) of the largest onset-time error
    of the Euler hexapod (Fig. 2 couplings, reduced: vbar 0.61, 6 seeded starts, 25 s) against
    the exact engine falls as dt^p with 0.8 <= p <= 1.2 over dt = 0.01 ... 0.00125. Runs whose
    onset counts differ or that chatter in the exact run are excluded (counted)."""
    horizon, dts = 25.0, (0.01, 0.005, 0.0025, 0.00125)
    base = {"network": {"preset": "hexapod"}, "sweep": {"vbar": [0.61], "ic": {"num": 6}}}
    cfg = config.from_dict({**base, "integrate": {"method": "exact", "transient": 0.0,
                                                  "window": horizon}})  # fmt: skip
    (x, prot, vbar, alpha), _, s = en.network_grid(cfg)
    traces = [en.trace(x[n], prot[n], vbar[n], alpha[n], s) for n in range(len(vbar))]
    medians, excluded = [], 0
    for dt in dts:
        ecfg = config.from_dict({**base, "integrate": {"dt": dt, "transient": 0.0,
                                                       "window": horizon}})  # fmt: skip
        state, params, _ = simulate.network_grid(ecfg)
        steps = simulate.onset_steps(state, params, ecfg.n_window, 40)
        errs = []
        for n, tr in enumerate(traces):
            if (tr.kind >= 2).any():
                excluded += 1
                continue
            worst, ok = 0.0, True
            for leg in range(6):
                t_ex = tr.time[(tr.leg == leg) & (tr.kind == 1)]
                t_eu = steps[n, leg][steps[n, leg] >= 0] * dt
                t_ex, t_eu = t_ex[t_ex < horizon - 1], t_eu[t_eu < horizon - 1]
                if len(t_ex) != len(t_eu):
                    ok = False
                    break
                worst = max(worst, float(np.max(np.abs(t_ex - t_eu), initial=0.0)))
            if ok:
                errs.append(worst)
            else:
                excluded += 1
        assert len(errs) >= 3, f"dt={dt}: only {len(errs)} comparable runs"
        medians.append(np.median(errs))
    slope = np.polyfit(np.log(dts), np.log(medians), 1)[0]
    assert 0.8 <= slope <= 1.2, (slope, medians, excluded)


# ---- variants: M2 by duration, M4 targeting ------------------------------------------------


def two_legs(coupling, vbar=0.55, num=4):
    cfg = net_cfg(["A", "B"], [coupling], "A", [vbar], num)
    return en.network_grid(cfg)


def test_m2_duration_equals_position_window_when_durations_match():
    """Catches an M2T timer off by a piece (start, expiry, initial timer): with a constant AEP
    the duration form with ``duration = c IAEP / u_r`` is the position window
    (``legjax.network``), so the event sequences are the same to rounding."""
    vbar = 0.55
    base = {"mechanism": 2, "from": "A", "to": "B", "alpha": 0.25}
    (x, prot, vb, a_pos), _, s_pos = two_legs(base, vbar)
    dur = {**base, "variant": "duration", "duration": 0.1 / vbar}
    (_, _, _, a_dur), _, s_dur = two_legs(dur, vbar)
    assert a_dur[:, 1].max() == 0 and a_dur[:, 4].max() == 0.25
    for n in range(len(vb)):
        t_pos = en.trace(x[n], prot[n], vb[n], a_pos[n], s_pos)
        t_dur = en.trace(x[n], prot[n], vb[n], a_dur[n], s_dur)
        np.testing.assert_array_equal(np.c_[t_pos.leg, t_pos.kind], np.c_[t_dur.leg, t_dur.kind])
        np.testing.assert_allclose(t_pos.time, t_dur.time, atol=1e-9, rtol=0)


def test_m4_full_targeting_ends_the_swing_at_the_standing_sender():
    """Catches a wrong AEP slope or M4 sign: with alpha4 = D the receiver's AEP is the
    standing sender's position (``legjax.network``), so every swing of B that ends while A
    stands ends exactly at A's position, A's being extrapolated from A's own last switch."""
    (x, prot, vb, a), _, s = two_legs({"mechanism": 4, "from": "A", "to": "B", "alpha": 2.0})
    checked = 0
    for n in range(len(vb)):
        tr = en.trace(x[n], prot[n], vb[n], a[n], s)
        a_sw = np.flatnonzero(tr.leg == 0)
        for e in np.flatnonzero((tr.leg == 1) & (tr.kind == 0)):
            before = a_sw[a_sw < e]
            if len(before) and tr.kind[before[-1]] == 0:  # A stands since its last switch
                j = before[-1]
                x_a = tr.x[j] - vb[n] * (tr.time[e] - tr.time[j])
                assert abs(tr.x[e] - x_a) < 1e-12
                checked += 1
    assert checked >= 10


# ---- same instant, no crossing, the sweep path ---------------------------------------------


def test_symmetric_in_phase_state_switches_together():
    """Catches one-leg-at-a-time switching at an instant: two identical legs coupled
    symmetrically both ways (M1, M2, M3) and started in the same state stay identical, every
    switch of one leg at the same instant (and round) as the other's."""
    pairs = (("A", "B"), ("B", "A"))
    sym = [
        {"mechanism": m, "from": f, "to": t, "alpha": a}
        for m, a in ((1, -0.6), (2, 0.25), (3, 0.5))
        for f, t in pairs
    ]
    (x, prot, vb, a), _, s = en.network_grid(net_cfg(["A", "B"], sym, "A", [0.7], 2))
    for n in range(len(vb)):
        x0, p0 = np.full(2, x[n][0]), np.full(2, prot[n][0])
        tr = en.trace(x0, p0, vb[n], a[n], s)
        assert len(tr.time) > 20
        np.testing.assert_array_equal(tr.leg, np.tile([0, 1], len(tr.time) // 2))
        np.testing.assert_array_equal(tr.instant[0::2], tr.instant[1::2])
        np.testing.assert_array_equal(tr.time[0::2], tr.time[1::2])


@pytest.mark.usefixtures("x64")  # calls the engine's jax building blocks directly
def test_no_crossing_when_the_pep_falls_faster_than_the_leg():
    """Catches a negative or infinite root taken as an event: with alpha3 = -2.5 (< -D) B's
    PEP falls faster than B retracts while A stands (closing speed u_r (1 + alpha3 / D) < 0),
    so every onset of B happens while A protracts (M3 off), and the run ends finite."""
    m3 = {"mechanism": 3, "from": "A", "to": "B", "alpha": -2.5}
    (x, prot, vb, a), _, s = two_legs(m3, 0.5, 4)
    for n in range(len(vb)):
        tr = en.trace(x[n], prot[n], vb[n], a[n], s)
        a_sw = np.flatnonzero(tr.leg == 0)
        for e in np.flatnonzero((tr.leg == 1) & (tr.kind == 1)):
            before = a_sw[tr.instant[a_sw] <= tr.instant[e]]
            assert len(before) == 0 or tr.kind[before[-1]] == 1  # A protracting (or initial)
        out = en.run_one(x[n], prot[n], vb[n], a[n], s)
        assert np.isfinite(out["x"]).all() and out["zeno"] == 0


def test_exact_network_sweep_makes_the_network_cube(tmp_path):
    """Catches a broken dispatch / result layout: ``method = "exact"`` on a network config goes
    through ``sweep.run_sweep`` to the Euler network cube's schema (dims, per-leg variables),
    with dt NaN and the per-run phases those of ``run_one`` on the same inputs."""
    from legjax import sweep

    cfg = net_cfg(["A", "B"], TWO_WAY, "A", [0.5, 0.8], 2, transient=20.0)
    cube = sweep.run_sweep(cfg)
    assert cube.phase.dims == ("alpha", "vbar", "ic", "leg") and np.isnan(cube.attrs["dt"])
    (x, prot, vb, a), _, s = en.network_grid(cfg)
    want = [en.run_one(x[n], prot[n], vb[n], a[n], s)["phase"][0] for n in range(len(vb))]
    np.testing.assert_array_equal(cube.phase.values.ravel(), want)
