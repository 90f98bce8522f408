"""ST-HMP and HMP features: the papers' sizes, and enough signal for a linear SVM to tell a
contact event from steady contact."""

from __future__ import annotations

import numpy as np
import pytest

import manigraph as mg


def dictionary(seed=0, atoms=100):
    rng = np.random.default_rng(seed)
    d = rng.normal(size=(atoms, 9))
    return d / np.linalg.norm(d, axis=1, keepdims=True)


def test_feature_sizes_match_the_papers():
    D = dictionary()
    window = np.random.default_rng(1).normal(size=(16, 7, 3))  # 160 ms of a 7 x 3 electrode array
    f = mg.st_hmp_features(window, D, sparsity=4)
    assert f.shape == (14 * 15 * 100 * 2,)  # 42,000 per array, 168,000 for four
    assert np.all(f >= 0.0)
    h = mg.hmp_features(window, D, sparsity=4)
    assert h.shape == (16 * 14 * 100 * 2,)
    vib = np.random.default_rng(2).normal(size=(16, 22, 3))  # the 22 x 3 vibration array
    assert mg.st_hmp_features(vib, D).shape == f.shape


def windows(kind, n, rng):
    """Contact onsets (pressure ramps up inside the window) or steady contact."""
    out = []
    for _ in range(n):
        level = rng.uniform(0.5, 1.5)
        w = np.full((16, 7, 3), level) + 0.05 * rng.normal(size=(16, 7, 3))
        if kind == "onset":
            t0 = rng.integers(4, 12)
            w[:t0] *= 0.1
        out.append(w)
    return out


def test_an_svm_on_st_hmp_features_detects_contact_onsets():
    rng = np.random.default_rng(3)
    D = (
        mg.KSVD(n_atoms=20, sparsity=2, n_iter=5)
        .fit(rng.normal(size=(500, 9)) + np.linspace(0, 1, 9))
        .dictionary_
    )
    X, y = [], []
    for label, kind in [(1, "onset"), (0, "steady")]:
        for w in windows(kind, 40, rng):
            X.append(mg.st_hmp_features(w, D, sparsity=2))
            y.append(label)
    X, y = np.array(X), np.array(y)
    idx = rng.permutation(len(y))
    train, test = idx[:60], idx[60:]
    model = mg.LinearSVC().fit(X[train], y[train])
    assert model.score(X[test], y[test]) >= 0.9


def test_bad_windows():
    D = dictionary()
    with pytest.raises(mg.ShapeError, match="3-D"):
        mg.st_hmp_features(np.zeros((16, 21)), D)
    with pytest.raises(mg.ShapeError, match="neighbourhoods"):
        mg.st_hmp_features(np.zeros((16, 7, 3)), D[:, :4])
    with pytest.raises(mg.InvalidParameterError, match="odd"):
        mg.st_hmp_features(np.zeros((16, 7, 3)), np.eye(4), patch=2)
    bad = np.zeros((16, 7, 3))
    bad[3, 2, 1] = np.nan
    with pytest.raises(mg.NonFiniteError):
        mg.st_hmp_features(bad, D)
    with pytest.raises(mg.EmptyInputError):
        mg.st_hmp_features(np.zeros((0, 7, 3)), D)
