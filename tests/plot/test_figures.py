"""Fig. 3 from the theory: panel data against the paper's closed forms and the theory's own
maps, and the ``legjax figure`` verb (PNG written; bad input -> one line, exit 2)."""

import numpy as np
import pytest

from legjax import cli, theory
from legjax.cube.reduce import bin_edges
from legjax.plot import figures

PNG = b"\x89PNG\r\n\x1a\n"
VB, A1 = 0.9, -0.5  # the paper's sect. 3 example


def _run(argv) -> int:
    """``cli.main`` exit status, whether it returns or argparse exits."""
    try:
        return cli.main(argv)
    except SystemExit as e:
        return e.code


@pytest.fixture(scope="module")
def m1():
    return figures.fig3_data(1, VB, A1, "retraction")


def test_trajectory_starts_are_the_breakpoints_of_sigma(m1):
    bp = theory.first_return(1, VB, A1, "retraction").breakpoints
    np.testing.assert_array_equal(figures.trajectory_starts(1, VB, A1, "retraction"), bp)
    np.testing.assert_array_equal(m1.x0, bp)
    # eq. 8: ends of the five pieces of Sigma_r at (vbar, alpha_1) = (0.9, -0.5)
    paper = [-1, A1 * VB + A1 + 1, 2 * VB + A1 - 1, 2 * VB - 2 / VB + 1, 2 * VB - 1, 1]
    np.testing.assert_allclose(m1.x0, paper, atol=1e-12)
    np.testing.assert_array_equal(m1.piece, [0, 1, 2, 3, 4, 4])  # IAEP: the last piece


def test_panel_a_trajectories_return_to_sigma(m1):
    """Each trajectory starts at its x0 and is at Sigma(x0) after one cycle of L1."""
    T1 = float(m1.geometry.T1)
    x1, _ = m1.sigma(m1.x0)
    for x0, tr, want in zip(m1.x0, m1.trajectories, x1, strict=True):
        assert tr["t"][0] == 0 and tr["x"][0] == x0
        at_t1 = tr["x"][np.flatnonzero(np.isclose(tr["t"], T1))]
        np.testing.assert_allclose(at_t1, want, atol=1e-9)
        assert np.isclose(tr["t"][-1], 2 * T1)
    # PEP_2 of M1 (eq. 7): IPEP + alpha_1 while L1 protracts, IPEP otherwise, with its jumps
    tr = m1.trajectories[0]
    assert set(np.round(tr["pep"], 12)) == {-1.0 + A1, -1.0}
    assert np.any(np.diff(tr["pep_t"]) == 0)  # vertical jumps are in the polyline


def test_panels_b_c_pieces_and_colors(m1):
    xy, prot, conv = figures.map_segments(m1.sigma)
    assert xy.shape == (5, 2, 2) and conv.all()
    np.testing.assert_array_equal(prot, [False, True, True, False, False])  # eq. 8 colors
    for seg, p in zip(xy, m1.sigma.pieces, strict=True):
        np.testing.assert_allclose(seg[:, 1], p.slope * seg[:, 0] + p.intercept)
    np.testing.assert_allclose(xy[:, 0, 0], m1.x0[:-1])
    np.testing.assert_allclose(xy[:, 1, 0], m1.x0[1:])
    xs, prot_s, conv_s = figures.map_segments(m1.sigma_star)
    assert len(xs) == 9 and conv_s.all()  # "a total of nine pieces for Sigma_r^*" (sect. 3)


def test_panel_d_curve_breaks_at_jumps():
    asym = theory.asymptotic(3, 0.5, 0.6, "retraction")  # phi* jumps at x = -0.4 here
    x, phi = figures.phi_star_curve(asym, n=801)
    ok = ~np.isnan(x)
    np.testing.assert_allclose(phi[ok], asym.phi_star(x[ok]))
    assert np.all(np.isin(asym.breakpoints, x[ok]))
    finite = ~np.isnan(phi[:-1]) & ~np.isnan(phi[1:])
    assert np.max(np.abs(np.diff(phi))[finite]) < 0.01  # no line drawn across a jump
    assert np.isnan(x).sum() >= 1


def test_panel_e_is_the_binned_density(m1):
    np.testing.assert_array_equal(m1.edges, bin_edges(0.0075))
    np.testing.assert_allclose(m1.hist, theory.density(1, VB, A1, "retraction").binned(0.0075))
    np.testing.assert_allclose(m1.hist.sum() * 0.0075, 1.0)
    # eq. 11: 2/v + 3v + 5 on (-alpha_1, 1/(v+1)) = (0.5, 0.526)
    centre = np.searchsorted(m1.edges, 0.513) - 1
    np.testing.assert_allclose(m1.hist[centre], 2 / VB + 3 * VB + 5, rtol=1e-9)


def _sampled_density(args, edges):
    """p(phi*) by sampling panel D's phi* at uniform x: what E should be the density of."""
    asym = theory.asymptotic(*args)
    x = np.linspace(-1, 1, 100_001)
    phi = asym.phi_star(0.5 * (x[1:] + x[:-1]))
    h, _ = np.histogram(phi[~np.isnan(phi)], edges)
    return h / (h.sum() * (edges[1] - edges[0]))


@pytest.mark.parametrize(
    "args",
    [
        (1, VB, A1, "retraction"),
        (1, VB, A1, "protraction"),  # phi* reaches 1 at x = IPEP: must not wrap the piece
        (2, 0.6, 0.25, "protraction"),
        (3, 0.5, 0.6, "retraction"),  # an atom of mass 0.8
    ],
)
def test_panel_e_is_the_density_of_panel_d(args):
    d = figures.fig3_data(*args)
    w1 = np.abs(np.cumsum(d.hist - _sampled_density(args, d.edges))).sum() * 0.0075**2
    assert w1 < 1e-3


@pytest.mark.parametrize(
    "argv",
    [
        ["--vbar", "0.9", "--alpha", "-0.5", "--mechanism", "1"],
        ["--vbar", "0.6", "--alpha", "0.25", "--mechanism", "2", "--start", "protraction"],
        ["--vbar", "0.9", "--alpha", "-0.5,0.25", "--mechanism", "1,2"],
    ],
    ids=["M1", "M2-protraction", "M1+M2"],
)
def test_cli_writes_png(argv, tmp_path, capsys):
    out = tmp_path / "sub" / "fig.png"
    assert _run(["figure", "fig3", *argv, "-o", str(out)]) == 0
    data = out.read_bytes()
    assert data.startswith(PNG) and len(data) > 20_000
    assert capsys.readouterr().out.strip() == f"wrote {out}"


@pytest.mark.parametrize(
    "argv, says",
    [
        (["fig3", "--vbar", "0"], "vbar must be > 0"),
        (["fig3", "--vbar", "-0.5"], "vbar must be > 0"),
        (["fig3", "--vbar", "nan"], "vbar must be a finite number"),
        (["fig3", "--mechanism", "1,2", "--alpha", "-0.5"], "needs 2 alpha values"),
        (["fig3", "--mechanism", "4"], "mechanism must be 1, 2, 3"),
        (["fig3", "--mechanism", "one"], "--mechanism"),
        (["fig3", "--alpha", "-0.5,x", "--mechanism", "1,2"], "--alpha"),
        (["fig3", "--start", "sideways"], "--start"),
        (["fig9"], "invalid choice: 'fig9'"),
        ([], "required"),
    ],
)
def test_cli_bad_input_one_line_exit_2(argv, says, tmp_path, capsys):
    out = tmp_path / "fig.png"
    extra = ["-o", str(out)] if argv and argv[0] == "fig3" else []
    assert _run(["figure", *argv, *extra]) == cli.EXIT_BAD_INPUT
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("legjax: error: ") and says in err
    assert "Traceback" not in err and not out.exists()


def test_fig3_returns_a_figure_without_out():
    fig = figures.fig3(1, VB, A1)
    try:
        assert len(fig.axes) == 6  # A, B, C, D, E and E's density strip
    finally:
        import matplotlib.pyplot as plt

        plt.close(fig)
