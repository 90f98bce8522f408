"""Sparse coding for ST-HMP: manigraph's Batch-OMP and K-SVD against scikit-learn.

    python benches/bench_sparse.py [--quick]

OMP: 100,000 patches of 9 values (3 x 3 tactile neighbourhoods) over 100 unit atoms, 4 nonzeros,
against ``sklearn.decomposition.sparse_encode(algorithm="omp")``. K-SVD: the same atoms and
sparsity against ``MiniBatchDictionaryLearning`` (OMP transform), with both reconstruction errors.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

import manigraph as mg


def timed(f):
    t0 = time.perf_counter()
    out = f()
    return time.perf_counter() - t0, out


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true")
    args = ap.parse_args()
    from sklearn.decomposition import MiniBatchDictionaryLearning
    from sklearn.decomposition import sparse_encode as sk_encode

    rng = np.random.default_rng(0)
    n = 10_000 if args.quick else 100_000
    D = rng.normal(size=(100, 9))
    D /= np.linalg.norm(D, axis=1, keepdims=True)
    X = rng.normal(size=(n, 9))
    t_ours, ours = timed(lambda: mg.sparse_encode(X, D, 4))
    t_sk, theirs = timed(lambda: sk_encode(X, D, algorithm="omp", n_nonzero_coefs=4))
    print(
        f"OMP     {n} patches: manigraph {t_ours:.3f} s, scikit-learn {t_sk:.3f} s, "
        f"speed-up {t_sk / t_ours:.1f}x, max code difference {np.abs(ours - theirs).max():.1e}"
    )

    m = 2_000 if args.quick else 20_000
    hidden = rng.normal(size=(100, 9))
    hidden /= np.linalg.norm(hidden, axis=1, keepdims=True)
    codes = np.zeros((m, 100))
    for row in codes:
        idx = rng.choice(100, 4, replace=False)
        row[idx] = rng.normal(0, 1, 4)
    S = codes @ hidden + 0.01 * rng.normal(size=(m, 9))
    t_k, model = timed(lambda: mg.KSVD(n_atoms=100, sparsity=4, n_iter=10).fit(S))
    mb = MiniBatchDictionaryLearning(
        n_components=100,
        transform_algorithm="omp",
        transform_n_nonzero_coefs=4,
        max_iter=10,
        random_state=0,
    )
    t_mb, mb = timed(lambda: mb.fit(S))

    def rms(dictionary):
        c = mg.sparse_encode(S, dictionary / np.linalg.norm(dictionary, axis=1, keepdims=True), 4)
        d = dictionary / np.linalg.norm(dictionary, axis=1, keepdims=True)
        return float(np.sqrt(np.mean((S - c @ d) ** 2)))

    print(
        f"K-SVD   {m} signals, 100 atoms, K = 4, 10 iterations: manigraph {t_k:.2f} s "
        f"(RMS {rms(model.dictionary_):.4f}); MiniBatchDictionaryLearning {t_mb:.2f} s "
        f"(RMS {rms(mb.components_):.4f}); speed-up {t_mb / t_k:.1f}x"
    )


if __name__ == "__main__":
    main()
