"""Exact return maps (legjax.theory) against the paper's closed forms (legjax.theory.paper), the
model's invariants and its stability structure. Misprints are reproduced in exact rational
arithmetic (``fractions.Fraction``) at several points, never on floats alone."""

import math
from fractions import Fraction as F

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from legjax import config, theory
from legjax.engine import exact
from legjax.theory import paper

V, A = 0.9, -0.5  # the paper's worked example, sect. 3


def _inside(m, k=7):
    """k interior points of every piece of map m (away from breakpoints)."""
    return np.concatenate([np.linspace(p.lo, p.hi, k + 2)[1:-1] for p in m.pieces])


def _exact_points(m, k=3):
    """Rational interior points of every piece of an exact (Fraction) map."""
    return [p.lo + (p.hi - p.lo) * F(j, k + 1) for p in m.pieces for j in range(1, k + 1)]


def _value(m, x):
    """Exact image of a rational x (piece lookup in rationals, right-continuous)."""
    for p in m.pieces:
        if p.lo <= x < p.hi or x == p.hi == m.pieces[-1].hi:
            return p.slope * x + p.intercept, p.protracting
    raise AssertionError(x)


# ---- sect. 3 worked example -------------------------------------------------------------


def test_eq8_at_paper_point_float_and_exact():
    m = theory.first_return(1, V, A, "retraction")
    assert len(m) == 5
    x = _inside(m, 25)
    want, col = paper.eq8_sigma_r(x, V, A)
    got, gcol = m(x)
    assert np.max(np.abs(got - want)) < 1e-12 and np.array_equal(col, gcol)
    # breakpoints are eq. 8's, exactly in rationals
    me = theory.first_return(1, F(9, 10), F(-1, 2), "retraction")
    v, a = F(9, 10), F(-1, 2)
    assert [p.lo for p in me.pieces] == [-1, a * v + a + 1, 2 * v + a - 1, 2 * v - 2 / v + 1,
                                         2 * v - 1]  # fmt: skip
    for x in _exact_points(me):
        assert _value(me, x) == tuple(np.asarray(paper.eq8_sigma_r(np.array([x]), v, a))[:, 0])


def test_sequences_of_intersections_are_the_papers_five():
    m = theory.first_return(1, V, A, "retraction")
    got = [p.sequence[0] for p in reversed(m.pieces)]
    assert got == [("s3", "s0"), ("s2", "s0"), ("s2",), ("s1",), ("s1", "s0")]
    # Sigma_p is the identity map (sequence {s0, s3})
    mp = theory.first_return(1, V, A, "protraction")
    assert len(mp) == 1 and mp.pieces[0].sequence == (("s0", "s3"),)
    assert mp.pieces[0].slope == 1 and abs(mp.pieces[0].intercept) < 1e-15


def test_eq9_sigma_star_nine_pieces_with_corrected_fourth_piece():
    a = theory.asymptotic(1, V, A, "retraction")
    assert len(a) == 9 and {p.status for p in a.pieces} == {"finite"}
    x = _inside(a, 25)
    want, col = paper.eq9_sigma_r_star(x, V, A)
    got, gcol = a(x)
    assert np.max(np.abs(got - want)) < 1e-12 and np.array_equal(col, gcol)


@pytest.mark.parametrize("v,a", [(F(9, 10), F(-1, 2)), (F(4, 5), F(-1, 2)), (F(9, 10), F(-12, 25)),
                                 (F(17, 20), F(-1, 2)), (F(19, 20), F(-1, 2))])  # fmt: skip
def test_eq9_misprint_reproduced_in_rationals(v, a):
    """Eq. 9's fourth piece has intercept (a+1)v + (a+2)v^2 - 1; the printed '+ 1' is off by
    exactly 2 on that whole piece, and every other piece matches exactly."""
    assert paper.eq9_11_domain(v, a)
    m = theory.iterate(1, v, a, "retraction", 2)
    lo4, hi4 = -2 / v + (a + 2) * v + a + 1, (a + 2) * v + a - 1
    n4 = 0
    for x in _exact_points(m):
        got = _value(m, x)
        fixed = paper.eq9_sigma_r_star(np.array([x], object), v, a)
        printed = paper.eq9_sigma_r_star(np.array([x], object), v, a, as_printed=True)
        assert got == (fixed[0][0], fixed[1][0])
        if lo4 <= x < hi4:
            n4 += 1
            assert printed[0][0] - got[0] == 2
    assert n4 >= 3


def test_eq10_phi_star_exact():
    for v, a in [(F(9, 10), F(-1, 2)), (F(4, 5), F(-1, 2))]:
        ph = theory.asymptotic(1, v, a, "retraction")
        T1 = ph.geometry.T1
        for p in ph.pieces:
            for x in (p.lo + (p.hi - p.lo) * F(j, 4) for j in (1, 2, 3)):
                assert p.onset_time.at(x) / T1 == paper.eq10_phi_r_star(np.array([x], object),
                                                                        v, a)[0]  # fmt: skip


def test_eq11_density_in_its_domain():
    rng = np.random.default_rng(11)
    n = 0
    while n < 12:
        v, a = rng.uniform(0.7, 1.0), rng.uniform(-0.6, -0.35)
        if not paper.eq9_11_domain(v, a):
            continue
        n += 1
        d = theory.density(1, v, a, "retraction")
        assert d.atoms.size == 0 and d.undefined == 0
        edges = np.sort(np.concatenate([d.continuous[:, :2].ravel(), [0.0, 1.0]]))
        mids = 0.5 * (edges[1:] + edges[:-1])
        mids = mids[np.diff(edges) > 1e-9]
        assert np.max(np.abs(d.pdf(mids) - paper.eq11_density(mids, v, a))) < 1e-9
        assert abs(d.continuous[:, 2].sum() - 1) < 1e-12


def test_eq8_eq10_random_points_in_domain():
    rng = np.random.default_rng(8)
    checked = 0
    for _ in range(400):
        v, a = rng.uniform(0.3, 1.0), rng.uniform(-1.2, 0.0)
        if paper.eq8_domain(v, a):
            m = theory.first_return(1, v, a, "retraction")
            x = _inside(m)
            assert np.max(np.abs(m(x)[0] - paper.eq8_sigma_r(x, v, a)[0])) < 1e-12
            checked += 1
        if paper.eq9_11_domain(v, a):
            ph = theory.phi_star(1, v, a, "retraction")
            x = np.linspace(-0.999, 0.999, 301)
            assert np.nanmax(np.abs(ph(x) - paper.eq10_phi_r_star(x, v, a))) < 1e-9
    assert checked > 20


@pytest.mark.parametrize("v", [F(1, 2), F(9, 10), F(3, 10)])
def test_phi_p_star_misprint(v):
    """phi_p* = 1 - v (x+1)/(2v+2) exactly; the printed (x+1)/(2v+2) agrees only at x = 1
    (and at x = -1 modulo 1)."""
    ph = theory.asymptotic(1, v, F(-1, 2), "protraction")
    T1 = ph.geometry.T1
    for x in (F(-3, 4), F(0), F(1, 3), F(7, 8)):
        (p,) = [p for p in ph.pieces if p.lo <= x < p.hi]
        got = p.onset_time.at(x) / T1
        assert got == paper.phi_p_star(np.array([x], object), v)[0]
        assert got != paper.phi_p_star(np.array([x], object), v, as_printed=True)[0]


def test_discussion_phase_misprint_is_the_rising_edge_phase():
    """Onsets at L1's switch to retraction have phase Tp/T1 = v/(v+1), not v(v+1)."""
    for v in (F(9, 10), F(1, 2), F(7, 10)):
        m = theory.asymptotic(3, v, F(1, 2) * v, "protraction")
        g = m.geometry
        assert g.Tp / g.T1 == paper.discussion_phase(v) != paper.discussion_phase(v, True)
        assert np.allclose(m.phi_star(np.linspace(-0.9, 0.9, 7)), float(v / (v + 1)), atol=1e-9)


# ---- boundaries and iteration counts ----------------------------------------------------


def _max_l(mech, v, a, starts=theory.STARTS):
    return max(p.l for s in starts for p in theory.asymptotic(mech, v, a, s).pieces
               if p.status == "finite")  # fmt: skip


@pytest.mark.parametrize("v", [F(3, 10), F(1, 2), F(4, 5)])
@pytest.mark.parametrize("n", [1, 2, 3])
def test_m1_iteration_boundaries_and_max_steps(v, n):
    b = paper.m1_iteration_boundary(v, n)
    eps = F(1, 10**6)
    assert _max_l(1, v, b - eps, ("retraction",)) == n
    assert _max_l(1, v, b + eps, ("retraction",)) == n + 1
    for a in (b - eps, b + eps):
        assert _max_l(1, v, a) == paper.m1_max_steps(v, a)


@pytest.mark.parametrize("v", [F(3, 10), F(1, 2), F(4, 5)])
@pytest.mark.parametrize("n", [1, 2])
def test_m2_iteration_boundaries_are_offset_by_one(v, n):
    """Exact: Sigma* = Sigma^n above IAEP c/(n v + n - 1) and Sigma^(n+1) below, i.e. the
    printed n-th boundary IAEP c/((n+1) v + n) separates Sigma^(n+1) from Sigma^(n+2), and
    the printed max-steps formula is one short."""
    c, eps = F(1, 10), F(1, 10**7)
    b = c / (n * v + n - 1)  # the exact n-th boundary (docs/chart.md), checked on the maps below
    if n > 1:
        assert paper.m2_iteration_boundary(v, n - 1, iaep=1, c=c) == b  # the printed (n-1)-th
    assert _max_l(2, v, b + eps) == n and _max_l(2, v, b - eps) == n + 1
    printed = paper.m2_iteration_boundary(v, n, iaep=1, c=c)
    assert _max_l(2, v, printed + eps) == n + 1
    for a in (b + eps, (b + printed) / 2):
        assert _max_l(2, v, a) == paper.m2_max_steps(v, a, iaep=1, c=c) + 1


@pytest.mark.parametrize("v", [F(1, 5), F(1, 2), F(1), F(3, 2)])
def test_m2_multiple_stepping_boundary_sign_misprint(v):
    """Bouncing between the top of M2 and the IAEP (two onsets inside L1's M2 window)
    starts at D - IAEP c/(v+1); the printed D + IAEP c/(v+1) lies above D, where the PEP is
    above the AEP (chatter)."""
    c, eps = F(1, 10), F(1, 10**6)
    b = 2 - c / (v + 1)

    def bounces(a):
        maps = [theory.first_return(2, v, a, s0) for s0 in theory.STARTS]
        return max(sum(s in ("s2", "s3") for s in p.sequence[0]) for m in maps for p in m.pieces)

    assert bounces(b - eps) == 1 and bounces(b + eps) >= 2
    assert paper.m2_region_boundaries(v, c=c)["multiple stepping D+IAEP c/(vbar+1)"] > 2


def _form(mech, v, a, **geom):
    return [tuple((p.sequence, p.protracting) for p in theory.first_return(mech, v, a, s,
                                                                           **geom).pieces)
            for s in theory.STARTS]  # fmt: skip


@pytest.mark.parametrize("v", [0.7, 0.8, 0.95])
def test_m1_region_boundaries_change_the_form(v):
    for b in paper.m1_region_boundaries(v).values():
        assert _form(1, v, b - 1e-5) != _form(1, v, b + 1e-5)
    # and the form is the same at two points of one region (II: the worked example's)
    assert _form(1, 0.9, -0.5) == _form(1, 0.92, -0.45)


def test_m1_boundary_with_overridden_geometry():
    """-D vbar with D = 3 (IAEP = 2, IPEP = -1): the boundary moves with D."""
    geom = dict(iaep=2.0, ipep=-1.0)
    assert _form(1, 0.5, -1.5 - 1e-5, **geom) != _form(1, 0.5, -1.5 + 1e-5, **geom)
    assert _form(1, 0.5, -1.0 - 1e-5, **geom) == _form(1, 0.5, -1.0 + 1e-5, **geom)


def test_m1_triple_point():
    g, a = paper.m1_triple_point()
    assert abs(a - (1 - np.sqrt(5))) < 1e-15
    assert np.allclose(list(paper.m1_region_boundaries(g).values()), a)


@pytest.mark.parametrize("v", [0.2, 0.3, 0.45])
def test_m2_m3_region_boundaries_change_the_form(v):
    for b in paper.m3_region_boundaries(v).values():
        assert _form(3, v, b - 1e-5) != _form(3, v, b + 1e-5)
    bs = paper.m2_region_boundaries(v)
    for k in ("D(1-vbar)", "D(1-vbar)-IAEP c"):
        assert _form(2, v, bs[k] - 1e-5) != _form(2, v, bs[k] + 1e-5)


# ---- invariants and stability --------------------------------------------------------------


@settings(max_examples=25, deadline=None)
@given(v=st.fractions(F(1, 20), F(3, 2)), mech=st.sampled_from([1, 2, 3]))
def test_alpha_zero_is_the_identity(v, mech):
    for s in theory.STARTS:
        m = theory.first_return(mech, v, F(0), s)
        assert len(m) == 1 and m.pieces[0].slope == 1 and m.pieces[0].intercept == 0
        assert m.pieces[0].protracting == (s == "protraction")


@settings(max_examples=15, deadline=None)
@given(v=st.fractions(F(1, 5), F(1)), a=st.fractions(F(-1), F(-1, 10)),
       k=st.fractions(F(1, 4), F(4)))  # fmt: skip
def test_phase_invariant_to_time_rescaling(v, a, k):
    """Scaling v_p (and so v_r) by k rescales every time by 1/k and leaves maps and phases."""
    for s in theory.STARTS:
        m1 = theory.asymptotic(1, v, a, s)
        mk = theory.asymptotic(1, v, a, s, vp=k)
        assert [(p.lo, p.slope, p.intercept) for p in m1.pieces] == [
            (p.lo, p.slope, p.intercept) for p in mk.pieces]  # fmt: skip
        for p, q in zip(m1.pieces, mk.pieces, strict=True):
            if p.onset_time is not None:
                x = (p.lo + p.hi) / 2
                assert p.onset_time.at(x) / m1.geometry.T1 == q.onset_time.at(x) / mk.geometry.T1


def test_m1_continuum_of_neutral_fixed_points():
    fs = [f for f in theory.fixed_points(1, V, A) if not f.protracting]
    (cont,) = [f for f in fs if f.lo < f.hi]
    assert cont.classification == "neutral"
    assert abs(cont.lo - (2 * V - 1)) < 1e-12 and cont.hi == 1.0


def test_m3_half_stable_edge():
    """Sect. 5: in region I every protraction start goes (geometrically) to the upper edge of
    Sigma_r*'s neutral continuum; the edge is half-stable."""
    a3 = 0.5
    fs = [f for f in theory.fixed_points(3, V, a3) if not f.protracting and f.lo < f.hi]
    (cont,) = fs
    x_edge, cls = cont.edges[1]
    assert cls == "half-stable"
    ap = theory.asymptotic(3, V, a3, "protraction")
    assert {p.status for p in ap.pieces} == {"limit"}
    x = np.linspace(-0.99, 0.99, 41)
    x1, col = ap(x)
    assert np.all(~col) and np.max(np.abs(x1 - x_edge)) < 1e-9
    assert np.allclose(ap.phi_star(x), V / (V + 1), atol=1e-9)
    assert np.all(ap.iterations(x) == -1)


def test_mechanism_tuple_combines():
    """M1 + M2 with alpha2 = 0 is M1; the combination differs from both alone."""
    x = np.linspace(-0.99, 0.99, 101)
    m12 = theory.first_return((1, 2), V, (A, 0.0), "retraction")
    assert np.allclose(m12(x)[0], theory.first_return(1, V, A, "retraction")(x)[0], atol=1e-12)
    both = theory.first_return((1, 2), V, (A, 0.25), "retraction")(x)[0]
    assert not np.allclose(both, theory.first_return(2, V, 0.25, "retraction")(x)[0])
    with pytest.raises(ValueError, match="alpha"):
        theory.first_return((1, 2), V, A, "retraction")
    with pytest.raises(ValueError, match="start"):
        theory.first_return(1, V, A, "swing")


def test_chatter_terminates():
    """PEP above the AEP (M2 alpha = 2.5): finite, flagged, phase undefined."""
    m = theory.first_return(2, 0.5, 2.5, "retraction")
    assert any(p.chatter for p in m.pieces)
    # the asymptotic state avoids the window where the PEP is above the AEP
    d = theory.density(2, 0.5, 2.5, "retraction", n_max=20)
    assert abs(d.continuous[:, 2].sum() + d.atoms[:, 1].sum() + d.undefined - 1) < 1e-12


@settings(max_examples=12, deadline=None)
@given(
    case=st.sampled_from([(1, -1.5, -0.1), (2, 0.05, 0.5), (3, 0.1, 0.6)]),
    v=st.floats(0.3, 1.0),
    u=st.floats(0.0, 1.0),
    start=st.sampled_from(theory.STARTS),
)
def test_density_matches_histogram_of_phi_star(case, v, u, start):
    """The change of variables (exact per piece, atoms included) against a plain histogram of
    phi*(x) on 20001 equally spaced x: the two must be the same distribution."""
    from legjax.cube import compare

    mech, lo, hi = case
    a = lo + u * (hi - lo)
    d = theory.density(mech, v, a, start)
    x = np.linspace(-1, 1, 20001)
    ph = theory.phi_star(mech, v, a, start)(x)
    assert abs(np.mean(np.isnan(ph)) - d.undefined) < 1e-3
    if np.all(np.isnan(ph)):
        return
    bw = 0.0075
    edges = np.arange(0, 1 + bw, bw)
    hist, _ = np.histogram(ph[~np.isnan(ph)], bins=edges[: len(d.binned(bw)) + 1])
    w1 = compare.circular_w1(hist / (hist.sum() * bw), d.binned(bw), bw)
    assert w1 < 2 * bw


@pytest.mark.usefixtures("x64")  # calls the engine's jax building blocks directly
def test_negative_multiplier_fixed_point_is_a_limit_not_a_two_cycle():
    """M1 + M2 at (0.9; -0.5, 0.25): most retraction starts converge to x = 0.8 with
    multiplier -0.9, always with the onset at L1's switch (phase v/(v+1)): one atom.

    Its mass is not a pasted number: it is counted by brute force on the exact event engine
    (independent code): 8000 starts at the midpoints of equal cells of [-1, 1], 400 cycles
    (0.9^400 ~ 1e-18), then the fraction that sits at (0.8, retracting) with its onset at
    phase v/(v+1). A cell is misclassified only if a basin boundary cuts it, and the basins'
    boundaries are among Sigma*'s breakpoints, so the count is within (pieces - 1) / 8000."""
    d = theory.density((1, 2), V, (A, 0.25), "retraction")
    assert d.undefined == 0 and len(d.atoms) == 1
    assert abs(d.atoms[0, 0] - V / (V + 1)) < 1e-9
    n = 8000
    x = -1 + 2 * (np.arange(n) + 0.5) / n
    p = exact.params(V, [A, 0.25, 0.0])
    cyc = jax.vmap(exact.one_cycle, in_axes=(0, 0, None))

    @jax.jit
    def settle(x):
        def body(c, _):
            k = cyc(*c, p)
            return (k.x, k.prot), None

        return cyc(*jax.lax.scan(body, (x, jnp.zeros(x.shape, bool)), None, length=400)[0], p)

    last = settle(jnp.asarray(x))
    t1 = 2 + 2 / V
    at = (np.abs(np.asarray(last.x) - 0.8) < 1e-9) & ~np.asarray(last.prot)
    at &= np.asarray(last.defined) & (np.abs(np.asarray(last.first) / t1 - V / (V + 1)) < 1e-9)
    pieces = len(theory.asymptotic((1, 2), V, (A, 0.25), "retraction").pieces)
    assert abs(d.atoms[0, 1] - at.mean()) <= (pieces - 1) / n, (d.atoms[0, 1], at.mean())
    assert 0.5 < at.mean() < 1  # "most", not all


@pytest.mark.parametrize("mech,v,a,start", [(1, 0.9, -0.5, "retraction"),
                                            (2, 0.6, 0.25, "protraction"),
                                            (3, 0.3, 1.2, "retraction")])  # fmt: skip
def test_iterations_and_phi_star_are_their_pieces_values_start_by_start(mech, v, a, start):
    """``Asymptotic.iterations`` / ``phi_star`` (the chart's fields) gather per-piece values
    by piece index. Brute force reference: for each start, the piece found by a linear scan
    (lo <= x < hi, the last piece closed), its l (finite pieces, else -1) and the scalar
    onset phase. Catches an off-by-one in the gather (the fill row, a start on a breakpoint
    read as the left piece) and a phase from another piece."""
    am = theory.asymptotic(mech, v, a, start, n_max=60)
    edges = [float(p.lo) for p in am.pieces] + [float(am.pieces[-1].hi)]
    x = np.concatenate([np.linspace(-1.2, 1.2, 301), edges])
    it, phi = am.iterations(x), am.phi_star(x)
    assert np.array_equal(it, am.iterations(x, am.index(x)))
    T1 = float(am.geometry.T1)
    for k, xk in enumerate(x):
        inside = [i for i in range(len(am.pieces)) if edges[i] <= xk < edges[i + 1]]
        if xk == edges[-1]:
            inside = [len(am.pieces) - 1]
        if not inside:  # outside [IPEP, IAEP]
            assert it[k] == -1 and np.isnan(phi[k])
            continue
        p = am.pieces[inside[0]]
        assert it[k] == (p.l if p.status == "finite" else -1)
        if not p.phase_defined:
            assert np.isnan(phi[k])
        else:
            want = ((float(p.onset_time.a) + float(p.onset_time.b) * float(xk)) / T1) % 1.0
            assert phi[k] == want


@pytest.mark.parametrize("num", [float, F])
def test_m2_window_longer_than_the_retraction_ends_with_it(num):
    """c IAEP > D (IAEP 1, IPEP 1/2, c 9/10: the window would reach below the IPEP): L1 is in
    M2's window for all of its retraction, no longer (``docs/exact-spec.md``: the window is
    ``clip(c IAEP, 0, D) / u_r``; Euler's position test and the exact engine agree). The theory
    once let the window run past T1, so its "cycle" lasted 1.4 instead of 1.
    By hand at vbar = v_p = 1 (Tp = 1/2, T1 = 1), a2 = 1/5: from (4/5, retracting) L2 meets
    the IPEP at s = 3/10 (onset), reaches the IAEP at 4/5 and retracts towards the PEP 7/10
    of the window; at s = T1 it is back at 4/5, still retracting: one onset, the identity."""
    geom = dict(iaep=num("1"), ipep=num("0.5"), c=num("0.9"), vp=num("1"))
    m = theory.first_return(2, num("1"), num("0.2"), "retraction", **geom)
    x1, prot = m(0.8)
    assert float(x1) == pytest.approx(0.8, abs=1e-12) and not prot
    p = m.pieces[int(m.index(0.8))]
    assert p.onsets == 1 and float(p.onset_time.a + p.onset_time.b * 0.8) == pytest.approx(0.3)


def test_trajectory_decides_the_tie_at_t1_exactly():
    """M1 with alpha1 = 2.592 > D, vbar 0.0831, from (0.673887, retracting): L2 meets the IPEP
    at s = 0 with the PEP above the AEP (chatter), is pinned at the IAEP until Tp, retracts
    with L1 and reaches the IPEP exactly at T1, which starts the next cycle: one onset per
    cycle, at k T1 (docs/exact-spec.md, by hand). The float trajectory once put that onset
    an ulp before T1 and protracted, doubling the onsets of Fig. 3A's panel."""
    v = 0.0831
    tr = theory.trajectory(1, v, 2.592, "retraction", 0.673887, 3)
    t1 = 2 + 2 / v
    np.testing.assert_allclose(tr["onset_t"], [0.0, t1, 2 * t1], rtol=0, atol=1e-9)


@pytest.mark.parametrize(
    "kw, name",
    [
        (dict(iaep=-1.0, ipep=1.0), "iaep"),  # AEP below the PEP: was accepted, a map came back
        (dict(iaep=1.0, ipep=1.0), "iaep"),  # D = 0: ZeroDivisionError
        (dict(vp=-1.0), "vp"),  # IndexError
        (dict(vp=0.0), "vp"),  # ZeroDivisionError
        (dict(c=1.5), "c"),  # accepted
        (dict(c=-0.2), "c"),  # accepted
        (dict(vbar=math.inf), "vbar"),  # OverflowError
        (dict(alpha=math.nan), "alpha"),  # "cannot convert NaN to integer ratio"
    ],
)
def test_geometry_where_the_model_is_undefined_is_refused(kw, name):
    """The theory API refuses what the config refuses (legjax.config: iaep > ipep, vp > 0,
    c in (0, 1), finite numbers), with a ValueError naming the input, instead of a map or an
    unrelated exception."""
    args = {"vbar": 0.5, "alpha": -0.6, **kw}
    vbar, alpha = args.pop("vbar"), args.pop("alpha")
    with pytest.raises(ValueError, match=name):
        theory.first_return(1, vbar, alpha, "retraction", **args)
    with pytest.raises(config.ConfigError):  # the same inputs in a config (the reference)
        model = {k: v for k, v in kw.items() if k in ("iaep", "ipep", "vp", "c")}
        sweep = {"vbar": [vbar], "alpha": [alpha], "ic": {"num": 3}}
        config.from_dict({"model": model, "sweep": sweep})
