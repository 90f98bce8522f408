//! Conversions between numpy arrays and the core's row-major slices, with shape errors that
//! name the argument.

use std::borrow::Cow;

use manigraph_core::Error;
use numpy::{PyArray1, PyArray2, PyArrayMethods, PyReadonlyArray, PyUntypedArrayMethods};
use pyo3::prelude::*;

use crate::errors::{ShapeError, to_py};

/// A float64 vector from any array-like of one dimension.
pub fn vector(py: Python<'_>, name: &str, obj: &Bound<'_, PyAny>) -> PyResult<Vec<f64>> {
    let arr = as_float_array(py, name, obj)?;
    let arr = arr.cast_into::<PyArray1<f64>>().map_err(|_| {
        let ndim = obj
            .getattr("ndim")
            .ok()
            .and_then(|n| n.extract::<usize>().ok());
        ShapeError::new_err(format!(
            "{name}: expected a 1-D array, got {}",
            ndim.map_or("something else".to_string(), |n| format!("{n}-D"))
        ))
    })?;
    Ok(arr.readonly().as_array().iter().copied().collect())
}

/// A row-major float64 matrix `(rows, cols)` from any 2-D array-like, copied.
pub fn matrix(
    py: Python<'_>,
    name: &str,
    obj: &Bound<'_, PyAny>,
) -> PyResult<(Vec<f64>, usize, usize)> {
    with_matrix(py, name, obj, |values, rows, cols| {
        Ok((values.into_owned(), rows, cols))
    })
}

/// `f` on a 2-D array-like's values, row-major, with its shape: a C-contiguous float64 array
/// is lent in place (no copy of a long series), anything else copied once.
pub fn with_matrix<R>(
    py: Python<'_>,
    name: &str,
    obj: &Bound<'_, PyAny>,
    f: impl FnOnce(Cow<'_, [f64]>, usize, usize) -> PyResult<R>,
) -> PyResult<R> {
    let arr = as_float_array(py, name, obj)?;
    let ndim: usize = arr.getattr("ndim")?.extract()?;
    let arr = arr.cast_into::<PyArray2<f64>>().map_err(|_| {
        ShapeError::new_err(format!("{name}: expected a 2-D array (T, d), got {ndim}-D"))
    })?;
    let ro = arr.readonly();
    let (rows, cols) = (ro.shape()[0], ro.shape()[1]);
    match ro.as_slice() {
        Ok(s) if ro.is_c_contiguous() => f(Cow::Borrowed(s), rows, cols),
        _ => f(Cow::Owned(row_major(&ro)), rows, cols),
    }
}

/// The array's values in row-major (C) order. `as_slice` alone would not do: it also lends a
/// Fortran-ordered buffer, whose memory runs column by column, so a transposed or
/// column-indexed array would be read scrambled. Only a C-contiguous buffer is copied whole.
fn row_major<D: numpy::ndarray::Dimension>(ro: &PyReadonlyArray<'_, f64, D>) -> Vec<f64> {
    match ro.as_slice() {
        Ok(s) if ro.is_c_contiguous() => s.to_vec(),
        _ => ro.as_array().iter().copied().collect(),
    }
}

fn as_float_array<'py>(
    py: Python<'py>,
    name: &str,
    obj: &Bound<'py, PyAny>,
) -> PyResult<Bound<'py, PyAny>> {
    let np = py.import("numpy")?;
    np.call_method1("asarray", (obj, "float64")).map_err(|e| {
        to_py(Error::Shape {
            name: name.to_string(),
            expected: "an array of numbers".into(),
            found: format!("something numpy cannot read as float64 ({e})"),
        })
    })
}

/// A row-major float64 block `(a, b, c)` from any 3-D array-like.
pub fn tensor3(
    py: Python<'_>,
    name: &str,
    obj: &Bound<'_, PyAny>,
) -> PyResult<(Vec<f64>, [usize; 3])> {
    let arr = as_float_array(py, name, obj)?;
    let ndim: usize = arr.getattr("ndim")?.extract()?;
    let arr = arr
        .cast_into::<numpy::PyArray3<f64>>()
        .map_err(|_| ShapeError::new_err(format!("{name}: expected a 3-D array, got {ndim}-D")))?;
    let ro = arr.readonly();
    let s = ro.shape();
    let shape = [s[0], s[1], s[2]];
    Ok((row_major(&ro), shape))
}
