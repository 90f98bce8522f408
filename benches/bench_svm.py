"""Goal-detection SVM: 5-fold cross-validation on 1,120 x 168,000 sparse features (10% dense, the
size of the paper's ST-HMP protocol), manigraph's LinearSVC against scikit-learn's.

    python benches/bench_svm.py [--quick]
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import scipy.sparse as sp

import manigraph as mg


def cross_validate(model_factory, X, y, folds=5):
    idx = np.random.default_rng(0).permutation(X.shape[0])
    parts = np.array_split(idx, folds)
    scores = []
    t0 = time.perf_counter()
    for k in range(folds):
        test = parts[k]
        train = np.concatenate([parts[j] for j in range(folds) if j != k])
        model = model_factory().fit(X[train], y[train])
        scores.append(np.mean(model.predict(X[test]) == y[test]))
    return time.perf_counter() - t0, float(np.mean(scores)), float(np.std(scores))


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true")
    args = ap.parse_args()
    from sklearn.svm import LinearSVC as SkLinearSVC

    n, d = (1120, 16_800) if args.quick else (1120, 168_000)
    X = sp.random(n, d, density=0.1, random_state=0, format="csr", dtype=np.float64)
    w = np.random.default_rng(1).normal(size=d)
    y = (X @ w > np.median(X @ w)).astype(int)
    t_ours, acc_ours, sd_ours = cross_validate(lambda: mg.LinearSVC(), X, y)
    t_sk, acc_sk, sd_sk = cross_validate(lambda: SkLinearSVC(random_state=0), X, y)
    print(
        f"5-fold CV on {n} x {d} at 10% density: manigraph {t_ours:.2f} s "
        f"(accuracy {acc_ours:.3f} +- {sd_ours:.3f}); scikit-learn LinearSVC {t_sk:.2f} s "
        f"(accuracy {acc_sk:.3f} +- {sd_sk:.3f}); speed-up {t_sk / t_ours:.1f}x"
    )


if __name__ == "__main__":
    main()
