"""Combined one-way mechanisms on a pair (``legjax.theory.combined``, issue 17 item 3)."""

from fractions import Fraction as F

import numpy as np
import pytest

from legjax import theory
from legjax.engine import exact_network
from legjax.network import CHANNELS
from legjax.theory import combined

HALF = {"n_stable", "n_half_stable", "n_unstable", "n_neutral"}


def _counts(sets, D=2):
    """The cell's counts and measures recomputed from a fixed-set list by hand."""
    iso = [s for s in sets if s.lo == s.hi]
    cont = [s for s in sets if s.lo < s.hi]
    return {
        "n_stable": sum(s.classification == "stable" for s in iso),
        "n_half_stable": sum(s.classification == "half-stable" for s in iso)
        + sum(e[1] == "half-stable" for s in cont for e in s.edges),
        "n_unstable": sum(s.classification == "unstable" for s in iso),
        "n_neutral": len(cont),
        "neutral_r": sum(s.hi - s.lo for s in cont if not s.protracting) / D,
        "neutral_p": sum(s.hi - s.lo for s in cont if s.protracting) / D,
    }


def test_chart_cell_equals_fixed_points_in_fractions():
    """A cell of an (alpha1, alpha2) chart is theory.fixed_points of M1 + M2 at that point,
    computed directly in Fractions (the decimals of the grid values). Catches swapped axes or
    couplings handed to the wrong mechanism (the grid is asymmetric: alpha1 <= 0 <= alpha2),
    and inputs read as binary floats instead of decimals (the cell would differ from the
    rational one in its last digits or, at a boundary, in its sets)."""
    ds = combined.chart({"alpha1": [-0.6, -0.2], "alpha2": [0.25, 1.0]}, {"vbar": 0.5}, nx=21,
                        n_max=60)  # fmt: skip
    assert ds["n_stable"].dims == ("alpha1", "alpha2") and float(ds["vbar"]) == 0.5
    for a1, a2 in ((-0.6, 0.25), (-0.2, 1.0), (-0.6, 1.0)):
        sets = theory.fixed_points((1, 2), F(1, 2), (F(str(a1)), F(str(a2))))
        want = _counts(sets)
        got = ds.sel(alpha1=a1, alpha2=a2)
        for k, v in want.items():
            assert float(got[k]) == pytest.approx(float(v), abs=1e-15), (a1, a2, k)


def test_zero_coupling_gives_the_single_mechanism():
    """With alpha1 = 0 the M1 + M2 cell is M2's alone, with alpha2 = 0 M1's alone: the same
    fixed sets, positions, multipliers and classes as theory.fixed_points of the single
    mechanism (which the paper's closed forms check in test_returnmap). Catches a zero coupling
    that still changes the PEP's segments (a zero-height jump splitting a piece) or a
    combined geometry that drops a mechanism."""
    for v in (0.3, 0.9):
        for zero, (m, a) in (({1: 0.0, 2: 0.25}, (2, 0.25)), ({1: -0.6, 2: 0.0}, (1, -0.6))):
            got = combined.cell(zero, v).sets
            want = theory.fixed_points(m, F(str(v)), F(str(a)))
            assert [(s.lo, s.hi, s.protracting, s.left, s.right, s.classification, s.edges)
                    for s in got] == [(s.lo, s.hi, s.protracting, s.left, s.right,
                                       s.classification, s.edges) for s in want]  # fmt: skip


@pytest.mark.parametrize("v", ["3/10", "1/2", "9/10"])
def test_m1_m2_capture_on_the_rising_edge_closed_form(v):
    """Closed form (derived by hand, docs/beyond.md): with M1 (a1 < 0) and M2 (a2 > 0), a
    retracting L2 at x near x* = IPEP + vbar Tp = 2 vbar - 1 meets the PEP jump at L1's end of
    protraction (t = Tp) below it, so its onset is at Tp whatever x is, and it protracts from
    x - vbar Tp: Sigma_r(x) = -1 + vbar + 2 vbar^2 - vbar x. Fixed point 2 vbar - 1, multiplier
    -vbar on both sides, phase Tp / T1 = vbar/(vbar+1). Catches a wrong multiplier (e.g. the
    one-sided slope of the wrong piece), a phase taken from the wrong piece, or a stable
    point lost in the merge with continua."""
    vb = F(v)
    c = combined.cell({1: -0.6, 2: 0.25}, float(vb))
    assert c.n_stable == 1
    stable = [s for s in c.sets if s.classification == "stable"]
    assert stable[0].lo == pytest.approx(float(2 * vb - 1), abs=1e-15)
    assert not stable[0].protracting
    assert c.mult_left == pytest.approx(float(-vb), abs=1e-15)
    assert c.mult_right == pytest.approx(float(-vb), abs=1e-15)
    assert c.rate == pytest.approx(float(vb), abs=1e-15)
    assert c.phase == pytest.approx(float(vb / (vb + 1)), abs=1e-15)


def test_basin_matches_the_exact_asymptotic_atom():
    """The float iteration of the exact pieces (combined.basin) against theory.asymptotic in
    Fractions (an independent computation: pieces of Sigma* iterated in rationals): at
    (0.5, M1 -0.6, M2 0.25) the retraction starts whose phi* is the atom at 1/3 have exact
    mass 27/40 and no protraction start reaches it, so the stable basin is 27/80 of all
    starts, to the grid's resolution 1/nx. Catches a basin that counts starts on the wrong
    colour, or a stop test that misses the geometric (limit) convergence."""
    a = theory.asymptotic((1, 2), F(1, 2), (F(-3, 5), F(1, 4)), "retraction", n_max=80)
    atoms = a.density().atoms
    assert atoms.shape == (1, 2) and atoms[0, 0] == pytest.approx(1 / 3, abs=1e-12)
    mass = atoms[0, 1]
    assert mass == pytest.approx(27 / 40, abs=1e-12)
    b = combined.basin({1: -0.6, 2: 0.25}, 0.5, nx=201, n_max=80)
    assert b.basin_stable == pytest.approx(mass / 2, abs=2 / 201)
    assert b.basin_stable_r == pytest.approx(mass, abs=2 / 201)
    assert b.basin_stable + b.basin_neutral == pytest.approx(1.0, abs=1e-12)
    # deviations shrink by vbar = 1/2 a cycle from at most the capture width: the state needs
    # a handful of cycles, the onset phase (fixed once captured) fewer
    assert 0 < b.cycles_phase <= b.cycles_state < 20


def _net_phase(v, x0, couplings, transient=40.0):
    """The exact network engine (an independent implementation of the event rules) on the
    pair L1 -> L2: L1 at IPEP starting to protract, L2 retracting at x0."""
    a = np.zeros((len(CHANNELS), 2, 2))
    for m, al in couplings.items():
        a[m - 1, 0, 1] = al
    s = exact_network.Static(ref=0, transient=transient, window=60.0)
    return float(exact_network.run_one([-1.0, x0], [True, False], v, a, s)["phase"][0])


def test_exact_network_engine_agrees_on_stable_and_neutral_points():
    """Against the exact network engine: a start in the stable fixed point's basin locks to
    its phase vbar/(vbar+1); a start on the retracting neutral continuum keeps the phase the
    theory gives it (neutral: it stays where it starts); with M3 added every start locks.
    Catches a fixed set or phase that the dynamics do not have."""
    v, cp = 0.5, {1: -0.6, 2: 0.25}
    c = combined.cell(cp, v)
    assert _net_phase(v, -0.3, cp) == pytest.approx(c.phase, abs=1e-9)
    cont = [s for s in c.sets if s.lo < s.hi and not s.protracting][0]
    x = 0.5 * (cont.lo + cont.hi)
    fr = theory.first_return((1, 2), F(1, 2), (F(-3, 5), F(1, 4)), "retraction")
    want = float(fr.pieces[int(fr.index([x])[0])].onset_time.at(F(x))) / float(fr.geometry.T1)
    assert _net_phase(v, x, cp) == pytest.approx(want, abs=1e-9)
    cp3 = {**cp, 3: 0.5}
    c3 = combined.cell(cp3, v)
    assert c3.n_neutral == 0 and c3.n_stable == 1
    assert _net_phase(v, x, cp3) == pytest.approx(c3.phase, abs=1e-6)


def test_chart_rejects_bad_axes():
    """Two axes, vbar somewhere, names vbar / alpha1..alpha3 only."""
    with pytest.raises(ValueError, match="two axes"):
        combined.chart({"alpha1": [-0.5], "alpha4": [0.1]}, {"vbar": 0.5})
    with pytest.raises(ValueError, match="two axes"):
        combined.chart({"alpha1": [-0.5], "alpha2": [0.1]}, {})


def test_negative_multiplier_next_to_a_jump_does_not_attract():
    """At (0.5; M1 -0.6, M2 0.25, M3 1.0) x = 0 has the left multiplier -1/2 and Sigma jumps
    on its right; a class read from |multipliers| alone (theory.classify) calls it "stable",
    but a negative multiplier maps the left side onto the right, across the jump, so the point
    attracts nothing (theory.fixed_points, via local_class). The exact network engine
    (independent) agrees: a start 1e-3 below it does not lock 1:1 (cycles without exactly one
    onset), and the float iteration ends on a period-3 orbit. Catches a class read from
    |multipliers| alone."""
    cp = {1: -0.6, 2: 0.25, 3: 1.0}
    sets = theory.fixed_points((1, 2, 3), F(1, 2), (F(-3, 5), F(1, 4), F(1)))
    assert [(s.lo, s.left, s.right, s.classification) for s in sets] == [
        (0.0, -0.5, None, "unstable")]  # fmt: skip
    assert combined.local_class(-0.5, None)[0] == "unstable"
    assert combined.local_class(-0.5, -0.5) == ("stable", 0.5)
    assert combined.local_class(0.5, None) == ("half-stable", 0.5)
    c = combined.cell(cp, 0.5)
    assert c.n_stable == 0 and c.n_unstable == 1
    a = np.zeros((len(CHANNELS), 2, 2))
    a[0, 0, 1], a[1, 0, 1], a[2, 0, 1] = -0.6, 0.25, 1.0
    s = exact_network.Static(ref=0, transient=40.0, window=60.0)
    r = exact_network.run_one([-1.0, -1e-3], [True, False], 0.5, a, s)
    assert r["undefined"][0] > 0
    b = combined.basin(cp, 0.5, c, nx=21, n_max=60)
    assert b.basin_periodic == 1.0 and b.period == 3


def test_period_two_sets_with_a_multiplier_minus_one_point():
    """theory.fixed_points(period=2) at vbar = 1 (M1 -0.6, M2 0.25) meets an isolated point
    of multiplier -1 (classified neutral, no edges) next to a continuum; merging it into the
    continuum indexed its missing edges (IndexError). Catches that merge."""
    sets = theory.fixed_points((1, 2), F(1), (F(-3, 5), F(1, 4)), period=2)
    assert sets and all(s.lo < s.hi and len(s.edges) == 2 for s in sets)


def test_m1_closes_the_neutral_side_of_m3s_half_stable_edge():
    """M1 + M3 at (0.9; -0.6, 0.5): M3 alone has a half-stable edge at x = 0.8 (multiplier 1
    below, 0.62 above: docs/theory.md); M1 captures the starts below on the rising edge with
    the closed-form multiplier -vbar (see the M1 + M2 test). theory.fixed_points finds the
    point twice (from the pieces on both sides of the breakpoint it sits on); the cell holds
    it once, with both sides. Catches a point counted twice or its sides lost in the merge;
    the exact network engine confirms the lock from below and above."""
    pts = [s for s in theory.fixed_points((1, 3), F(9, 10), (F(-3, 5), F(1, 2))) if s.lo == s.hi]
    assert [(s.lo, s.left, s.right, s.classification) for s in pts] == [
        (pytest.approx(0.8, abs=1e-15), pytest.approx(-0.9), pytest.approx(0.62), "stable")
    ]
    c = combined.cell({1: -0.6, 3: 0.5}, 0.9)
    assert c.n_stable == 1 and c.n_neutral == 0
    assert c.mult_left == pytest.approx(-0.9, abs=1e-15)
    assert c.mult_right == pytest.approx(0.62, abs=1e-15) and c.rate == c.mult_right
    for x0 in (0.7, 0.9):
        # from above the phase creeps in by 0.62 a cycle: 47 cycles of transient to 1e-9
        phi = _net_phase(0.9, x0, {1: -0.6, 3: 0.5}, transient=200.0)
        assert phi == pytest.approx(0.9 / 1.9, abs=1e-6)
