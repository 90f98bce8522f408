//! manigraph-core: the pure-Rust numerics of manigraph, free of any Python dependency.
//!
//! - [`bocpd`]: Bayesian online changepoint detection with a joint multivariate Student-t
//!   (Normal-Inverse-Wishart) model or independent Normal-Gamma channels.
//! - [`cluster`]: spectral clustering (eigengap-chosen k) and k-means++.
//! - [`contact`]: contact-state templates, slot classification and the task grammar (002).
//! - [`sparse`]: Batch-OMP sparse coding and K-SVD dictionaries (for ST-HMP, 001 §3.4).
//! - [`sthmp`]: ST-HMP and HMP features of tactile windows.
//! - [`svm`]: linear SVM by dual coordinate descent, dense or CSR input.
//! - [`graph`]: skill graphs, modes and their detector, manipulation graphs, the file format.
//! - [`haptics`]: the simulated hand's per-frame sensor read-out (F/T, electrodes, PAC).
//! - [`standardize`]: per-channel standardisation.

pub mod bocpd;
pub mod cluster;
pub mod contact;
pub mod cpu;
pub mod error;
pub mod graph;
pub mod haptics;
pub mod oracle;
pub mod rng;
pub mod sparse;
pub mod special;
pub mod standardize;
pub mod sthmp;
pub mod svm;

pub use error::{Error, Result};
