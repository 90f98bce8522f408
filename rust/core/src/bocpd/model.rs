//! What BOCPD needs from a conjugate observation model, and the FMA switch its kernels share.

/// A conjugate model whose per-run sufficient statistics live in a flat slot of `f64`s, so that
/// the detector can keep thousands of runs in one arena without allocating per step.
pub trait ConjugateModel: Send {
    /// Dimension of one observation.
    fn dim(&self) -> usize;
    /// Number of `f64`s in one run's slot.
    fn slot_len(&self) -> usize;
    /// Writes the prior's statistics (a run with no observations) into `slot`.
    fn write_prior(&self, slot: &mut [f64]);
    /// `log p(x | prior)`, without touching any run.
    fn prior_log_predictive(&mut self, x: &[f64]) -> f64;
    /// `log p(x | run)` for a run holding `n` observations, then absorbs `x` into the run.
    fn predict_and_absorb(&mut self, slot: &mut [f64], n: usize, x: &[f64]) -> f64;
}

/// Fused multiply-add, resolved at compile time: the hardware instruction inside kernels
/// compiled for FMA, plain arithmetic elsewhere (`f64::mul_add` without the instruction is a
/// slow library call).
pub trait Fma {
    fn fma(a: f64, b: f64, c: f64) -> f64;
}

pub struct HardwareFma;
pub struct SoftwareFma;

impl Fma for HardwareFma {
    #[inline(always)]
    fn fma(a: f64, b: f64, c: f64) -> f64 {
        a.mul_add(b, c)
    }
}

impl Fma for SoftwareFma {
    #[inline(always)]
    fn fma(a: f64, b: f64, c: f64) -> f64 {
        a * b + c
    }
}

/// Whether this CPU runs the AVX2 + FMA kernels.
pub fn has_hardware_fma() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        std::is_x86_feature_detected!("avx2") && std::is_x86_feature_detected!("fma")
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        false
    }
}
