"""Simulated asymptotic phases against the paper's closed forms (within their domains)."""

import numpy as np
import pytest
from conftest import BIN, circ_allclose

import legjax
from legjax import config
from legjax.cube import reduce
from legjax.theory import paper


def phi_r_eq10(x, v, a):
    """Eq. 10 (``legjax.theory.paper``), held against ``legjax.theory`` in
    tests/theory/test_returnmap.py."""
    return paper.eq10_phi_r_star(x, v, a)


def test_eq10_is_continuous_and_spans_eq11_support():
    """Sanity of the transcription: eq. 10 is continuous and its range is eq. 11's support."""
    v, a = 0.9, -0.5
    x = np.linspace(-1, 1, 200001)
    phi = phi_r_eq10(x, v, a)
    assert np.max(np.abs(np.diff(phi))) < 1e-4
    assert np.isclose(phi.min(), v / (v + 1)) and np.isclose(phi.max(), v * (2 - a) / (2 * v + 2))


@pytest.mark.parametrize("dtype", ["float64", "float32"])
def test_m1_phases_follow_eq10_per_initial_condition(dtype):
    """(vbar, alpha1) = (0.9, -0.5), Fig. 4 protocol: every retraction IC's asymptotic phase is
    within two bins of eq. 10 and inside eq. 11's support widened by one bin (Euler bias)."""
    v, a = 0.9, -0.5
    cfg = config.from_dict(
        {
            "network": {"mechanism": 1},
            "sweep": {"vbar": [v], "alpha": [a], "ic": {"num": 200, "start": ["retraction"]}},
            "integrate": {"dtype": dtype},
        }
    )
    ds = legjax.run_sweep(cfg)
    phase = ds["phase"].sel(start="retraction", alpha=a, vbar=v).values
    assert np.all(ds["status"].values == 0)
    assert circ_allclose(phase, phi_r_eq10(ds["x0"].values, v, a), atol=2 * BIN)
    lo, hi = v / (v + 1) - BIN, v * (2 - a) / (2 * v + 2) + BIN
    assert np.all((phase >= lo) & (phase <= hi))
    # The density is supported on eq. 11's support too.
    dens = ds["density"].sel(start="retraction", alpha=a, vbar=v)
    phi = ds["phi"].values
    assert np.all(dens.values[(phi < lo - BIN) | (phi > hi + BIN)] == 0)


def test_m1_protraction_starts_are_the_identity_map():
    """Sigma_p is the identity for M1: a protraction start at x keeps its phase, the corrected
    phi_p* = 1 - vbar (x + 1)/(2 vbar + 2) (docs/theory.md, misprint 2; printed (x + 1)/(2 vbar
    + 2)), since the leg never meets the shifted PEP; Euler moves it by a few steps at most."""
    v = 0.6
    cfg = config.from_dict(
        {
            "network": {"mechanism": 1},
            "sweep": {"vbar": [v], "alpha": [-0.6], "ic": {"num": 41, "start": ["protraction"]}},
        }
    )
    ds = legjax.run_sweep(cfg)
    x = ds["x0"].values
    # Onset of L2 at (IAEP - x)/v_p + D/|v_r| after L1's; as a fraction of T = 2 + 2/v.
    expected = np.mod(((1 - x) + 2 / v) / (2 + 2 / v), 1.0)
    phase = ds["phase"].values.ravel()
    inner = (x > -0.95) & (x < 0.95)  # away from the wrap-around at phase 0
    assert circ_allclose(phase[inner], expected[inner], atol=4 * BIN)


def test_m1_deviation_from_eq10_shrinks_with_dt():
    """The Euler bias against eq. 10 is a discretisation error: dt / 10 cuts it at least 4x
    (measured: max |phi - eq. 10| = 0.0068 at dt = 0.01, 0.00068 at dt = 0.001)."""
    v, a = 0.9, -0.5
    worst = {}
    for dt, steps in ((0.01, (5000, 10000)), (0.001, (50000, 100000))):
        cfg = config.from_dict(
            {
                "network": {"mechanism": 1},
                "sweep": {"vbar": [v], "alpha": [a], "ic": {"num": 101, "start": ["retraction"]}},
                "integrate": {"dt": dt, "transient": steps[0] * dt, "window": steps[1] * dt},
            }
        )
        ds = legjax.run_sweep(cfg)
        d = reduce.circ_distance(ds["phase"].values.ravel(), phi_r_eq10(ds["x0"].values, v, a))
        worst[dt] = np.abs(d).max()
    assert worst[0.01] > 0
    assert worst[0.001] <= 0.25 * worst[0.01]


def test_paper_module_cites_existing_tests():
    """Every ``tests/file.py::test_name`` that ``legjax.theory.paper`` cites is a test function
    in that file (a renamed or deleted test breaks this, not silently the docstring), and each
    function the docstring lists as corrected by default has an ``as_printed`` switch."""
    import ast
    import inspect
    import re
    from pathlib import Path

    root = Path(__file__).resolve().parents[2]
    text = inspect.getsource(paper)
    cited = set(re.findall(r"tests/((?:\w+/)?test_\w+\.py)::(test_\w+)", text))
    assert len(cited) >= 7
    for file, name in cited:
        tree = ast.parse((root / "tests" / file).read_text())
        assert name in {n.name for n in tree.body if isinstance(n, ast.FunctionDef)}, name
    for fn in (paper.eq9_sigma_r_star, paper.phi_p_star, paper.discussion_phase):
        assert "as_printed" in inspect.signature(fn).parameters, fn.__name__
