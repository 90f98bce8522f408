//! Where one skill's own explorations lay when they ended in its success mode.
//!
//! A mode can be the success of several skills (unscrewing's insert and its twists all end
//! with the blade in the slot): its model spans all their ends, and the detector's variance,
//! pooled over every mode, is as wide as the broadest mode makes it (the free hand's height
//! spreads 10 mm). At the papers' sizes a blade pressed on the block beside the screw head,
//! 2 mm below where every twist ended (within 0.4 mm of one another), read as the last
//! twist's success, and a learned retry was paid for it in 11 of 20 evaluations. The
//! envelope holds the skill to where its own success ended, before an oracle confirms it.

use serde::{Deserialize, Serialize};

use super::modes::{ENVELOPE_MARGIN, MIN_FEATURE_LIMIT};

/// Per feature, the mean of a skill's own success signals and the largest deviation from it
/// that is still that skill's success: `ENVELOPE_MARGIN` times the widest training signal's,
/// and at least `MIN_FEATURE_LIMIT` standard deviations of them (their variance floored).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SuccessEnvelope {
    pub mean: Vec<f64>,
    pub limit: Vec<f64>,
}

impl SuccessEnvelope {
    /// Fits on `rows` (each `floor.len()` features; at least one), with every feature's
    /// variance at least `floor`. The caller checks the rows' shape.
    pub fn fit(rows: &[&[f64]], floor: &[f64]) -> Self {
        let dim = floor.len();
        let n = rows.len().max(1) as f64;
        let mean: Vec<f64> = (0..dim)
            .map(|j| rows.iter().map(|r| r[j]).sum::<f64>() / n)
            .collect();
        let limit = (0..dim)
            .map(|j| {
                let widest = rows
                    .iter()
                    .map(|r| (r[j] - mean[j]).abs())
                    .fold(0.0, f64::max);
                let variance =
                    rows.iter().map(|r| (r[j] - mean[j]).powi(2)).sum::<f64>() / n + floor[j];
                (ENVELOPE_MARGIN * widest).max(MIN_FEATURE_LIMIT * variance.sqrt())
            })
            .collect();
        Self { mean, limit }
    }

    /// The largest `|x - mean| / limit` over the features `subset` (`x` has `dim` values, the
    /// subset's indices are below it: the caller checks): above 1, `x` lies outside.
    pub fn excess_on(&self, x: &[f64], subset: &[usize]) -> f64 {
        subset
            .iter()
            .map(|&j| (x[j] - self.mean[j]).abs() / self.limit[j])
            .fold(0.0, f64::max)
    }

    pub fn contains_on(&self, x: &[f64], subset: &[usize]) -> bool {
        self.excess_on(x, subset) <= 1.0
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_envelope_is_as_wide_as_the_skills_own_signals_not_the_pooled_spread() {
        // Two features: the second agrees within 0.1 among the skill's signals.
        let rows: Vec<Vec<f64>> = (0..5)
            .map(|i| vec![i as f64, 10.0 + 0.05 * (i as f64 - 2.0)])
            .collect();
        let refs: Vec<&[f64]> = rows.iter().map(|r| r.as_slice()).collect();
        let env = SuccessEnvelope::fit(&refs, &[1e-6, 1e-6]);
        assert!((env.mean[0] - 2.0).abs() < 1e-12 && (env.mean[1] - 10.0).abs() < 1e-12);
        // Widest deviation 2 and 0.1, doubled; sd sqrt(2) and 0.0707, tripled.
        assert!((env.limit[0] - 4.24264).abs() < 1e-4, "{:?}", env.limit);
        assert!((env.limit[1] - 0.21213).abs() < 1e-4, "{:?}", env.limit);
        assert!(env.contains_on(&[5.0, 10.2], &[0, 1]));
        assert!(!env.contains_on(&[5.0, 10.3], &[0, 1]));
        // A feature left out of the subset does not count.
        assert!(env.contains_on(&[5.0, 10.3], &[0]));
        assert!((env.excess_on(&[2.0, 9.7879], &[1]) - 1.0).abs() < 1e-3);
    }

    #[test]
    fn the_floor_keeps_signals_that_agree_exactly_from_an_empty_envelope() {
        let rows = [[1.0, 2.0].as_slice(), [1.0, 2.0].as_slice()];
        let env = SuccessEnvelope::fit(&rows, &[0.01, 0.04]);
        assert!((env.limit[0] - 0.3).abs() < 1e-12);
        assert!((env.limit[1] - 0.6).abs() < 1e-12);
    }
}
