//! Python access to spectral clustering; the scikit-learn-style estimator is in
//! `manigraph/cluster.py`.

use manigraph_core::cluster::{SpectralOptions, spectral_clustering as cluster};
use numpy::{IntoPyArray, PyArray1, PyArray2};
use pyo3::prelude::*;

use crate::arrays::matrix;
use crate::errors::guarded;

/// The raw result; `SpectralClustering` turns it into fitted attributes.
#[pyclass(module = "manigraph", name = "SpectralResult", frozen)]
pub struct PySpectralResult {
    labels: Vec<usize>,
    n_clusters: usize,
    eigenvalues: Vec<f64>,
    affinity: Vec<f64>,
    sigma: f64,
}

#[pymethods]
impl PySpectralResult {
    #[getter]
    fn labels<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<i64>> {
        let v: Vec<i64> = self.labels.iter().map(|&l| l as i64).collect();
        v.into_pyarray(py)
    }
    #[getter]
    fn n_clusters(&self) -> usize {
        self.n_clusters
    }
    #[getter]
    fn eigenvalues<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        self.eigenvalues.clone().into_pyarray(py)
    }
    #[getter]
    fn affinity<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        let n = self.labels.len();
        numpy::ndarray::Array2::from_shape_vec((n, n), self.affinity.clone())
            .expect("n x n by construction")
            .into_pyarray(py)
    }
    #[getter]
    fn sigma(&self) -> f64 {
        self.sigma
    }
}

/// Spectral clustering of the rows of a (n, dim) array (the GIL is released meanwhile).
#[pyfunction]
#[pyo3(signature = (x, n_clusters=None, sigma=None, seed=0, min_clusters=2, max_clusters=10, n_init=10))]
#[allow(clippy::too_many_arguments)]
fn spectral_clustering(
    py: Python<'_>,
    x: &Bound<'_, PyAny>,
    n_clusters: Option<usize>,
    sigma: Option<f64>,
    seed: u64,
    min_clusters: usize,
    max_clusters: usize,
    n_init: usize,
) -> PyResult<PySpectralResult> {
    let (data, _, dim) = matrix(py, "X", x)?;
    let options = SpectralOptions {
        n_clusters,
        min_clusters,
        max_clusters,
        sigma,
        seed,
        n_init,
        ..SpectralOptions::default()
    };
    let r = py.detach(|| guarded(|| cluster(&data, dim, &options)))?;
    Ok(PySpectralResult {
        labels: r.labels,
        n_clusters: r.n_clusters,
        eigenvalues: r.eigenvalues,
        affinity: r.affinity,
        sigma: r.sigma,
    })
}

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<PySpectralResult>()?;
    m.add_function(wrap_pyfunction!(spectral_clustering, m)?)?;
    Ok(())
}
