//! Python access to the linear SVM; the scikit-learn-style `LinearSVC` is in
//! `manigraph/svm.py`, which picks the dense or the CSR entry points.

use manigraph_core::Error;
use manigraph_core::svm::{self as core, Rows, SvmOptions};
use numpy::{IntoPyArray, PyArray1, PyArray2, PyArrayMethods};
use pyo3::prelude::*;

use crate::arrays::{matrix, vector};
use crate::errors::{guarded, to_py};

/// Integer index arrays (CSR indices and offsets), read as int64 without a float detour.
fn index_vec(py: Python<'_>, name: &str, obj: &Bound<'_, PyAny>) -> PyResult<Vec<usize>> {
    let arr = py
        .import("numpy")?
        .call_method1("ascontiguousarray", (obj, "int64"))?
        .cast_into::<numpy::PyArray1<i64>>()
        .map_err(|_| to_py(Error::shape(name, "a 1-D integer array", "something else")))?;
    let ro = arr.readonly();
    ro.as_slice()
        .map_err(|_| to_py(Error::shape(name, "a contiguous array", "a strided one")))?
        .iter()
        .map(|&v| {
            usize::try_from(v)
                .map_err(|_| to_py(Error::invalid(name, v, "must hold non-negative integers")))
        })
        .collect()
}

struct Csr {
    data: Vec<f64>,
    indices: Vec<usize>,
    indptr: Vec<usize>,
    rows: usize,
    cols: usize,
}

impl Csr {
    fn read(
        py: Python<'_>,
        data: &Bound<'_, PyAny>,
        indices: &Bound<'_, PyAny>,
        indptr: &Bound<'_, PyAny>,
        shape: (usize, usize),
    ) -> PyResult<Self> {
        Ok(Self {
            data: vector(py, "X.data", data)?,
            indices: index_vec(py, "X.indices", indices)?,
            indptr: index_vec(py, "X.indptr", indptr)?,
            rows: shape.0,
            cols: shape.1,
        })
    }
    fn rows(&self) -> Rows<'_> {
        Rows::Csr {
            data: &self.data,
            indices: &self.indices,
            indptr: &self.indptr,
            rows: self.rows,
            cols: self.cols,
        }
    }
}

fn labels(py: Python<'_>, y: &Bound<'_, PyAny>) -> PyResult<Vec<i64>> {
    vector(py, "y", y)?
        .into_iter()
        .map(|v| {
            if v.fract() == 0.0 {
                Ok(v as i64)
            } else {
                Err(to_py(Error::invalid("y", v, "labels must be integers")))
            }
        })
        .collect()
}

/// A fitted linear SVM (squared hinge, dual coordinate descent).
#[pyclass(module = "manigraph", name = "LinearSvmModel", frozen)]
pub struct PyLinearSvm {
    inner: core::LinearSvm,
}

#[pymethods]
impl PyLinearSvm {
    #[staticmethod]
    #[pyo3(signature = (x, y, c=1.0, tol=1e-4, max_iter=1000, seed=0))]
    #[allow(clippy::too_many_arguments)]
    fn fit_dense(
        py: Python<'_>,
        x: &Bound<'_, PyAny>,
        y: &Bound<'_, PyAny>,
        c: f64,
        tol: f64,
        max_iter: usize,
        seed: u64,
    ) -> PyResult<Self> {
        let (data, rows, cols) = matrix(py, "X", x)?;
        let y = labels(py, y)?;
        let options = SvmOptions {
            c,
            tol,
            max_iter,
            seed,
            ..SvmOptions::default()
        };
        let inner = py.detach(|| {
            guarded(|| {
                core::LinearSvm::fit(
                    Rows::Dense {
                        data: &data,
                        rows,
                        cols,
                    },
                    &y,
                    &options,
                )
            })
        })?;
        Ok(Self { inner })
    }

    #[staticmethod]
    #[pyo3(signature = (data, indices, indptr, shape, y, c=1.0, tol=1e-4, max_iter=1000, seed=0))]
    #[allow(clippy::too_many_arguments)]
    fn fit_csr(
        py: Python<'_>,
        data: &Bound<'_, PyAny>,
        indices: &Bound<'_, PyAny>,
        indptr: &Bound<'_, PyAny>,
        shape: (usize, usize),
        y: &Bound<'_, PyAny>,
        c: f64,
        tol: f64,
        max_iter: usize,
        seed: u64,
    ) -> PyResult<Self> {
        let csr = Csr::read(py, data, indices, indptr, shape)?;
        let y = labels(py, y)?;
        let options = SvmOptions {
            c,
            tol,
            max_iter,
            seed,
            ..SvmOptions::default()
        };
        let inner = py.detach(|| guarded(|| core::LinearSvm::fit(csr.rows(), &y, &options)))?;
        Ok(Self { inner })
    }

    fn decision_dense<'py>(
        &self,
        py: Python<'py>,
        x: &Bound<'_, PyAny>,
    ) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let (data, rows, cols) = matrix(py, "X", x)?;
        let out = guarded(|| {
            self.inner.decision_function(Rows::Dense {
                data: &data,
                rows,
                cols,
            })
        })?;
        self.shape(py, out, rows)
    }

    fn decision_csr<'py>(
        &self,
        py: Python<'py>,
        data: &Bound<'_, PyAny>,
        indices: &Bound<'_, PyAny>,
        indptr: &Bound<'_, PyAny>,
        shape: (usize, usize),
    ) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let csr = Csr::read(py, data, indices, indptr, shape)?;
        let out = guarded(|| self.inner.decision_function(csr.rows()))?;
        self.shape(py, out, shape.0)
    }

    #[getter]
    fn classes<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<i64>> {
        self.inner.classes.clone().into_pyarray(py)
    }
    #[getter]
    fn coef<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        let models = self.inner.intercepts.len();
        let cols = self.inner.weights.len() / models;
        numpy::ndarray::Array2::from_shape_vec((models, cols), self.inner.weights.clone())
            .expect("models x cols by construction")
            .into_pyarray(py)
    }
    #[getter]
    fn intercept<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        self.inner.intercepts.clone().into_pyarray(py)
    }
    #[getter]
    fn n_iter(&self) -> Vec<usize> {
        self.inner.iterations.clone()
    }
}

impl PyLinearSvm {
    fn shape<'py>(
        &self,
        py: Python<'py>,
        out: Vec<f64>,
        rows: usize,
    ) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let models = self.inner.intercepts.len();
        Ok(numpy::ndarray::Array2::from_shape_vec((rows, models), out)
            .expect("rows x models by construction")
            .into_pyarray(py))
    }
}

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<PyLinearSvm>()?;
    Ok(())
}
