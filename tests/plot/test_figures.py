"""Fig. 3 from the theory: panel data against the paper's closed forms and the theory's own
maps, and the ``legjax figure`` verb (PNG written; bad input -> one line, exit 2)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from legjax import cli, theory
from legjax.cube.reduce import bin_edges
from legjax.engine import exact
from legjax.plot import figures
from legjax.theory import paper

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
    """Panel B/C segments against eq. 8 (the paper's closed form, ``paper.eq8_sigma_r``), not
    against the pieces they are drawn from: at interior points of every segment the drawn
    line is eq. 8's image and the segment's color is eq. 8's."""
    xy, prot, conv = figures.map_segments(m1.sigma)
    assert xy.shape == (5, 2, 2) and conv.all()
    for seg, col in zip(xy, prot, strict=True):
        t = np.array([0.1, 0.5, 0.9])
        x = seg[0, 0] + t * (seg[1, 0] - seg[0, 0])
        want, wcol = paper.eq8_sigma_r(x, VB, A1)
        np.testing.assert_allclose(seg[0, 1] + t * (seg[1, 1] - seg[0, 1]), want, atol=1e-12)
        assert np.all(wcol == col)
    np.testing.assert_allclose(xy[:, 0, 0], m1.x0[:-1])
    np.testing.assert_allclose(xy[:, 1, 0], m1.x0[1:])
    xs, prot_s, conv_s = figures.map_segments(m1.sigma_star)
    assert len(xs) == 9 and conv_s.all()  # "a total of nine pieces for Sigma_r^*" (sect. 3)


def test_panel_d_curve_breaks_at_jumps(x64):
    """Panel D's curve is phi*(x), checked on the exact event engine (independent code: 300
    cycles of ``exact.one_cycle`` from each plotted x, then the next cycle's onset time / T1),
    at every plotted x more than 1e-3 from a breakpoint; and it breaks (NaN) at the jumps."""
    asym = theory.asymptotic(3, 0.5, 0.6, "retraction")  # phi* jumps at x = -0.4 here
    x, phi = figures.phi_star_curve(asym, n=801)
    ok = ~np.isnan(x)
    far = ok & ~np.isnan(phi)
    far[far] = np.min(np.abs(x[far][:, None] - asym.breakpoints[None]), axis=1) > 1e-3
    p = exact.params(0.5, [0.0, 0.0, 0.6])
    cyc = jax.vmap(exact.one_cycle, in_axes=(0, 0, None))

    @jax.jit
    def settle(x0):
        def body(c, _):
            k = cyc(*c, p)
            return (k.x, k.prot), None

        return cyc(*jax.lax.scan(body, (x0, jnp.zeros(x0.shape, bool)), None, length=300)[0], p)

    last = settle(jnp.asarray(x[far]))
    assert far.sum() > 700 and np.all(np.asarray(last.defined))
    np.testing.assert_allclose(phi[far], np.asarray(last.first) / (2 + 2 / 0.5), atol=1e-9)
    assert np.all(np.isin(asym.breakpoints, x[ok]))
    finite = ~np.isnan(phi[:-1]) & ~np.isnan(phi[1:])
    assert np.max(np.abs(np.diff(phi))[finite]) < 0.01  # no line drawn across a jump
    assert np.isnan(x).sum() >= 1


def test_panel_e_is_the_binned_density(m1):
    """Panel E against eq. 11 (``paper.eq11_density``, the closed form), not against the
    density it is binned from: each bin's height is eq. 11's mean over the bin (401 samples
    of the piecewise-constant density per bin, so within 1/400 of the largest jump where a
    bin straddles a piece edge, exact elsewhere); mass 1."""
    np.testing.assert_array_equal(m1.edges, bin_edges(0.0075))
    np.testing.assert_allclose(m1.hist.sum() * 0.0075, 1.0)
    e = m1.edges
    sub = e[:-1, None] + (e[1:] - e[:-1])[:, None] * (np.arange(401) + 0.5)[None] / 401
    dens = paper.eq11_density(np.mod(sub, 1.0), VB, A1)
    want = dens.mean(axis=1)
    flat = np.ptp(dens, axis=1) == 0  # bins inside one piece of eq. 11
    assert flat.sum() > 100 and (~flat).sum() >= 4
    np.testing.assert_allclose(m1.hist[flat], want[flat], rtol=1e-9, atol=1e-12)
    assert np.max(np.abs(m1.hist - want)) <= np.max(dens) / 400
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
