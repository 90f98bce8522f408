//! Python access to Batch-OMP and K-SVD; the estimator wrapper is in `manigraph/sparse.py`.

use manigraph_core::Error;
use manigraph_core::sparse::{self as core, KsvdOptions};
use manigraph_core::sthmp::{self, ArrayShape};
use numpy::{IntoPyArray, PyArray1, PyArray2};
use pyo3::prelude::*;

use crate::arrays::matrix;
use crate::errors::{guarded, to_py};

/// Sparse codes (n, m) of the rows of X (n, f) over a dictionary (m, f) with unit-norm rows,
/// at most `n_nonzero_coefs` nonzeros each (Batch-OMP; the GIL is released meanwhile).
#[pyfunction]
#[pyo3(signature = (x, dictionary, n_nonzero_coefs))]
fn sparse_encode<'py>(
    py: Python<'py>,
    x: &Bound<'_, PyAny>,
    dictionary: &Bound<'_, PyAny>,
    n_nonzero_coefs: usize,
) -> PyResult<Bound<'py, PyArray2<f64>>> {
    let (x, n, f) = matrix(py, "X", x)?;
    let (d, m, fd) = matrix(py, "dictionary", dictionary)?;
    if fd != f {
        return Err(to_py(Error::shape(
            "dictionary",
            format!("atoms of {f} features, like X"),
            format!("{fd} features"),
        )));
    }
    let codes = py.detach(|| guarded(|| core::batch_omp(&x, n, &d, m, f, n_nonzero_coefs)))?;
    Ok(numpy::ndarray::Array2::from_shape_vec((n, m), codes)
        .expect("n x m by construction")
        .into_pyarray(py))
}

/// Learns a (n_atoms, f) dictionary from the rows of X by K-SVD; returns it with the RMS
/// reconstruction error after each iteration.
#[pyfunction]
#[pyo3(signature = (x, n_atoms=100, sparsity=4, n_iter=10, seed=0))]
fn ksvd<'py>(
    py: Python<'py>,
    x: &Bound<'_, PyAny>,
    n_atoms: usize,
    sparsity: usize,
    n_iter: usize,
    seed: u64,
) -> PyResult<(Bound<'py, PyArray2<f64>>, Vec<f64>)> {
    let (x, n, f) = matrix(py, "X", x)?;
    let options = KsvdOptions {
        atoms: n_atoms,
        sparsity,
        iterations: n_iter,
        seed,
    };
    let (dict, errors) = py.detach(|| guarded(|| core::ksvd(&x, n, f, &options)))?;
    let dict = numpy::ndarray::Array2::from_shape_vec((n_atoms, f), dict)
        .expect("atoms x f by construction")
        .into_pyarray(py);
    Ok((dict, errors))
}

fn window_of(py: Python<'_>, window: &Bound<'_, PyAny>) -> PyResult<(Vec<f64>, ArrayShape)> {
    let arr = py
        .import("numpy")?
        .call_method1("ascontiguousarray", (window, "float64"))?;
    let ndim: usize = arr.getattr("ndim")?.extract()?;
    if ndim != 3 {
        return Err(to_py(Error::shape(
            "window",
            "a 3-D array (frames, height, width)",
            format!("{ndim}-D"),
        )));
    }
    let shape: (usize, usize, usize) = arr.getattr("shape")?.extract()?;
    let flat = arr.call_method1("reshape", (-1,))?;
    let data = crate::arrays::vector(py, "window", &flat)?;
    Ok((
        data,
        ArrayShape {
            frames: shape.0,
            height: shape.1,
            width: shape.2,
        },
    ))
}

type Pooling =
    fn(&[f64], ArrayShape, &[f64], usize, usize, usize) -> manigraph_core::Result<Vec<f64>>;

/// Reads the window and dictionary, then runs one of the core's pooled feature extractors.
fn pooled_features<'py>(
    py: Python<'py>,
    window: &Bound<'_, PyAny>,
    dictionary: &Bound<'_, PyAny>,
    sparsity: usize,
    patch: usize,
    features: Pooling,
) -> PyResult<Bound<'py, PyArray1<f64>>> {
    let (data, shape) = window_of(py, window)?;
    let (d, atoms, _) = matrix(py, "dictionary", dictionary)?;
    let f = py.detach(|| guarded(|| features(&data, shape, &d, atoms, patch, sparsity)))?;
    Ok(f.into_pyarray(py))
}

/// ST-HMP features (14 spatial x 15 temporal cells x atoms x 2 signs) of a (frames, height,
/// width) window of one tactile array, coding every `patch x patch` neighbourhood over a
/// dictionary (atoms, patch * patch) with `sparsity` nonzeros.
#[pyfunction]
#[pyo3(signature = (window, dictionary, sparsity=4, patch=3))]
fn st_hmp_features<'py>(
    py: Python<'py>,
    window: &Bound<'_, PyAny>,
    dictionary: &Bound<'_, PyAny>,
    sparsity: usize,
    patch: usize,
) -> PyResult<Bound<'py, PyArray1<f64>>> {
    pooled_features(py, window, dictionary, sparsity, patch, sthmp::st_hmp)
}

/// HMP features (the baseline): per-frame spatial pyramid pooling, frames concatenated.
#[pyfunction]
#[pyo3(signature = (window, dictionary, sparsity=4, patch=3))]
fn hmp_features<'py>(
    py: Python<'py>,
    window: &Bound<'_, PyAny>,
    dictionary: &Bound<'_, PyAny>,
    sparsity: usize,
    patch: usize,
) -> PyResult<Bound<'py, PyArray1<f64>>> {
    pooled_features(py, window, dictionary, sparsity, patch, sthmp::hmp)
}

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(st_hmp_features, m)?)?;
    m.add_function(wrap_pyfunction!(hmp_features, m)?)?;
    m.add_function(wrap_pyfunction!(sparse_encode, m)?)?;
    m.add_function(wrap_pyfunction!(ksvd, m)?)?;
    Ok(())
}
