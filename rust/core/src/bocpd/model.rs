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
    /// Told by the detector, before it stores any run, whether it keeps few runs at a time
    /// (it prunes, with no large cap): a model may then store each run on its own rather than
    /// across a block's lanes, and must read its blocks that way from then on.
    fn expect_few_runs(&mut self, _few: bool) {}
    /// How many frames the detector should hand [`Self::predict_and_absorb`] at once, at
    /// most: a model whose blocks fit in L1 gains nothing from more than one.
    fn frames_per_call(&self) -> usize {
        1
    }
    /// For each frame in turn (`xs` holds them row-major) and every lane with
    /// `frames[f].counts[lane] = Some(n)`, a run holding n observations: writes `log p(x_f |
    /// run)` to `out[f][lane]`, then absorbs `x_f` into the run. With `frames[f].fresh =
    /// Some(l)`, lane l first starts over from the prior (its count must be `Some(0)`): fused
    /// into the pass, this costs far less than rewriting a lane, which touches every cache line
    /// of the block. Other lanes hold no run; their contents may change but stay finite, and
    /// their `out` is meaningless. Several frames per call let a model keep the block in cache
    /// while they pass through it; the result is the same as one call per frame.
    fn predict_and_absorb(
        &mut self,
        block: &mut [Lanes],
        frames: &[FrameLanes],
        xs: &[f64],
        out: &mut [[f64; LANES]],
    );
}

/// Which lanes of a block hold a run at one frame, and which one (if any) starts at it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FrameLanes {
    /// Observations each lane's run holds before the frame (None: no run).
    pub counts: [Option<usize>; LANES],
    /// The lane whose run starts at this frame (its count is `Some(0)`).
    pub fresh: Option<usize>,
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
