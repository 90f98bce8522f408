"""Goal-detection SVM: 5-fold cross-validation on 1,120 x 168,000 sparse features (10% dense, the
size of the paper's ST-HMP protocol), manigraph's LinearSVC against scikit-learn's.

    python benches/bench_svm.py [--quick]

Both fit and predict the same pre-sliced folds; each 5-fold run three times, alternating, and
the best of each is compared. manigraph's solver runs each row's dot product
and update on two threads (one per column half) when rows are this wide and the machine has two
cores (rows of 2,048 entries or more: the full size, not --quick); scikit-learn's liblinear runs
on one.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import scipy.sparse as sp

import manigraph as mg


def folds_of(X, y, folds=5):
    """The folds' train and test matrices, sliced before any timing: row slicing of a scipy
    CSR matrix is the same cost for both solvers and is not the SVM's work."""
    idx = np.random.default_rng(0).permutation(X.shape[0])
    parts = np.array_split(idx, folds)
    out = []
    for k in range(folds):
        test = parts[k]
        train = np.concatenate([parts[j] for j in range(folds) if j != k])
        out.append((X[train], y[train], X[test], y[test]))
    return out


def cross_validate(model_factory, folds):
    """Wall-clock of fitting and predicting every fold, and the folds' accuracy."""
    scores = []
    t0 = time.perf_counter()
    for x_train, y_train, x_test, y_test in folds:
        model = model_factory().fit(x_train, y_train)
        scores.append(np.mean(model.predict(x_test) == y_test))
    return time.perf_counter() - t0, float(np.mean(scores)), float(np.std(scores))


REPEATS = 3


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true")
    args = ap.parse_args()
    from sklearn.svm import LinearSVC as SkLinearSVC

    n, d = (1120, 16_800) if args.quick else (1120, 168_000)
    X = sp.random(n, d, density=0.1, random_state=0, format="csr", dtype=np.float64)
    w = np.random.default_rng(1).normal(size=d)
    y = (X @ w > np.median(X @ w)).astype(int)
    folds = folds_of(X, y)
    # Best of three, alternating: this VM's speed drifts by up to 2x between runs.
    ours, theirs = [], []
    for _ in range(REPEATS):
        ours.append(cross_validate(lambda: mg.LinearSVC(), folds))
        theirs.append(cross_validate(lambda: SkLinearSVC(random_state=0), folds))
    (t_ours, acc_ours, sd_ours), (t_sk, acc_sk, sd_sk) = min(ours), min(theirs)
    print(
        f"5-fold CV on {n} x {d} at 10% density, best of {REPEATS}: manigraph {t_ours:.2f} s "
        f"(accuracy {acc_ours:.3f} +- {sd_ours:.3f}); scikit-learn LinearSVC {t_sk:.2f} s "
        f"(accuracy {acc_sk:.3f} +- {sd_sk:.3f}); speed-up {t_sk / t_ours:.1f}x"
    )


if __name__ == "__main__":
    main()
