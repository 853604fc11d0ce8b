"""The constant-factor fast paths of the chart cell (issue 16 item 2, docs/chart.md "Cost of
a chart cell") compute what the generic code computes, bit for bit.

The guarded cycle (``cycle._one_cycle_fl``), the guarded oracle's float test
(``Oracle._float_decide``) and the fused kernels (``_asub``, ``_at``, ``_amap``) write out
``Fl``'s operators on floats; the rational replay (``cycle._one_cycle_q``) keeps unreduced
integers; ``_Chain.state`` takes runs of one path as a power of its map; ``_Shadow`` serves
forms from the sides its replays kept; ``Asymptotic.iterations`` / ``phi_star`` (gathered by
piece index, one lookup for both in the chart) and ``_exact_breakpoints`` look the starts up
once. The reference for each is the code it replaces, still in the tree: the
``Fl`` / ``Fraction`` operators and the generic ``one_cycle`` loop (reached by making the
fast paths' dispatch fail), composition cycle by cycle, fresh replays, and the per-piece
loops ``Asymptotic`` had (``PiecewiseMap._field``). Values *and* error bounds must be equal
(a bound one ulp looser could move a decision to the exact fallback; a tighter one is a
dropped term)."""

import math
from fractions import Fraction as F

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from legjax import theory
from legjax.theory import chart, cycle
from legjax.theory import returnmap as rm
from legjax.theory.cycle import Aff, Fl, Undecided, fmax

GEOM = dict(iaep=1.0, ipep=-1.0, c=0.1, vp=1.0)


def _bits(v):
    """A number as comparable plain values: (value, bound) for a guarded float (its sign of
    zero included), nested for tuples."""
    if type(v) is Fl:
        return ("Fl", v.v, v.e, math.copysign(1.0, v.v))
    if isinstance(v, tuple):
        return tuple(_bits(u) for u in v)
    return repr(v)


def _walks(mech, v, a, n_max):
    """Every piece of the four guarded walks of a cell (Sigma and Sigma*, both starts)."""
    rm._walk_cached.cache_clear()
    rm._shadow.cache_clear()
    g = rm.geometry(mech, Fl(v), Fl(a), **{k: Fl(x) for k, x in GEOM.items()})
    out = []
    for prot in (False, True):
        for n, detect in ((1, False), (n_max, True)):
            ps = rm._walk(g, prot, n, detect, 64, 4096)
            out.append([(_bits(p.lo), _bits(p.hi), _bits(p.slope), _bits(p.intercept),
                         p.protracting, p.sequence, p.onsets,
                         _bits(tuple(p.onset_time) if p.onset_time else None), p.chatter,
                         p.status, p.l, p.q, p.cycles, p.phase_l,
                         None if p.lo_form is None else p.lo_form[:3] + p.lo_form[4:])
                        for p in ps])  # fmt: skip
    rm._walk_cached.cache_clear()
    rm._shadow.cache_clear()
    return out


# M1 (finite, a weak-coupling drift that the skips shorten), M2 (below and above D: chatter),
# M3 (region I's geometric limit, region III's periodic orbits, a chattering cell above D)
CELLS = [(1, 0.62, -1.3, 60), (1, 0.3, -0.03, 60), (2, 0.4, 0.7, 60), (2, 0.55, 2.3, 60),
         (3, 0.9, 0.5, 120), (3, 0.551, 1.877, 120), (3, 0.446, 2.5, 40)]  # fmt: skip


@pytest.mark.parametrize(("mech", "v", "a", "n_max"), CELLS)
def test_fast_cycles_give_the_walks_of_the_generic_cycle(monkeypatch, mech, v, a, n_max):
    """Every piece of every walk of a cell (ends, slopes, intercepts and onset times with
    their error bounds, sequences, statuses, cycle counts, the forms that end pieces) is the
    same with the fast cycles as with the generic ``one_cycle`` loop on ``Fl`` and
    ``Fraction`` operators (the fast paths switched off by failing their dispatch), and with
    every exact state composed cycle by cycle. Catches an operation of the written-out
    arithmetic reordered, dropped or misplaced (an inlined branch at the wrong indent took
    a comparison the loop never makes: the replay then made more comparisons than recorded),
    a bound term lost, and a power of a run or an unreduced integer that is not the value."""
    fast = _walks(mech, v, a, n_max)
    with monkeypatch.context() as mp:
        mp.setattr(cycle, "Oracle", type("NotTheOracle", (), {}))  # _one_cycle_fl: off
        mp.setattr(rm, "_SHORT", -1)  # _one_cycle_q: off
        mp.setattr(rm, "_POWER_RUN", 10**9)  # _Chain.state: every cycle composed
        generic = _walks(mech, v, a, n_max)
    assert fast == generic


finite = st.floats(-1e3, 1e3, allow_nan=False)
bound = st.one_of(st.just(0.0), st.floats(1e-18, 1e-6))
fls = st.builds(Fl, st.one_of(finite, st.just(0.0), st.just(-0.0)), bound)
affs = st.builds(Aff, fls, fls)


@settings(max_examples=300, deadline=None)
@given(affs, affs, fls, fls)
def test_fused_kernels_are_the_operators(f, g, x, s):
    """``_asub``, ``_at``, ``_amap`` and the guarded ``_delta`` give the values and bounds of
    the ``Fl`` operators they replace (zero bounds, where ``Fl`` adds by TwoSum, and signed
    zeros included). Catches a kernel that takes the TwoSum branch on the wrong bounds, or
    sums a bound's terms in another order (another rounding)."""
    assert _bits(tuple(cycle._asub(f, g))) == _bits(tuple(f - g))
    assert _bits(cycle._at(f, x)) == _bits(f.at(x))
    assert _bits(tuple(cycle._amap(x, s, f))) == _bits((x + s * f.a, s * f.b))
    lo, hi = Fl(min(x.v, s.v), x.e), Fl(max(x.v, s.v), s.e)
    d = f - g
    want = fmax(abs(d.at(lo)), abs(d.at(hi)))
    assert _bits(rm._delta((f, True), (g, True), lo, hi)) == _bits(want)


@settings(max_examples=300, deadline=None)
@given(st.fractions(), st.integers(0, 400))
def test_rounding_a_rational_on_integers_is_the_fraction_formula(q, shift):
    """``cycle._fl`` (a rational as a guarded float) computes float(q) and the bound
    float(|Fraction(float(q)) - q|) (1 + 4u) on integers; both must be those of the
    ``Fraction`` formula, also for huge and tiny rationals. Catches a bound computed in
    floats (the cancellation a - q loses it) or a quotient rounded twice."""
    q = q / 2**shift + F(1, 3**shift)
    v = float(q)
    want = (v, float(abs(F(v) - q)) * (1 + 4 * 2.0**-53))
    got = cycle._fl(q)
    assert (got.v, got.e) == want


def _decide_with_operators(orc, h):
    """``Oracle._float_decide`` as it read before its operators were written out (the
    reference): the sign and the piece's ends moved, or Undecided."""
    r = -h.a / h.b if h.b != 0 else None
    below = r is not None and r <= orc.x
    v = h.a + h.b * orc.x
    sg = (1 if v > 0 else -1) if v != 0 else (h.b > 0) - (h.b < 0)
    return sg, below, r


@settings(max_examples=300, deadline=None)
@given(fls, fls, st.floats(-0.9, 0.9), st.floats(0.0, 1e-15))
def test_float_decide_is_the_operators(a, b, xv, xe):
    """The oracle's float test on the floats of a form decides as ``Fl``'s operators do:
    the same sign, the same root moving the same end, Undecided exactly where they raise it.
    Catches a written-out test that decides a sign the operators leave undecided (a branch
    the exact computation might not take) or moves the wrong end."""
    orc = cycle.Oracle(Fl(xv, xe), Fl(-1.0), Fl(1.0), 0.0)
    orc.exact_form = lambda *args: None
    try:
        want = _decide_with_operators(orc, Aff(a, b))
    except Undecided:
        want = "Undecided"
    try:
        got = orc._float_decide(a.v, a.e, b.v, b.e)
    except Undecided:
        got = "Undecided"
    if want == "Undecided" or got == "Undecided":
        assert got == want
        return
    sg, below, r = want
    assert got == sg
    if below:
        assert _bits(orc.lo) == _bits(fmax(Fl(-1.0), r))
    else:
        assert _bits(orc.lo) == _bits(Fl(-1.0))


def test_runs_as_powers_equal_the_composed_states():
    """``_Chain.state`` takes a run of cycles on one path as a power of its exact map; the
    states must be those composed cycle by cycle, for a contracting map, s = 1 (a drift:
    t times the run, not the geometric sum) and s = 0, read in any order. Catches a
    geometric sum off by one cycle or wrong at s = 1, and a state stored under the wrong k."""
    maps = {"c": (F(1, 3), F(-2, 7)), "u": (F(1), F(1, 5)), "z": (F(0), F(3, 11))}

    class Shadow:  # the one-cycle maps y -> t + s y of three paths
        def cycle(self, prot, name):
            s, t = maps[name]
            return Aff(t, s), prot, None

    keys = [(False, k) for k in "cccccccuuuuuuzcccccc"]
    states = [Aff(F(0), F(1))]
    for _, name in keys:
        s, t = maps[name]
        st_ = states[-1]
        states.append(Aff(t + s * st_.a, s * st_.b))
    for order in (range(len(states)), reversed(range(len(states))), [20, 3, 11, 19, 6]):
        chain = rm._Chain(Shadow())
        chain.keys = list(keys)
        for k in order:
            assert chain.state(k) == states[k]


def test_forms_from_kept_sides_equal_fresh_replays():
    """The forms ``_Shadow`` serves from the sides its replays kept (``cycle_forms``, and
    ``form`` after a ``cycle``) are the forms a fresh replay to each prefix gives; an M3
    cycle of several comparisons. Catches a side filed under the wrong prefix (off by one
    comparison) or colour."""
    g = rm.geometry(3, Fl(0.551), Fl(1.877))
    probe = cycle.Oracle(Fl(0.2), Fl(-1.0), Fl(1.0), 0.0)
    probe.exact_form = lambda *args: (_ for _ in ()).throw(AssertionError("no exact form"))
    segs = g.segments()
    x = Aff(Fl(0.2), Fl(1.0))
    for prot in (False, True):
        probe.trace.clear()
        cycle.one_cycle(g, segs, x, prot, probe, 64)
        signs = tuple(probe.trace)
        assert len(signs) >= 3
        kept = rm._Shadow(g, 64)
        forms = kept.cycle_forms(prot, signs)
        y = Aff(F(0), F(1))
        for i, h in enumerate(forms):
            assert rm._Shadow(g, 64).form(y, prot, signs[:i]) == h
            assert kept.form(y, prot, signs[:i]) == h


def _l_of(p, v):
    return p.l if p.status == "finite" else -1


def _phase_of(am):
    """The per-piece phase of ``Asymptotic.phi_star`` before 5c9741d."""
    T1 = float(am.geometry.T1)

    def get(p, v):
        if not p.phase_defined:
            return np.nan
        return np.mod((float(p.onset_time.a) + float(p.onset_time.b) * v) / T1, 1.0)

    return get


@pytest.mark.parametrize(("mech", "v", "a", "n_max"), [(1, 0.62, -1.3, 60), (3, 0.9, 0.5, 120)])
def test_grid_fields_equal_the_per_piece_loops(mech, v, a, n_max):
    """The chart's fields (``Asymptotic.iterations`` / ``phi_star`` gathered at one lookup
    of every start's piece, ``PiecewiseMap.gather``) equal the per-piece loops they replaced
    (``PiecewiseMap._field``, written out here) exactly, NaN where phi* is undefined; and
    ``_exact_breakpoints``'s test of the two starts around a breakpoint replaces the
    breakpoints the test of all starts replaces. Catches an off-by-one piece index (the -1
    fill), a phase taken from a piece where it is undefined, and a near start missed."""
    x = np.linspace(-1.0, 1.0, 2001)[1:-1]
    for start in ("retraction", "protraction"):
        a_ = theory.asymptotic(mech, Fl(v), Fl(a), start, n_max=n_max,
                               **{k: Fl(u) for k, u in GEOM.items()})  # fmt: skip
        idx = a_.index(x)
        it, phi = a_.iterations(x, idx), a_.phi_star(x, idx)
        np.testing.assert_array_equal(it, a_._field(x, _l_of, -1))
        np.testing.assert_array_equal(phi, a_._field(x, _phase_of(a_), np.nan))
    # a breakpoint within its bound of a start, one just outside it, and one far away
    root = F(x[700]) + F(1, 2**60)
    form = (1, 0.0, 1.0, lambda: Aff(-root, F(1)), ())
    far = (1, 0.0, 1.0, lambda: Aff(F(-1, 3), F(1)), ())
    base = theory.asymptotic(1, Fl(0.62), Fl(-1.3), "retraction", n_max=60,
                             **{k: Fl(u) for k, u in GEOM.items()})  # fmt: skip
    p0 = base.pieces[0]
    import dataclasses

    e = 1e-16
    cases = [(Fl(x[700] + 2e-16, e), form), (Fl(x[700] + 1e-12, e), form), (Fl(1 / 3, e), far)]
    pieces = tuple(dataclasses.replace(p0, lo=lo, lo_form=fm) for lo, fm in cases)
    pm = rm.PiecewiseMap(pieces, base.geometry, "retraction", None)
    got = [p.lo for p in chart._exact_breakpoints(pm, x).pieces]
    for (lo, _), new in zip(cases, got, strict=True):
        m = cycle._SAFETY * lo.e + 2 * math.ulp(lo.v)
        near = bool(np.any(np.abs(x - lo.v) <= m))  # the test of all starts
        assert (new is not lo) == near
    assert [new is not lo for (lo, _), new in zip(cases, got, strict=True)] == [True, False, False]


def test_segments_are_kept_per_geometry_and_not_shared():
    """``Geometry.segments`` is computed once per instance, and a geometry made from it by
    ``dataclasses.replace`` computes its own. Catches segments cached on something two
    geometries share (a stale PEP after a change of alpha)."""
    import dataclasses

    g = rm.geometry(2, 0.5, 0.7)
    assert g.segments() is g.segments()
    h = dataclasses.replace(g, a=(0.0, 0.3, 0.0))
    assert h.segments() == h._segments_of() != g.segments()
    assert h == rm.geometry(2, 0.5, 0.3)  # the kept segments are no field
