//! The diagonal model: an independent Normal-Gamma prior per channel, whose predictive is a
//! product of univariate Student-t densities. O(d) per run length per step, for cheap
//! high-dimensional runs where the channels' correlations do not matter.

use crate::error::{Error, Result, check_finite};
use crate::special::ln_gamma;

use super::model::{ConjugateModel, FrameLanes, LANES, Lanes};
use super::niw::NiwPrior;

/// Per channel j: `precision_j ~ Gamma(alpha, beta_j)`, `mean_j ~ N(mean_j, 1/(kappa precision_j))`.
#[derive(Debug, Clone, PartialEq)]
pub struct NormalGammaPrior {
    mean: Vec<f64>,
    kappa: f64,
    alpha: f64,
    beta: Vec<f64>,
}

impl NormalGammaPrior {
    pub fn new(mean: Vec<f64>, kappa: f64, alpha: f64, beta: Vec<f64>) -> Result<Self> {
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
        if !(alpha.is_finite() && alpha > 0.0) {
            return Err(Error::invalid("alpha", alpha, "must be finite and > 0"));
        }
        if beta.len() != d {
            return Err(Error::shape(
                "beta",
                format!("{d} entries (one per channel)"),
                format!("{} entries", beta.len()),
            ));
        }
        check_finite("beta", &beta, d, 0)?;
        if let Some(j) = beta.iter().position(|b| *b <= 0.0) {
            return Err(Error::invalid(format!("beta[{j}]"), beta[j], "must be > 0"));
        }
        Ok(Self {
            mean,
            kappa,
            alpha,
            beta,
        })
    }

    /// The same default as [`NiwPrior::default_for`] per channel: `E[sigma^2] = 0.1`, here with
    /// `alpha = 3` pseudo-observations' worth of confidence per channel.
    pub fn default_for(d: usize) -> Result<Self> {
        if d == 0 {
            return Err(Error::invalid("d", d, "must be >= 1"));
        }
        Self::new(vec![0.0; d], 0.1, 3.0, vec![0.2; d])
    }

    /// The per-channel marginals of a NIW prior: `alpha = (dof - d + 1) / 2`, `beta_j = scale_jj / 2`.
    pub fn from_niw(niw: &NiwPrior) -> Self {
        let d = niw.dim();
        Self {
            mean: niw.mean().to_vec(),
            kappa: niw.kappa(),
            alpha: 0.5 * (niw.dof() - d as f64 + 1.0),
            beta: (0..d).map(|j| 0.5 * niw.scale()[j * d + j]).collect(),
        }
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
    pub fn alpha(&self) -> f64 {
        self.alpha
    }
    pub fn beta(&self) -> &[f64] {
        &self.beta
    }
}

/// Blocks hold, per run, `[mean (d) | beta (d) | sum_j ln beta_j (1)]`.
#[derive(Debug, Clone)]
pub struct NormalGammaModel {
    prior: NormalGammaPrior,
    prior_slot: Vec<f64>,
    /// `log_const[n]`: the count-dependent part of one channel's log predictive.
    log_const: Vec<f64>,
}

impl NormalGammaModel {
    pub fn new(prior: NormalGammaPrior) -> Self {
        let mut slot = prior.mean.clone();
        slot.extend_from_slice(&prior.beta);
        slot.push(prior.beta.iter().map(|b| b.ln()).sum());
        Self {
            prior,
            prior_slot: slot,
            log_const: Vec::new(),
        }
    }

    pub fn prior(&self) -> &NormalGammaPrior {
        &self.prior
    }

    fn log_constant(&mut self, n: usize) -> f64 {
        while self.log_const.len() <= n {
            let m = self.log_const.len() as f64;
            let kappa = self.prior.kappa + m;
            let alpha = self.prior.alpha + 0.5 * m;
            self.log_const.push(
                ln_gamma(alpha + 0.5)
                    - ln_gamma(alpha)
                    - 0.5 * (2.0 * std::f64::consts::PI * (kappa + 1.0) / kappa).ln(),
            );
        }
        self.log_const[n]
    }
}

/// `sum_j ln(1 + y_j)` with one logarithm per 1e150 of product rather than one per channel.
#[inline]
fn sum_ln_1p(values: impl Iterator<Item = f64>) -> f64 {
    let mut acc = 0.0;
    let mut prod = 1.0;
    for y in values {
        prod *= 1.0 + y;
        if prod > 1e150 {
            acc += prod.ln();
            prod = 1.0;
        }
    }
    acc + prod.ln()
}

impl ConjugateModel for NormalGammaModel {
    fn dim(&self) -> usize {
        self.prior.dim()
    }

    fn block_len(&self) -> usize {
        2 * self.prior.dim() + 1
    }

    fn prior_slot(&self) -> &[f64] {
        &self.prior_slot
    }

    fn predict_and_absorb(
        &mut self,
        block: &mut [Lanes],
        frames: &[FrameLanes],
        xs: &[f64],
        out: &mut [[f64; LANES]],
    ) {
        let d = self.prior.dim();
        for ((frame, x), out) in frames.iter().zip(xs.chunks_exact(d)).zip(out) {
            self.absorb_frame(block, frame, x, out);
        }
    }
}

impl NormalGammaModel {
    /// One frame of [`ConjugateModel::predict_and_absorb`]: O(d) per lane, nothing to fuse.
    fn absorb_frame(
        &mut self,
        block: &mut [Lanes],
        frame: &FrameLanes,
        x: &[f64],
        out: &mut [f64; LANES],
    ) {
        let counts = &frame.counts;
        if let Some(lane) = frame.fresh {
            self.write_prior(block, lane);
        }
        let d = self.prior.dim();
        let (mean, rest) = block.split_at_mut(d);
        let (beta, rest) = rest.split_at_mut(d);
        let ln_beta_sum = &mut rest[0];
        for (lane, n) in counts.iter().enumerate() {
            let Some(n) = *n else { continue };
            let kappa = self.prior.kappa + n as f64;
            let alpha = self.prior.alpha + 0.5 * n as f64;
            let half_ratio = kappa / (2.0 * (kappa + 1.0));
            let s = sum_ln_1p(
                mean.iter_mut()
                    .zip(beta.iter_mut())
                    .zip(x)
                    .map(|((mi, bi), xi)| {
                        let (m, b) = (&mut mi.0[lane], &mut bi.0[lane]);
                        let w = xi - *m;
                        let y = half_ratio * w * w / *b;
                        *b *= 1.0 + y;
                        *m += w / (kappa + 1.0);
                        y
                    }),
            );
            let old = ln_beta_sum.0[lane];
            ln_beta_sum.0[lane] = old + s;
            out[lane] = d as f64 * self.log_constant(n) - 0.5 * old - (alpha + 0.5) * s;
        }
    }
}
