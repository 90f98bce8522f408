"""Spectral clustering against scikit-learn, and its estimator contract."""

from __future__ import annotations

import numpy as np
import pytest
from sklearn.cluster import SpectralClustering as SkSpectral
from sklearn.datasets import make_blobs
from sklearn.metrics import adjusted_rand_score

import manigraph as mg


@pytest.mark.parametrize(
    ("n", "dim", "centers", "std"),
    [(150, 2, 3, 1.0), (300, 6, 5, 1.0), (200, 2, 3, 2.5), (200, 30, 4, 1.0)],
    ids=["blobs", "6-D blobs", "overlapping", "high-dimensional"],
)
def test_matches_or_beats_sklearn_and_finds_k(n, dim, centers, std):
    X, y = make_blobs(n, n_features=dim, centers=centers, cluster_std=std, random_state=1)
    ours = mg.SpectralClustering(seed=0).fit(X)
    theirs = SkSpectral(n_clusters=centers, random_state=0).fit(X)
    ari_ours = adjusted_rand_score(y, ours.labels_)
    ari_sk = adjusted_rand_score(y, theirs.labels_)
    if std < 2.0:
        assert ours.n_clusters_ == centers, ours.eigenvalues_
    assert ari_ours >= ari_sk - 0.02, (ari_ours, ari_sk)


def test_fitted_attributes():
    X, _ = make_blobs(60, n_features=3, centers=3, random_state=0)
    est = mg.SpectralClustering(seed=3)
    labels = est.fit_predict(X)
    assert labels.shape == (60,) and labels.dtype == np.int64
    assert set(labels) == set(range(est.n_clusters_))
    A = est.affinity_matrix_
    assert A.shape == (60, 60)
    np.testing.assert_allclose(A, A.T)
    assert np.all(np.diag(A) == 0.0)
    assert np.all(np.diff(est.eigenvalues_) >= -1e-12)
    assert est.eigenvalues_[0] == pytest.approx(0.0, abs=1e-9)
    assert est.sigma_ > 0
    assert est.get_params()["seed"] == 3
    assert "SpectralClustering(" in repr(est.set_params(n_init=3))


def test_deterministic_for_a_seed_and_fixed_k():
    X, _ = make_blobs(120, n_features=4, centers=4, cluster_std=2.0, random_state=2)
    a = mg.SpectralClustering(n_clusters=4, seed=5).fit_predict(X)
    b = mg.SpectralClustering(n_clusters=4, seed=5).fit_predict(X)
    np.testing.assert_array_equal(a, b)
    assert len(set(a)) == 4


def test_bad_input():
    with pytest.raises(mg.EmptyInputError):
        mg.SpectralClustering().fit(np.zeros((0, 3)))
    X = np.ones((5, 2))
    X[2, 1] = np.nan
    with pytest.raises(mg.NonFiniteError, match="row 2, column 1"):
        mg.SpectralClustering().fit(X)
    with pytest.raises(mg.InvalidParameterError, match="n_clusters"):
        mg.SpectralClustering(n_clusters=10).fit(np.arange(8.0).reshape(4, 2))
    with pytest.raises(mg.InvalidParameterError, match="identical"):
        mg.SpectralClustering(n_clusters=2).fit(np.ones((6, 2)))
    with pytest.raises(mg.InvalidParameterError, match="sigma"):
        mg.SpectralClustering(sigma=1e-3).fit(np.array([[0.0, 0], [100, 0], [200, 0]]))
    with pytest.raises(mg.ShapeError):
        mg.SpectralClustering().fit(np.zeros(5))


def test_identical_points_form_one_cluster():
    est = mg.SpectralClustering().fit(np.ones((7, 3)))
    assert est.n_clusters_ == 1 and set(est.labels_) == {0}
