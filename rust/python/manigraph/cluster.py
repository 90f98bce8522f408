"""Spectral clustering with scikit-learn's estimator conventions, over the Rust core.

>>> import numpy as np, manigraph as mg
>>> noise = np.random.default_rng(0).normal(0, 0.3, (40, 2))
>>> X = np.vstack([np.zeros((20, 2)), np.full((20, 2), 5.0)]) + noise
>>> mg.SpectralClustering().fit(X).n_clusters_
2
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from manigraph._core import spectral_clustering


class SpectralClustering:
    """Spectral clustering: squared-exponential affinities (zero diagonal), random-walk
    Laplacian via its symmetric form, k by the eigengap (k = 1 skipped) within
    ``[min_clusters, max_clusters]`` unless ``n_clusters`` is given, k-means++ with ``n_init``
    seeded restarts on the eigenvector embedding. Deterministic for a fixed ``seed``.

    Fitted attributes: ``labels_``, ``n_clusters_``, ``eigenvalues_`` (smallest Laplacian
    eigenvalues, ascending), ``affinity_matrix_``, ``sigma_``.
    """

    def __init__(
        self,
        n_clusters: int | None = None,
        sigma: float | None = None,
        seed: int = 0,
        *,
        min_clusters: int = 2,
        max_clusters: int = 10,
        n_init: int = 10,
    ) -> None:
        self.n_clusters = n_clusters
        self.sigma = sigma
        self.seed = seed
        self.min_clusters = min_clusters
        self.max_clusters = max_clusters
        self.n_init = n_init

    def fit(self, X: ArrayLike, y: object = None) -> SpectralClustering:
        r = spectral_clustering(
            X,
            n_clusters=self.n_clusters,
            sigma=self.sigma,
            seed=self.seed,
            min_clusters=self.min_clusters,
            max_clusters=self.max_clusters,
            n_init=self.n_init,
        )
        self.labels_: NDArray[np.int64] = r.labels
        self.n_clusters_: int = r.n_clusters
        self.eigenvalues_: NDArray[np.float64] = r.eigenvalues
        self.affinity_matrix_: NDArray[np.float64] = r.affinity
        self.sigma_: float = r.sigma
        return self

    def fit_predict(self, X: ArrayLike, y: object = None) -> NDArray[np.int64]:
        return self.fit(X).labels_

    def get_params(self, deep: bool = True) -> dict[str, object]:
        return {
            "n_clusters": self.n_clusters,
            "sigma": self.sigma,
            "seed": self.seed,
            "min_clusters": self.min_clusters,
            "max_clusters": self.max_clusters,
            "n_init": self.n_init,
        }

    def set_params(self, **params: object) -> SpectralClustering:
        for k, v in params.items():
            if k not in self.get_params():
                raise ValueError(f"unknown parameter {k!r}")
            setattr(self, k, v)
        return self

    def __repr__(self) -> str:
        args = ", ".join(f"{k}={v!r}" for k, v in self.get_params().items())
        return f"SpectralClustering({args})"
