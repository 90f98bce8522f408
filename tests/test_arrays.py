"""Arrays reach the Rust core as their values, whatever their memory layout.

numpy hands out C-ordered, Fortran-ordered and strided arrays alike (a transpose, a column
selection ``x[:, [0, 2]]``, a slice with a step). The bindings once copied any contiguous
buffer as it lay in memory, so a Fortran-ordered matrix was read column by column: silently
wrong results, no error. Every layout must give what its C-ordered copy gives.
"""

from __future__ import annotations

import numpy as np
import pytest

import manigraph as mg


def layouts(x: np.ndarray) -> dict[str, np.ndarray]:
    """``x`` (2-D) as a C copy, a Fortran copy, a transposed view and a strided view."""
    wide = np.zeros((x.shape[0], 2 * x.shape[1]))
    wide[:, ::2] = x
    out = {
        "c": np.ascontiguousarray(x),
        "fortran": np.asfortranarray(x),
        "transposed view": np.ascontiguousarray(x.T).T,
        "strided view": wide[:, ::2],
    }
    assert not out["fortran"].flags["C_CONTIGUOUS"] and out["fortran"].flags["F_CONTIGUOUS"]
    assert not out["strided view"].flags["C_CONTIGUOUS"]
    for v in out.values():
        np.testing.assert_array_equal(v, x)
    return out


@pytest.fixture
def steps() -> np.ndarray:
    rng = np.random.default_rng(0)
    x = rng.normal(size=(120, 3))
    x[60:, 0] += 6.0
    x[90:, 2] -= 6.0
    return x


def test_bocpd_reads_every_layout_alike(steps):
    det = mg.Bocpd(mg.NiwPrior.default(3))
    expected = det.run(steps).changepoints
    np.testing.assert_array_equal(expected, [60, 90])
    for name, x in layouts(steps).items():
        np.testing.assert_array_equal(det.run(x).changepoints, expected, err_msg=name)


def test_spectral_clustering_reads_every_layout_alike():
    rng = np.random.default_rng(1)
    centres = np.array([[0.0, 0.0, 0.0], [5.0, 0.0, 1.0], [0.0, 6.0, -1.0]])
    x = np.concatenate([c + 0.3 * rng.normal(size=(30, 3)) for c in centres])
    expected = mg.SpectralClustering(seed=0).fit_predict(x)
    assert len(np.unique(expected)) == 3
    for name, v in layouts(x).items():
        np.testing.assert_array_equal(
            mg.SpectralClustering(seed=0).fit_predict(v), expected, err_msg=name
        )


def test_standardizer_reads_every_layout_alike(steps):
    expected = mg.Standardizer.fit(steps).transform(steps)
    for name, x in layouts(steps).items():
        np.testing.assert_allclose(
            mg.Standardizer.fit(x).transform(x), expected, rtol=0, atol=0, err_msg=name
        )
