//! The one error type of the core. Every variant says what was wrong and where, so that a
//! binding can turn it into a specific exception without parsing messages.

use thiserror::Error;

/// Result alias used throughout the core.
pub type Result<T> = std::result::Result<T, Error>;

/// Errors raised by manigraph's core. None of them is ever a panic.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum Error {
    /// An array has the wrong number of rows, columns or entries.
    #[error("{name}: expected {expected}, got {found}")]
    Shape {
        name: String,
        expected: String,
        found: String,
    },

    /// A value is NaN or infinite.
    #[error("{name}: non-finite value {value} at row {row}, column {col}")]
    NonFinite {
        name: String,
        row: usize,
        col: usize,
        value: f64,
    },

    /// An input that must hold data holds none.
    #[error("{name}: {what} is empty")]
    Empty { name: String, what: String },

    /// A scalar parameter is outside its allowed range.
    #[error("{name} = {value}: {requirement}")]
    InvalidParameter {
        name: String,
        value: String,
        requirement: String,
    },

    /// A matrix that must be symmetric positive definite is not.
    #[error("{name}: {reason}")]
    NotPositiveDefinite { name: String, reason: String },

    /// A configuration names something unknown or malformed.
    #[error("{name}: {reason}")]
    Config { name: String, reason: String },

    /// A file could not be read or written, or does not hold what it should (corrupt,
    /// truncated, another kind, a newer schema).
    #[error("{path}: {reason}")]
    File { path: String, reason: String },
}

impl Error {
    pub fn invalid(
        name: impl Into<String>,
        value: impl ToString,
        requirement: impl Into<String>,
    ) -> Self {
        Error::InvalidParameter {
            name: name.into(),
            value: value.to_string(),
            requirement: requirement.into(),
        }
    }

    pub fn shape(name: impl Into<String>, expected: impl ToString, found: impl ToString) -> Self {
        Error::Shape {
            name: name.into(),
            expected: expected.to_string(),
            found: found.to_string(),
        }
    }
}

/// Checks that every value of a row-major `rows x cols` block is finite, naming the first
/// offending entry.
pub fn check_finite(name: &str, data: &[f64], cols: usize, row_offset: usize) -> Result<()> {
    match data.iter().position(|v| !v.is_finite()) {
        None => Ok(()),
        Some(i) => Err(Error::NonFinite {
            name: name.to_string(),
            row: row_offset + i / cols.max(1),
            col: i % cols.max(1),
            value: data[i],
        }),
    }
}

/// Validates a row-major block of rows of `cols` values: `cols >= 1`, at least one row, a whole
/// number of rows, and (when `finite`) no NaN or infinity. Returns the number of rows.
/// `what` names the data in the "empty" message ("the series", "the point set").
pub(crate) fn check_rows(
    name: &str,
    what: &str,
    data: &[f64],
    cols: usize,
    finite: bool,
) -> Result<usize> {
    if cols == 0 {
        return Err(Error::invalid(format!("{name} columns"), 0, "must be >= 1"));
    }
    if data.is_empty() {
        return Err(Error::Empty {
            name: name.into(),
            what: what.into(),
        });
    }
    if !data.len().is_multiple_of(cols) {
        return Err(Error::shape(
            name,
            format!("rows of {cols} values"),
            format!("{} values in all", data.len()),
        ));
    }
    if finite {
        check_finite(name, data, cols, 0)?;
    }
    Ok(data.len() / cols)
}
