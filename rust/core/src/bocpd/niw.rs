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

use crate::error::{Error, Result, check_finite};
use crate::special::ln_gamma;

use super::model::{ConjugateModel, Fma, HardwareFma, SoftwareFma};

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

/// The NIW observation model for BOCPD: per-run slots hold `[mean (d) | 1/L_kk (d) |
/// log det Psi (1) | L packed by columns (d(d+1)/2)]`.
#[derive(Debug, Clone)]
pub struct NiwModel {
    prior: NiwPrior,
    prior_slot: Vec<f64>,
    /// Whether the prior scale is diagonal, which makes the prior predictive O(d).
    diagonal_prior: bool,
    /// `log_const[n]`: the part of the log predictive that depends only on the run's count n.
    log_const: Vec<f64>,
    scratch: Vec<f64>,
    hardware_fma: bool,
}

impl NiwModel {
    pub fn new(prior: NiwPrior) -> Self {
        let d = prior.dim();
        let chol = cholesky_packed(&prior.scale, d).expect("validated by NiwPrior::new");
        let mut slot = Vec::with_capacity(slot_len(d));
        slot.extend_from_slice(&prior.mean);
        let mut off = 0;
        for k in 0..d {
            slot.push(1.0 / chol[off]);
            off += d - k;
        }
        let logdet: f64 = {
            let mut s = 0.0;
            let mut off = 0;
            for k in 0..d {
                s += 2.0 * chol[off].ln();
                off += d - k;
            }
            s
        };
        slot.push(logdet);
        slot.extend_from_slice(&chol);
        let diagonal_prior =
            (0..d).all(|i| (0..d).all(|j| i == j || prior.scale[i * d + j] == 0.0));
        Self {
            prior,
            prior_slot: slot,
            diagonal_prior,
            log_const: Vec::new(),
            scratch: vec![0.0; d],
            hardware_fma: super::model::has_hardware_fma(),
        }
    }

    pub fn prior(&self) -> &NiwPrior {
        &self.prior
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

fn slot_len(d: usize) -> usize {
    2 * d + 1 + d * (d + 1) / 2
}

impl ConjugateModel for NiwModel {
    fn dim(&self) -> usize {
        self.prior.dim()
    }

    fn slot_len(&self) -> usize {
        slot_len(self.prior.dim())
    }

    fn write_prior(&self, slot: &mut [f64]) {
        slot.copy_from_slice(&self.prior_slot);
    }

    fn prior_log_predictive(&mut self, x: &[f64]) -> f64 {
        let d = self.prior.dim();
        let kappa = self.prior.kappa;
        let b0 = (kappa + 1.0) / kappa;
        let (mean, rest) = self.prior_slot.split_at(d);
        let (inv_diag, rest) = rest.split_at(d);
        let logdet = rest[0];
        let chol = &rest[1..];
        let q = if self.diagonal_prior {
            x.iter()
                .zip(mean)
                .zip(inv_diag)
                .map(|((xi, mi), il)| {
                    let z = (xi - mi) * il;
                    z * z
                })
                .sum::<f64>()
        } else {
            let w = &mut self.scratch;
            for i in 0..d {
                w[i] = x[i] - mean[i];
            }
            forward_solve_norm2(w, inv_diag, chol)
        };
        let u = (q / b0).ln_1p();
        self.log_predictive(0, logdet, u)
    }

    fn predict_and_absorb(&mut self, slot: &mut [f64], n: usize, x: &[f64]) -> f64 {
        let d = self.prior.dim();
        let kappa = self.prior.kappa + n as f64;
        let (mean, rest) = slot.split_at_mut(d);
        let (inv_diag, rest) = rest.split_at_mut(d);
        let (logdet, chol) = rest.split_at_mut(1);
        let w = &mut self.scratch;
        for i in 0..d {
            w[i] = x[i] - mean[i];
            mean[i] += w[i] / (kappa + 1.0);
        }
        let b0 = (kappa + 1.0) / kappa;
        let bd = if self.hardware_fma {
            // SAFETY: `hardware_fma` is set only when the CPU reports AVX2 and FMA.
            unsafe { absorb_fma(w, inv_diag, chol, b0) }
        } else {
            absorb::<SoftwareFma>(w, inv_diag, chol, b0)
        };
        let u = (bd / b0).ln();
        let old_logdet = logdet[0];
        logdet[0] += u;
        self.log_predictive(n, old_logdet, u)
    }
}

/// `|L^-1 w|^2` by forward substitution on a column-packed factor; overwrites `w`.
fn forward_solve_norm2(w: &mut [f64], inv_diag: &[f64], chol: &[f64]) -> f64 {
    let d = w.len();
    let mut q = 0.0;
    let mut off = 0;
    for k in 0..d {
        let col = &chol[off..off + d - k];
        let z = w[k] * inv_diag[k];
        q += z * z;
        for (wi, li) in w[k + 1..].iter_mut().zip(&col[1..]) {
            *wi -= z * li;
        }
        off += d - k;
    }
    q
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn absorb_fma(w: &mut [f64], inv_diag: &mut [f64], chol: &mut [f64], b0: f64) -> f64 {
    absorb::<HardwareFma>(w, inv_diag, chol, b0)
}

#[cfg(not(target_arch = "x86_64"))]
unsafe fn absorb_fma(w: &mut [f64], inv_diag: &mut [f64], chol: &mut [f64], b0: f64) -> f64 {
    absorb::<HardwareFma>(w, inv_diag, chol, b0)
}

/// The fused forward solve and rank-one Cholesky update `L L^T += w w^T / b0`.
/// Returns `b_d = b0 + |L^-1 w|^2`.
///
/// Column k: `z_k = w_k / L_kk`, `b_{k+1} = b_k + z_k^2`, and with `t = 1/sqrt(b_k b_{k+1})`
/// the new column is `(b_k t) L + (z_k t) w`, while `w` loses `z_k L` for the solve. Only
/// the cheap `w` recurrence is serial; the square root and the update of each column hang off it.
#[inline(always)]
fn absorb<F: Fma>(w: &mut [f64], inv_diag: &mut [f64], chol: &mut [f64], b0: f64) -> f64 {
    let d = w.len();
    let mut b = b0;
    let mut off = 0;
    for k in 0..d {
        let len = d - k;
        let (diag, col_tail) = chol[off..off + len]
            .split_first_mut()
            .expect("a column holds at least its diagonal");
        let z = w[k] * inv_diag[k];
        let b1 = F::fma(z, z, b);
        let t = 1.0 / (b * b1).sqrt();
        let ic = b * t;
        let g = z * t;
        *diag *= b1 * t;
        inv_diag[k] *= ic;
        for (li, wi) in col_tail.iter_mut().zip(w[k + 1..].iter_mut()) {
            let lo = *li;
            let wo = *wi;
            *wi = F::fma(-z, lo, wo);
            *li = F::fma(g, wo, ic * lo);
        }
        b = b1;
        off += len;
    }
    b
}

#[cfg(test)]
mod tests {
    use super::*;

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
        let d = 5;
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
        let mut chol = cholesky_packed(&a, d).unwrap();
        let mut inv_diag: Vec<f64> = {
            let l = dense_from_packed(&chol, d);
            (0..d).map(|k| 1.0 / l[k * d + k]).collect()
        };
        let w0 = [0.5, -1.0, 2.0, 0.1, -0.7];
        let b0 = 1.7;
        let mut w = w0.to_vec();
        let bd = absorb::<SoftwareFma>(&mut w, &mut inv_diag, &mut chol, b0);
        // Reference: refactorise a + w w^T / b0 and compare.
        let mut a2 = a.clone();
        for i in 0..d {
            for j in 0..d {
                a2[i * d + j] += w0[i] * w0[j] / b0;
            }
        }
        let expected = cholesky_packed(&a2, d).unwrap();
        for (x, y) in chol.iter().zip(&expected) {
            assert!((x - y).abs() < 1e-12, "{x} vs {y}");
        }
        let l = dense_from_packed(&expected, d);
        for k in 0..d {
            assert!((inv_diag[k] - 1.0 / l[k * d + k]).abs() < 1e-12);
        }
        // b_d - b0 is the Mahalanobis norm w^T a^-1 w: check via the solve on the old factor.
        let mut w2 = w0.to_vec();
        let old = cholesky_packed(&a, d).unwrap();
        let ld = dense_from_packed(&old, d);
        let inv: Vec<f64> = (0..d).map(|k| 1.0 / ld[k * d + k]).collect();
        let q = forward_solve_norm2(&mut w2, &inv, &old);
        assert!((bd - b0 - q).abs() < 1e-12);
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
