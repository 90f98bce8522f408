//! Python access to the linear SVM; the scikit-learn-style `LinearSVC` is in
//! `manigraph/svm.py`, which picks the dense or the CSR entry points.

use manigraph_core::Error;
use manigraph_core::svm::{self as core, Rows, SvmOptions};
use numpy::{IntoPyArray, PyArray1, PyArray2, PyArrayMethods, PyReadonlyArray1};
use pyo3::prelude::*;

use crate::arrays::{matrix, vector};
use crate::errors::{guarded, to_py};

/// CSR offsets, read as int64 without a float detour (a few thousand of them: copied).
fn index_vec(py: Python<'_>, name: &str, obj: &Bound<'_, PyAny>) -> PyResult<Vec<usize>> {
    let arr = contiguous::<i64>(py, name, obj, "int64")?;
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

/// A 1-D contiguous numpy array of `dtype`; numpy converts only when it must, so a float64
/// `X.data` and a uint32 view of scipy's int32 `X.indices` are borrowed as they are.
fn contiguous<'py, T: numpy::Element>(
    py: Python<'py>,
    name: &str,
    obj: &Bound<'py, PyAny>,
    dtype: &str,
) -> PyResult<Bound<'py, PyArray1<T>>> {
    py.import("numpy")?
        .call_method1("ascontiguousarray", (obj, dtype))
        .map_err(|e| {
            to_py(Error::shape(
                name,
                format!("a 1-D {dtype} array"),
                e.to_string(),
            ))
        })?
        .cast_into::<PyArray1<T>>()
        .map_err(|_| {
            to_py(Error::shape(
                name,
                format!("a 1-D {dtype} array"),
                "something else",
            ))
        })
}

/// A CSR matrix whose values and column indices stay in numpy's memory (tens of millions of
/// entries for the goal detectors' features: copying them cost more than the training).
struct Csr<'py> {
    data: PyReadonlyArray1<'py, f64>,
    indices: PyReadonlyArray1<'py, u32>,
    indptr: Vec<usize>,
    rows: usize,
    cols: usize,
}

impl<'py> Csr<'py> {
    fn read(
        py: Python<'py>,
        data: &Bound<'py, PyAny>,
        indices: &Bound<'py, PyAny>,
        indptr: &Bound<'py, PyAny>,
        shape: (usize, usize),
    ) -> PyResult<Self> {
        Ok(Self {
            data: contiguous::<f64>(py, "X.data", data, "float64")?.readonly(),
            indices: contiguous::<u32>(py, "X.indices", indices, "uint32")?.readonly(),
            indptr: index_vec(py, "X.indptr", indptr)?,
            rows: shape.0,
            cols: shape.1,
        })
    }
    fn rows(&self) -> PyResult<Rows<'_>> {
        let strided = |name: &str| to_py(Error::shape(name, "a contiguous array", "a strided one"));
        Ok(Rows::Csr {
            data: self.data.as_slice().map_err(|_| strided("X.data"))?,
            indices: self.indices.as_slice().map_err(|_| strided("X.indices"))?,
            indptr: &self.indptr,
            rows: self.rows,
            cols: self.cols,
        })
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
        let rows = csr.rows()?;
        let y = labels(py, y)?;
        let options = SvmOptions {
            c,
            tol,
            max_iter,
            seed,
            ..SvmOptions::default()
        };
        let inner = py.detach(|| guarded(|| core::LinearSvm::fit(rows, &y, &options)))?;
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
        let rows = csr.rows()?;
        let out = py.detach(|| guarded(|| self.inner.decision_function(rows)))?;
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
