"""Shared test helpers: strict float64 JAX, tolerances in one place, small configs."""

import numpy as np
import pytest

import legjax
from legjax import config
from legjax.cube import reduce
from legjax.engine import simulate

# One XLA host device per core, as the legjax command has (before jax first computes), so
# the suite exercises the sharded path. float64 is not switched on here: legjax scopes it.
legjax.use_cpu_devices()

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


@pytest.fixture
def x64():
    """float64 JAX for a test that calls the engine's jax building blocks (``run_one``,
    ``one_cycle``, ``model.step``) directly: legjax's entry points scope x64 themselves
    (``legjax.engine.backend``), its building blocks follow the caller's setting."""
    import jax

    with jax.enable_x64(True):
        yield
