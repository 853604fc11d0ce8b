"""Distances between density cubes: the kernels against independent facts, then the CLI."""

import numpy as np
import pytest
import xarray as xr
from conftest import BIN, small_cfg
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.optimize import linprog

import legjax
from legjax import cli

# ---------------------------------------------------------------------------------------------
from legjax.cube import compare, reduce
from legjax.plot.compare import plot_side_by_side

# Random densities on n bins (mass per bin / bw, as a cube stores them).


@st.composite
def densities(draw, n=None, count=1, sparse=True, bw=None):
    """``count`` random densities (sum * bw = 1) on the same ``n`` bins, and ``bw``."""
    n = draw(st.integers(3, 40)) if n is None else n
    bw = draw(st.sampled_from([BIN, 0.01, 0.1, 0.25])) if bw is None else bw
    out = []
    for _ in range(count):
        w = draw(st.lists(st.floats(0.0, 1.0), min_size=n, max_size=n))
        w = np.asarray(w) * (np.asarray(draw(st.lists(st.booleans(), min_size=n, max_size=n)))
                             if sparse else 1.0)  # fmt: skip
        if w.sum() <= 1e-6:
            w[draw(st.integers(0, n - 1))] = 1.0
        out.append(w / (w.sum() * bw))
    return bw, out


def point(n, k, bw):
    p = np.zeros(n)
    p[k] = 1.0 / bw
    return p


# ---------------------------------------------------------------------------------------------
# W1


@settings(max_examples=40, deadline=None)
@given(densities())
def test_w1_of_a_density_with_itself_is_zero(case):
    bw, (p,) = case
    assert compare.circular_w1(p, p, bw) == 0.0


@settings(max_examples=50, deadline=None)
@given(data=st.data(), n=st.integers(4, 200), bw=st.sampled_from([BIN, 0.01, 0.05]))
def test_shift_by_k_bins_of_a_narrow_density_is_k_bin_widths(data, n, bw):
    # Rotating a distribution whose support spans w bins by k bins costs k bins of transport
    # as long as w + k <= n/2 (then the arc between the supports on the other side is longer
    # and no mass goes round it). The support may straddle the seam (offset s).
    w = data.draw(st.integers(1, n // 2 - 1), label="width")
    k = data.draw(st.integers(1, n // 2 - w), label="shift")
    s = data.draw(st.integers(0, n - 1), label="offset")
    m = np.asarray(data.draw(st.lists(st.floats(0.01, 1.0), min_size=w, max_size=w)))
    p = np.zeros(n)
    p[(s + np.arange(w)) % n] = m / (m.sum() * bw)
    for q in (np.roll(p, k), np.roll(p, -k)):
        assert abs(compare.circular_w1(p, q, bw) - k * bw) < 1e-12
        assert abs(compare.circular_w1(q, p, bw) - k * bw) < 1e-12


@settings(max_examples=40, deadline=None)
@given(densities(sparse=False))
def test_one_bin_shift_costs_at_most_one_bin(case):
    # W1(p, rotate(p, tau)) <= tau for every p (move every mass by tau), with equality for
    # narrow supports (above) but not in general: the uniform density is rotation invariant.
    bw, (p,) = case
    assert compare.circular_w1(p, np.roll(p, 1), bw) <= bw + 1e-12
    u = np.full(len(p), 1.0 / (len(p) * bw))
    assert compare.circular_w1(u, np.roll(u, 1), bw) < 1e-15


def test_point_masses_at_both_ends_are_one_bin_apart():
    n = len(reduce.bin_centres(BIN))  # 134 bins, the last overhanging 1
    first, last = point(n, 0, BIN), point(n, n - 1, BIN)
    assert abs(compare.circular_w1(first, last, BIN) - BIN) < 1e-15
    assert abs(compare.mode_shift(first, last, BIN) + BIN) < 1e-15  # b's mode is one bin below
    assert compare.l1_distance(first, last, BIN) == 2.0
    assert compare.support_overlap(first, last, BIN) == 0.0
    # and the far side of the circle is half of it: n/2 bins, whichever way round
    assert abs(compare.circular_w1(first, point(n, n // 2, BIN), BIN) - n // 2 * BIN) < 1e-12


@settings(max_examples=40, deadline=None)
@given(densities(count=2))
def test_metrics_are_symmetric(case):
    bw, (p, q) = case
    for f in (compare.circular_w1, compare.l1_distance, compare.support_overlap):
        assert abs(f(p, q, bw) - f(q, p, bw)) < 1e-14, f.__name__


@settings(max_examples=50, deadline=None)
@given(densities(count=3))
def test_w1_triangle_inequality(case):
    bw, (p, q, r) = case
    w = lambda a, b: compare.circular_w1(a, b, bw)
    assert w(p, r) <= w(p, q) + w(q, r) + 1e-12


@settings(max_examples=40, deadline=None)
@given(densities(count=2))
def test_w1_is_the_minimum_over_c_on_a_fine_grid(case):
    # Independent of the median: W1 = min_c sum |F - G - c| bw, here by brute force over c.
    # The objective is piecewise linear with slope <= n bw, so a grid of step h overestimates
    # the minimum by at most n bw h / 2.
    bw, (p, q) = case
    n = len(p)
    diff = np.array([sum(p[: i + 1]) - sum(q[: i + 1]) for i in range(n)]) * bw  # F - G
    c = np.linspace(diff.min(), diff.max(), 20001)
    brute = (np.abs(diff[None, :] - c[:, None]).sum(1) * bw).min()
    h = c[1] - c[0]
    w1 = compare.circular_w1(p, q, bw)
    assert w1 <= brute + 1e-12 and brute - w1 <= n * bw * h / 2 + 1e-12


@settings(max_examples=25, deadline=None)
@given(data=st.data(), bw=st.sampled_from([0.1, 0.12, 0.15, 0.3]))
def test_w1_equals_the_optimal_transport_linear_programme(data, bw):
    # The most independent oracle: solve the transport problem between two histograms on a
    # cube's bins (4 to 10 of them; all but 0.1 overhang 1) with the ground cost of the n-bin
    # circle. With the true unit-circle cost (centres mod 1) W1 may differ by at most the
    # overhang n bw - 1 (module docstring of legjax.cube.compare).
    ctr = reduce.bin_centres(bw)
    n = len(ctr)
    _, (p, q) = data.draw(densities(n=n, count=2, bw=bw))
    i, j = np.meshgrid(np.arange(n), np.arange(n), indexing="ij")
    cost_bins = bw * np.minimum(np.abs(i - j), n - np.abs(i - j))
    cost_unit = np.abs(reduce.circ_distance(ctr[:, None], ctr[None, :]))
    rows = np.kron(np.eye(n), np.ones(n))  # sum_j T_ij = p_i bw
    cols = np.kron(np.ones(n), np.eye(n))  # sum_i T_ij = q_j bw
    a_eq, b_eq = np.vstack([rows, cols]), np.concatenate([p, q]) * bw

    def ot(cost):
        return linprog(cost.ravel(), A_eq=a_eq, b_eq=b_eq, bounds=(0, None)).fun

    w1 = compare.circular_w1(p, q, bw)
    tol = 1e-6  # the LP solver's (HiGHS) primal feasibility tolerance is 1e-7 per constraint
    assert abs(w1 - ot(cost_bins)) < tol
    assert abs(w1 - ot(cost_unit)) <= n * bw - 1 + tol


def test_kernels_vectorise_over_leading_axes_and_nan_where_no_mass():
    rng = np.random.default_rng(0)
    p, q = rng.random((2, 3, 4, 20)) ** 4 / (20 * 0.05)
    q[1, 2] = np.nan  # a slice with nothing binned, as a cube stores it
    p[0, 1] = 0.0  # and one with no mass at all
    for f in (compare.circular_w1, compare.l1_distance, compare.support_overlap,
              compare.mode_shift):  # fmt: skip
        got = f(p, q, 0.05)
        assert got.shape == (3, 4)
        assert np.isnan(got[1, 2]) and np.isnan(got[0, 1])
        for a in range(3):
            for b in range(4):
                if (a, b) not in ((1, 2), (0, 1)):
                    assert got[a, b] == pytest.approx(f(p[a, b], q[a, b], 0.05), abs=1e-15)


@settings(max_examples=40, deadline=None)
@given(densities(count=2))
def test_l1_and_overlap_ranges(case):
    bw, (p, q) = case
    assert compare.l1_distance(p, p, bw) == 0.0
    assert compare.support_overlap(p, p, bw) == pytest.approx(1.0, abs=1e-14)
    assert -1e-12 <= compare.l1_distance(p, q, bw) <= 2 + 1e-12
    assert 0 <= compare.support_overlap(p, q, bw) <= 1 + 1e-12
    disjoint = np.where(p > 0, 0.0, 1.0)
    if disjoint.any():
        assert abs(compare.l1_distance(p, disjoint / (disjoint.sum() * bw), bw) - 2) < 1e-12


# ---------------------------------------------------------------------------------------------
# Labelled cubes


def synthetic(vbar, phases, bw=BIN, method="euler", start=("retraction",)):
    """A minimal cube: ``density`` of per-IC ``phases (start, 1, vbar, ic)`` at alpha -0.6."""
    dens, _ = reduce.density(np.asarray(phases, float), bw)
    e = reduce.bin_edges(bw)
    return xr.Dataset(
        {"density": (("start", "alpha", "vbar", "phi"), dens),
         "phi_bounds": (("phi", "bound"), np.stack([e[:-1], e[1:]], 1))},
        coords={"start": list(start), "alpha": [-0.6], "vbar": list(vbar),
                "phi": reduce.bin_centres(bw)},
        attrs={"bin_width": bw, "method": method, "mechanism": 1},
    )  # fmt: skip


def test_distances_align_on_common_coords():
    a = synthetic([0.3, 0.6, 0.9], [[[[0.1, 0.2], [0.5, 0.5], [np.nan, np.nan]]]])
    # b: other order, float noise on 0.6, a vbar a lacks, and an extra variable (a theory cube)
    b = synthetic(
        [1.2, 0.9, 0.6 + 1e-14], [[[[0.1, 0.1], [0.4, 0.4], [0.51, 0.5]]]], method="theory"
    )
    b["sigma"] = b["density"] * 0
    b = b.assign_coords(phi=b["phi"] + 1e-13)  # the same bins, computed differently
    d = compare.distances(a, b)
    assert list(d.data_vars) == ["w1", "l1", "overlap", "band_shift"]
    assert d["w1"].dims == ("start", "alpha", "vbar")
    np.testing.assert_array_equal(d["vbar"].values, [0.6, 0.9])
    assert d.attrs["method_a"] == "euler" and d.attrs["method_b"] == "theory"
    w1 = d["w1"].sel(start="retraction", alpha=-0.6)
    # 0.5 and 0.51 are in bins 66 and 68 (half the runs each): half of the mass moves 2 bins
    assert w1.sel(vbar=0.6) == pytest.approx(BIN)
    assert np.isnan(w1.sel(vbar=0.9))  # a binned nothing there
    assert d["band_shift"].sel(vbar=0.6).item() in (0.0, pytest.approx(2 * BIN))
    text = compare.table(d)
    assert "retraction" in text and "median" in text and len(text.splitlines()) == 3 + 2 + 1


@pytest.mark.parametrize(
    "b, needle",
    [
        (synthetic([0.3], [[[[0.1]]]], bw=0.01), "different phi bins"),
        (synthetic([0.4], [[[[0.1]]]]), "share no vbar"),
        (synthetic([0.3], [[[[0.1]]]], start=("protraction",)), "share no start"),
        (synthetic([0.3], [[[[0.1]]]]).drop_vars("density"), "no density variable"),
    ],
)
def test_distances_reject_what_cannot_be_compared(b, needle):
    a = synthetic([0.3], [[[[0.1]]]])
    with pytest.raises(legjax.cube.io.CubeError, match=needle):
        compare.distances(a, b)


# ---------------------------------------------------------------------------------------------
# CLI, on cubes from the real engine


@pytest.fixture(scope="module")
def cubes(tmp_path_factory):
    d = tmp_path_factory.mktemp("cubes")
    a = legjax.write_cube(legjax.run_sweep(small_cfg()), d / "a.nc")
    b = legjax.write_cube(
        legjax.run_sweep(small_cfg(integrate={"dt": 0.005}, sweep={"vbar": [0.6, 0.9, 1.0]})),
        d / "b.nc",
    )
    return a, b


def test_cli_compare_prints_table_and_writes_png(cubes, tmp_path, capsys):
    a, b = cubes
    png = tmp_path / "fig" / "ab.png"
    assert cli.main(["compare", str(a), str(b), "-o", str(png)]) == 0
    out = capsys.readouterr().out.splitlines()
    assert out[0] == f"A: euler {a}" and out[1] == f"B: euler {b}"
    assert out[2].split() == ["start", "alpha", "vbar", "w1", "l1", "overlap", "band_shift"]
    rows = out[3:-2]  # 2 starts x 1 alpha x 2 common vbar, then the summary and "wrote"
    assert [r.split()[:3] for r in rows] == [
        [s, "-0.6", v] for s in ("retraction", "protraction") for v in ("0.6", "0.9")
    ]
    assert out[-2].startswith("w1 over 4 of 4 slices: max ") and "median" in out[-2]
    assert out[-1] == f"wrote {png}" and png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    # a cube against itself: every distance 0, full overlap
    assert cli.main(["compare", str(a), str(a)]) == 0
    same = compare.distances(legjax.open_cube(a), legjax.open_cube(a))
    assert float(same["w1"].max()) == 0.0 and float(same["overlap"].min()) == 1.0


def test_cli_compare_bad_input_is_one_line_and_exit_2(cubes, tmp_path, capsys):
    a, _ = cubes
    other = legjax.write_cube(synthetic([5.0], [[[[0.1]]]]), tmp_path / "far.nc")
    junk = tmp_path / "junk.nc"
    junk.write_text("not a cube")
    for args, needle in [
        ([str(a), str(tmp_path / "nope.nc")], "no such cube"),
        ([str(junk), str(a)], "not a readable NetCDF4 cube"),
        ([str(a), str(other)], "nothing to compare"),
        ([str(a), str(a), "-o", str(tmp_path / "x.png"), "--alpha", "3"], "alpha 3 is not"),
    ]:
        assert cli.main(["compare", *args]) == 2, args
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and needle in err[0] and err[0].startswith("legjax: error: "), err


# ---------------------------------------------------------------------------------------------
# Network cubes: slices over (alpha, vbar, leg), no start


def network_cfg(**integrate):
    return legjax.config.from_dict({
        "network": {"preset": "hexapod"},
        "sweep": {"vbar": [0.5, 0.8], "ic": {"num": 10, "seed": 1}},
        "integrate": {"transient": 30.0, "window": 40.0, **integrate},
    })  # fmt: skip


@pytest.fixture(scope="module")
def network_cubes():
    """The hexapod at dt 0.01 (the default), 0.005 and 0.0025, same ICs (seed 1)."""
    return tuple(legjax.run_sweep(network_cfg(dt=dt)) for dt in (0.01, 0.005, 0.0025))


def test_network_cube_against_itself_is_zero_everywhere(network_cubes):
    a = network_cubes[0]
    d = compare.distances(a, a)
    assert d["w1"].dims == compare.NETWORK_SLICE_DIMS == ("alpha", "vbar", "leg")
    assert d.sizes == {"alpha": 1, "vbar": 2, "leg": 5}
    assert list(d["leg"].values) == list(a["leg"].values)
    # every slice has mass (10 ICs binned per leg) and is at distance 0 from itself
    assert np.all(d["w1"].values == 0.0)
    assert np.all(d["l1"].values == 0.0) and np.all(d["band_shift"].values == 0.0)
    assert np.allclose(d["overlap"].values, 1.0, rtol=0, atol=1e-14)
    assert d.attrs["reference_leg"] == "L3" and d.attrs["network"] == "hexapod"


def _w1_by_median(p, q, bw):
    """Circular W1 on the n-bin circle from its closed form min_c sum |F - G - c| bw, the
    minimum at the median c of F - G (plain numpy, not ``compare``)."""
    diff = np.cumsum(p - q) * bw
    return float(np.sum(np.abs(diff - np.median(diff))) * bw)


def _per_run_change(x, y):
    """|phase(x) - phase(y)| per run (alpha, vbar, ic, leg), on the circle."""
    return np.abs(reduce.circ_distance(x["phase"].values, y["phase"].values))


def test_network_dt_halved_is_close_with_the_right_dims(network_cubes, tmp_path):
    """dt = 0.01 against 0.005 on the hexapod: bounds derived from dt, not a loose 0.5.
    Per run, Euler's onset times are off the continuous ones by less than the per-cycle period
    error (2 + vbar + 1/vbar) dt (tests/engine/test_simulate.py), so the phase moves by at
    most (1 + 1/2) (2 + vbar + 1/vbar) dt / T1 between dt and dt / 2. Pairing the runs by
    initial state is a transport plan, and binning moves a run by less than one bin, so per
    slice W1 <= mean per-run change + bw + (n bw - 1) (the n-bin circle's overhang). Halving
    dt again (0.0025) must shrink the per-run change (O(dt): at most 3/4 of it) and not raise
    any slice's W1. Catches a dt-dependent bug (e.g. a step count or increment off by a
    factor), which moves phases by many steps."""
    a, b, c = network_cubes
    d = compare.distances(a, b)
    assert d["w1"].dims == ("alpha", "vbar", "leg")
    np.testing.assert_array_equal(d["vbar"].values, [0.5, 0.8])
    assert [str(v) for v in d["leg"].values] == ["L1", "L2", "R1", "R2", "R3"]
    w1 = d["w1"].values
    vbar = a["vbar"].values[None, :, None, None]
    t1 = 2 + 2 / vbar
    change = _per_run_change(a, b)
    assert np.all(change <= 1.5 * (2 + vbar + 1 / vbar) * 0.01 / t1)
    n_bins = a.sizes["phi"]
    bound = change.mean(axis=2) + BIN + (n_bins * BIN - 1)
    assert np.all(np.isfinite(w1)) and np.all((w1 >= 0) & (w1 <= bound + 1e-12)), (w1, bound)
    finer = _per_run_change(b, c)
    assert finer.mean() <= 0.75 * change.mean(), (finer.mean(), change.mean())
    assert np.all(compare.distances(b, c)["w1"].values <= w1 + 1e-12)
    # every slice is W1 of its two densities (the closed form, computed here)
    for i in np.ndindex(w1.shape):
        sl = dict(zip(("alpha", "vbar", "leg"), i, strict=True))
        want = _w1_by_median(a["density"].isel(sl).values, b["density"].isel(sl).values, BIN)
        assert abs(w1[i] - want) < 1e-12, (i, w1[i], want)
    lines = compare.table(d).splitlines()
    assert lines[2].split() == ["leg", "alpha", "vbar", "w1", "l1", "overlap", "band_shift"]
    rows = lines[3:-1]  # 5 legs x 1 alpha x 2 vbar, leg in the cube's order
    assert [r.split()[:3] for r in rows] == [
        [leg, "1", v] for leg in ("L1", "L2", "R1", "R2", "R3") for v in ("0.5", "0.8")
    ]
    assert lines[-1].startswith("w1 over 10 of 10 slices: max ") and "(leg=" in lines[-1]
    png = plot_side_by_side(a, b, tmp_path / "net.png")
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    png = plot_side_by_side(a, b, tmp_path / "r3.png", alpha=1.0, leg="R3")
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    for kw, needle in [({"leg": "L3"}, "leg 'L3' is not common"),
                       ({"start": "retraction"}, "network cubes have no start")]:  # fmt: skip
        with pytest.raises(legjax.cube.io.CubeError, match=needle):
            plot_side_by_side(a, b, tmp_path / "x.png", **kw)


def test_pair_cube_against_network_cube_is_a_cube_error(network_cubes, cubes, tmp_path):
    net = network_cubes[0]
    pair = legjax.open_cube(cubes[0])
    for x, y in ((pair, net), (net, pair)):
        with pytest.raises(
            legjax.cube.io.CubeError, match="cannot compare a pair cube with a network"
        ):
            compare.distances(x, y)
    with pytest.raises(legjax.cube.io.CubeError, match="pair cubes have no leg"):
        plot_side_by_side(pair, pair, tmp_path / "x.png", leg="L2")


def test_cli_compare_network_cubes_and_bad_input(network_cubes, tmp_path, capsys):
    a = legjax.write_cube(network_cubes[0], tmp_path / "a.nc")
    b = legjax.write_cube(network_cubes[1], tmp_path / "b.nc")
    png = tmp_path / "ab.png"
    assert cli.main(["compare", str(a), str(b), "-o", str(png)]) == 0
    out = capsys.readouterr().out.splitlines()
    assert out[2].split()[0] == "leg" and len(out) == 3 + 10 + 2
    assert out[-1] == f"wrote {png}" and png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    pair = legjax.write_cube(synthetic([0.5], [[[[0.1]]]]), tmp_path / "pair.nc")
    for args, needle in [
        ([str(a), str(pair)], "cannot compare a pair cube with a network cube"),
        ([str(a), str(b), "-o", str(png), "--start", "retraction"], "have no start"),
    ]:
        assert cli.main(["compare", *args]) == 2, args
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and needle in err[0], err
