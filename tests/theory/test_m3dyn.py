"""legjax.theory.m3dyn: orbits of M3's exact return map, exponents, rotation numbers, periods."""

import functools
import math
from fractions import Fraction as F

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import compose, first_return_tables

from legjax import theory
from legjax.engine import exact
from legjax.plot import m3 as m3plot
from legjax.theory import m3dyn


def _form(mech, v, a):
    """The paper's criterion for 'qualitatively different forms': the sequences of
    intersections and colors of Sigma_r and Sigma_p."""
    return [tuple((p.sequence, p.protracting) for p in theory.first_return(mech, v, a, s).pieces)
            for s in theory.STARTS]  # fmt: skip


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


def _engine_period(xs, prot, p_max, tol=1e-9):
    """Smallest p whose last 3 p states repeat p cycles apart (a plain loop)."""
    for p in range(1, p_max + 1):
        a, b = xs[-3 * p :], prot[-3 * p :]
        if np.all(np.abs(a[p:] - a[:-p]) < tol) and np.array_equal(b[p:], b[:-p]):
            return p
    return 0


@pytest.mark.usefixtures("x64")  # calls the engine's jax building blocks directly
def test_periodic_orbit_found_and_repeats():
    """(0.1, 0.5), region III: an attracting cycle of L1 cycles with more onsets of L2 than
    cycles. Period and onsets are derived from the JAX exact engine (independent code: 600
    cycles of ``exact.one_cycle`` from (0.3, retracting), a plain period search), not pasted:
    the engine finds an 8-cycle with 9 onsets (rotation 9/8, the number docs/m3.md quotes).
    m3dyn's period search, its onset counts and its rotation number must give the same."""
    ex, ep, eo = (np.asarray(a) for a in _exact_orbit(
        jnp.float64(0.3), jnp.asarray(False), exact.params(0.1, [0.0, 0.0, 0.5]), 600))  # fmt: skip
    p_eng = _engine_period(ex, ep, 100)
    q_eng = int(eo[-p_eng:].sum())
    assert (p_eng, q_eng) == (8, 9)  # the docs' numbers, as the engine finds them
    p = m3dyn.periodic_orbit(0.1, 0.5, 0.3, "retraction", transient=500)
    assert p == p_eng
    xs, prot, ons = m3dyn.orbit(0.1, 0.5, 0.3, 600)
    tail, tprot = xs[-3 * p :], prot[-3 * p :]
    assert np.allclose(tail[p:], tail[:-p], atol=1e-12, rtol=0)
    assert np.array_equal(tprot[p:], tprot[:-p])
    assert all(np.min(np.abs(tail[j:] - tail[:-j])) > 1e-3 for j in range(1, p))  # minimal
    assert ons[-p:].sum() == q_eng
    assert m3dyn.rotation_number(0.1, 0.5, 0.3, n=p * 250, transient=500) == q_eng / p_eng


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
    orbit (attracting or not) has a positive exponent; the measured ones lie below.

    The bound and its n are checked against a naive composition of Sigma_r and Sigma_p in
    ``Fraction`` (conftest ``compose``, not ``theory.iterate``): the doubling must stop at the
    first n = 2^k whose pieces all contract (Sigma^8 still has one with |slope| >= 1), and the
    bound is log(max |slope| of Sigma^16) / 16 over both starts."""
    b, n = m3dyn.contraction_bound(F(1, 10), F(1, 2))
    first = first_return_tables(3, F(1, 10), F(1, 2))

    def max_slope(k):
        return max(abs(q[2]) for c in (False, True) for q in compose(first, c, k))

    assert max_slope(8) >= 1 > max_slope(16)
    assert n == 16 and b == math.log(max_slope(16)) / 16 and b < 0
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
    # Crossings against the paper's own criterion for region boundaries, not the formulas'
    # roots: the form of the maps (intersection sequences and colors) changes along the sweep
    # exactly near the reported crossings (a 301-point scan) and across each of them.
    (c1, n1), (c2, n2) = m3dyn.crossings(ds)
    assert n1 == "4 vbar/(vbar^2+1)" and n2 == "2 vbar"
    # the closed-form roots of the boundary equations at alpha3 = 0.5, solved by hand:
    # 4 v / (v^2 + 1) = 1/2 -> v = 4 - sqrt(15); 2 v = 1/2 -> v = 0.25 (docs/reproduction.md)
    assert abs(c1 - (4 - np.sqrt(15))) < 1e-6 and abs(c2 - 0.25) < 1e-6
    g = np.linspace(0.05, 0.35, 301)
    forms = [_form(3, x, 0.5) for x in g]
    changes = [i for i in range(len(g) - 1) if forms[i] != forms[i + 1]]
    near = lambda i: any(g[i] - 1e-9 <= c <= g[i + 1] + 1e-9 for c in (c1, c2))  # noqa: E731
    assert changes and all(near(i) for i in changes)
    for c in (c1, c2):
        assert _form(3, c - 1e-6, 0.5) != _form(3, c + 1e-6, 0.5)
    m3plot.plot_bifurcation(ds, tmp_path / "b.png")
    m3plot.plot_example_iterates(0.1, 0.5, tmp_path / "i.png", ns=(1, 3))
    assert (tmp_path / "b.png").stat().st_size > 1000 and (tmp_path / "i.png").stat().st_size > 1000


def test_alpha3_sweep_crossings():
    ds = m3dyn.bifurcation(0.3, np.linspace(0.1, 1.9, 4), x0s=[0.0], transient=10, n=20,
                           keep=1, p_max=10)  # fmt: skip
    assert ds.attrs["param"] == "alpha3"
    vals = [c for c, _ in m3dyn.crossings(ds)]
    assert len(vals) == 2 and vals == sorted(vals)
    for c in vals:  # the form of the maps changes across each (the paper's criterion)
        assert _form(3, 0.3, c - 1e-6) != _form(3, 0.3, c + 1e-6)
    assert _form(3, 0.3, 0.1) == _form(3, 0.3, 0.5)  # and not inside region I


# ---- the "no chaos" verdict on many points ------------------------------------------------


@pytest.mark.usefixtures("x64")  # calls the engine's jax building blocks directly
def test_no_chaos_on_200_points_of_regions_two_and_three():
    """docs/m3.md's verdict (no chaos: every orbit ends on an attracting periodic orbit, every
    exponent < 0) on 200 seeded random points of regions II/III (vbar in [0.02, 0.98],
    alpha3 between the lower Fig. 6A curve and 1.95), 4 orbits each (x0 = -0.5, 0.5 in both
    colors). Fails on one aperiodic orbit or one exponent >= 0 (the tent-map test above shows
    the detector sees chaos). The same verdict on the JAX exact engine, which does not use the
    theory's maps: 2000 + 400 cycles of ``exact.one_cycle`` from (+-0.5, retracting) at every
    point, and every orbit's last 400 states repeat with a period <= 200 (a plain search)."""
    rng = np.random.default_rng(47)
    v = rng.uniform(0.02, 0.98, 300)
    lo = np.minimum(2 * v, 4 * v / (v**2 + 1))
    a = lo + rng.uniform(0, 1, 300) * (1.95 - lo)
    keep = np.flatnonzero(a > lo + 1e-3)[:200]  # strictly inside, off the boundary itself
    v, a = v[keep], a[keep]
    ds = m3dyn.bifurcation(v, a, x0s=[-0.5, 0.5], transient=3000, n=1000, keep=1, p_max=500)
    assert len(v) == 200 and set(ds.region.values) <= {"II", "III"}
    assert np.all(ds.period.values > 0), "an orbit without a period <= 500"
    assert np.all(ds.lyapunov.values < 0), float(ds.lyapunov.max())

    vv, aa = np.repeat(v, 2), np.repeat(a, 2)
    p = exact.params(vv, np.stack([0 * vv, 0 * vv, aa], 1))
    cyc = jax.vmap(exact.one_cycle, in_axes=(0, 0, 0))

    @jax.jit
    def tail(x, prot):
        def go(c, _):
            k = cyc(*c, p)
            return (k.x, k.prot), (k.x, k.prot, k.chatter)

        c = jax.lax.scan(lambda c, _: (go(c, _)[0], None), (x, prot), None, length=2000)[0]
        return jax.lax.scan(go, c, None, length=400)[1]

    xs, ps, chat = (np.asarray(h).T for h in tail(jnp.tile(jnp.array([-0.5, 0.5]), 200),
                                                  jnp.zeros(400, bool)))  # fmt: skip
    assert chat.sum() == 0
    periodic = np.zeros(len(xs), bool)
    for q in range(1, 201):
        same = np.all(np.abs(xs[:, q:] - xs[:, :-q]) < 1e-9, 1) & np.all(ps[:, q:] == ps[:, :-q], 1)
        periodic |= same
    assert periodic.all(), np.flatnonzero(~periodic)
