"""A linear SVM with scikit-learn's ``LinearSVC`` conventions (squared hinge, C = 1, tol 1e-4,
one-vs-rest), solved in Rust by dual coordinate descent on dense arrays or scipy CSR matrices.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from manigraph._core import LinearSvmModel, ShapeError


def _is_sparse(X: object) -> bool:
    return hasattr(X, "indptr") and hasattr(X, "indices") and hasattr(X, "tocsr")


def _csr_parts(X) -> tuple:
    """``X`` as CSR parts the Rust core borrows without copying: float64 values and the
    column indices as a uint32 view (scipy's int32 indices reinterpret as they are; the core
    names a negative one, read as 2^31 or more, when it checks the column range)."""
    X = X.tocsr()
    indices = np.asarray(X.indices)
    if indices.dtype != np.int32 and indices.dtype != np.uint32:
        if indices.size and int(indices.max()) > np.iinfo(np.uint32).max:
            raise ShapeError(f"X.indices: column index {int(indices.max())} above 2**32 - 1")
        indices = indices.astype(np.uint32)
    data = np.ascontiguousarray(X.data, dtype=np.float64)
    return data, np.ascontiguousarray(indices).view(np.uint32), X.indptr, X.shape


class LinearSVC:
    """Linear support vector classifier (squared-hinge loss, dual coordinate descent)."""

    def __init__(self, C: float = 1.0, tol: float = 1e-4, max_iter: int = 1000, seed: int = 0):
        self.C = C
        self.tol = tol
        self.max_iter = max_iter
        self.seed = seed

    def fit(self, X: ArrayLike, y: ArrayLike) -> LinearSVC:
        y = np.asarray(y)
        self._labels, codes = np.unique(y, return_inverse=True)
        kw = dict(c=self.C, tol=self.tol, max_iter=self.max_iter, seed=self.seed)
        if _is_sparse(X):
            self.model_ = LinearSvmModel.fit_csr(*_csr_parts(X), codes, **kw)
        else:
            self.model_ = LinearSvmModel.fit_dense(X, codes, **kw)
        self.classes_ = self._labels
        self.coef_ = self.model_.coef
        self.intercept_ = self.model_.intercept
        self.n_iter_ = max(self.model_.n_iter)
        return self

    def decision_function(self, X: ArrayLike) -> NDArray[np.float64]:
        if _is_sparse(X):
            scores = self.model_.decision_csr(*_csr_parts(X))
        else:
            scores = self.model_.decision_dense(X)
        return scores[:, 0] if scores.shape[1] == 1 else scores

    def predict(self, X: ArrayLike) -> NDArray:
        scores = self.decision_function(X)
        idx = (scores > 0).astype(int) if scores.ndim == 1 else scores.argmax(axis=1)
        return self.classes_[idx]

    def score(self, X: ArrayLike, y: ArrayLike) -> float:
        return float(np.mean(self.predict(X) == np.asarray(y)))
