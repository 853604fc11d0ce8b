"""Shared test helpers: strict float64 JAX, tolerances in one place, small configs."""

import numpy as np
import pytest

import legjax  # noqa: F401  (enables x64 and the host devices before jax is used)
from legjax import config
from legjax.cube import reduce
from legjax.engine import simulate

BIN = 0.0075  # the paper's bin width


def circ_allclose(a, b, atol):
    """Phases equal modulo 1 within ``atol`` (NaNs must match)."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    same_nan = np.isnan(a) == np.isnan(b)
    d = np.abs(reduce.circ_distance(a, b))
    return bool(np.all(same_nan) and np.all(np.where(np.isnan(a), 0, d) <= atol))


def small_cfg(**sections):
    """A validated Config with small defaults, overridden per section."""
    base = {
        "sweep": {"vbar": [0.3, 0.6, 0.9], "alpha": [-0.6], "ic": {"num": 9}},
        "integrate": {"transient": 30.0, "window": 60.0},
    }
    for sec, vals in sections.items():
        base.setdefault(sec, {}).update(vals)
    return config.from_dict(base)


@pytest.fixture
def pair_runs():
    """(state, params, shape) of a small M1 grid."""
    return simulate.pair_grid(small_cfg())


def drift_free_speeds(k, *, dt=0.01, n_transient=5000, n_window=10000, dtypes=("float64",),
                      lo=0.4, hi=1.0, seed=13):  # fmt: skip
    """``k`` speeds in [lo, hi] at which criterion (D3) of ``legjax.cube.drift`` rules out Euler
    drift for any density: the sender's phase advance S (D2) stays below a quarter bin in every
    float type of ``dtypes``, so W1(p*, p*(. - S)) <= |S| < BIN / 4. Half are whole-step speeds
    (``D / (vbar v_p dt)`` a whole number, drawn at random), half uniform draws: the criterion,
    not avoiding whole steps, is what makes them safe. Sorted, deterministic for a seed. ``lo``
    stays clear of M3's region I/II boundary vbar = alpha3 / 2 = 0.25, where convergence is
    slow enough to leave a 50 s transient unsettled (docs/m3.md), which is not Euler drift."""
    from legjax.cube import drift

    rng = np.random.default_rng(seed)
    n_lo, n_hi = int(np.ceil(2 / (hi * dt))), int(np.floor(2 / (lo * dt)))
    whole = 2 / (dt * rng.permutation(np.arange(n_lo, n_hi + 1))[: 4 * k])
    uniform = rng.uniform(lo, hi, 4 * k)
    ok = np.ones(4 * k, bool), np.ones(4 * k, bool)
    for dtype in dtypes:
        for m, cand in zip(ok, (whole, uniform), strict=True):
            s = drift.sender_advance(cand, dt, n_transient, n_window, dtype=dtype).shift
            m &= np.abs(s) < BIN / 4
    picks = [*whole[ok[0]][: k - k // 2], *uniform[ok[1]][: k // 2]]
    assert len(picks) == k, "too few drift-free candidates"
    return sorted(float(v) for v in picks)
