"""Shared test helpers: strict float64 JAX, tolerances in one place, small configs, the
baseline's own inputs, and a brute-force composition of return maps in rationals."""

import atexit
import os
import shutil
import tempfile
from fractions import Fraction

import numpy as np
import pytest

import legjax
from legjax import config
from legjax.cube import reduce
from legjax.engine import reference, simulate

# One XLA host device per core, as the legjax command has (before jax first computes), so
# the suite exercises the sharded path. float64 is not switched on here: legjax scopes it.
legjax.use_cpu_devices()

# Compiled programs (legjax.engine.progcache) go to this session's own cache, shared with the
# CLI subprocesses the tests start, never to the user's ~/.cache (a setting of theirs wins).
if "LEGJAX_PROGRAM_CACHE" not in os.environ:
    _programs = tempfile.mkdtemp(prefix="legjax-test-programs-")
    os.environ["LEGJAX_PROGRAM_CACHE"] = _programs
    atexit.register(shutil.rmtree, _programs, ignore_errors=True)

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


# configs/network_custom.toml's chain: M1 + M2 forward, M3 backward (network tests' couplings)
CHAIN = [
    {"mechanism": 1, "from": "hind", "to": "middle", "alpha": -0.6},
    {"mechanism": 2, "from": "hind", "to": "middle", "alpha": 0.25},
    {"mechanism": 1, "from": "middle", "to": "front", "alpha": -0.6},
    {"mechanism": 2, "from": "middle", "to": "front", "alpha": 0.25},
    {"mechanism": 3, "from": "front", "to": "middle", "alpha": 0.5},
    {"mechanism": 3, "from": "middle", "to": "hind", "alpha": 0.5},
]

# reproduce's quick charts for tests of its panels (not of the charts' cells): 6 x 6 cells in
# this process (a chart on a worker pool: tests/test_safety.py, tests/theory/
# test_chart_resume.py; reproduce's own quick sets: tests/test_reproduce_quick_sets.py)
TINY_QUICK_CHART = ["chart.vbar.num=6", "chart.alpha.num=6", "chart.nx=201", "chart.n_max=20",
                    "chart.workers=1"]  # fmt: skip
# a 2 x 2 M1 chart that takes well under a second (the output-safety and zarr tests)
TINY_CHART = """
[chart]
mechanism = 1
vbar = [0.5, 0.9]
alpha = [-0.5, -0.2]
nx = 11
n_max = 10
workers = 1
"""


def pair_sweep_toml(method: str = "euler", window: float = 60.0) -> str:
    """A pair sweep of 2 x 2 x 3 slices of 5 runs (60 runs) in chunks of 6, so that chunks
    straddle slices (a slice's density needs runs of two chunks); a long window makes each
    chunk slow enough to kill between (the zarr and interrupt tests)."""
    return f"""
[sweep]
vbar = [0.5, 0.7, 0.9]
alpha = [-0.6, -0.3]
ic = {{ num = 5, start = ["retraction", "protraction"] }}
[integrate]
method = "{method}"
transient = 20.0
window = {window}
[run]
chunk_size = 6
"""


def exact_pair_cfg(mechanism: int, alpha, vbar=(0.1, 0.3, 0.55, 0.8, 1.0), window=60.0):
    """A small exact pair config from t = 0, both starts, 9 ICs equally spaced over
    [IPEP, IAEP] (the end points included: the knife edges of ``docs/exact.md``)."""
    return config.from_dict(
        {
            "network": {"mechanism": mechanism},
            "sweep": {
                "vbar": list(vbar),
                "alpha": [float(a) for a in alpha],
                "ic": {"num": 9, "start": ["retraction", "protraction"]},
            },
            "integrate": {"method": "exact", "transient": 0.0, "window": window},
        }
    )


def ref_pair_inputs(cfg) -> dict:
    """The numpy baseline's own inputs for a pair config (``reference.pair_grid_inputs``, from
    the config's numbers, not from ``simulate.pair_grid``: a grid-building bug on either side
    shows up as a mismatch)."""
    return reference.pair_grid_inputs(cfg.starts, cfg.alpha, cfg.vbar, cfg.x0, cfg.mechanism,
                                      cfg.vp, cfg.dt, ipep=cfg.ipep)  # fmt: skip


def ref_network_inputs(cfg) -> dict:
    """The numpy baseline's own inputs for a network config (``reference.network_inputs``,
    from the coupling entries as written, not from ``simulate.network_grid``)."""
    net = cfg.network
    return reference.network_inputs(
        net.legs, [c.to_dict() for c in net.couplings], cfg.vbar, cfg.alpha, n_ic=net.n_ic,
        seed=net.seed, reference=net.reference, scaled=net.scaled, vp=cfg.vp, dt=cfg.dt,
        iaep=cfg.iaep, ipep=cfg.ipep,
    )  # fmt: skip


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


def first_return_tables(mech, vbar, alpha, **geom) -> dict[bool, list[tuple]]:
    """Sigma_r (key False) and Sigma_p (key True) of ``theory.first_return`` as plain tuples
    ``(lo, hi, slope, intercept, image protracting)``, for ``compose``."""
    from legjax import theory

    return {
        s == "protraction": [(p.lo, p.hi, p.slope, p.intercept, p.protracting)
                             for p in theory.first_return(mech, vbar, alpha, s, **geom).pieces]
        for s in theory.STARTS
    }  # fmt: skip


def compose(first: dict[bool, list[tuple]], protracting: bool, n: int, lo=-1, hi=1) -> list:
    """Sigma^n from ``(lo, hi)`` by brute force, exact in ``Fraction``: an independent (naive)
    composition of the first-return pieces, not ``theory.iterate``. Each piece of the current
    map, affine ``x -> s x + c`` with image color ``col``, is cut where its image crosses a
    breakpoint of the first return of that color. Returns the open pieces
    ``(lo, hi, slope, intercept, protracting)`` in increasing x (adjacent ones may share an
    affine map: ``affine_count``)."""
    pieces = [(Fraction(lo), Fraction(hi), Fraction(1), Fraction(0), protracting)]
    for _ in range(n):
        new = []
        for a, b, s, c, col in pieces:
            for qa, qb, qs, qc, qcol in first[col]:
                if s == 0:
                    if qa <= c < qb or c == qb == hi:
                        new.append((a, b, Fraction(0), qs * c + qc, qcol))
                    continue
                xa, xb = sorted(((qa - c) / s, (qb - c) / s))
                u, v = max(a, xa), min(b, xb)
                if u < v:
                    new.append((u, v, qs * s, qs * c + qc, qcol))
        pieces = sorted(new)
    return pieces


def affine_count(pieces: list) -> int:
    """Maximal intervals on which a map from ``compose`` is one affine map of one color."""
    n, prev = 0, None
    for a, b, s, c, col in pieces:
        if prev is None or (s, c, col) != prev[0] or a != prev[1]:
            n += 1
        prev = ((s, c, col), b)
    return n


@pytest.fixture
def x64():
    """float64 JAX for a test that calls the engine's jax building blocks (``run_one``,
    ``one_cycle``, ``model.step``) directly: legjax's entry points scope x64 themselves
    (``legjax.engine.backend``), its building blocks follow the caller's setting."""
    import jax

    with jax.enable_x64(True):
        yield
