//! manigraph-core: the pure-Rust numerics of manigraph, free of any Python dependency.
//!
//! - [`bocpd`]: Bayesian online changepoint detection with a joint multivariate Student-t
//!   (Normal-Inverse-Wishart) model or independent Normal-Gamma channels.
//! - [`standardize`]: per-modality standardisation and per-modality priors.

pub mod bocpd;
pub mod error;
pub mod special;
pub mod standardize;

pub use error::{Error, Result};
