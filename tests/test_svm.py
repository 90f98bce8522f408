"""The linear SVM against scikit-learn's LinearSVC (the same objective), dense and sparse."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp
from sklearn.datasets import make_classification
from sklearn.svm import LinearSVC as SkLinearSVC

import manigraph as mg


@pytest.mark.parametrize("n_classes", [2, 3])
def test_matches_scikit_learn(n_classes):
    X, y = make_classification(
        400, 30, n_informative=8, n_classes=n_classes, n_clusters_per_class=1, random_state=0
    )
    ours = mg.LinearSVC().fit(X, y)
    theirs = SkLinearSVC(random_state=0).fit(X, y)
    assert abs(ours.score(X, y) - theirs.score(X, y)) <= 0.02
    np.testing.assert_allclose(ours.coef_, theirs.coef_, atol=5e-3)
    agree = np.mean(ours.predict(X) == theirs.predict(X))
    assert agree >= 0.98


def test_sparse_and_dense_input_give_the_same_model():
    rng = np.random.default_rng(0)
    X = sp.random(300, 2000, density=0.05, random_state=1, format="csr")
    w = rng.normal(size=2000)
    y = np.where(X @ w > 0, "goal", "none")
    a = mg.LinearSVC().fit(X, y)
    b = mg.LinearSVC().fit(X.toarray(), y)
    np.testing.assert_allclose(a.coef_, b.coef_, atol=1e-12)
    assert set(a.predict(X)) <= {"goal", "none"}
    assert a.score(X, y) > 0.95
    # int64 indices (large scipy matrices) and float32 values give the same model
    wide = sp.csr_matrix(
        (X.data.astype(np.float32), X.indices.astype(np.int64), X.indptr.astype(np.int64)),
        shape=X.shape,
    )
    c = mg.LinearSVC().fit(wide, y)
    np.testing.assert_allclose(c.coef_, mg.LinearSVC().fit(wide.toarray(), y).coef_, atol=1e-12)
    np.testing.assert_array_equal(c.predict(wide), c.predict(wide.toarray()))


def test_bad_sparse_input_is_named():
    X = sp.random(20, 50, density=0.2, random_state=0, format="csr")
    y = np.arange(20) % 2
    bad = X.copy()
    bad.indices = bad.indices.copy()
    bad.indices[3] = -1
    with pytest.raises(mg.ShapeError, match="negative column index"):
        mg.LinearSVC().fit(bad, y)
    bad = X.copy()
    bad.data = bad.data.copy()
    bad.data[5] = np.nan
    with pytest.raises(mg.NonFiniteError, match="X"):
        mg.LinearSVC().fit(bad, y)
    model = mg.LinearSVC().fit(X, y)
    with pytest.raises(mg.ShapeError, match="features"):
        model.predict(sp.random(3, 40, density=0.2, format="csr"))


def test_bad_input():
    X = np.zeros((5, 3))
    with pytest.raises(mg.InvalidParameterError, match="two classes"):
        mg.LinearSVC().fit(X, np.zeros(5))
    with pytest.raises(mg.ShapeError, match="labels"):
        mg.LinearSVC().fit(X, np.array([0, 1, 0]))
    X[2, 1] = np.inf
    with pytest.raises(mg.NonFiniteError, match="row 2, column 1"):
        mg.LinearSVC().fit(X, np.array([0, 1, 0, 1, 0]))
    with pytest.raises(mg.InvalidParameterError, match="C"):
        mg.LinearSVC(C=0.0).fit(np.eye(4), [0, 1, 0, 1])
    model = mg.LinearSVC().fit(np.eye(4), [0, 1, 0, 1])
    with pytest.raises(mg.ShapeError, match="features"):
        model.predict(np.zeros((2, 3)))
