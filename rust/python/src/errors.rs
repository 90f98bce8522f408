//! The core's error enum as specific Python exceptions, all subclasses of `ValueError` defined
//! with module `manigraph` (so `__module__` reads `manigraph` and they pickle).

use manigraph_core::Error;
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;

pyo3::create_exception!(
    manigraph,
    ManigraphError,
    PyValueError,
    "Base class of every error manigraph raises for bad input."
);
pyo3::create_exception!(
    manigraph,
    ShapeError,
    ManigraphError,
    "An array has the wrong number of rows, columns or entries."
);
pyo3::create_exception!(
    manigraph,
    NonFiniteError,
    ManigraphError,
    "An input holds NaN or an infinite value; the message names its row and column."
);
pyo3::create_exception!(
    manigraph,
    EmptyInputError,
    ManigraphError,
    "An input that must hold data (a series, a demonstration) holds none."
);
pyo3::create_exception!(
    manigraph,
    InvalidParameterError,
    ManigraphError,
    "A parameter lies outside its allowed range."
);
pyo3::create_exception!(
    manigraph,
    NotPositiveDefiniteError,
    InvalidParameterError,
    "A matrix that must be symmetric positive definite is not."
);
pyo3::create_exception!(
    manigraph,
    ConfigError,
    ManigraphError,
    "A configuration names something unknown or holds a malformed value."
);
pyo3::create_exception!(
    manigraph,
    GraphFileError,
    ManigraphError,
    "A graph file is missing, corrupt, truncated, of another kind or from a newer schema."
);
pyo3::create_exception!(
    manigraph,
    InternalError,
    ManigraphError,
    "A bug inside manigraph, caught before it could crash the interpreter; please report it."
);

/// Converts a core error into its Python exception.
pub fn to_py(err: Error) -> PyErr {
    let msg = err.to_string();
    match err {
        Error::Shape { .. } => ShapeError::new_err(msg),
        Error::NonFinite { .. } => NonFiniteError::new_err(msg),
        Error::Empty { .. } => EmptyInputError::new_err(msg),
        Error::InvalidParameter { .. } => InvalidParameterError::new_err(msg),
        Error::NotPositiveDefinite { .. } => NotPositiveDefiniteError::new_err(msg),
        Error::Config { .. } => ConfigError::new_err(msg),
        Error::File { .. } => GraphFileError::new_err(msg),
    }
}

/// Runs core code so that neither an error nor a panic crosses into Python unconverted.
pub fn guarded<T>(f: impl FnOnce() -> manigraph_core::Result<T>) -> PyResult<T> {
    match std::panic::catch_unwind(std::panic::AssertUnwindSafe(f)) {
        Ok(Ok(v)) => Ok(v),
        Ok(Err(e)) => Err(to_py(e)),
        Err(payload) => {
            let what = payload
                .downcast_ref::<&str>()
                .map(|s| s.to_string())
                .or_else(|| payload.downcast_ref::<String>().cloned())
                .unwrap_or_else(|| "unknown panic".into());
            Err(InternalError::new_err(format!("internal error: {what}")))
        }
    }
}

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    let py = m.py();
    m.add("ManigraphError", py.get_type::<ManigraphError>())?;
    m.add("ShapeError", py.get_type::<ShapeError>())?;
    m.add("NonFiniteError", py.get_type::<NonFiniteError>())?;
    m.add("EmptyInputError", py.get_type::<EmptyInputError>())?;
    m.add(
        "InvalidParameterError",
        py.get_type::<InvalidParameterError>(),
    )?;
    m.add(
        "NotPositiveDefiniteError",
        py.get_type::<NotPositiveDefiniteError>(),
    )?;
    m.add("ConfigError", py.get_type::<ConfigError>())?;
    m.add("GraphFileError", py.get_type::<GraphFileError>())?;
    m.add("InternalError", py.get_type::<InternalError>())?;
    Ok(())
}
