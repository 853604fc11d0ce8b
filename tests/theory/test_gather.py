"""``Asymptotic.iterations`` / ``phi_star`` (gathered by piece index since 5c9741d) keep what
they gave through ``PiecewiseMap._field``: an array of x's shape, 0-d for a scalar, the
fill outside [IPEP, IAEP] for any float there (infinities included) and no warning. The
reference: the same values read at x in a 1-element array (the shape), and the domain
(IPEP = -1, IAEP = 1: outside it there is no piece)."""

import warnings

import numpy as np

from legjax import theory


def test_scalar_and_infinite_starts_read_as_before():
    """Bugs caught: a scalar x gave a numpy scalar from ``iterations`` (an int64, no longer
    an array: no ``.shape`` for a caller that reads one); ``phi_star`` at an x of +-inf
    computed 0 * inf for the fill (RuntimeWarning 'invalid value', an error under -W error)."""
    am = theory.asymptotic(1, 0.9, -0.5, "retraction", n_max=60)
    for x in (0.0, -0.37, 1.0, 2.0):
        it, phi = am.iterations(x), am.phi_star(x)
        assert isinstance(it, np.ndarray) and it.shape == () and it.dtype == np.int64
        assert isinstance(phi, np.ndarray) and phi.shape == () and phi.dtype == float
        assert it == am.iterations([x])[0]
        assert np.array_equal(phi, am.phi_star([x])[0], equal_nan=True)
    x = np.array([[-np.inf, np.nan], [np.inf, 1.5]])
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        it, phi = am.iterations(x), am.phi_star(x)
    assert it.shape == phi.shape == (2, 2)
    assert np.all(it == -1) and np.all(np.isnan(phi))
