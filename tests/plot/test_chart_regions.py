"""The chart's regions are the paper's (issue 15): ``legjax.plot.chart.paper_regions`` numbers
M1's five regions I-V, M2's and M3's three, as the text counts them."""

import numpy as np
import pytest

from legjax import theory
from legjax.plot.chart import DEFAULT_POINTS, paper_regions
from legjax.theory import m3dyn, paper


def _form(mech, v, a):
    """The form of (Sigma_r, Sigma_p): the colour sequence of their pieces (exact maps)."""
    return tuple(tuple(bool(p.protracting) for p in theory.first_return(mech, v, a, s).pieces)
                 for s in ("retraction", "protraction"))  # fmt: skip


def _samples(mech, lo, hi, n=80, seed=0):
    rng = np.random.default_rng(seed)
    return [(rng.uniform(0.05, 0.98), rng.uniform(lo, hi)) for _ in range(n)]


def test_m1_each_region_is_one_form_of_sigma_r():
    """Sect. 3: "five distinct regions, each corresponding to a qualitatively different form
    for Sigma_r". Oracle: the exact first-return maps at random points. Catches a misplaced or
    missing boundary (two forms in one region) and a region split in two (one form twice)."""
    forms: dict[int, set] = {}
    for v, a in _samples(1, -2.0, -0.01):
        forms.setdefault(int(paper_regions(1, v, a)[0]), set()).add(_form(1, v, a))
    assert sorted(forms) == [0, 1, 2, 3, 4]
    assert all(len(f) == 1 for f in forms.values()), forms
    assert len({next(iter(f)) for f in forms.values()}) == 5


def test_m1_region_ii_is_eq8s_domain():
    """Region II is where eq. 8 holds (the text: "the expression for region II was given in
    (8)"); oracle ``legjax.theory.paper.eq8_domain``. Catches a swapped numbering."""
    for v, a in _samples(1, -2.0, -0.01, n=200, seed=1):
        assert (paper_regions(1, v, a)[0] == 1) == paper.eq8_domain(v, a), (v, a)


def test_m2_regions_share_no_form():
    """Sect. 4: three regions of different forms of (Sigma_p, Sigma_r), below the multiple
    stepping zone. Oracle: the exact maps. Catches a boundary drawn in the wrong place."""
    forms: dict[int, set] = {}
    for v, a in _samples(2, 0.01, 1.85, seed=2):
        forms.setdefault(int(paper_regions(2, v, a)[0]), set()).add(_form(2, v, a))
    assert sorted(forms) == [0, 1, 2]
    seen = [f for fs in forms.values() for f in fs]
    assert len(seen) == len(set(seen))


def test_m3_regions_are_m3dyns():
    """Sect. 5: I below 2 vbar, II up to 4 vbar/(vbar^2+1), III above; oracle the independent
    ``legjax.theory.m3dyn.region``."""
    for v, a in _samples(3, 0.01, 2.4, n=200, seed=3):
        assert paper_regions(3, v, a)[1][int(paper_regions(3, v, a)[0])] == m3dyn.region(v, a)


@pytest.mark.parametrize("mech", [1, 2, 3])
def test_default_points_sample_each_region_in_order(mech):
    """Panel C shows one sample per region (Fig. 4A: "Sample Sigma_r* for each region"),
    in the order I, II, ...; catches a sample point placed in the wrong region."""
    got = [int(paper_regions(mech, v, a)[0]) for v, a in DEFAULT_POINTS[mech]]
    assert got == list(range(len(paper_regions(mech, 0.5, 0.1)[1])))
