"""Parameter charts: the classification on either side of each closed-form boundary that the
computation confirms (docs/chart.md), the paper's iteration counts against the exact maps,
the agreement measurement itself, and a small run_chart -> plot_chart round trip."""

import math
from fractions import Fraction as F

import numpy as np
import pytest
import xarray as xr
from hypothesis import given, settings
from hypothesis import strategies as st

from legjax import theory
from legjax.theory import boundaries, chart, paper

G = (math.sqrt(5) - 1) / 2  # the M1 triple point's vbar
NX = 2001
H = 2 / (NX - 1)  # spacing of classify's start positions (D = 2)


def cl(mech, v, a, **kw):
    kw.setdefault("nx", NX)
    return chart.classify(mech, v, a, **kw)


def _xs(nx):
    return np.linspace(-1.0, 1.0, nx)[1:-1]  # classify's start positions


# ---- M1 -------------------------------------------------------------------------------------


@pytest.mark.parametrize("v", [0.3, 0.5, 0.8])
@pytest.mark.parametrize("n", [1, 2, 3])
def test_m1_iteration_boundary_n_below_n_plus_1_above(v, n):
    """Thick gray n: iterations n just below, n + 1 just above (a step of a quarter of the
    way to the next boundary, so the starts needing n + 1 cover several sample spacings)."""
    b = paper.m1_iteration_boundary(v, n)
    eps = 0.25 * (paper.m1_iteration_boundary(v, n + 1) - b)
    assert cl(1, v, b - eps)["iterations"] == n
    assert cl(1, v, b + eps)["iterations"] == n + 1


@pytest.mark.parametrize("n", [1, 2])
def test_m1_just_above_an_iteration_boundary_the_extra_step_is_too_thin_to_sample(n):
    """Just above boundary n, only x in [IPEP, IPEP + w) with w = n (alpha - b_n)(vbar + 1)
    need n + 1 steps: with w below classify's sample spacing the chart reads n."""
    v = 0.5
    b = paper.m1_iteration_boundary(v, n)
    delta = 0.3 * H / (n * (v + 1))  # w = 0.3 spacings
    a = b + delta
    exact = max(p.l for p in theory.asymptotic(1, F(v), F(a), "retraction").pieces)
    assert exact == n + 1 == paper.m1_max_steps(v, a)
    assert cl(1, v, a)["iterations"] == n
    assert cl(1, v, b + 4 * H / (n * (v + 1)))["iterations"] == n + 1  # w = 4 spacings


def _worst_width_m1(v, a, D=2):
    """Width of the starts [IPEP, IPEP + w) that need all m1_max_steps(v, a) steps: each
    step moves them by |alpha| (vbar + 1) towards the continuum at IPEP + D vbar. D is an
    int so that Fraction inputs stay exact (a float D made w = |alpha| (vbar + 1) read as
    0.10000000000000009 > 0.1 at vbar = 1, alpha1 = -1/20, where the ceiling is a whole number)."""
    f = paper.m1_max_steps(v, a, D)
    return D * v - (f - 1) * abs(a) * (v + 1)


@settings(max_examples=30, deadline=None)
@given(v=st.fractions(F(1, 20), F(1)), a=st.fractions(F(-2), F(-1, 20)),
       nx=st.sampled_from([201, 2001]))  # fmt: skip
def test_m1_iterations_are_the_printed_max_steps_unless_the_worst_starts_are_unsampled(v, a, nx):
    """Exact arithmetic: the largest l over the pieces of both starts is exactly
    ceil(-D vbar/(alpha1 (vbar+1))) (end of sect. 3); ``classify`` takes the max over nx
    sample positions and reads one less exactly when the starts that need the last step,
    [IPEP, IPEP + w), hold no sample (w <= 2/(nx-1)): the measured "4 of 200 at nx = 201"."""
    f = paper.m1_max_steps(v, a)
    exact = max(p.l for s in theory.STARTS for p in theory.asymptotic(1, v, a, s).pieces)
    assert exact == f
    w = _worst_width_m1(v, a)
    assert 0 < w <= abs(a) * (v + 1)
    sampled = bool(np.any(_xs(nx) < -1 + float(w)))
    assert cl(1, v, a, nx=nx)["iterations"] == (f if sampled else f - 1)


@pytest.mark.parametrize(("v", "key"), [(0.3, "-D vbar"), (0.8, "-D vbar"),
                                        (0.8, "D(1-1/vbar)"), (0.8, "-D/(vbar+1)")])  # fmt: skip
def test_m1_region_boundaries_change_pieces_first(v, key):
    b = paper.m1_region_boundaries(v)[key]
    below, above = cl(1, v, b - 1e-4, nx=11), cl(1, v, b + 1e-4, nx=11)
    assert below["signature"] != above["signature"]
    assert below["pieces_first"][0] != above["pieces_first"][0]
    assert list(below["pieces_first"][1:]) == list(above["pieces_first"][1:]) == [1]  # Sigma_p


@pytest.mark.parametrize("key", ["D(1-1/vbar)", "-D/(vbar+1)"])
def test_m1_left_of_the_triple_point_two_curves_bound_nothing(key):
    v = 0.56
    b = paper.m1_region_boundaries(v)[key]
    assert cl(1, v, b - 1e-4, nx=11)["signature"] == cl(1, v, b + 1e-4, nx=11)["signature"]


@pytest.mark.parametrize("a", [-1.3, -1.6, -1.95])
def test_m1_vertical_boundary_below_the_triple_point(a):
    """Unlisted in the text: below the triple point the regions left and right of it differ
    at vbar = (sqrt5 - 1)/2 for every alpha1 < -D (sqrt5 - 1)/2 (Sigma_r's piece with
    sequence s2 ending in protraction starts at 2v - 2/v + 1, which passes IPEP there)."""
    left, right = cl(1, G - 1e-4, a, nx=11), cl(1, G + 1e-4, a, nx=11)
    assert left["pieces_first"][0] == 2 and right["pieces_first"][0] == 3


@pytest.mark.parametrize("v", [0.85, 0.9, 0.95])
def test_m1_thin_region_ii_boundary_sign_misprint(v):
    """In region II Sigma_r* goes from 4n - 2 to 4n - 1 pieces across
    +D(1-v-v^2)/((n-1)(v^2+v)) (inside region II for n = 2 only from v ~ 0.8 on); the printed
    -D(1-v-v^2)/(...) is positive, outside the chart, wherever v is above the triple point."""
    n = 2
    b = 2 * (1 - v - v * v) / ((n - 1) * (v * v + v))
    assert paper.m1_thin_boundaries(v, n)["II: -D(1-vbar-vbar^2)/((n-1)(vbar^2+vbar))"] > 0
    eps = 0.01
    assert cl(1, v, b - eps)["pieces_asymptotic"][0] == 4 * n - 2
    assert cl(1, v, b + eps)["pieces_asymptotic"][0] == 4 * n - 1


# ---- M2 -------------------------------------------------------------------------------------


def _l_m2(x, v, a, c=F(1, 10)):
    """Exact iterations of Sigma_r at start x (M2, region III), derived by hand: with
    y = x - (IPEP + D v), the starts captured by M2 are y in [0, a + c); a capture on the
    top of M2 maps y to y - a (v + 1), one at its rising edge (y < a) sends the start into
    the continuum of fixed points below IPEP + D v, so l = floor(y / (a (v + 1))) + 1 there
    and 0 elsewhere; its supremum is ceil((c + a)/(a (v + 1))) = m2_max_steps + 1.

    The boundaries e + k a (v + 1) and e + a + c (e = IPEP + D v) are computed in rationals
    and, as ``PiecewiseMap.index`` reads a map's breakpoints, rounded to float (a float
    sample at a boundary's rounded value lies on its right: y = a + c computed in floats
    made x = -0.687 at v = 13/125, a = 1/200 read as inside)."""
    v, a, c = F(v), F(a), F(c)
    e, w = -1 + 2 * v, a * (v + 1)
    x = np.asarray(x, float)
    inside = (x >= float(e)) & (x < float(e + a + c))
    k = np.arange(1, math.ceil((a + c) / w) + 1)
    steps = np.array([float(e + n * w) for n in k])
    l = 1 + (x[:, None] >= steps[None, :]).sum(axis=1)  # noqa: E741
    return np.where(inside, l, 0).astype(int)


@settings(max_examples=30, deadline=None)
@given(v=st.fractions(F(1, 10), F(4, 5)), a=st.fractions(F(1, 200), F(3, 10)),
       nx=st.sampled_from([201, 2001]))  # fmt: skip
def test_m2_iterations_are_the_printed_max_steps_plus_one(v, a, nx):
    """Region III (alpha2 < D(1-vbar) - IAEP c), exact arithmetic: Sigma_r needs exactly
    ceil((IAEP c + alpha2)/(alpha2 (vbar + 1))) = m2_max_steps + 1 iterations (the printed
    formula counts one step less; the printed n-th thick gray boundary is the exact
    (n+1)-th, test below), Sigma_p no more. ``classify`` reads the max of ``_l_m2`` over its
    sample positions: m2_max_steps + 1 unless the starts needing the last step, an interval
    of width a + c - f a (v + 1) that can be arbitrarily thin, hold no sample (then less:
    the measured "193 of 200")."""
    c = F(1, 10)
    if a >= 2 * (1 - v) - c:
        return  # regions I / II: the captured interval is cut at the IAEP
    f = paper.m2_max_steps(v, a, c=c)
    assert math.ceil((c + a) / (a * (v + 1))) == f + 1
    ret = theory.asymptotic(2, v, a, "retraction")
    pro = theory.asymptotic(2, v, a, "protraction")
    assert max(p.l for p in ret.pieces) == f + 1 >= max(p.l for p in pro.pieces)
    x = _xs(nx)
    assert np.array_equal(ret.iterations(x), _l_m2(x, v, a, c))
    want = max(int(_l_m2(x, v, a, c).max()), int(pro.iterations(x).max()))
    assert cl(2, v, a, nx=nx)["iterations"] == want


@pytest.mark.parametrize("v", [0.3, 0.5, 0.8])
@pytest.mark.parametrize("n", [1, 2, 3])
def test_m2_printed_iteration_boundaries_are_the_exact_ones_shifted_by_one(v, n):
    """The printed n-th thick gray boundary IAEP c/((n+1) v + n) has n + 2 iterations below
    and n + 1 above (the paper: n + 1 and n); the exact n-th is IAEP c/(n v + n - 1), the
    printed formula at n - 1 (n = 1: IAEP c / vbar, which the printed list starts after)."""
    b = paper.m2_iteration_boundary(v, n)
    nxt = paper.m2_iteration_boundary(v, n + 1)
    prv = paper.m2_iteration_boundary(v, n - 1)  # n - 1 = 0: IAEP c / vbar
    assert cl(2, v, b - 0.25 * (b - nxt))["iterations"] == n + 2
    assert cl(2, v, b + 0.25 * (prv - b))["iterations"] == n + 1
    assert math.isclose(prv, 0.1 / (n * v + n - 1))


@pytest.mark.parametrize("v", [0.3, 0.6])
@pytest.mark.parametrize("n", [1, 2])
def test_m2_thin_boundaries_hold_with_piece_counts_two_higher(v, n):
    """Across IAEP c/(n (v+1)) Sigma_r* goes from 2n + 4 (below) to 2n + 3 pieces (above);
    the paper says 2n + 2 / 2n + 1, i.e. counts for one iteration less (as its max steps)."""
    b = paper.m2_thin_boundary(v, n)
    below = paper.m2_iteration_boundary(v, n)  # the thick gray curves on either side
    above = paper.m2_iteration_boundary(v, n - 1)
    assert cl(2, v, b - 0.3 * (b - below))["pieces_asymptotic"][0] == 2 * n + 4
    assert cl(2, v, b + 0.3 * (above - b))["pieces_asymptotic"][0] == 2 * n + 3


@pytest.mark.parametrize("v", [0.1, 0.45, 0.9])
def test_m2_multiple_stepping_band(v):
    """``multiple_stepping`` (>= 2 onsets in a cycle, no chatter) holds exactly on
    D - IAEP c < alpha2 < D at every speed; the printed boundary D + IAEP c/(vbar+1) lies
    above D where it is False; the sign-corrected D - IAEP c/(vbar+1) (bouncing inside the
    M2 window) lies inside the band."""
    D, c, eps = 2.0, 0.1, 1e-4
    ms = {a: cl(2, v, a, nx=11)["multiple_stepping"] for a in
          (D - c - eps, D - c + eps, D - eps, D + eps)}  # fmt: skip
    assert list(ms.values()) == [False, True, True, False]
    printed = paper.m2_region_boundaries(v)["multiple stepping D+IAEP c/(vbar+1)"]
    assert printed > D
    assert not cl(2, v, printed - eps, nx=11)["multiple_stepping"]
    assert not cl(2, v, printed + eps, nx=11)["multiple_stepping"]
    assert D - c < D - c / (v + 1) < D


@pytest.mark.parametrize("v", [F(1, 5), F(37, 100), F(9, 10)])
def test_m2_above_d_chatter_is_transient(v):
    """alpha2 > D (PEP above the AEP): every first-return family has chattering pieces, and
    none below D; but exactly, every start not on Sigma_r's continuum of fixed points then
    settles on IPEP + IAEP c in retraction within one cycle, a cycle that reaches the IAEP
    exactly when the M2 window closes -- so no chatter in Sigma*, status "finite". The float
    chart reads the same (test_chart_exact.py::test_m2_above_d_float_status_is_the_exact_one)."""
    a = F(21, 10)
    x = np.linspace(-0.99, 0.99, 23)
    fixed = (x >= -0.9) & (x < -1 + 2 * float(v))  # Sigma_r's continuum below IPEP + D v
    for s in theory.STARTS:
        assert any(p.chatter for p in theory.first_return(2, v, a, s).pieces)
        assert not any(p.chatter for p in theory.first_return(2, v, F(199, 100), s).pieces)
        m = theory.asymptotic(2, v, a, s)
        assert {p.status for p in m.pieces} == {"finite"} and not any(p.chatter for p in m.pieces)
        assert max(p.l for p in m.pieces) <= 1
        x1, prot = m(x)
        want = np.where(fixed, x, -0.9) if s == "retraction" else np.full_like(x, -0.9)
        assert np.allclose(x1, want) and not prot.any()
    assert cl(2, v, a, nx=21)["status"] == 0


# ---- M3 -------------------------------------------------------------------------------------


def _sig3(v, a):
    return cl(3, v, a, nx=11, n_max=20)["signature"]


@pytest.mark.parametrize("v", [0.2, 0.3, 0.45])
def test_m3_region_boundaries_change_the_form(v):
    for b in paper.m3_region_boundaries(v).values():
        assert _sig3(v, b - 1e-3) != _sig3(v, b + 1e-3)
    # and not between two points of region I, nor of the lower part of region II (its upper
    # part, alpha3 > ~1.3, is split further by multiple stepping: docs/chart.md)
    assert _sig3(v, 0.3 * v) == _sig3(v, 1.7 * v)
    lo, hi = 2 * v, min(4 * v / (v * v + 1), 1.25)
    assert _sig3(v, lo + 0.1 * (hi - lo)) == _sig3(v, lo + 0.9 * (hi - lo))


def test_m3_status_region_i_limit_ii_iii_periodic():
    """Region I (alpha3 < 2 vbar) converges only in the limit (geometrically, so n_max must
    be large: 60 is not enough close to 2 vbar); the paper's two-cycle lies in region III."""
    assert cl(3, 0.9, 0.5, nx=201, n_max=120)["status"] == chart.STATUS.index("limit")
    assert cl(3, 0.9, 0.5, nx=201, n_max=30)["status"] == chart.STATUS.index("none")
    ii = cl(3, 0.3, 0.8, nx=201, n_max=120)
    iii = cl(3, 0.15, 1.2, nx=201, n_max=120)
    assert ii["status"] == iii["status"] == chart.STATUS.index("periodic")
    assert iii["period"] == 2


@pytest.mark.usefixtures("x64")  # the exact engine's one_cycle, called directly
@pytest.mark.parametrize("v, a", [(0.3, 2.2), (0.5, 2.45), (0.8, 2.2)])
def test_m3_above_d_zeno_cells_are_chatter_not_multiple_stepping(v, a):
    """alpha3 > D (the top strip of the paper's M3 chart, alpha3 up to 2.5): the PEP rises
    to IPEP + alpha3 > IAEP within L1's retraction, L2 switches ever faster (Zeno), and every
    cycle runs out of max_events, whose rest is chatter (docs/exact-spec.md). The exact engine
    reports chatter in every cycle from every start (the independent check here); the chart
    read the walk's pieces without their "chatter" label and said finite with multiple
    stepping."""
    import jax

    from legjax.engine import exact

    x = np.tile(np.linspace(-0.95, 0.95, 9), 2)
    prot = np.repeat([False, True], 9)
    c = jax.jit(jax.vmap(exact.one_cycle, in_axes=(0, 0, None)))(
        x, prot, exact.params(v, [0, 0, a])
    )
    assert np.all(np.asarray(c.chatter) >= 1) and not np.any(np.asarray(c.defined))
    got = cl(3, v, a, nx=21, n_max=20)
    assert got["status"] == chart.STATUS.index("chatter")
    assert not got["multiple_stepping"]


# ---- the measurement ------------------------------------------------------------------------


def _fake_chart(shift_cells=0.0, nv=40, na=50):
    """An M1-like chart whose iterations field is m1_max_steps evaluated ``shift_cells``
    alpha cells away from the true position."""
    vb = np.linspace(0.1, 1.0, nv)
    al = np.linspace(-2.0, -0.05, na)
    da = al[1] - al[0]
    it = np.array([[paper.m1_max_steps(v, min(a - shift_cells * da, -1e-9)) for a in al]
                   for v in vb], np.int32)  # fmt: skip
    z = np.zeros((nv, na), np.int32)
    dims = ("vbar", "alpha")
    return xr.Dataset(
        {"iterations": (dims, it), "signature": (dims, z),
         "pieces_asymptotic": ((*dims, "start"), np.stack([it, it], -1)),
         "multiple_stepping": (dims, z.astype(bool)), "status": (dims, z.astype(np.int8)),
         "signatures": (("region",), np.array(["x"], dtype=object))},
        coords={"vbar": vb, "alpha": al, "start": ["retraction", "protraction"]},
        attrs={"mechanism": 1, "iaep": 1.0, "ipep": -1.0, "c": 0.1},
    )  # fmt: skip


@pytest.mark.parametrize("shift", [0.0, 3.0])
def test_agreement_measures_offsets_in_cells(shift):
    """Offsets are distances in grid cells to the nearest edge of the field (perpendicular
    for a sloping curve, so a vertical shift of 3 cells reads a little less)."""
    rows = boundaries.agreement(_fake_chart(shift), n_iter=3)
    it = {r["n"]: r for r in rows if r["kind"] == "paper" and r["family"] == "iteration"}
    r = it[1]
    assert r["samples"] > 20
    if shift == 0:
        for n in (1, 2, 3):
            assert it[n]["found"] and it[n]["median"] <= 0.6 and it[n]["max"] <= 1.0
            assert it[n]["transition"] == it[n]["claim"] == f"{n}|{n + 1}"
            assert it[n]["claim_frac"] >= 0.9
    else:
        assert 2.0 <= r["median"] <= 3.2 and r["within"] < 0.2 and not r["found"]
    assert "iterations" in boundaries.render(rows)


def test_edges_locates_changes_between_cells():
    f = np.array([[0, 0, 1], [0, 1, 1]])
    xy, lo, hi, along = boundaries.edges(f)
    rows = zip(xy, lo, hi, along, strict=True)
    got = sorted((tuple(p), int(a), int(b), bool(s)) for p, a, b, s in rows)
    assert got == [((0.0, 1.5), 0, 1, True), ((0.5, 1.0), 0, 1, False),
                   ((1.0, 0.5), 0, 1, True)]  # fmt: skip


# ---- run_chart and plot_chart ---------------------------------------------------------------


def test_run_chart_small_and_plot(tmp_path):
    cfg = chart.chart_from_dict({
        "model": dict(chart.DEFAULTS["model"]),
        "chart": {**chart.DEFAULTS["chart"], "mechanism": 1, "nx": 41, "n_max": 20,
                  "workers": 1, "vbar": {"start": 0.2, "stop": 0.9, "num": 5},
                  "alpha": {"start": -1.5, "stop": -0.2, "num": 5}},
        "output": {"path": str(tmp_path / "c.nc")},
    })  # fmt: skip
    ds = chart.run_chart(cfg)
    assert ds.attrs["kind"] == "chart" and ds.attrs["mechanism"] == 1
    assert dict(ds.sizes) == {"vbar": 5, "alpha": 5, "start": 2, "region": ds.sizes["region"]}
    assert ds["pieces_asymptotic"].dims == ("vbar", "alpha", "start")
    want = {"iterations": np.int32, "pieces_first": np.int32, "pieces_asymptotic": np.int32,
            "status": np.int8, "multiple_stepping": np.bool_, "period": np.int32,
            "compression": np.float64, "signature": np.int32}  # fmt: skip
    for k, dt in want.items():
        assert ds[k].dtype == dt, k
    assert ds["signature"].max() < ds.sizes["region"]
    assert (ds["iterations"] >= 1).all()  # M1 below alpha = 0: always finite
    from legjax.plot.chart import plot_chart

    out = plot_chart(ds, tmp_path / "chart.png")
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    out2 = plot_chart(ds, tmp_path / "pts.png", points=[(0.5, -0.8)])
    assert out2.stat().st_size > 10_000
    rows = boundaries.agreement(ds)
    assert any(r["name"] == "-D vbar" for r in rows if r["kind"] == "paper")
