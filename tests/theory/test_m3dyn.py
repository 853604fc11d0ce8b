"""legjax.theory.m3dyn: orbits of M3's exact return map, exponents, rotation numbers, periods."""

import functools
import math
from fractions import Fraction as F

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from legjax import theory
from legjax.engine import exact
from legjax.plot import m3 as m3plot
from legjax.theory import m3dyn


def _exp(t, x0, n=4000, transient=100):
    r = m3dyn.run(t, [x0], [False], n, transient=transient)
    return r["log_slope"][0] / n


# ---- the exponent is exact per step -------------------------------------------------------


def test_exponent_is_log_slope_on_one_piece_synthetic():
    t = m3dyn.Tables.from_arrays([-1.0, 1.0], [0.5], [0.25], [False])
    assert math.isclose(_exp(t, -0.9), math.log(0.5), rel_tol=1e-13)


def test_exponent_is_log_slope_on_one_piece_m3():
    """At (0.3, 1.5) Sigma_p is one piece whose image is protracting: an orbit started in
    protraction stays on it, so the exponent is log|slope| and the rotation number its
    onsets per cycle (2)."""
    (piece,) = theory.first_return(3, 0.3, 1.5, "protraction").pieces
    assert piece.protracting and piece.onsets == 2
    lam = m3dyn.lyapunov(0.3, 1.5, -0.2, "protraction", n=3000, transient=10)
    assert math.isclose(lam, math.log(abs(piece.slope)), rel_tol=1e-12)
    assert m3dyn.rotation_number(0.3, 1.5, -0.2, "protraction", n=3000) == 2.0
    assert m3dyn.periodic_orbit(0.3, 1.5, -0.2, "protraction", p_max=50) == 1


def test_flat_piece_gives_minus_inf():
    t = m3dyn.Tables.from_arrays([-1.0, 0.0, 1.0], [0.5, 0.0], [0.6, 0.3], [False, False])
    assert _exp(t, -0.5) == -math.inf


def test_expanding_tent_map_has_positive_exponent_and_no_period():
    """Positive control: the detector sees chaos where there is some. The tent map
    1 - 1.8 |x| on [-1, 1] has |slope| = 1.8 on both pieces."""
    t = m3dyn.Tables.from_arrays([-1.0, 0.0, 1.0], [1.8, -1.8], [1.0, 1.0], [False, False])
    r = m3dyn.run(t, [0.123], [False], 4000, transient=100, keep=2000)
    assert math.isclose(r["log_slope"][0] / 4000, math.log(1.8), rel_tol=1e-12)
    assert m3dyn.find_period(r["x"], r["prot"], p_max=1000)[0] == 0


def test_find_period_synthetic():
    xs = np.tile([0.1, 0.5, -0.3], 10)[None, :]
    prot = np.zeros_like(xs, bool)
    assert m3dyn.find_period(xs, prot, p_max=10)[0] == 3
    prot[0, ::3] = True  # colors are part of the state
    assert m3dyn.find_period(xs, prot, p_max=10)[0] == 3
    prot[0, -1] = True
    assert m3dyn.find_period(xs, prot, p_max=10)[0] == 0


# ---- region I ------------------------------------------------------------------------------


@pytest.mark.parametrize("start", theory.STARTS)
@pytest.mark.parametrize("x0", [-0.8, 0.0, 0.6, 0.95])
def test_region_one_exponent_nonpositive_rotation_one(start, x0):
    """(0.9, 0.5): Sigma_r* has a neutral continuum and protraction starts converge to its
    half-stable edge: one onset per cycle, no expansion."""
    assert m3dyn.region(0.9, 0.5) == "I"
    assert m3dyn.lyapunov(0.9, 0.5, x0, start, n=2000, transient=500) <= 0
    assert m3dyn.rotation_number(0.9, 0.5, x0, start, n=2000, transient=500) == 1.0


# ---- orbits against the other engines -----------------------------------------------------


@functools.partial(jax.jit, static_argnums=3)
def _exact_orbit(x, prot, p, n):
    """n cycles of the JAX exact engine: (x, prot, onsets) after each."""

    def body(c, _):
        cyc = exact.one_cycle(c[0], c[1], p)
        return (cyc.x, cyc.prot), (cyc.x, cyc.prot, cyc.onsets)

    return jax.lax.scan(body, (x, prot), None, length=n)[1]


@pytest.mark.usefixtures("x64")  # calls the engine's jax building blocks directly
@pytest.mark.parametrize(
    "vbar, a3, x0, start",
    [(0.2, 0.5, -0.7, "retraction"), (0.1, 0.5, 0.3, "protraction"),
     (0.3, 1.0, -0.95, "retraction"), (0.05, 0.3, 0.1, "retraction")],
)  # fmt: skip
def test_orbit_matches_exact_engine_and_theory_iterate(vbar, a3, x0, start):
    """States at L1's onsets, colors and L2's onsets per cycle equal the JAX exact engine's
    (independent code) for 20 cycles, and Sigma^n(x0) of ``theory.iterate``."""
    n = 20
    xs, prot, ons = m3dyn.orbit(vbar, a3, x0, n, start)
    p = exact.params(vbar, [0.0, 0.0, a3])
    ex, ep, eo = _exact_orbit(jnp.float64(x0), jnp.asarray(start == "protraction"), p, n)
    assert np.max(np.abs(np.asarray(ex) - xs)) < 1e-12
    assert np.array_equal(np.asarray(ep), prot) and np.array_equal(np.asarray(eo), ons)
    for k in (1, 7, n):
        x1, c1 = theory.iterate(3, vbar, a3, start, k)(np.array([x0]))
        assert abs(x1[0] - xs[k - 1]) < 1e-12 and c1[0] == prot[k - 1]


# ---- periods and rotation numbers ---------------------------------------------------------


def test_periodic_orbit_found_and_repeats():
    """(0.1, 0.5), region III: an attracting 8-cycle with 9 onsets of L2 (rotation 9/8)."""
    p = m3dyn.periodic_orbit(0.1, 0.5, 0.3, "retraction", transient=500)
    assert p == 8
    xs, prot, ons = m3dyn.orbit(0.1, 0.5, 0.3, 600)
    tail, tprot = xs[-3 * p :], prot[-3 * p :]
    assert np.allclose(tail[p:], tail[:-p], atol=1e-12, rtol=0)
    assert np.array_equal(tprot[p:], tprot[:-p])
    assert all(np.min(np.abs(tail[j:] - tail[:-j])) > 1e-3 for j in range(1, p))  # minimal
    assert ons[-p:].sum() == 9
    assert m3dyn.rotation_number(0.1, 0.5, 0.3, n=8 * 250, transient=500) == 9 / 8


def test_period_adding_at_the_papers_alpha3():
    """Region II at alpha3 = 0.5: q = p + 1 onsets per period, the period growing towards
    the boundary 2 vbar (Farey / period adding, rotation numbers (p + 1) / p)."""
    v = np.array([0.14, 0.17, 0.2, 0.22])
    ds = m3dyn.bifurcation(v, 0.5, x0s=[-0.5, 0.5], transient=1000, n=2000, keep=2, p_max=100)
    assert set(ds.region.values) == {"II"}
    per, q = ds.period.values, ds.q.values
    assert np.all(per > 1) and np.array_equal(q, per + 1)
    assert np.all(np.diff(per[:, 0]) > 0)
    assert np.all(ds.lyapunov.values < 0) and np.all(ds.chatter.values == 0)


# ---- the contraction bound ----------------------------------------------------------------


def test_contraction_bound_exact_and_above_the_exponents():
    """In exact rationals every piece of Sigma^16 at (1/10, 1/2) has |slope| < 1, so no
    orbit (attracting or not) has a positive exponent; the measured ones lie below."""
    b, n = m3dyn.contraction_bound(F(1, 10), F(1, 2))
    assert b < 0 and n == 16
    for s in theory.STARTS:
        m = theory.iterate(3, F(1, 10), F(1, 2), s, n)
        assert max(abs(p.slope) for p in m.pieces) < 1
    ds = m3dyn.bifurcation(0.1, 0.5, transient=500, n=2000, keep=1)
    assert np.all(ds.lyapunov.values <= b)


# ---- datasets and plots --------------------------------------------------------------------


def test_bifurcation_dataset_and_crossings(tmp_path):
    v = np.linspace(0.05, 0.35, 7)
    ds = m3dyn.bifurcation(v, 0.5, x0s=[0.0], transient=200, n=200, keep=5, p_max=100)
    assert ds.attrs["param"] == "vbar"
    assert ds.x.dims == ("point", "ic", "k") and ds.x.shape == (7, 2, 5)
    assert list(ds.region.values) == [m3dyn.region(x, 0.5) for x in v]
    assert np.all((ds.x >= -1) & (ds.x <= 1))
    (c1, n1), (c2, n2) = m3dyn.crossings(ds)
    assert abs(c1 - (4 - math.sqrt(15))) < 1e-6 and n1 == "4 vbar/(vbar^2+1)"
    assert abs(c2 - 0.25) < 1e-6 and n2 == "2 vbar"
    m3plot.plot_bifurcation(ds, tmp_path / "b.png")
    m3plot.plot_example_iterates(0.1, 0.5, tmp_path / "i.png", ns=(1, 3))
    assert (tmp_path / "b.png").stat().st_size > 1000 and (tmp_path / "i.png").stat().st_size > 1000


def test_alpha3_sweep_crossings():
    ds = m3dyn.bifurcation(0.3, np.linspace(0.1, 1.9, 4), x0s=[0.0], transient=10, n=20,
                           keep=1, p_max=10)  # fmt: skip
    assert ds.attrs["param"] == "alpha3"
    vals = [c for c, _ in m3dyn.crossings(ds)]
    assert np.allclose(vals, [0.6, 1.2 / 1.09])
