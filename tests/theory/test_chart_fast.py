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
from legjax.theory.cycle import _SAFETY, Fl, fmax, fmin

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
