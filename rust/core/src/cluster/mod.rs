//! Clustering for skills and modes: spectral clustering and the k-means it ends with.

mod kmeans;
mod krylov;
mod spectral;

pub use kmeans::{canonical, kmeans};
pub use spectral::{SpectralOptions, SpectralResult, kernel_width, spectral_clustering};
