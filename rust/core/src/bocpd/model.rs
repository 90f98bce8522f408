//! What BOCPD needs from a conjugate observation model, and the SIMD plumbing its kernels share.
//!
//! Runs are stored in blocks of [`LANES`] runs, structure-of-arrays: element e of every run in a
//! block sits in one [`Lanes`] vector. A kernel then updates `LANES` runs with each vector
//! instruction, and the serial recurrence inside a rank-one update (one column after another)
//! is shared by `LANES` runs instead of stalling each of them alone.

/// Runs per block: one AVX-512 register of f64, or two AVX2 registers.
pub const LANES: usize = 8;

/// One element of a block: the same statistic of each of the block's runs.
#[derive(Debug, Clone, Copy, PartialEq)]
#[repr(C, align(64))]
pub struct Lanes(pub [f64; LANES]);

impl Lanes {
    pub const ZERO: Lanes = Lanes([0.0; LANES]);

    #[inline(always)]
    pub fn splat(v: f64) -> Self {
        Lanes([v; LANES])
    }

    #[inline(always)]
    pub fn map(self, f: impl Fn(f64) -> f64) -> Self {
        let mut out = [0.0; LANES];
        for (o, v) in out.iter_mut().zip(self.0) {
            *o = f(v);
        }
        Lanes(out)
    }

    #[inline(always)]
    pub fn zip(self, other: Self, f: impl Fn(f64, f64) -> f64) -> Self {
        let mut out = [0.0; LANES];
        for ((o, a), b) in out.iter_mut().zip(self.0).zip(other.0) {
            *o = f(a, b);
        }
        Lanes(out)
    }
}

impl std::ops::Add for Lanes {
    type Output = Lanes;
    #[inline(always)]
    fn add(self, o: Lanes) -> Lanes {
        self.zip(o, |a, b| a + b)
    }
}
impl std::ops::Sub for Lanes {
    type Output = Lanes;
    #[inline(always)]
    fn sub(self, o: Lanes) -> Lanes {
        self.zip(o, |a, b| a - b)
    }
}
impl std::ops::Mul for Lanes {
    type Output = Lanes;
    #[inline(always)]
    fn mul(self, o: Lanes) -> Lanes {
        self.zip(o, |a, b| a * b)
    }
}
impl std::ops::Div for Lanes {
    type Output = Lanes;
    #[inline(always)]
    fn div(self, o: Lanes) -> Lanes {
        self.zip(o, |a, b| a / b)
    }
}

/// A conjugate model whose per-run sufficient statistics live in blocks of [`LANES`] runs, so
/// that the detector keeps thousands of runs in one arena without allocating per step.
pub trait ConjugateModel: Send {
    /// Dimension of one observation.
    fn dim(&self) -> usize;
    /// Number of [`Lanes`] in one block.
    fn block_len(&self) -> usize;
    /// The prior's statistics (a run with no observations), one value per block element.
    fn prior_slot(&self) -> &[f64];
    /// Writes the prior's statistics into one lane of a block.
    fn write_prior(&self, block: &mut [Lanes], lane: usize) {
        for (e, v) in block.iter_mut().zip(self.prior_slot()) {
            e.0[lane] = *v;
        }
    }
    /// For every lane with `counts[lane] = Some(n)`, a run holding n observations: writes
    /// `log p(x | run)` to `out[lane]`, then absorbs `x` into the run. With `fresh = Some(l)`,
    /// lane l first starts over from the prior (its `counts` entry must be `Some(0)`): fused into
    /// the pass, this costs far less than rewriting a lane, which touches every cache line of
    /// the block. Other lanes hold no run; their contents may change but stay finite, and their
    /// `out` is meaningless.
    fn predict_and_absorb(
        &mut self,
        block: &mut [Lanes],
        counts: &[Option<usize>; LANES],
        fresh: Option<usize>,
        x: &[f64],
        out: &mut [f64; LANES],
    );
}

/// The instruction sets the kernels are compiled for, best first.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Simd {
    Avx512,
    Avx2,
    Portable,
}

/// What this CPU runs.
pub fn detect_simd() -> Simd {
    #[cfg(target_arch = "x86_64")]
    {
        if std::is_x86_feature_detected!("avx512f") && std::is_x86_feature_detected!("fma") {
            return Simd::Avx512;
        }
        if std::is_x86_feature_detected!("avx2") && std::is_x86_feature_detected!("fma") {
            return Simd::Avx2;
        }
    }
    Simd::Portable
}

/// Whether this CPU runs the FMA kernels at all.
pub fn has_hardware_fma() -> bool {
    detect_simd() != Simd::Portable
}
