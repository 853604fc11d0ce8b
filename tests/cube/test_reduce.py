"""Circular statistics and densities on plain arrays."""

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from legjax.cube import reduce


def test_paper_bins_overhang_one():
    e = reduce.bin_edges(0.0075)
    assert len(e) == 135 and np.isclose(e[-1], 134 * 0.0075) and e[-2] < 1 < e[-1]
    assert np.allclose(reduce.bin_edges(0.25), [0, 0.25, 0.5, 0.75, 1.0])


@settings(max_examples=50, deadline=None)
@given(
    phi=arrays(np.float64, st.integers(1, 30), elements=st.floats(0, 0.999999)),
    shift=st.floats(0, 1),
)
def test_circular_mean_is_rotation_equivariant(phi, shift):
    m, r = reduce.circular_mean(phi)
    m2, r2 = reduce.circular_mean(np.mod(phi + shift, 1.0))
    if r > 1e-6:
        assert abs(reduce.circ_distance(m2, m + shift)) < 1e-7
    assert abs(r - r2) < 1e-9 and 0 <= r <= 1 + 1e-12


def test_circular_mean_wraps_around_zero():
    m, r = reduce.circular_mean(np.array([0.98, 0.02]))
    assert abs(reduce.circ_distance(m, 0.0)) < 1e-12 and r > 0.99


@settings(max_examples=30, deadline=None)
@given(
    phase=arrays(np.float64, (3, 17), elements=st.one_of(st.floats(0, 0.9999), st.just(np.nan))),
    bw=st.sampled_from([0.0075, 0.01, 0.1, 0.3]),
)
def test_density_normalised_and_nan_counted_not_binned(phase, bw):
    dens, binned = reduce.density(phase, bw)
    assert dens.shape == (3, len(reduce.bin_edges(bw)) - 1)
    np.testing.assert_array_equal(binned, np.sum(~np.isnan(phase), axis=-1))
    for row, n in zip(dens, binned, strict=True):
        if n:
            assert np.isclose(row.sum() * bw, 1.0)
        else:
            assert np.all(np.isnan(row))


def test_density_puts_each_phase_in_its_bin():
    dens, _ = reduce.density(np.array([[0.0, 0.26, 0.26, 0.99]]), 0.25)
    np.testing.assert_allclose(dens[0] * 0.25 * 4, [1, 2, 0, 1])


def test_status_precedence():
    s = reduce.status(np.array([3, 0, 3, 0]), np.array([0, 0, 2, 2]), np.array([1, 1, 1, 0], bool))
    assert [reduce.STATUS[k] for k in s] == ["ok", "never_defined", "chatter", "non_finite"]
