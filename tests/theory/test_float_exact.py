"""Plain float calls to the theory functions decide every branch as exact arithmetic does.

The reference is always the same function in rational arithmetic on ``Fraction(float)`` of
every input, geometry keywords included (every float is a dyadic rational), computed here; the
float calls are the defaults (guarded floats with an exact fallback, ``returnmap._decided``).
Before, plain floats ran a tolerance-based walk that was silently wrong at the points below.
"""

import math
from fractions import Fraction as F

import numpy as np
import pytest

from legjax import config, theory
from legjax.theory import returnmap
from legjax.theory.cube import run_theory
from legjax.theory.cycle import Fl, Undecided

GEOM = dict(iaep=1.0, ipep=-1.0, c=0.1, vp=1.0)
X = np.linspace(-1, 1, 401)[1:-1]  # start positions off the ends
BW = 0.0075  # the paper's bin width
# the same speeds as values of the 400-point chart grid (0.4963, 0.4988, 0.5038 to 4 places)
GRID400 = [float(np.linspace(0.01, 1.0, 400)[i]) for i in (196, 197, 199)]


def _exact(mech, v, a, start, **kw):
    return theory.asymptotic(mech, F(v), F(a), start, **{k: F(x) for k, x in GEOM.items()}, **kw)


def _branches(m):
    """Everything a branch decides, per piece."""
    return [(p.status, p.l, p.q, p.protracting, p.sequence, p.onsets, p.chatter, p.phase_l)
            for p in m.pieces]  # fmt: skip


def _assert_same(got, want):
    """Same pieces with the same branches; numbers equal to float rounding; same p(phi*)."""
    assert _branches(got) == _branches(want)
    np.testing.assert_allclose(got.breakpoints, want.breakpoints, rtol=0, atol=1e-12)
    np.testing.assert_allclose(got.slopes, want.slopes, rtol=1e-9, atol=1e-15)
    np.testing.assert_allclose(got.intercepts, want.intercepts, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(got.iterations(X), want.iterations(X))
    np.testing.assert_allclose(got.phi_star(X), want.phi_star(X), rtol=0, atol=1e-12)
    dg, dw = got.density(), want.density()
    np.testing.assert_allclose(dg.binned(BW), dw.binned(BW), rtol=0, atol=1e-9)
    assert abs(dg.undefined - dw.undefined) < 1e-12


@pytest.mark.parametrize("v", [0.4951, 0.4963, 0.4988, 0.5038, *GRID400])
def test_m1_identity_piece_reached_at_iteration_zero(v):
    """M1, alpha1 = -0.6, retraction starts: on [2 vbar - 1, IAEP] Sigma_r is the identity
    (the continuum of neutral fixed points, sect. 3), so l = 0 there (closed form), and every
    piece equals the exact one. Bug caught: the tolerance walk put the breakpoint 2 vbar - 1
    an ulp-sized step below the exact one, so its probe took the left neighbour's branches
    (s2 for a few cycles, then s3) and reported l = 4 on the identity piece at vbar 0.4951 and
    0.4963 (density off by ~23 per bin), l = 2 and 3 at the grid values of 0.4963, 0.4988."""
    got = theory.asymptotic(1, v, -0.6, "retraction")
    _assert_same(got, _exact(1, v, -0.6, "retraction"))
    edge = 2 * v - 1
    assert np.all(got.iterations(X[X > edge + 1e-9]) == 0)
    assert got.arithmetic == "guarded"


def test_m1_listed_points_are_ones_where_the_tolerance_walk_is_wrong():
    """The points above discriminate: the plain float walk (``arithmetic="float"``, the
    former default) gets them wrong, so the equality above is not a tautology."""
    for v in (0.4951, 0.4963, *GRID400[:2]):
        fl = theory.asymptotic(1, v, -0.6, "retraction", arithmetic="float")
        assert _branches(fl) != _branches(_exact(1, v, -0.6, "retraction"))


def test_m3_listed_point():
    """M3 (vbar, alpha3) = (0.4281, 0.912), protraction starts: the float walk merged two
    periodic pieces of Sigma_p* into one (2 pieces instead of 3; retraction starts agreed);
    guarded floats were Undecided at every M3 point (the end of a piece took the error bound
    of far-away roots of nearly flat forms, ``cycle.fmax``)."""
    got = theory.asymptotic(3, 0.4281, 0.912, "protraction")
    _assert_same(got, _exact(3, 0.4281, 0.912, "protraction"))
    assert got.arithmetic == "guarded"


def test_m3_fig6_slice_where_the_float_cube_disagreed():
    """M3, alpha3 = 0.5, vbar = 0.3, retraction starts (Fig. 6B's protocol): on the piece
    [2 vbar - 1, -0.275) the float walk's state, converging to the PEP's corner, came within
    its tie tolerance (64 eps) of it in cycle 8, took branch s1 instead of s2, and landed
    2e-16 from its previous state, which its "finite after a jump" rule took for an exact
    repeat ("finite", l = 8). The exact state only converges ("limit", 81 cycles): its
    phases form one atom, not a spread over bins (density off by 5 per bin)."""
    _assert_same(theory.asymptotic(3, 0.3, 0.5, "retraction"), _exact(3, 0.3, 0.5, "retraction"))


def _sample(mech, lo, hi, n, seed):
    rng = np.random.default_rng(seed)
    return [(float(v), float(a)) for v, a in zip(rng.uniform(0.1, 1.0, n),
                                                  rng.uniform(lo, hi, n), strict=True)]  # fmt: skip


@pytest.mark.parametrize(
    "mech,lo,hi,n",
    [(1, -2.0, 0.0, 12), (2, 0.0, 2.0, 12), (3, 0.6, 1.0, 2)],  # M3 in rationals: ~1 s a point
)
def test_random_points_float_equals_fraction(mech, lo, hi, n):
    """Seeded (vbar, alpha) over each chart's range (M3: alpha3 >= 0.6, where it converges
    fast enough for rationals), starts alternating (M1, M2: both): every piece, iteration
    count, phase and density of the default float call equals the exact one."""
    for i, (v, a) in enumerate(_sample(mech, lo, hi, n, seed=100 + mech)):
        for start in theory.STARTS if mech < 3 else theory.STARTS[i % 2 :][:1]:
            _assert_same(theory.asymptotic(mech, v, a, start), _exact(mech, v, a, start))


def test_first_return_and_iterate_float_equal_fraction():
    """Sigma_r and Sigma^3 (detect off) in floats have the exact pieces and branches."""
    v, a = 0.4963, -0.6
    for n in (1, 3):
        got = theory.iterate(1, v, a, "retraction", n)
        want = theory.iterate(1, F(v), F(a), "retraction", n, **{k: F(x) for k, x in GEOM.items()})
        assert _branches(got) == _branches(want)
        np.testing.assert_allclose(got.breakpoints, want.breakpoints, rtol=0, atol=1e-12)
    assert isinstance(theory.first_return(1, v, a, "retraction").pieces[0].lo, float)


def test_undecided_guarded_walk_falls_back_to_rationals(monkeypatch):
    """When guarded floats cannot decide, the call is redone in ``Fraction(float)`` and says
    so (``arithmetic == "exact fallback"``), with float numbers in its pieces. The Undecided
    is forced here (such points are rare: none in the samples above)."""
    walk = returnmap._walk

    def undecided_in_floats(g, *args):
        if type(g.vbar) is Fl:
            raise Undecided("forced")
        return walk(g, *args)

    monkeypatch.setattr(returnmap, "_walk", undecided_in_floats)
    got = theory.asymptotic(1, 0.4951, -0.6, "retraction")
    assert got.arithmetic == "exact fallback"
    assert all(type(p.lo) is float and type(p.slope) is float for p in got.pieces)
    monkeypatch.setattr(returnmap, "_walk", walk)
    _assert_same(got, _exact(1, 0.4951, -0.6, "retraction"))


def test_bad_arithmetic_is_refused():
    with pytest.raises(ValueError, match="arithmetic"):
        theory.asymptotic(1, 0.5, -0.6, "retraction", arithmetic="fast")


def test_theory_cube_slices_are_the_exact_densities():
    """``legjax theory``'s cube at the M1 points: each slice's density is the exact one, and
    the cube records how it was decided."""
    cfg = config.from_dict({
        "network": {"mechanism": 1},
        "sweep": {"vbar": [0.4951, 0.4963], "alpha": [-0.6], "ic": {"start": ["retraction"]}},
    })  # fmt: skip
    ds = run_theory(cfg)
    assert "exact" in ds.attrs["arithmetic"] and not ds["exact_fallback"].values.any()
    for k, v in enumerate((0.4951, 0.4963)):
        want = _exact(1, v, -0.6, "retraction").density().binned(cfg.bin_width)
        got = ds["density"].isel(start=0, alpha=0, vbar=k).values
        np.testing.assert_allclose(got, want, rtol=0, atol=1e-9)


def test_cli_does_not_keep_a_float_walk_theory_cube(tmp_path, capsys):
    """A theory cube made by the tolerance walk (no ``arithmetic`` attribute: every cube
    written before this fix) is not "up to date" for ``legjax theory``: it stops in one line
    naming --overwrite instead of silently keeping the old numbers."""
    import xarray as xr

    from legjax import cli

    out = tmp_path / "t.nc"
    argv = ["theory", "configs/quickstart.toml", "-o", str(out), "-q", "--set", "sweep.vbar=[0.6]"]
    assert cli.main(argv) == 0
    assert cli.main(argv) == 0 and "up to date" in capsys.readouterr().out
    with xr.open_dataset(out, engine="h5netcdf") as ds:
        old = ds.load()
    del old.attrs["arithmetic"]
    old.to_netcdf(out, engine="h5netcdf")
    assert cli.main(argv) == 2
    err = capsys.readouterr().err
    assert "float walk" in err and "--overwrite" in err and err.count("\n") == 1


def test_a_walk_too_costly_to_decide_exactly_is_flagged_not_stalled(monkeypatch):
    """M3 at vbar = 1 - 2**-53 (a hypothesis draw of test_density_matches_histogram_of_phi_star):
    1 - vbar is one ulp, every cycle's comparisons are too close to call in floats, and the
    exact recomputation's rationals grew past 25,000 bits and ran for many minutes (the suite
    stalled). The walk now stops at forms of cycle.EXACT_BUDGET bits, warns
    (theory.PrecisionWarning) and says so in ``arithmetic``; paper points, including M3 at
    (0.5, 2.5) with over 1000 cheap exact decisions, stay guarded. Catches the stall, a float
    result passed off as decided, and a budget that flags cheap exact work."""
    from legjax.theory import cycle

    v = math.nextafter(1.0, 0.0)
    budget = cycle.EXACT_BUDGET
    # a fifth of the budget (still twice what paper points need) stops the walk 5x sooner
    monkeypatch.setattr(cycle, "EXACT_BUDGET", 20_000_000)
    with pytest.warns(theory.PrecisionWarning, match="exact"):
        m = theory.asymptotic(3, v, 0.1, "protraction")
    assert m.arithmetic == "float (exact too costly)"
    monkeypatch.setattr(cycle, "EXACT_BUDGET", budget)
    assert cycle.EXACT_BUDGET >= 100
    assert theory.asymptotic(3, 0.5, 0.6, "protraction").arithmetic == "guarded"
    for start in theory.STARTS:
        assert theory.iterate(3, 0.5, 2.5, start, 3).arithmetic == "guarded"
