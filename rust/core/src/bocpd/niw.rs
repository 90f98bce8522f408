//! The joint multivariate model: a Normal-Inverse-Wishart prior whose posterior predictive is a
//! multivariate Student-t (Turner et al.; 001 §3.3).
//!
//! Each run keeps the Cholesky factor `L` of its scale matrix `Psi`. Absorbing an observation
//! is a rank-one update `Psi' = Psi + kappa/(kappa+1) w w^T` with `w = x - mean`, done in one
//! fused pass that also performs the forward solve `z = L^-1 w` the predictive needs: O(d^2)
//! per run length per step and never a refactorisation.
//!
//! The fused pass uses one identity: if the update vector is `a w`, the classic rank-one
//! algorithm keeps it proportional to the partially solved `w`, with `1/a_k^2 = 1/a_0^2 +
//! sum_{j<k} z_j^2`. So one vector does both jobs, and the Mahalanobis term of the predictive
//! equals the log-determinant increment: one logarithm per run length per step.
//!
//! Columns are stored scaled, `L[:, k] = s_k M[:, k]`, and the update writes `M` and `s`: the
//! new column is `t_k (b_k L[:, k] + z_k w)` with `t_k = 1/sqrt(b_k b_{k+1})`, so storing
//! `b_k L[:, k] + z_k w` and `s_k = t_k` takes the square root and the division off the serial
//! column recurrence (they wait for nothing later and overlap the next columns).
//!
//! This layout, runs across a block's lanes, serves the exact and capped modes, which keep
//! many runs. A detector that keeps few (the pruned default) gets each run stored on its own
//! from 16 dimensions on: `niw_per_run`.

use crate::error::{Error, Result, check_finite};
use crate::special::ln_gamma;

use super::model::{ConjugateModel, FrameLanes, LANES, Lanes, Simd, detect_simd};
use super::niw_per_run::PerRun;
use super::simd::{self, Vector};

/// Normal-Inverse-Wishart prior `NIW(mean, kappa, dof, scale)` over a d-dimensional mean and
/// covariance. `E[Sigma] = scale / (dof - d - 1)` for `dof > d + 1`.
#[derive(Debug, Clone, PartialEq)]
pub struct NiwPrior {
    mean: Vec<f64>,
    kappa: f64,
    dof: f64,
    /// Row-major d x d, symmetric positive definite.
    scale: Vec<f64>,
}

impl NiwPrior {
    /// Validates and builds a prior. `scale` is row-major `d x d`.
    pub fn new(mean: Vec<f64>, kappa: f64, dof: f64, scale: Vec<f64>) -> Result<Self> {
        let d = mean.len();
        if d == 0 {
            return Err(Error::Empty {
                name: "mean".into(),
                what: "the prior mean".into(),
            });
        }
        check_finite("mean", &mean, d, 0)?;
        if !(kappa.is_finite() && kappa > 0.0) {
            return Err(Error::invalid("kappa", kappa, "must be finite and > 0"));
        }
        if !(dof.is_finite() && dof > d as f64 - 1.0) {
            return Err(Error::invalid(
                "dof",
                dof,
                format!("must be finite and > d - 1 = {}", d - 1),
            ));
        }
        if scale.len() != d * d {
            return Err(Error::shape(
                "scale",
                format!("a {d} x {d} matrix ({} entries)", d * d),
                format!("{} entries", scale.len()),
            ));
        }
        check_finite("scale", &scale, d, 0)?;
        for i in 0..d {
            for j in 0..i {
                let (a, b) = (scale[i * d + j], scale[j * d + i]);
                if (a - b).abs() > 1e-10 * (1.0 + a.abs().max(b.abs())) {
                    return Err(Error::NotPositiveDefinite {
                        name: "scale".into(),
                        reason: format!(
                            "not symmetric: scale[{i}, {j}] = {a} but scale[{j}, {i}] = {b}"
                        ),
                    });
                }
            }
        }
        cholesky_packed(&scale, d)?;
        Ok(Self {
            mean,
            kappa,
            dof,
            scale,
        })
    }

    /// A prior for standardised signals (zero mean, unit variance per channel).
    ///
    /// `dof = 2d + 2` keeps the covariance estimate of a young run well conditioned, so that a
    /// handful of frames in 50 dimensions does not look like a new segment (priors with `dof`
    /// near `d` make every run overconfident and fire false changepoints). `E[Sigma] = 0.1 I`:
    /// within a segment, a standardised channel varies much less than across segments.
    /// `kappa = 0.1`: the prior mean is weak, so any segment level is plausible.
    pub fn default_for(d: usize) -> Result<Self> {
        if d == 0 {
            return Err(Error::invalid("d", d, "must be >= 1"));
        }
        let dof = 2.0 * d as f64 + 2.0;
        let variance = 0.1 * (dof - d as f64 - 1.0);
        let mut scale = vec![0.0; d * d];
        for i in 0..d {
            scale[i * d + i] = variance;
        }
        Self::new(vec![0.0; d], 0.1, dof, scale)
    }

    pub fn dim(&self) -> usize {
        self.mean.len()
    }
    pub fn mean(&self) -> &[f64] {
        &self.mean
    }
    pub fn kappa(&self) -> f64 {
        self.kappa
    }
    pub fn dof(&self) -> f64 {
        self.dof
    }
    /// Row-major d x d.
    pub fn scale(&self) -> &[f64] {
        &self.scale
    }
}

/// Cholesky factor of a row-major SPD matrix, packed column by column (lower triangle).
fn cholesky_packed(a: &[f64], d: usize) -> Result<Vec<f64>> {
    let mut l = vec![0.0; d * d];
    for j in 0..d {
        let mut diag = a[j * d + j];
        for k in 0..j {
            diag -= l[j * d + k] * l[j * d + k];
        }
        if diag.is_nan() || diag <= 0.0 || !diag.is_finite() {
            return Err(Error::NotPositiveDefinite {
                name: "scale".into(),
                reason: format!("not positive definite (pivot {j} is {diag:e})"),
            });
        }
        let ljj = diag.sqrt();
        l[j * d + j] = ljj;
        for i in j + 1..d {
            let mut v = a[i * d + j];
            for k in 0..j {
                v -= l[i * d + k] * l[j * d + k];
            }
            l[i * d + j] = v / ljj;
        }
    }
    let mut packed = Vec::with_capacity(d * (d + 1) / 2);
    for j in 0..d {
        for i in j..d {
            packed.push(l[i * d + j]);
        }
    }
    Ok(packed)
}

/// The NIW observation model for BOCPD: a block holds, for `LANES` runs at once,
/// `[mean (d) | D (d) | log det Psi (1) | L below its unit diagonal, packed by rows
/// (d(d-1)/2)]`, the scale as `Psi = L D L^T`.
///
/// Why `L D L^T` and not a Cholesky factor: its rank-one update (Gill, Golub, Murray and
/// Saunders' method C1) takes two fused multiply-adds per element and one division per column,
/// where the Cholesky update takes three operations per element and a square root and a
/// division per column; across a block's lanes the per-element work is what counts.
#[derive(Debug, Clone)]
pub struct NiwModel {
    prior: NiwPrior,
    prior_slot: Vec<f64>,
    /// The prior as a scaled Cholesky factor, the layout [`PerRun`] starts from:
    /// `[mean (d) | 1/L_kk (d) | column scales, all 1 (d) | log det Psi (1) | L packed by
    /// columns (d(d+1)/2)]`.
    cholesky_prior: Vec<f64>,
    /// `log_const[n]`: the part of the log predictive that depends only on the run's count n.
    log_const: Vec<f64>,
    /// Per frame of a pass (`F x d` each): the residuals `x - mean` of a block's runs, then
    /// their forward solves; the columns' `-p` and `beta` (see [`absorb`]).
    scratch: Vec<Lanes>,
    simd: Simd,
    /// Set when the detector keeps few runs: each run stored on its own (see `niw_per_run`)
    /// instead of across a block's lanes.
    per_run: Option<Box<PerRun>>,
}

impl NiwModel {
    pub fn new(prior: NiwPrior) -> Self {
        let d = prior.dim();
        let chol = cholesky_packed(&prior.scale, d).expect("validated by NiwPrior::new");
        let diag: Vec<f64> = (0..d).map(|k| chol[packed_offset(d, k)]).collect();
        let logdet: f64 = diag.iter().map(|l| 2.0 * l.ln()).sum();

        let mut slot = Vec::with_capacity(slot_len(d));
        slot.extend_from_slice(&prior.mean);
        slot.extend(diag.iter().map(|l| l * l));
        slot.push(logdet);
        for i in 1..d {
            slot.extend((0..i).map(|k| chol[packed_offset(d, k) + i - k] / diag[k]));
        }

        let mut cholesky_prior = Vec::with_capacity(3 * d + 1 + chol.len());
        cholesky_prior.extend_from_slice(&prior.mean);
        cholesky_prior.extend(diag.iter().map(|l| 1.0 / l));
        cholesky_prior.extend(std::iter::repeat_n(1.0, d));
        cholesky_prior.push(logdet);
        cholesky_prior.extend_from_slice(&chol);
        Self {
            prior,
            prior_slot: slot,
            cholesky_prior,
            log_const: Vec::new(),
            scratch: vec![Lanes::ZERO; 3 * d],
            simd: detect_simd(),
            per_run: None,
        }
    }

    pub fn prior(&self) -> &NiwPrior {
        &self.prior
    }

    /// The prior as a scaled Cholesky factor (see the field).
    #[cfg(test)]
    pub(super) fn cholesky_prior(&self) -> &[f64] {
        &self.cholesky_prior
    }

    fn log_constant(&mut self, n: usize) -> f64 {
        while self.log_const.len() <= n {
            let m = self.log_const.len() as f64;
            let d = self.prior.dim() as f64;
            let kappa = self.prior.kappa + m;
            let v = self.prior.dof + m - d + 1.0;
            let c = (kappa + 1.0) / (kappa * v);
            self.log_const.push(
                ln_gamma(0.5 * (v + d))
                    - ln_gamma(0.5 * v)
                    - 0.5 * d * (v * std::f64::consts::PI).ln()
                    - 0.5 * d * c.ln(),
            );
        }
        self.log_const[n]
    }

    /// `log t(x)` given `u = ln(b_d / b_0) = ln(1 + q / b_0)` and the old log-determinant.
    fn log_predictive(&mut self, n: usize, logdet: f64, u: f64) -> f64 {
        let d = self.prior.dim() as f64;
        let v = self.prior.dof + n as f64 - d + 1.0;
        self.log_constant(n) - 0.5 * logdet - 0.5 * (v + d) * u
    }
}

/// A block's memory as doubles: `Lanes` is `repr(C)` over `[f64; LANES]`.
pub(super) fn as_doubles(block: &mut [Lanes]) -> &mut [f64] {
    // SAFETY: `Lanes` is `repr(C, align(64))` around `[f64; LANES]`, 64 bytes with no padding,
    // so a slice of them is `LANES` times as many contiguous, initialised doubles.
    unsafe { std::slice::from_raw_parts_mut(block.as_mut_ptr().cast::<f64>(), block.len() * LANES) }
}

fn slot_len(d: usize) -> usize {
    2 * d + 1 + d * (d - 1) / 2
}

/// Where column k starts in a lower triangle packed by columns, diagonal included.
fn packed_offset(d: usize, k: usize) -> usize {
    k * d - k * k.saturating_sub(1) / 2
}

/// Where row i starts in a lower triangle packed by rows without its diagonal.
fn row_start(i: usize) -> usize {
    i * i.saturating_sub(1) / 2
}

impl ConjugateModel for NiwModel {
    fn dim(&self) -> usize {
        self.prior.dim()
    }

    fn block_len(&self) -> usize {
        match &self.per_run {
            Some(per_run) => per_run.block_len(),
            None => slot_len(self.prior.dim()),
        }
    }

    fn prior_slot(&self) -> &[f64] {
        &self.prior_slot
    }

    fn write_prior(&self, block: &mut [Lanes], lane: usize) {
        match &self.per_run {
            Some(per_run) => per_run.write_prior(block, lane),
            None => {
                for (e, v) in block.iter_mut().zip(&self.prior_slot) {
                    e.0[lane] = *v;
                }
            }
        }
    }

    fn expect_few_runs(&mut self, few: bool) {
        let d = self.prior.dim();
        self.per_run = (few && PerRun::worth_it(d))
            .then(|| Box::new(PerRun::new(d, self.prior.kappa, &self.cholesky_prior)));
    }

    fn frames_per_call(&self) -> usize {
        if self.per_run.is_some() {
            // Each run's statistics are touched once per frame, and only its own.
            return 1;
        }
        // A pass loads and stores each element of a block once for all its frames, so
        // frames go through together even when the block would stay in L1 anyway.
        2 * MAX_FRAMES_PER_PASS
    }

    fn predict_and_absorb(
        &mut self,
        block: &mut [Lanes],
        frames: &[FrameLanes],
        xs: &[f64],
        out: &mut [[f64; LANES]],
    ) {
        let d = self.prior.dim();
        if let Some(mut per_run) = self.per_run.take() {
            for (f, frame) in frames.iter().enumerate() {
                let (mut before, mut u) = ([0.0; LANES], [0.0; LANES]);
                let x = &xs[f * d..(f + 1) * d];
                per_run.frame(self.simd, block, frame, x, &mut before, &mut u);
                for (lane, n) in frame.counts.iter().enumerate() {
                    if let Some(n) = *n {
                        out[f][lane] = self.log_predictive(n, before[lane], u[lane]);
                    }
                }
            }
            self.per_run = Some(per_run);
            return;
        }
        let mut f = 0;
        while f < frames.len() {
            let (fr, xs, out) = (&frames[f..], &xs[f * d..], &mut out[f..]);
            f += match fr.len() {
                MAX_FRAMES_PER_PASS.. => self.pass::<MAX_FRAMES_PER_PASS>(block, fr, xs, out),
                2.. => self.pass::<2>(block, fr, xs, out),
                _ => self.pass::<1>(block, fr, xs, out),
            };
        }
    }
}

/// At most this many frames go through a block together (passes of 8, 2 and 1 frames are
/// compiled): each element of the block is loaded and stored once for all of them, while their
/// residuals wait in registers (`run` feeds a series in chunks; `update` one frame at a time).
/// At d = 50, 8 frames in tiles of 2 rows measured 6% faster than 4 frames in tiles of 4 rows,
/// and 12 frames no faster.
pub const MAX_FRAMES_PER_PASS: usize = 8;

impl NiwModel {
    /// The first `F` of `frames` through one block (see [`absorb`]); returns `F`.
    fn pass<const F: usize>(
        &mut self,
        block: &mut [Lanes],
        frames: &[FrameLanes],
        xs: &[f64],
        out: &mut [[f64; LANES]],
    ) -> usize {
        let d = self.prior.dim();
        let mut kappa = [Lanes::splat(self.prior.kappa); F];
        let mut fresh = [None; F];
        for ((k, fr), frame) in kappa.iter_mut().zip(&mut fresh).zip(frames) {
            for (lane, n) in k.0.iter_mut().zip(&frame.counts) {
                *lane += n.unwrap_or(0) as f64;
            }
            *fr = frame.fresh;
        }
        if self.scratch.len() < 3 * F * d {
            self.scratch.resize(3 * F * d, Lanes::ZERO);
        }
        let scratch = &mut self.scratch[..3 * F * d];
        let xs = &xs[..F * d];
        let p = &self.prior_slot;
        let any_fresh = fresh.iter().any(Option::is_some);
        let (u, old_logdet) = match self.simd {
            // SAFETY: `simd` comes from `detect_simd`, which checked these features.
            #[cfg(target_arch = "x86_64")]
            Simd::Avx512 => unsafe {
                absorb_avx512::<F>(block, scratch, xs, &kappa, &fresh, any_fresh, p)
            },
            #[cfg(target_arch = "x86_64")]
            Simd::Avx2 => unsafe {
                absorb_avx2::<F>(block, scratch, xs, &kappa, &fresh, any_fresh, p)
            },
            // SAFETY: the portable vector needs no CPU feature.
            _ => unsafe {
                absorb_any::<simd::Portable, F>(block, scratch, xs, &kappa, &fresh, any_fresh, p)
            },
        };
        for (f, frame) in frames[..F].iter().enumerate() {
            for (lane, n) in frame.counts.iter().enumerate() {
                if let Some(n) = *n {
                    out[f][lane] = self.log_predictive(n, old_logdet[f].0[lane], u[f].0[lane]);
                }
            }
        }
        F
    }
}

/// What a pass returns per frame: `u = ln(alpha_0 / alpha_d)` and the log-determinant before the
/// frame.
type PassOut<const F: usize> = ([Lanes; F], [Lanes; F]);

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,avx2,fma")]
unsafe fn absorb_avx512<const F: usize>(
    block: &mut [Lanes],
    scratch: &mut [Lanes],
    xs: &[f64],
    kappa: &[Lanes; F],
    fresh: &[Option<usize>; F],
    any_fresh: bool,
    prior: &[f64],
) -> PassOut<F> {
    // SAFETY: the caller checked AVX-512F and FMA.
    unsafe { absorb_any::<simd::Avx512, F>(block, scratch, xs, kappa, fresh, any_fresh, prior) }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn absorb_avx2<const F: usize>(
    block: &mut [Lanes],
    scratch: &mut [Lanes],
    xs: &[f64],
    kappa: &[Lanes; F],
    fresh: &[Option<usize>; F],
    any_fresh: bool,
    prior: &[f64],
) -> PassOut<F> {
    // SAFETY: the caller checked AVX2 and FMA.
    unsafe { absorb_any::<simd::Avx2, F>(block, scratch, xs, kappa, fresh, any_fresh, prior) }
}

/// Picks the kernel with or without fresh-lane resets, so blocks without one pay nothing.
///
/// # Safety
/// The CPU must support `V`'s instructions.
#[inline(always)]
unsafe fn absorb_any<V: Vector, const F: usize>(
    block: &mut [Lanes],
    scratch: &mut [Lanes],
    xs: &[f64],
    kappa: &[Lanes; F],
    fresh: &[Option<usize>; F],
    any_fresh: bool,
    prior: &[f64],
) -> PassOut<F> {
    unsafe {
        if any_fresh {
            absorb::<V, F, true>(block, scratch, xs, kappa, fresh, prior)
        } else {
            absorb::<V, F, false>(block, scratch, xs, kappa, fresh, prior)
        }
    }
}

/// Rows of a tile in [`absorb`]: their residuals for all `F` frames stay in registers while
/// the tile's rows of `L` pass (16 of AVX-512's 32 registers at `F` = 8).
const TILE_ROWS: usize = 2;

/// Absorbs `F` frames `xs` (row-major), one after another, into every run of a block: per
/// frame the mean update, then the fused forward solve and rank-one update `L D L^T += alpha_0
/// w w^T` with `w = x - mean`, `alpha_0 = kappa / (kappa + 1)`. Returns per frame `u = ln(1 +
/// alpha_0 |w|^2_Psi^-1)`, which is both the predictive's Mahalanobis term and the
/// log-determinant increment, and the log-determinant before the frame.
///
/// Column k (method C1): `p = w_k`, `D_k' = D_k + alpha_k p^2`, `beta_k = alpha_k p / D_k'`,
/// `alpha_{k+1} = alpha_k D_k / D_k'`; below the diagonal `w_i -= p L_ik` (the forward solve)
/// and `L_ik += beta_k w_i` with the new `w_i`. `det Psi' / det Psi = prod D_k' / D_k =
/// alpha_0 / alpha_d`, so `u = ln(alpha_0 / alpha_d)`. Each step serves all `LANES` runs of
/// the block.
///
/// The update runs left-looking, [`TILE_ROWS`] rows at a time: row i needs only the columns'
/// `p` and `beta` of rows above it, so a tile's residuals stay in registers across its rows of
/// `L`, and each element of `L` is loaded and stored once for all `F` frames, which pass it one
/// after another (frame f sees it as frame f-1 left it). Stores, not arithmetic, bound the
/// column-by-column order: two per element per frame, against one per element here. The
/// arithmetic is exactly that of `F` single-frame passes.
///
/// With `FRESH`, lane `fresh[f]` is read as the prior (`prior` is the prior's slot, element
/// by element) wherever frame f reads the block, which restarts that lane inside the pass.
///
/// # Safety
/// The CPU must support `V`'s instructions.
#[inline(always)]
unsafe fn absorb<V: Vector, const F: usize, const FRESH: bool>(
    block: &mut [Lanes],
    scratch: &mut [Lanes],
    xs: &[f64],
    kappa: &[Lanes; F],
    fresh: &[Option<usize>; F],
    prior: &[f64],
) -> PassOut<F> {
    let d = xs.len() / F;
    let (mean, rest) = block.split_at_mut(d);
    let (diag, rest) = rest.split_at_mut(d);
    let (logdet, unit) = rest.split_at_mut(1);
    let (p_mean, p_rest) = prior.split_at(d);
    let (p_diag, p_rest) = p_rest.split_at(d);
    let (p_logdet, p_unit) = p_rest.split_at(1);
    let (w, rest) = scratch.split_at_mut(F * d);
    let (neg_p, beta) = rest.split_at_mut(F * d);
    let tile = Tile {
        d,
        fresh,
        p_unit,
        p_diag,
    };
    unsafe {
        let one = V::splat(1.0);
        let mut alpha0 = [one; F];
        for f in 0..F {
            let kappa = V::load(&kappa[f]);
            let inv_kp1 = one.div(kappa.add(one));
            let x = &xs[f * d..(f + 1) * d];
            let wf = &mut w[f * d..(f + 1) * d];
            for (((wi, mi), xi), pm) in wf.iter_mut().zip(mean.iter_mut()).zip(x).zip(p_mean) {
                let m = V::load(mi);
                let m = if FRESH { tile.reset(m, f, *pm) } else { m };
                let r = V::splat(*xi).sub(m);
                r.store(wi);
                r.fma(inv_kp1, m).store(mi);
            }
            alpha0[f] = kappa.mul(inv_kp1);
        }
        let mut alpha = alpha0;
        let mut i0 = 0;
        while i0 + TILE_ROWS <= d {
            tile.rows::<V, TILE_ROWS, FRESH>(i0, unit, diag, w, neg_p, beta, &mut alpha);
            i0 += TILE_ROWS;
        }
        for i in i0..d {
            tile.rows::<V, 1, FRESH>(i, unit, diag, w, neg_p, beta, &mut alpha);
        }
        let mut u = [Lanes::ZERO; F];
        let mut before = [Lanes::ZERO; F];
        let mut ld = logdet[0];
        for f in 0..F {
            let mut ratio = Lanes::ZERO;
            alpha0[f].div(alpha[f]).store(&mut ratio);
            u[f] = ratio.map(f64::ln);
            if let Some(lane) = fresh[f]
                && FRESH
            {
                ld.0[lane] = p_logdet[0];
            }
            before[f] = ld;
            ld = ld + u[f];
        }
        logdet[0] = ld;
        (u, before)
    }
}

/// What a tile of [`absorb`] reads besides the block: the pass's restarts and the prior.
struct Tile<'a, const F: usize> {
    d: usize,
    fresh: &'a [Option<usize>; F],
    p_unit: &'a [f64],
    p_diag: &'a [f64],
}

impl<const F: usize> Tile<'_, F> {
    /// `v` as frame f reads it: the prior's `p` in a lane that restarts at frame f.
    #[inline(always)]
    unsafe fn reset<V: Vector>(&self, v: V, f: usize, p: f64) -> V {
        match self.fresh[f] {
            // SAFETY: the caller guarantees V's CPU features.
            Some(lane) => unsafe { v.with_lane(lane, p) },
            None => v,
        }
    }

    /// Rows `i0..i0 + R` of the update for all frames: first their elements left of the tile
    /// (whose columns' `-p` and `beta` are known), with the residuals in registers, then the
    /// triangle inside the tile and each row's diagonal, which gives its column's `-p`, `beta`
    /// and the next `alpha`.
    ///
    /// # Safety
    /// The CPU must support `V`'s instructions.
    #[allow(clippy::too_many_arguments)]
    #[inline(always)]
    unsafe fn rows<V: Vector, const R: usize, const FRESH: bool>(
        &self,
        i0: usize,
        unit: &mut [Lanes],
        diag: &mut [Lanes],
        w: &mut [Lanes],
        neg_p: &mut [Lanes],
        beta: &mut [Lanes],
        alpha: &mut [V; F],
    ) {
        let d = self.d;
        unsafe {
            let mut r: [[V; R]; F] =
                std::array::from_fn(|f| std::array::from_fn(|j| V::load(&w[f * d + i0 + j])));
            let starts: [usize; R] = std::array::from_fn(|j| row_start(i0 + j));
            for k in 0..i0 {
                let mut l: [V; R] = std::array::from_fn(|j| V::load(&unit[starts[j] + k]));
                for f in 0..F {
                    if FRESH {
                        for j in 0..R {
                            l[j] = self.reset(l[j], f, self.p_unit[starts[j] + k]);
                        }
                    }
                    let np = V::load(&neg_p[f * d + k]);
                    let b = V::load(&beta[f * d + k]);
                    for j in 0..R {
                        r[f][j] = np.fma(l[j], r[f][j]);
                        l[j] = b.fma(r[f][j], l[j]);
                    }
                }
                for j in 0..R {
                    l[j].store(&mut unit[starts[j] + k]);
                }
            }
            for (f, rf) in r.iter().enumerate() {
                for (j, v) in rf.iter().enumerate() {
                    v.store(&mut w[f * d + i0 + j]);
                }
            }
            let zero = V::splat(0.0);
            let one = V::splat(1.0);
            for (j, start) in starts.iter().enumerate() {
                let i = i0 + j;
                for k in i0..i {
                    let mut l = V::load(&unit[start + k]);
                    for f in 0..F {
                        if FRESH {
                            l = self.reset(l, f, self.p_unit[start + k]);
                        }
                        let wi = &mut w[f * d + i];
                        let wn = V::load(&neg_p[f * d + k]).fma(l, V::load(wi));
                        wn.store(wi);
                        l = V::load(&beta[f * d + k]).fma(wn, l);
                    }
                    l.store(&mut unit[start + k]);
                }
                let mut d_i = V::load(&diag[i]);
                for f in 0..F {
                    if FRESH {
                        d_i = self.reset(d_i, f, self.p_diag[i]);
                    }
                    let p = V::load(&w[f * d + i]);
                    let ap = alpha[f].mul(p);
                    let d_new = ap.fma(p, d_i);
                    let inv = one.div(d_new);
                    ap.mul(inv).store(&mut beta[f * d + i]);
                    zero.sub(p).store(&mut neg_p[f * d + i]);
                    alpha[f] = alpha[f].mul(d_i.mul(inv));
                    d_i = d_new;
                }
                d_i.store(&mut diag[i]);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `|L^-1 w|^2` by forward substitution on a column-packed factor; overwrites `w`.
    fn forward_solve_norm2(w: &mut [f64], inv_diag: &[f64], chol: &[f64]) -> f64 {
        let d = w.len();
        let mut q = 0.0;
        let mut off = 0;
        for k in 0..d {
            let z = w[k] * inv_diag[k];
            q += z * z;
            for (wi, li) in w[k + 1..].iter_mut().zip(&chol[off + 1..off + d - k]) {
                *wi -= z * li;
            }
            off += d - k;
        }
        q
    }

    fn dense_from_packed(packed: &[f64], d: usize) -> Vec<f64> {
        let mut l = vec![0.0; d * d];
        let mut off = 0;
        for j in 0..d {
            for i in j..d {
                l[i * d + j] = packed[off + i - j];
            }
            off += d - j;
        }
        l
    }

    #[test]
    fn rank_one_update_matches_refactorisation() {
        let d = 11;
        let mut a = vec![0.0; d * d];
        for i in 0..d {
            for j in 0..d {
                a[i * d + j] = if i == j {
                    2.0 + i as f64
                } else {
                    0.3 / (1 + i + j) as f64
                };
            }
        }
        let prior = NiwPrior::new(vec![0.0; d], 0.5, d as f64 + 3.0, a.clone()).unwrap();
        let model = NiwModel::new(prior);
        let mut block = vec![Lanes::ZERO; model.block_len()];
        for lane in 0..LANES {
            model.write_prior(&mut block, lane);
        }
        let x: Vec<f64> = (0..d)
            .map(|i| ((i * 7 % 5) as f64 - 2.0) * 0.4 + 0.1)
            .collect();
        let mut w = vec![Lanes::ZERO; 3 * d];
        let mut kappa = Lanes::splat(0.5);
        kappa.0[3] = 2.5; // lanes are independent: another count in another lane
        // SAFETY: the portable vector needs no CPU feature.
        let (u, _) = unsafe {
            absorb::<simd::Portable, 1, false>(
                &mut block,
                &mut w,
                &x,
                &[kappa],
                &[None],
                &model.prior_slot,
            )
        };
        let u = u[0];
        for lane in [0, 3] {
            let k = kappa.0[lane];
            let mut a2 = a.clone();
            for i in 0..d {
                for j in 0..d {
                    a2[i * d + j] += k / (k + 1.0) * x[i] * x[j];
                }
            }
            // L D L^T of the refactorised scale: D_k = C_kk^2, L[:, k] = C[:, k] / C_kk.
            let expected = cholesky_packed(&a2, d).unwrap();
            for k in 0..d {
                let (off, c_kk) = (packed_offset(d, k), expected[packed_offset(d, k)]);
                let got = block[d + k].0[lane];
                assert!((got - c_kk * c_kk).abs() < 1e-12 * got, "lane {lane} D_{k}");
                for i in 1..d - k {
                    let got = block[2 * d + 1 + row_start(k + i) + k].0[lane];
                    let e = expected[off + i] / c_kk;
                    assert!(
                        (got - e).abs() < 1e-12,
                        "lane {lane}: L[{}, {k}] {got} vs {e}",
                        k + i
                    );
                }
            }
            // u = ln(1 + x^T a^-1 x k/(k+1)).
            let old = cholesky_packed(&a, d).unwrap();
            let ld = dense_from_packed(&old, d);
            let inv: Vec<f64> = (0..d).map(|k| 1.0 / ld[k * d + k]).collect();
            let mut w2 = x.clone();
            let q = forward_solve_norm2(&mut w2, &inv, &old);
            assert!((u.0[lane] - (q * k / (k + 1.0)).ln_1p()).abs() < 1e-12);
        }
    }

    /// A prior with correlated channels, and eleven frames (passes of 8, 2 and 1) in which
    /// lanes 1, 6, 2, 5 and 7 restart at frames 1, 3, 5, 7 and 9, lane 4 is idle and the rest
    /// hold runs.
    fn eleven_frames() -> (NiwPrior, Vec<f64>, Vec<FrameLanes>) {
        let d = 9;
        let mut a = vec![0.0; d * d];
        for i in 0..d {
            a[i * d + i] = 1.0 + 0.1 * i as f64;
            if i > 0 {
                a[i * d + i - 1] = 0.2;
                a[(i - 1) * d + i] = 0.2;
            }
        }
        let prior = NiwPrior::new(vec![0.1; d], 0.3, d as f64 + 2.0, a).unwrap();
        let n = 11;
        let xs: Vec<f64> = (0..n * d)
            .map(|i| ((i * 37 % 11) as f64 - 5.0) * 0.3)
            .collect();
        let frames: Vec<FrameLanes> = (0..n)
            .map(|f| {
                let mut counts = [None; LANES];
                for (lane, c) in counts.iter_mut().enumerate() {
                    *c = match lane {
                        4 => None,
                        1 => (f >= 1).then(|| f - 1),
                        6 => (f >= 3).then(|| f - 3),
                        2 => Some(if f >= 5 { f - 5 } else { 2 + f }),
                        5 => Some(if f >= 7 { f - 7 } else { 5 + f }),
                        7 => Some(if f >= 9 { f - 9 } else { 7 + f }),
                        _ => Some(lane + f),
                    };
                }
                let fresh = match f {
                    1 => Some(1),
                    3 => Some(6),
                    5 => Some(2),
                    7 => Some(5),
                    9 => Some(7),
                    _ => None,
                };
                FrameLanes { counts, fresh }
            })
            .collect();
        (prior, xs, frames)
    }

    fn prior_block(model: &NiwModel) -> Vec<Lanes> {
        let mut block = vec![Lanes::ZERO; model.block_len()];
        for lane in 0..LANES {
            model.write_prior(&mut block, lane);
        }
        block
    }

    /// Frames passed through a block together, with lanes restarting at different frames,
    /// give bit for bit what one pass per frame gives: `run` and `update` agree exactly.
    #[test]
    fn frames_in_one_pass_equal_one_pass_per_frame() {
        let (prior, xs, frames) = eleven_frames();
        let d = prior.dim();
        let mut joint = NiwModel::new(prior);
        let mut single = joint.clone();
        let mut block = prior_block(&joint);
        let mut block_single = block.clone();
        let mut out = vec![[0.0; LANES]; frames.len()];
        joint.predict_and_absorb(&mut block, &frames, &xs, &mut out);
        for (f, frame) in frames.iter().enumerate() {
            let mut one = [[0.0; LANES]];
            let x = &xs[f * d..(f + 1) * d];
            single.predict_and_absorb(&mut block_single, std::slice::from_ref(frame), x, &mut one);
            for (lane, n) in frame.counts.iter().enumerate() {
                if n.is_some() {
                    assert_eq!(out[f][lane].to_bits(), one[0][lane].to_bits(), "frame {f}");
                }
            }
        }
        assert_eq!(block, block_single);
    }

    /// Every kernel this CPU can run gives the same predictives and statistics: AVX-512 and
    /// AVX2 bit for bit (the same fused operations), the portable one (no FMA) to rounding.
    /// The kernel picked at run time is the best one, so the others are only run here.
    #[test]
    fn every_instruction_set_agrees() {
        let (prior, xs, frames) = eleven_frames();
        let best = detect_simd();
        let mut runs = Vec::new();
        for simd in [Simd::Avx512, Simd::Avx2, Simd::Portable] {
            let available = match simd {
                Simd::Avx512 => best == Simd::Avx512,
                Simd::Avx2 => best != Simd::Portable,
                Simd::Portable => true,
            };
            if !available {
                continue;
            }
            let mut model = NiwModel::new(prior.clone());
            model.simd = simd;
            let mut block = prior_block(&model);
            let mut out = vec![[0.0; LANES]; frames.len()];
            model.predict_and_absorb(&mut block, &frames, &xs, &mut out);
            runs.push((simd, out, block));
        }
        let (_, out0, block0) = &runs[0];
        for (simd, out, block) in &runs[1..] {
            for (f, frame) in frames.iter().enumerate() {
                for (lane, n) in frame.counts.iter().enumerate() {
                    if n.is_none() {
                        continue;
                    }
                    let (a, b) = (out0[f][lane], out[f][lane]);
                    if *simd == Simd::Portable {
                        assert!(
                            (a - b).abs() <= 1e-10 * a.abs().max(1.0),
                            "{simd:?} {f} {lane}"
                        );
                    } else {
                        assert_eq!(a.to_bits(), b.to_bits(), "{simd:?} frame {f} lane {lane}");
                    }
                }
            }
            if *simd != Simd::Portable {
                assert_eq!(block0, block, "{simd:?}");
            }
        }
    }

    #[test]
    fn invalid_priors_are_rejected() {
        assert!(matches!(
            NiwPrior::new(vec![0.0; 2], 0.0, 3.0, vec![1.0, 0.0, 0.0, 1.0]),
            Err(Error::InvalidParameter { .. })
        ));
        assert!(matches!(
            NiwPrior::new(vec![0.0; 2], 1.0, 0.5, vec![1.0, 0.0, 0.0, 1.0]),
            Err(Error::InvalidParameter { .. })
        ));
        assert!(matches!(
            NiwPrior::new(vec![0.0; 2], 1.0, 3.0, vec![1.0, 2.0, 2.0, 1.0]),
            Err(Error::NotPositiveDefinite { .. })
        ));
        assert!(matches!(
            NiwPrior::new(vec![0.0; 2], 1.0, 3.0, vec![1.0, 0.1, 0.0, 1.0]),
            Err(Error::NotPositiveDefinite { .. })
        ));
        assert!(matches!(
            NiwPrior::new(vec![0.0; 2], 1.0, 3.0, vec![1.0; 3]),
            Err(Error::Shape { .. })
        ));
    }
}
