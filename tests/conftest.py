"""Shared test helpers: strict float64 JAX, tolerances in one place, small configs."""

import numpy as np
import pytest

import legjax  # noqa: F401  (enables x64 and the host devices before jax is used)
from legjax import config
from legjax.cube import reduce
from legjax.engine import reference, simulate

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
