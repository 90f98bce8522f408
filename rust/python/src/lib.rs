//! `manigraph._core`: thin pyo3 bindings over manigraph-core, one module per concept.

use pyo3::prelude::*;

mod arrays;
mod bocpd;
mod cluster;
mod contact;
mod errors;
mod graph;
mod haptics;
mod oracle;
mod sparse;
mod svm;

#[pymodule]
fn _core(m: &Bound<'_, PyModule>) -> PyResult<()> {
    errors::register(m)?;
    bocpd::register(m)?;
    cluster::register(m)?;
    graph::register(m)?;
    haptics::register(m)?;
    oracle::register(m)?;
    contact::register(m)?;
    sparse::register(m)?;
    svm::register(m)?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    Ok(())
}
