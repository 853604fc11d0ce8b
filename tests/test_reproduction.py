"""Claims of the paper that no other test file checks, one test per row of
``docs/reproduction.md`` that cites this file. Each test holds legjax against the paper's
closed forms, the paper's own definitions (eqs. 1-6), or exact rational arithmetic; none
compares against a number legjax produced earlier."""

import math
from fractions import Fraction as F

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import affine_count, compose, drift_free_speeds, first_return_tables

import legjax
from legjax import config, theory
from legjax.cube import compare
from legjax.engine import exact, model
from legjax.theory import m3dyn, paper
from legjax.theory.cube import run_theory

G = (math.sqrt(5) - 1) / 2  # the golden section (sqrt5 - 1)/2
CONFIGS = __import__("pathlib").Path(__file__).resolve().parents[1] / "configs"


def _pieces(mech, v, a, start="retraction"):
    return len(theory.asymptotic(mech, v, a, start).pieces)


def _form(mech, v, a, **geom):
    """The sequences of intersections and colours of Sigma_r and Sigma_p: the paper's
    criterion for 'qualitatively different forms' of the first return maps."""
    maps = [theory.first_return(mech, v, a, s, **geom) for s in theory.STARTS]
    return tuple(tuple((p.sequence, p.protracting) for p in m.pieces) for m in maps)


# ---- eqs. 6, 7, 12, 13: the sender's path and PEP_2(t), from eqs. 1-4 -------------------------


def _sender_path(vbar, dt, t_end):
    """Eq. 1 for the uncoupled sender from (IPEP, v_p) (v_p = 1, IAEP = 1, IPEP = -1), by plain
    Euler in Python: the independent check of the paper's closed form eq. 6."""
    n = int(round(t_end / dt))
    x, prot = np.empty(n), np.empty(n, bool)
    xi, pi = -1.0, True
    for k in range(n):
        if pi and xi >= 1.0:
            pi = False
        elif not pi and xi <= -1.0:
            pi = True
        x[k], prot[k] = xi, pi
        xi += dt if pi else -vbar * dt
    return np.arange(n) * dt, x, prot


@pytest.mark.usefixtures("x64")  # calls the engine's jax building blocks directly
def test_eqs_6_7_12_13_sender_path_and_pep_schedules():
    """Eq. 6 holds with IAEP (not the printed IPEP) as the start of the retraction branch; eq. 7
    holds; eq. 12's M2 window lasts IAEP c/|v_r| (printed IAEP (1-c)/|v_r|); eq. 13's M3 is on
    for t mod T1 >= D/|v_p| (printed D/|v_r|). The mechanisms are legjax's eqs. 2-4
    (``model.mechanism_output``) evaluated on the Euler path of eq. 1."""
    v, dt, D, c = 0.5, 1e-4, 2.0, 0.1
    T1, Tp, ur = D + D / v, D, v
    t, x, prot = _sender_path(v, dt, 2 * T1)
    tm = np.mod(t, T1)
    ret = tm > Tp
    eq6 = np.where(~ret, -1 + tm, 1 - ur * (tm - Tp))  # corrected: IAEP + v_r (t - D/|v_p|)
    printed = np.where(~ret, -1 + tm, -1 - ur * np.mod(t - Tp, T1))
    # Euler's period error is below (2 + v + 1/v) dt per cycle (docs/numerics.md)
    assert np.max(np.abs(x - eq6)) < 2 * (2 + v + 1 / v) * dt
    assert np.mean(prot != ~ret) < 1e-3
    # the printed branch is not the path: it is D away from the Euler path of eq. 1 at the
    # end of each retraction (it reaches IPEP - D, where the path is back at IPEP)
    assert np.max(np.abs(x - printed)[ret]) > 0.9 * D
    st = model.LegState(jnp.asarray(x)[None], jnp.asarray(prot)[None])
    p = model.StepParams(jnp.float64(dt), jnp.float64(-v * dt), jnp.zeros((3, 1, 1)), c=c)
    m1, m2, m3 = (np.asarray(model.mechanism_output(k, st, p, 0)) for k in range(3))
    # eq. 7: PEP_2 = IPEP + alpha_1 exactly while t mod T1 <= D/|v_p|
    assert np.mean((m1 == 1) != (tm <= Tp)) < 1e-3
    # eq. 12: the window's length, per cycle
    for k in range(2):
        on = t[(m2 == 1) & (t >= k * T1) & (t < (k + 1) * T1)]
        assert abs(on[0] - (k * T1 + Tp)) < 2 * (2 + v + 1 / v) * dt
        assert abs(on[-1] - on[0] - c / ur) < 2 * dt  # IAEP c / |v_r| = 0.2
        assert abs(on[-1] - on[0] - (1 - c) / ur) > 1.5  # printed: IAEP (1 - c)/|v_r| = 1.8
    # eq. 13: M3 = (IAEP - x)/D from D/|v_p| on; the printed D/|v_r| = 4 != 2 switches late
    on3 = m3 > 0
    assert np.mean(on3 != (tm > Tp)) < 1e-3
    assert np.mean(on3 != (tm >= D / ur)) > 0.2
    assert np.max(np.abs(m3[on3] - (1 - x[on3]) / D)) < 1e-12
    # the engines' PEP schedule (``theory.geometry(...).segments()``) uses the corrected forms
    s2 = theory.geometry(2, v, 0.25).segments()
    assert [float(s.te - s.ts) for s in s2] == pytest.approx([Tp, c / ur, T1 - Tp - c / ur])
    assert [(s.line, s.jump) for s in s2] == [("s1", None), ("s3", "s2"), ("s5", "s4")]
    s3 = theory.geometry(3, v, 0.5).segments()
    assert float(s3[0].te) == pytest.approx(Tp) and s3[-1].slope > 0


@pytest.mark.usefixtures("x64")  # calls the engine's jax building blocks directly
def test_sect3_equivalence_classes_partition_ipep_to_iaep():
    """Sect. 3 prints 'initial positions IAEP <= x <= IPEP'; the five classes partition
    [IPEP, IAEP] (also with a shifted geometry). Checked against the exact event engine (an
    independent implementation of one cycle, ``exact.one_cycle``): at 4000 starts spread over
    [IPEP, IAEP], both ends included, Sigma_r's pieces give the engine's image and color, and
    the engine's images fall into exactly five affine runs of the sampled starts (a brute-force
    count: neighbouring starts on one run share slope, intercept and color). Catches a piece
    missing, overlapping or ending short of an end of the interval."""
    cyc = jax.jit(jax.vmap(exact.one_cycle, in_axes=(0, 0, None)))
    for geom, (lo, hi) in (({}, (-1, 1)), ({"iaep": 2.0, "ipep": -1.0}, (-1, 2))):
        m = theory.first_return(1, 0.9, -0.5, "retraction", **geom)
        x = np.concatenate([[lo], lo + (hi - lo) * (np.arange(4000) + 0.5) / 4000, [hi]])
        c = cyc(x, np.zeros(x.shape, bool), exact.params(0.9, [-0.5, 0.0, 0.0], **geom))
        y, col = np.asarray(c.x), np.asarray(c.prot)
        x1, c1 = m(x)
        # (x = IAEP returns to IAEP exactly at T1, the instant L2 switches to retraction: a tie
        # of the colors, decided either way; its position is compared)
        assert np.max(np.abs(x1 - y)) < 1e-12 and np.array_equal(c1[:-1], col[:-1])
        slope = np.diff(y) / np.diff(x)
        cut = ((np.abs(np.diff(slope)) > 1e-6) | (np.abs(np.diff(y[:-1] - slope * x[:-1])) > 1e-6)
               | (col[1:-1] != col[:-2]) | (col[1:-1] != col[2:]))  # fmt: skip
        runs = np.diff(np.concatenate([[-1], np.flatnonzero(cut), [len(slope) - 1]]))
        assert np.sum(runs >= 3) == 5 == len(m.pieces)  # (runs of 1-2 straddle a breakpoint)


# ---- parameter-chart formulas not covered elsewhere ----------------------------------------


@pytest.mark.parametrize("v", [F(3, 10), F(1, 2)])
@pytest.mark.parametrize("n", [2, 3, 4])
def test_m1_region_i_thin_boundaries(v, n):
    """Region I: Sigma_r* has 2n pieces below -D v/((n-1) v + n) and 2n + 1 above (exact)."""
    b, eps = paper.m1_thin_boundaries(v, n, 2)["I: -D vbar/((n-1) vbar + n)"], F(1, 10**6)
    assert b > -2 * v  # inside region I
    assert (_pieces(1, v, b - eps), _pieces(1, v, b + eps)) == (2 * n, 2 * n + 1)


@pytest.mark.parametrize("v,n", [(F(9, 10), 2), (F(9, 10), 3), (F(4, 5), 2)])
def test_m1_region_ii_thin_boundaries_and_the_sign_misprint(v, n):
    """Region II: Sigma_r* has 4n-2 | 4n-1 | 4n | 4n+1 pieces across the three thin gray
    boundaries, in exact rationals, once the first is read with a plus sign:
    +D(1 - v - v^2)/((n-1)(v^2+v)). The printed -D(...) is positive for v > (sqrt5-1)/2, i.e.
    outside the M1 chart (alpha1 <= 0) everywhere in region II."""
    eps = F(1, 10**6)
    bs = paper.m1_thin_boundaries(v, n, 2)
    printed = bs["II: -D(1-vbar-vbar^2)/((n-1)(vbar^2+vbar))"]
    corrected = -printed
    assert printed > 0 and paper.eq8_domain(float(v), float(corrected))
    seq = [corrected, -2 * v / ((n - 1) * v + n), bs["II: -D/(n(vbar+1))"]]
    assert seq == sorted(seq)  # they lie in this order, bottom to top
    for k, b in enumerate(seq):
        assert (_pieces(1, v, b - eps), _pieces(1, v, b + eps)) == (4 * n - 2 + k, 4 * n - 1 + k)


def _max_l(mech, v, a):
    return max(p.l for s in theory.STARTS for p in theory.asymptotic(mech, v, a, s).pieces
               if p.status == "finite")  # fmt: skip


@pytest.mark.parametrize("v", [F(3, 10), F(1, 2), F(4, 5)])
@pytest.mark.parametrize("n", [1, 2, 3])
def test_m2_thin_boundaries(v, n):
    """The pieces of Sigma_r* change across IAEP c/(n(v+1)), from 2n + 4 below to 2n + 3
    above (printed 2n + 2 and 2n + 1), n + 1 being the iterations to Sigma* on both sides
    (exact rationals). The expected counts are not read off ``theory.asymptotic``: they are
    counted by brute force, composing Sigma_r and Sigma_p naively in ``Fraction`` (conftest
    ``compose``) m + 2, m + 3 and m + 4 times (Sigma* = Sigma^m after m iterations, so all
    three must agree) and counting maximal affine pieces. The paper's '2n + 1 or 2n + 2'
    holds with its own n, which is m - 1: the offset of its iteration boundaries
    (docs/theory.md, corrections 5 and 11)."""
    b, eps = paper.m2_thin_boundary(v, n, iaep=1, c=F(1, 10)), F(1, 10**7)
    m = _max_l(2, v, b - eps)
    assert m == _max_l(2, v, b + eps) == n + 1
    assert paper.m2_iteration_boundary(v, n, iaep=1, c=F(1, 10)) < b  # printed n-th below
    brute = []
    for a in (b - eps, b + eps):
        first = first_return_tables(2, v, a)
        counts = {affine_count(compose(first, False, k)) for k in (m + 2, m + 3, m + 4)}
        assert len(counts) == 1, counts  # Sigma^k has stopped changing
        brute.append(counts.pop())
    assert brute == [2 * n + 4, 2 * n + 3] != [2 * n + 2, 2 * n + 1]
    assert (_pieces(2, v, b - eps), _pieces(2, v, b + eps)) == tuple(brute)


def test_m1_triple_point_moves_with_the_geometry():
    """The three M1 boundaries meet at vbar = (sqrt5-1)/2 for any IAEP, IPEP, but at
    alpha1 = -D (sqrt5-1)/2, which is the printed 1 - sqrt5 only for D = 2. With D = 3
    (IAEP = 2, IPEP = -1) the form of Sigma_r changes across each boundary, at least three
    forms meet about (g, -3g) and only one about the printed (g, 1 - sqrt5)."""
    geom, D, e = dict(iaep=2.0, ipep=-1.0), 3.0, 2e-3
    for v in (0.75, 0.9):
        for b in paper.m1_region_boundaries(v, D).values():
            assert _form(1, v, b - 1e-5, **geom) != _form(1, v, b + 1e-5, **geom)

    def around(a, **g):  # forms on a circle of radius e about (G, a)
        t = np.linspace(0, 2 * np.pi, 24, endpoint=False)
        return {_form(1, G + e * np.cos(u), a + e * np.sin(u), **g) for u in t}

    assert len(around(-D * G, **geom)) >= 3
    assert len(around(1 - math.sqrt(5), **geom)) == 1
    assert len(around(1 - math.sqrt(5))) >= 3  # D = 2: the printed point


def test_m2_shadowing_trailing_edge_never_hit_and_maps_jump():
    """Sect. 4 / Fig. 1B: no trajectory bounces off M2's trailing edge (the PEP's downward
    jump, s4), and shadowing makes the return maps discontinuous."""
    hit = set()
    for v in np.linspace(0.1, 1.0, 10):
        for a in np.linspace(0.02, 1.8, 12):
            for s in theory.STARTS:
                for p in theory.first_return(2, v, a, s).pieces:
                    hit.update(p.sequence[0])
    assert {"s0", "s1", "s2", "s3", "s5"} <= hit and "s4" not in hit
    m = theory.first_return(2, 0.6, 0.25, "retraction")
    x = m.breakpoints[1:-1]
    left, right = m.slopes[:-1] * x + m.intercepts[:-1], m.slopes[1:] * x + m.intercepts[1:]
    assert np.max(np.abs(left - right)) > 0.1


def test_m3_limit_maps_multiple_stepping_and_the_two_cycle_sample():
    """Sect. 5: in region I Sigma* exists only in the limit and some starts step twice in a
    cycle (transient multiple stepping); Fig. 6A's two-cycle sample exists in region III."""
    assert {p.status for p in theory.asymptotic(3, 0.9, 0.5, "protraction").pieces} == {"limit"}
    assert m3dyn.region(0.3, 0.4) == "I"
    assert max(p.onsets for p in theory.first_return(3, 0.3, 0.4, "retraction").pieces) >= 2
    v, a = 0.3, 1.2  # legjax.reproduce.TWO_CYCLE, the sample drawn as fig6_two_cycle.png
    assert m3dyn.region(v, a) in ("II", "III")
    for s in theory.STARTS:
        assert m3dyn.periodic_orbit(v, a, start=s) == 2


# ---- Figs. 4-6 B/C -----------------------------------------------------------------------------


def test_bands_narrow_as_alpha_goes_to_zero():
    """Sect. 3 (M1) and sect. 4 (M2): the bright band next to vbar/(vbar+1) narrows as the
    coupling goes to 0, with width |alpha| vbar/(2 vbar + 2) (eq. 11's support for M1: above
    vbar/(vbar+1); for M2 below it), while the steps to reach it grow."""
    v = 0.6
    top = v / (v + 1)
    for mech, alphas in ((1, (-0.3, -0.1, -0.03)), (2, (0.1, 0.05, 0.02))):
        widths, steps = [], []
        for a in alphas:
            d = theory.density(mech, v, a, "retraction")
            c = d.continuous
            if mech == 1:  # pieces starting at the band's lower edge, up to the band's top
                band = c[(np.abs(c[:, 0] - top) < 1e-9) & (c[:, 1] < 1 / (v + 1) - 1e-9)]
                widths.append(band[:, 1].max() - top)
            else:
                band = c[(np.abs(c[:, 1] - top) < 1e-9) & (c[:, 0] > 1e-9)]
                widths.append(top - band[:, 0].min())
            steps.append(max(p.l for p in theory.asymptotic(mech, v, a, "retraction").pieces))
        want = [abs(a) * v / (2 * v + 2) for a in alphas]
        assert np.allclose(widths, want, atol=1e-6), (mech, widths, want)
        assert steps == sorted(steps) and steps[-1] > steps[0]


@pytest.mark.parametrize("v", [0.4, 0.7, 0.9])
def test_fig6_panel_b_is_protraction_and_c_retraction_for_alpha3(v):
    """Fig. 6 caption: the panels are M3 with alpha_3 = 0.5 (printed alpha_2); B = p(phi_p*):
    every protraction start ends at the half-stable edge (one atom, mass 1, at vbar/(vbar+1)),
    the 'single stable fixed point' look of B2; C = p(phi_r*) (printed p(phi_p*)): the same
    atom (the thin white curve) plus the neutral continuum's continuous part."""
    dp = theory.density(3, v, 0.5, "protraction")
    dr = theory.density(3, v, 0.5, "retraction")
    assert dp.atoms.shape == (1, 2) and dp.continuous[:, 2].sum() == pytest.approx(0, abs=1e-12)
    assert dp.atoms[0] == pytest.approx([v / (v + 1), 1.0], abs=1e-9)
    assert dr.atoms[0, 0] == pytest.approx(v / (v + 1), abs=1e-9)
    assert 0.05 < dr.continuous[:, 2].sum() < 0.95
    # M2 with alpha_2 = 0.5 (the caption as printed) has no atom in B at all
    assert theory.density(2, v, 0.5, "protraction").atoms.size == 0


def test_fig6_theory_blank_below_quarter():
    """Fig. 6 caption: B2 and C2 are blank for vbar < 0.25 (alpha3 = 0.5 > 2 vbar: regions II
    and III, no phi*); every start has phi* above."""
    for v in (0.1, 0.2, 0.24):
        assert m3dyn.region(v, 0.5) != "I"
        for s in theory.STARTS:
            assert theory.density(3, v, 0.5, s).undefined == pytest.approx(1.0)
    for v in (0.26, 0.5, 1.0):
        assert m3dyn.region(v, 0.5) == "I"
        for s in theory.STARTS:
            assert theory.density(3, v, 0.5, s).undefined == pytest.approx(0.0, abs=1e-12)


@pytest.mark.parametrize("name", ["fig4b", "fig4c", "fig5", "fig6"])
def test_paper_configs_euler_matches_theory_where_no_drift_is_predicted(name):
    """B1/C1 against B2/C2 with the shipped configs (paper protocol, dt = 0.01) on three speeds
    where the drift criterion rules drift out (``conftest.drift_free_speeds``, whole-step
    speeds among them) and 80 starts: circular W1 below one bin in every slice. Catches an
    Euler density that leaves the theory where the sender does not land on its thresholds."""
    base = config.load(CONFIGS / f"{name}.toml")
    speeds = drift_free_speeds(3, dt=base.dt, n_transient=base.n_transient,
                               n_window=base.n_window)  # fmt: skip
    cfg = config.load(CONFIGS / f"{name}.toml",
                      [f"sweep.vbar={speeds}", "sweep.ic.num=80"])  # fmt: skip
    d = compare.distances(run_theory(cfg), legjax.run_sweep(cfg))
    w = d["w1"].values
    assert np.all(np.isfinite(w)) and float(np.max(w)) < 0.0075, w


def test_euler_drift_at_a_knife_edge_shrinks_with_dt():
    """Euler artefact (docs/reproduction.md): M1, alpha1 = -0.6, Fig. 4B protocol. At vbar = 1
    L1's retraction is a whole number of steps at every dt and the Euler density is far from
    the theory's; at vbar = 0.98 it is not; both shrink with dt."""
    sets = ["sweep.vbar=[0.98, 1.0]", "sweep.ic.num=40"]
    th = run_theory(config.load(CONFIGS / "fig4b.toml", sets))
    w = {}
    for dt in (0.01, 0.005, 0.0025):
        eu = legjax.run_sweep(config.load(CONFIGS / "fig4b.toml", [*sets, f"integrate.dt={dt}"]))
        w[dt] = compare.distances(th, eu)["w1"].isel(start=0, alpha=0).values
    (off, on) = w[0.01]
    assert on > 0.05 and on > 10 * off
    assert w[0.0025][1] < 0.5 * w[0.01][1] and w[0.0025][0] < w[0.01][0]


# ---- the report itself ---------------------------------------------------------------------


def test_report_cites_only_existing_tests_and_covers_every_equation():
    """docs/reproduction.md: every ``tests/file.py::test_name`` it cites is a test function in
    that file (so a renamed or deleted test breaks this test, not silently the table), every
    table row has a verdict and a test, and eqs. 1-13 each have a row."""
    import ast
    import re

    root = CONFIGS.parent
    text = (root / "docs" / "reproduction.md").read_text()
    cited = set(re.findall(r"tests/((?:\w+/)?test_\w+\.py)::(test_\w+)", text))
    assert len(cited) > 40
    names = {}
    for file in {f for f, _ in cited}:
        tree = ast.parse((root / "tests" / file).read_text())
        names[file] = {n.name for n in tree.body if isinstance(n, ast.FunctionDef)}
    missing = sorted(f"{f}::{t}" for f, t in cited if t not in names[f])
    assert not missing, missing
    rows = [r for r in text.splitlines() if re.match(r"\| \d+ \|", r)]
    assert len(rows) >= 50
    for r in rows:
        cells = [c.strip() for c in re.split(r"(?<!\\)\|", r)[1:-1]]
        assert len(cells) == 7, r[:60]
        assert re.match(r"\**(reproduced|misprint|not reproduced)", cells[5]), r[:60]
        assert "tests/" in cells[6], r[:60]
    items = " ".join(re.split(r"(?<!\\)\|", r)[2] for r in rows)
    for k in range(1, 14):
        assert re.search(rf"Eqs?\. (\d+-)?{k}\b|Eqs\. {k}-", items) or (
            re.search(r"Eqs\. 2-4", items) and 2 <= k <= 4
        ), k
