//! Bayesian online changepoint detection (METHODS §2): the run-length recursion, its decision
//! rules, and the conjugate models it runs over.

mod detector;
mod model;
mod niw;
mod niw_per_run;
mod normal_gamma;
mod simd;

pub use detector::{Bocpd, BocpdOptions, DecisionRule, Segmentation, Step};
pub use model::{ConjugateModel, FrameLanes, LANES, Lanes, Simd, detect_simd, has_hardware_fma};
pub use niw::{NiwModel, NiwPrior};
pub use normal_gamma::{NormalGammaModel, NormalGammaPrior};
