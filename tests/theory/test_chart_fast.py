"""The guarded-float chart cell without whole-cell rational fallbacks (issue 16 item 2).

``chart.classify`` computes a cell in guarded floats (``cycle.Fl``) and recomputes it in
rationals when a comparison is too close to call. Two loose enclosures made nearly every M3
cell (and some M1/M2 cells) fall back, at seconds per cell: ``fmax``/``fmin`` took the
larger of both bounds even when the order was certain (one far-off root with a huge bound
spoiled the probe interval, and every delta measured on it), and states were re-anchored
on the exact cycle maps only above a bound of 2^-40 (about 1e-12, the size of TOL, so the
"limit" test delta <= TOL could never be decided near it). Every expected value here comes
from rational arithmetic: ``Fraction`` inputs (every float is a dyadic rational) or
``classify`` with ``Fraction(float)`` inputs, the definition of the float chart
(docs/chart.md, "Float artefacts of the chart")."""

from fractions import Fraction as F

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from legjax.theory import chart
from legjax.theory.cycle import _SAFETY, Fl, Undecided, fmax, fmin

GEOM = dict(iaep=1.0, ipep=-1.0, c=0.1, vp=1.0)
EXACT_GEOM = {k: F(v) for k, v in GEOM.items()}
FIELDS = ("iterations", "status", "period", "multiple_stepping", "pieces_first",
          "pieces_asymptotic", "signature")  # fmt: skip


def _exact(mech, v, a, **kw):
    return chart.classify(mech, F(v), F(a), **kw, **EXACT_GEOM)


def _differing(got, want):
    return [f for f in FIELDS if not np.array_equal(np.asarray(got[f]), np.asarray(want[f]))]


finite = st.floats(-1e3, 1e3, allow_nan=False)
bound = st.one_of(st.just(0.0), st.floats(1e-18, 1e2))


@settings(max_examples=150, deadline=None)
@given(finite, bound, st.floats(-1, 1), finite, bound, st.floats(-1, 1))
def test_fmax_fmin_enclose_the_exact_max_and_min(xv, xe, xs, yv, ye, ys):
    """An Fl (v, e) stands for any exact value within e of v (here v + s e, s in [-1, 1], in
    rationals); fmax / fmin must enclose the exact max / min of every such pair. Catches a
    shortcut that returns the wrong operand when the order is certain (e.g. the smaller one
    for fmax), or a bound that drops the other operand's error when the order is not."""
    x, y = Fl(xv, xe), Fl(yv, ye)
    ex, ey = F(xv) + F(xs) * F(xe), F(yv) + F(ys) * F(ye)
    for got, want in ((fmax(x, y), max(ex, ey)), (fmin(x, y), min(ex, ey))):
        assert abs(F(got.v) - want) <= F(got.e)


def test_fmax_of_a_certain_order_keeps_the_tight_bound():
    """A root far below the probe with a huge bound (the root of a form with a tiny slope)
    must not spoil the lower end of the probe interval: max(-1 exactly, -1e5 +- 1e3) is -1
    exactly, bound 0. The loose enclosure (max of both bounds) gave bound 1e3 here; in M3
    charts such a bound made the delta tests undecidable (docs/chart.md)."""
    far = Fl(-1e5, 1e3)
    assert -1e5 + _SAFETY * 2e3 < -1  # the order is certain by the rule Fl decides with
    lo = fmax(Fl(-1.0), far)
    assert (lo.v, lo.e) == (-1.0, 0.0)
    hi = fmin(Fl(0.5, 1e-16), Fl(1e5, 1e3))
    assert (hi.v, hi.e) == (0.5, 1e-16)
    # undecidable order: the enclosure still covers both (no operand is chosen)
    both = fmax(Fl(1.0, 1e-3), Fl(1.0005, 1e-3))
    assert (both.v, both.e) == (1.0005, 1e-3)


# M3 cells, full chart settings (nx 2001, n_max 120): region I (limit, below 2 vbar), above
# 2 vbar (limit), region III's periodic orbits; before the fix every one fell back to
# rationals (measured by benchmarks/bench_chart.py, docs/chart.md); and a chattering cell
# above D (its cycles' ties replayed in rationals: _Shadow.form's continuation)
M3_CELLS = [(0.754, 1.216), (0.951, 1.972), (0.551, 1.877), (0.425, 1.011), (0.446, 2.5)]


@pytest.mark.parametrize(("v", "a"), M3_CELLS)
def test_m3_cell_is_exact_without_falling_back(v, a):
    """The guarded M3 cell equals the cell in rationals (Fraction(float) inputs) in every
    field and needs no rational fallback. Catches an enclosure that decides a comparison
    the exact computation decides otherwise (a field differs), and the loose enclosures
    coming back (exact_fallback True: the status thresholds TOL and 1e-6 undecidable)."""
    got = chart.classify(3, v, a, n_max=120, **GEOM)
    want = _exact(3, v, a, nx=2001, n_max=120, band=0.05)
    assert _differing(got, want) == []
    assert not got["exact_fallback"]


@pytest.mark.parametrize(
    ("mech", "vbar", "alpha", "n_max"),
    [
        # M1 across -D vbar, the thick gray curve n = 1 and (sqrt5 - 1)/2
        (1, [0.3, 0.62, 0.9], [-1.9, -0.7, -0.4], 60),
        # M2 across IAEP c / vbar, D(1 - vbar), the multiple-stepping band and D
        (2, [0.04, 0.3, 0.8], [0.1, 0.5, 1.95, 2.3], 60),
        # M3 across 2 vbar and 4 vbar / (vbar^2 + 1)
        (3, [0.754, 0.951], [1.216, 1.972], 120),
    ],
)
def test_chart_grid_equals_the_exact_cells(mech, vbar, alpha, n_max):
    """``run_chart`` on a small grid straddling region boundaries equals ``classify`` in
    rationals cell by cell (signatures compared as strings, through the Dataset's label
    table). Catches a chart that fills or copies a cell from a neighbour across a boundary,
    or misassembles rows and labels, as well as any guarded decision that differs."""
    cfg = chart.chart_from_dict({
        "model": {}, "output": {"path": "unused.nc"},
        "chart": {"mechanism": mech, "vbar": vbar, "alpha": alpha, "nx": 201, "n_max": n_max,
                  "band": 0.05, "workers": 1}})  # fmt: skip
    ds = chart.run_chart(cfg)
    names = ds["signatures"].values
    bad = []
    for i, v in enumerate(vbar):
        for j, a in enumerate(alpha):
            want = _exact(mech, v, a, nx=201, n_max=n_max, band=0.05)
            got = {f: ds[f].values[i, j] for f in FIELDS}
            got["signature"] = names[got["signature"]]
            if _differing(got, want):
                bad.append((v, a, _differing(got, want)))
    assert bad == []


def test_continued_replay_caches_the_forms_a_fresh_replay_gives(monkeypatch):
    """A chattering M3 cycle (alpha3 = 2.5 > D: the PEP above the AEP) replayed once to its
    end from the empty prefix, deciding every comparison exactly at the probe point, caches
    a form for every prefix it passes; each must equal the form a fresh replay from the
    cycle's start gives for that prefix (the definition of the cache). Catches a
    continuation that files a form under the wrong prefix or color (off by one comparison)."""
    from legjax.theory import returnmap as rm
    from legjax.theory.cycle import Aff

    monkeypatch.setattr(rm, "_CONTINUE", 0)
    g = rm.geometry(3, Fl(0.446), Fl(2.5))
    state = Aff(F(0), F(1))
    for x in (F(-1), F(1, 3)):
        cont = rm._Shadow(g, 64)
        cont.form(state, False, (), x)
        assert len(cont.forms) >= 16  # a long (chattering) cycle
        for (prot, prefix), h in cont.forms.items():
            assert rm._Shadow(g, 64).form(state, prot, prefix) == h


# ---- closed-form skips over repeated cycles (theory.jump, issue 16 item 2) ----------------


def _walk_pieces(monkeypatch, mech, v, a, start, n_max, *, jump_on=True):
    """Every field of every piece of the guarded Sigma* walk, and the cycles skipped."""
    from legjax import theory
    from legjax.theory import returnmap as rm

    skipped = []
    real_skip = rm._skip
    monkeypatch.setattr(rm, "JUMP", jump_on)
    monkeypatch.setattr(rm, "_skip", lambda *a: skipped.append(real_skip(*a)) or skipped[-1])
    rm._walk_cached.cache_clear()
    rm._shadow.cache_clear()
    A = theory.asymptotic(mech, v, a, start, n_max=n_max, **GEOM)
    rm._walk_cached.cache_clear()
    rm._shadow.cache_clear()
    fields = [(p.lo, p.hi, p.slope, p.intercept, p.protracting, p.sequence, p.onsets,
               p.onset_time, p.chatter, p.status, p.l, p.q, p.cycles, p.phase_l)
              for p in A.pieces]  # fmt: skip
    return A.arithmetic, fields, sum(skipped)


# where the skips fire: M3's slow row (drifting orbits on one path, then an unconverged
# contraction by 0.996 a cycle), M3 region I (a geometric limit, the TOL crossing decides
# the cycle count) and M1 / M2 at weak coupling (a drift by alpha (vbar + 1) a cycle until
# the continuum is reached: Sigma^(l+1) = Sigma^l)
JUMP_CELLS = [(3, 0.5, 0.005, "protraction", 30), (3, 0.9, 0.5, "retraction", 120),
              (3, 0.3, 0.3, "protraction", 120), (1, 0.3, -0.03, "retraction", 60),
              (2, 0.2, 0.01, "retraction", 60)]  # fmt: skip


@pytest.mark.parametrize(("mech", "v", "a", "start", "n_max"), JUMP_CELLS)
def test_skipped_cycles_give_the_pieces_iterating_gives(monkeypatch, mech, v, a, start, n_max):
    """With the closed-form skips, Sigma* has exactly the pieces of running every cycle:
    the same ends (floats of the exact roots), maps, sequences, statuses, cycle counts l
    and cycles run; and the skips fire (a good share of the cycles is skipped). The
    reference is the per-cycle guarded walk, which is decided as exact arithmetic decides it
    (tests above and test_chart_exact). Catches a skip one cycle too long (cycle count,
    sequence length, status), a state or a piece end not moved as the skipped comparisons
    move it (ends, maps), and a skip that never fires (skipped == 0)."""
    kind0, want, none = _walk_pieces(monkeypatch, mech, v, a, start, n_max, jump_on=False)
    kind1, got, skipped = _walk_pieces(monkeypatch, mech, v, a, start, n_max)
    assert none == 0 and kind0 == kind1 == "guarded"
    assert got == want
    assert skipped >= 0.25 * sum(p[12] for p in want)  # p[12]: cycles run by the piece


def test_a_skip_one_cycle_too_long_or_without_its_roots_is_caught(monkeypatch):
    """The equality above can fail: skipping one cycle more than proved (a cycle that
    leaves the path: ``returnmap._skipped_roots`` raises, or Sigma* changes), or skipping
    without letting the skipped comparisons move the piece's ends (a piece extended too
    far), changes Sigma* of M3's slow row. Catches a comparison of pieces too coarse to see
    either mistake (e.g. counts only)."""
    from legjax.theory import jump
    from legjax.theory import returnmap as rm

    cell = (3, 0.5, 0.005, "protraction", 30)
    _, want, _ = _walk_pieces(monkeypatch, *cell, jump_on=False)
    real = jump.skippable
    with monkeypatch.context() as mp:
        mp.setattr(jump, "skippable", lambda *a: (lambda m: m + 1 if m else 0)(real(*a)))
        try:
            _, longer, _ = _walk_pieces(mp, *cell)
        except AssertionError as e:  # the skipped cycle's comparisons disagree with its path
            longer = str(e)
    with monkeypatch.context() as mp:
        mp.setattr(rm, "_skipped_roots", lambda ch, orc, st, key, k0, m:
                   orc.trace.extend(key[1] * m))  # fmt: skip
        _, rootless, _ = _walk_pieces(mp, *cell)
    assert longer != want
    assert rootless != want
    assert len(rootless) < len(want)  # pieces merged: ends never moved by skipped cycles


def test_m1_drift_skipped_equals_rationals_and_the_step_formula(monkeypatch):
    """M1 at weak coupling, with skips: every piece of Sigma_r* equals the exact walk
    (Fraction inputs, every cycle run: ends as floats, status, l), and the largest l is
    paper.m1_max_steps = ceil(D vbar / (|alpha1| (vbar + 1))) = 16 (docs/chart.md). Catches
    a drift skipped one cycle too far or too short (l), past the continuum's edge (ends)."""
    from legjax import theory
    from legjax.theory import paper

    _, got, skipped = _walk_pieces(monkeypatch, 1, 0.3, -0.03, "retraction", 60)
    ex = theory.asymptotic(1, F(0.3), F(-0.03), "retraction", n_max=60, **EXACT_GEOM)
    want = [(float(p.lo), float(p.hi), p.status, p.l) for p in ex.pieces]
    assert [(p[0], p[1], p[9], p[10]) for p in got] == want
    assert skipped > 0
    assert max(p[10] for p in got) == paper.m1_max_steps(0.3, -0.03) == 16


@settings(max_examples=150, deadline=None)
@given(st.one_of(st.just(1.0), st.floats(-0.98, -0.05), st.floats(0.05, 0.999)),
       st.floats(-0.1, 0.1), st.floats(0.01, 0.99), st.floats(-2.5, 0), st.floats(0.01, 3),
       st.integers(2, 40))  # fmt: skip
def test_verified_skips_hold_under_brute_force(s, t, f, lo, width, m):
    """``jump._verified`` claims that m cycles of y -> s y + t from y stay strictly inside
    (lo, lo + width) and pass the probe's status tests (steps > tol, returns p = 2..8
    cycles back > tol, the path extending back). Brute force in rationals, cycle by cycle,
    must confirm every claim. Catches a wrong hull (s > 0: the ends of the orbit; s < 0:
    the ball around the fixed point), a power off by one, and a status test decided at the
    wrong end of the skipped cycles."""
    from legjax.theory import jump

    tol = 1e-3
    hi, y = lo + width, lo + f * width  # start inside (lo, hi)
    forms = ((Fl(-lo), Fl(1.0), 1), (Fl(hi), Fl(-1.0), 1))  # y - lo > 0, hi - y > 0
    try:
        if not jump._verified(Fl(s), Fl(t), Fl(y), (), 8, forms, m, tol):
            return
    except Undecided:  # too close to call: no claim (the probe then runs the cycles)
        return
    S, T = F(s), F(t)
    ys = [F(y)]
    for _ in range(8):  # the path extends 8 cycles back (run = 8)
        ys.insert(0, (ys[0] - T) / S)
    for _ in range(m):
        ys.append(S * ys[-1] + T)
    for i in range(8, 8 + m):  # the skipped cycles start from ys[i]
        assert F(lo) < ys[i] < F(hi)
        assert abs(ys[i + 1] - ys[i]) > tol
        assert all(abs(ys[i + 1] - ys[i + 1 - p]) > tol for p in jump.PERIODS)


def test_verified_skips_fire_and_refuse_where_they_should():
    """The brute-force tests are not vacuous: a contraction towards a fixed point inside the
    interval is proved for many cycles with s > 0 and s = 1 (a drift); s < 0 is never
    skipped (not handled: ``jump``'s docstring); a path the orbit leaves is refused
    (computed by hand: from 0.5 the drift by 0.1 reaches 0.95 after 4.5 cycles, so 5 cycles
    start inside (0.5 .. 0.9) and the 6th would not)."""
    from legjax.theory import jump

    forms = ((Fl(1.0), Fl(1.0), 1), (Fl(1.0), Fl(-1.0), 1))  # -1 < y < 1
    assert jump._verified(Fl(0.9), Fl(0.0), Fl(0.5), (), 8, forms, 40, 1e-6)
    assert not jump._verified(Fl(-0.9), Fl(0.0), Fl(0.5), (), 8, forms, 40, 1e-6)
    edge = ((Fl(1.0), Fl(1.0), 1), (Fl(0.95), Fl(-1.0), 1))  # -1 < y < 0.95
    assert jump._verified(Fl(1.0), Fl(0.1), Fl(0.5), (), 8, edge, 5, 1e-6)
    assert not jump._verified(Fl(1.0), Fl(0.1), Fl(0.5), (), 8, edge, 6, 1e-6)


def test_verified_skips_with_a_short_path_hold_against_states_before_it():
    """``jump._verified`` with the look-back the probe really uses (``run`` = 1-3 cycles on
    the path, ``jump.RUN`` = 1): the period tests of the first skipped cycles reach back
    before the path, to the probe's own earlier states, given here at random and half of
    them within 3 tol of a coming state (a near-return the probe would call periodic).
    Brute force in rationals, cycle by cycle (the states before the path as given), must
    confirm every claim. Catches a look-back index off by one and the look-back skipped;
    the count asserts that claims with a look-back were really made (seeded)."""
    import random

    from legjax.theory import jump

    rng, tol, claims, looked_back = random.Random(0), 1e-3, 0, 0
    for _ in range(3000):
        s = rng.choice([1.0, rng.uniform(0.05, 0.999)])
        t, lo, width = rng.uniform(-0.1, 0.1), rng.uniform(-2.5, 0), rng.uniform(0.01, 3)
        hi, y = lo + width, lo + rng.uniform(0.01, 0.99) * width
        run, m, npast = rng.randint(1, 3), rng.randint(2, 40), rng.randint(0, 7)
        S, T = F(s), F(t)
        path = [F(y)]
        for _ in range(run):
            path.insert(0, (path[0] - T) / S)  # states on the path, oldest first
        before = []
        for _ in range(8):
            if rng.random() < 0.5:
                before.insert(0, F(rng.uniform(lo, hi)))
            else:
                fut = F(y)
                for _ in range(rng.randint(1, m)):
                    fut = S * fut + T
                before.insert(0, fut + F(rng.choice([1, -1]) * rng.uniform(0, 3 * tol)))
        hist = [F(float(v)) for v in (before + path)[-(npast + 1) :]]  # as the probe rounds
        past = tuple(Fl(float(v)) for v in reversed(hist[:-1]))
        forms = ((Fl(-lo), Fl(1.0), 1), (Fl(hi), Fl(-1.0), 1))
        try:
            if not jump._verified(Fl(s), Fl(t), Fl(y), past, run, forms, m, tol):
                continue
        except Undecided:
            continue
        claims += 1
        looked_back += npast > run
        ys = list(hist)
        for _ in range(m):
            ys.append(S * ys[-1] + T)
        for i in range(len(hist) - 1, len(hist) - 1 + m):
            assert F(lo) < ys[i] < F(hi)
            assert abs(ys[i + 1] - ys[i]) > tol
            assert all(abs(ys[i + 1] - ys[i + 1 - p]) > tol for p in jump.PERIODS
                       if i + 1 - p >= 0)  # fmt: skip
    assert claims > 300 and looked_back > 100, (claims, looked_back)
