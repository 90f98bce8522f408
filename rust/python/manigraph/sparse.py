"""K-SVD dictionaries and Batch-OMP codes (ST-HMP, 001 §3.4), scikit-learn style.

Layouts follow scikit-learn: signals are rows of ``X``, atoms rows of ``dictionary_``.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from manigraph._core import ksvd, sparse_encode


class KSVD:
    """K-SVD dictionary learning (approximate K-SVD: one power step per atom update) with
    unit-norm atoms; the papers use ``n_atoms=100`` and ``sparsity=4``. Fitted attributes:
    ``dictionary_`` (n_atoms, n_features) and ``errors_`` (RMS error after each iteration)."""

    def __init__(self, n_atoms: int = 100, sparsity: int = 4, n_iter: int = 10, seed: int = 0):
        self.n_atoms = n_atoms
        self.sparsity = sparsity
        self.n_iter = n_iter
        self.seed = seed

    def fit(self, X: ArrayLike, y: object = None) -> KSVD:
        self.dictionary_, self.errors_ = ksvd(
            X, n_atoms=self.n_atoms, sparsity=self.sparsity, n_iter=self.n_iter, seed=self.seed
        )
        return self

    @property
    def components_(self) -> NDArray[np.float64]:
        """The dictionary, under scikit-learn's name."""
        return self.dictionary_

    def transform(self, X: ArrayLike) -> NDArray[np.float64]:
        """Batch-OMP codes of the rows of X with at most ``sparsity`` nonzeros."""
        return sparse_encode(X, self.dictionary_, self.sparsity)

    def fit_transform(self, X: ArrayLike, y: object = None) -> NDArray[np.float64]:
        return self.fit(X).transform(X)
