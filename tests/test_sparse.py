"""Batch-OMP against scikit-learn's OMP, and K-SVD on signals with known atoms."""

from __future__ import annotations

import numpy as np
import pytest
from sklearn.decomposition import sparse_encode as sk_sparse_encode

import manigraph as mg


def unit_rows(a):
    return a / np.linalg.norm(a, axis=1, keepdims=True)


def test_omp_matches_scikit_learn():
    rng = np.random.default_rng(0)
    D = unit_rows(rng.normal(size=(100, 9)))  # the papers' 100 atoms, 3 x 3 neighbourhoods
    X = rng.normal(size=(500, 9))
    ours = mg.sparse_encode(X, D, 4)
    theirs = sk_sparse_encode(X, D, algorithm="omp", n_nonzero_coefs=4)
    np.testing.assert_allclose(ours, theirs, atol=1e-10)
    assert np.count_nonzero(ours, axis=1).max() == 4


def signals_from(atoms, n, k, rng):
    codes = np.zeros((n, len(atoms)))
    for row in codes:
        idx = rng.choice(len(atoms), k, replace=False)
        row[idx] = rng.choice([-1.0, 1.0], k) * (1.0 + rng.random(k))
    return codes @ atoms


def test_ksvd_recovers_most_atoms_and_keeps_them_unit():
    rng = np.random.default_rng(1)
    hidden = unit_rows(rng.normal(size=(30, 16)))
    X = signals_from(hidden, 3000, 3, rng) + 0.01 * rng.normal(size=(3000, 16))
    model = mg.KSVD(n_atoms=30, sparsity=3, n_iter=50, seed=0).fit(X)
    np.testing.assert_allclose(np.linalg.norm(model.dictionary_, axis=1), 1.0)
    assert model.errors_[-1] < 0.6 * model.errors_[0]
    recovered = (np.abs(model.dictionary_ @ hidden.T).max(axis=0) > 0.99).sum()
    assert recovered >= 24, recovered
    codes = model.transform(X[:10])
    assert codes.shape == (10, 30) and np.count_nonzero(codes, axis=1).max() <= 3
    again = mg.KSVD(n_atoms=30, sparsity=3, n_iter=3, seed=0).fit(X).dictionary_
    np.testing.assert_array_equal(
        again, mg.KSVD(n_atoms=30, sparsity=3, n_iter=3, seed=0).fit(X).dictionary_
    )


def test_bad_input():
    rng = np.random.default_rng(2)
    X = rng.normal(size=(20, 9))
    D = unit_rows(rng.normal(size=(10, 9)))
    with pytest.raises(mg.InvalidParameterError, match="larger than the data"):
        mg.KSVD(n_atoms=50).fit(X)
    with pytest.raises(mg.InvalidParameterError, match="n_nonzero_coefs"):
        mg.sparse_encode(X, D, 0)
    with pytest.raises(mg.ShapeError, match="features"):
        mg.sparse_encode(X, D[:, :5], 2)
    X[3, 4] = np.nan
    with pytest.raises(mg.NonFiniteError, match="row 3, column 4"):
        mg.sparse_encode(X, D, 2)
    with pytest.raises(mg.EmptyInputError):
        mg.sparse_encode(np.zeros((0, 9)), D, 2)
