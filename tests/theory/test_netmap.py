"""The network Poincare return map (``legjax.theory.netmap``) against independent oracles: the
pair theory's exact return maps (``returnmap.fixed_points``, a separate symbolic computation),
the exact network engine's event sequence, finite differences and rational arithmetic
(``fractions.Fraction``) for its Jacobian, and an exact rational fixed point for a state found
by solving."""

from fractions import Fraction

import numpy as np
import pytest
from conftest import CHAIN

from legjax import cli, config
from legjax.engine import exact_network as en
from legjax.theory import netmap as nm
from legjax.theory import returnmap as rm


def pair(mech, alpha, vbar) -> nm.System:
    """The one-way pair L1 -> L2 as a network (reference L1, the sender)."""
    a = np.zeros((5, 2, 2))
    a[mech - 1, 0, 1] = alpha
    return nm.System(("L1", "L2"), 0, vbar, a)


def two_way_m3(alpha, vbar) -> nm.System:
    a = np.zeros((5, 2, 2))
    a[2, 0, 1] = a[2, 1, 0] = alpha
    return nm.System(("L1", "L2"), 0, vbar, a)


def chain(vbar) -> nm.System:
    cfg = config.from_dict({
        "network": {"preset": "custom", "legs": ["front", "middle", "hind"], "couplings": CHAIN,
                    "reference": "hind"},
        "sweep": {"vbar": [vbar], "ic": {"num": 2, "seed": 1}},
    })  # fmt: skip
    return nm.system(cfg, vbar)


def test_one_way_pair_stable_fixed_point_is_the_pair_theorys():
    """Catches a section, a state or a multiplier that is not the pair theory's Sigma: M3 with
    alpha3 = 1.5 at vbar = 0.3 has one isolated stable fixed point of Sigma
    (``returnmap.fixed_points``, symbolic); the network map must find it from every start,
    with the same position, color and multiplier."""
    (th,) = rm.fixed_points(3, 0.3, 1.5)
    an = nm.analyse(pair(3, 1.5, 0.3), starts=4, seed=2)
    (st,) = [s for s in an.states if s.basin > 0]
    assert st.basin == 1.0 and an.unresolved == 0
    assert st.classification == th.classification == "stable"
    assert abs(st.s[0] - th.lo) < 1e-9 and st.prot == (True, th.protracting)
    np.testing.assert_allclose(st.multipliers, [th.left], atol=1e-9)


def test_one_way_pair_half_stable_edge_is_the_pair_theorys():
    """Catches one-sided multipliers or classes that differ from sect. 5's: M3 with alpha3 =
    0.5 at vbar = 0.6 has a neutral continuum [lo, hi] of Sigma with a half-stable edge at hi
    (``returnmap.fixed_points``); the network map must find a half-stable state at hi whose
    one-sided multipliers are 1 and the slope of Sigma's piece right of hi
    (``returnmap.first_return``), and any neutral state inside [lo, hi]."""
    (th,) = rm.fixed_points(3, 0.6, 0.5)
    assert th.edges[1][1] == "half-stable"
    sigma = rm.first_return(3, 0.6, 0.5, "retraction")
    right = next(p for p in sigma.pieces if abs(float(p.lo) - th.hi) < 1e-12)
    x0 = np.array([[-1.0, 0.9], [-1.0, 0.0]])  # L2 retracting, outside / inside the continuum
    an = nm.analyse(pair(3, 0.5, 0.6), starts=(x0, np.array([[True, False]] * 2)))
    half = [s for s in an.states if s.classification == "half-stable"]
    assert len(half) == 1 and abs(half[0].s[0] - th.hi) < 1e-9
    np.testing.assert_allclose(sorted(half[0].sides[0]), sorted([1.0, float(right.slope)]),
                               atol=1e-9)  # fmt: skip
    for s in an.states:
        if s.classification == "neutral":
            assert th.lo - 1e-9 <= s.s[0] <= th.hi + 1e-9 and s.continuum


def test_sections_follow_the_exact_network_engine():
    """Catches an event loop that drifts from ``legjax.engine.exact_network`` (the map
    re-implements the spec on dual numbers): from one hexapod start the cumulative return
    times are the engine's reference onset times, and every other leg's onsets are the
    engine's, to 1e-9, over 8 cycles."""
    cfg = config.load("configs/fig2.toml")
    sy = nm.system(cfg, 0.78)
    x0, prot0 = nm.draw_starts(6, 1, 5)
    s = en.Static(ref=sy.ref, transient=0.0, window=60.0)
    tr = en.trace(x0[0], prot0[0], 0.78, sy.alpha, s)
    ref_on = tr.time[(tr.leg == sy.ref) & (tr.kind == 1)]
    w = nm._Walk(sy)
    key, x = w.first(x0[0], prot0[0])
    t = ref_on[0]
    for k in range(8):
        r = w.step(key, x)
        for i in range(6):
            if i != sy.ref:
                eng = tr.time[(tr.leg == i) & (tr.kind == 1)]
                eng = eng[(eng > t + 1e-9) & (eng <= t + r.period + 1e-9)]
                np.testing.assert_allclose(t + np.array(r.onsets[i]), eng, atol=1e-9, rtol=0)
        t += r.period
        assert abs(t - ref_on[k + 1]) < 1e-9
        key, x = r.key_out, r.s1


def test_jacobian_equals_rational_arithmetic_and_finite_differences():
    """Catches a wrong piece matrix A (the dual numbers' gradient): on the 3-leg chain it
    equals the same walk run in Fractions (exact rationals at the same float state, so the
    only difference is float rounding), and on the hexapod every column equals a one-sided
    finite difference (F(s + h e_k) - F(s)) / h of the float map on the same piece."""
    sy = chain(0.6)
    w, wq = nm._Walk(sy), nm._Walk(sy, exact=True)
    key, s = w.first(*(v[0] for v in nm.draw_starts(3, 1, 4)))
    r = w.step(key, s)
    Aq, bq, img, keyq, sigq = wq.exact_step(key, s)
    assert keyq == r.key_out and all(isinstance(v, Fraction) for v in Aq.ravel())
    np.testing.assert_allclose(r.A, np.array(Aq, float), atol=1e-12, rtol=0)
    np.testing.assert_allclose(r.s1, np.array(img, float), atol=1e-12, rtol=0)
    hexa = nm._Walk(nm.system(config.load("configs/fig2.toml"), 0.78))
    key, s = hexa.first(*(v[0] for v in nm.draw_starts(6, 1, 3)))
    for _ in range(3):
        r = hexa.step(key, s)
        key, s = r.key_out, r.s1
    h = 1e-7
    for k in range(len(s)):
        rk = hexa.step(r.key_in, r.s + h * np.eye(len(s))[k])
        assert rk.sig == r.sig  # same piece: the difference quotient is the column
        np.testing.assert_allclose((rk.s1 - r.s1) / h, r.A[:, k], atol=1e-6, rtol=0)


def test_unstable_state_found_by_solving_is_an_exact_fixed_point():
    """Catches an 'unstable state' that is not a fixed point or not in its piece: two-way M3
    with alpha3 = -0.5 at vbar = 0.5 has a stable in-phase state and an unstable anti-phase
    one, found only by solving ``(I - A) s = b`` on a visited piece; in rational arithmetic
    the piece's fixed point is mapped exactly onto itself along the same event sequence, and
    the float state is it to 1e-12."""
    # starts near anti-phase, L2 half a cycle behind: their first pieces hold the state
    x0, prot0 = np.array([[-1.0, 0.46], [-1.0, 0.5]]), np.array([[True, False]] * 2)
    an = nm.analyse(two_way_m3(-0.5, 0.5), starts=(x0, prot0))
    cls = {s.classification for s in an.states}
    assert cls == {"stable", "unstable"}
    (st,) = [s for s in an.states if s.classification == "unstable"]
    assert st.basin == 0.0 and abs(st.multipliers[0]) > 1
    sq, img, same = nm.exact_fixed_point(two_way_m3(-0.5, 0.5), st)
    assert same and all(a == b for a, b in zip(sq, img, strict=True))
    np.testing.assert_allclose(st.s, np.array(sq, float), atol=1e-12, rtol=0)
    assert abs(st.phases[0] - 0.5) < 1e-12  # anti-phase, by the pair's symmetry


def test_states_cli_prints_the_states_and_rejects_bad_speeds(capsys, tmp_path):
    """Catches a states verb that does not print or write what ``netmap.sweep`` finds:
    ``legjax states`` on the two-way pair config (alpha3 = -0.5 both ways, vbar = 0.5, whose
    attracting state is in phase, as the solved test above finds) prints one stable state at
    phase 0 and writes it; a non-positive --vbar is one line on stderr with exit status 2."""
    import xarray as xr

    out = tmp_path / "s.nc"
    argv = ["states", "configs/two_way_pair.toml", "--vbar", "0.5", "--alpha", "-0.5",
            "--starts", "3", "-o", str(out)]  # fmt: skip
    assert cli.main(argv) == 0
    lines = capsys.readouterr().out.splitlines()
    assert "1 attracting, 1 stable" in lines[0]
    assert lines[1].split()[0] == "stable" and lines[1].endswith("L2 0.0000")
    with xr.open_dataset(out, engine="h5netcdf") as ds:
        assert (
            ds.n_stable.values.tolist() == [[1]]
            and str(ds.classification.values[0, 0, 0]) == "stable"
        )
    assert cli.main(["states", "configs/two_way_pair.toml", "--vbar", "0"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--vbar" in err[0]


@pytest.mark.parametrize("vbar", [0.78])
def test_hexapod_states_have_the_sweeps_cross_body_phases(vbar):
    """Catches a hexapod map whose states are not the simulated ones: at vbar = 0.78 every
    attracting state keeps L1, L2 on the discussion's curves (2 vbar/(vbar+1) mod 1,
    vbar/(vbar+1): the exact engine's medians, docs/network.md) and R3 near 1/2."""
    st = nm.states(config.load("configs/fig2.toml"), vbar, starts=4, seed=0)
    att = [s for s in st if s.basin > 0]
    assert att and sum(s.basin for s in att) == 1.0
    for s in att:
        ph = dict(zip(s.phased, s.phases, strict=True))
        assert abs(ph["L2"] - vbar / (vbar + 1)) < 1e-9
        assert abs(ph["L1"] - (2 * vbar / (vbar + 1)) % 1) < 1e-9
        assert abs(ph["R3"] - 0.5) < 0.05


def test_one_motion_seen_through_a_tie_is_one_state():
    """Catches a phase state counted twice because a leg switches at the reference's very
    instant (the section key then depends on the side of the tie): at vbar = 1 a half cycle
    is exactly D / v_p, so in the two-way M3 pair's anti-phase motion L2 starts retracting
    at L1's onset; the pair is symmetric under exchanging the legs, so there is one
    anti-phase state (phase 1/2), reached from every start. (One side of the tie is
    approached geometrically, so its phase is the iterate's: within 1e-8.)"""
    an = nm.analyse(two_way_m3(0.5, 1.0), starts=3, seed=0)  # 2 land on one side, 1 on the other
    (st,) = an.states
    assert st.classification == "stable" and st.basin == 1.0 and abs(st.phases[0] - 0.5) < 1e-8
