"""agents.features.nonzero_features is np.nonzero: the same index arrays, dtypes and order."""

import numpy as np
import pytest

from agents.features import nonzero_features


def _same(phi):
    want, got = np.nonzero(phi), nonzero_features(phi)
    assert len(got) == len(want)
    for g, w in zip(got, want):
        assert g.dtype == w.dtype
        np.testing.assert_array_equal(g, w)


@pytest.mark.parametrize("shape", [(7755,), (1, 7755), (5, 204), (10, 803), (3, 4, 5), (0,), (0, 7), (4, 0)])
def test_matches_numpy_on_sparse_features(shape):
    rng = np.random.default_rng(len(shape) * 100 + sum(shape))
    phi = np.where(rng.random(shape) < 0.02, rng.choice([1.0, 0.5, -2.0], shape), 0.0)
    _same(phi)


def test_signed_zeros_nan_and_infinities_count_as_numpy_does():
    phi = np.array([[0.0, -0.0, np.nan, np.inf, -np.inf, 5e-324, -5e-324, 1.0],
                    [-0.0, 0.0, 0.0, 1e-300, 0.0, 0.0, np.nan, -0.0]])
    _same(phi)
    _same(phi[0])
    _same(phi.T)  # not C-contiguous: the order is still row-major over the array's own shape
    got = nonzero_features(phi[0])[0]
    np.testing.assert_array_equal(got, [2, 3, 4, 5, 6, 7])  # -0.0 and 0.0 are off, NaN and subnormals on


def test_integer_and_boolean_features():
    _same(np.array([[0, 3, 0, -1], [2, 0, 0, 0]]))
    _same(np.array([True, False, True]))
