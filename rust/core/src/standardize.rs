//! Per-channel standardisation, so that one default prior fits signals as different as positions
//! in metres, forces in newtons and raw electrode counts (METHODS §2: per-modality scales).

use crate::error::{Error, Result, check_rows};

/// Channel means and standard deviations fitted on a series.
#[derive(Debug, Clone, PartialEq)]
pub struct Standardizer {
    mean: Vec<f64>,
    std: Vec<f64>,
}

/// Channels whose spread is below this (relative to their magnitude) are treated as constant:
/// they are centred but not scaled, so that numerical noise is not blown up to unit variance.
const RELATIVE_FLOOR: f64 = 1e-12;

impl Standardizer {
    /// Fits on a row-major `rows x d` series.
    pub fn fit(data: &[f64], d: usize) -> Result<Self> {
        check_rows("X", "the series (no frames)", data, d, true)?;
        let rows = (data.len() / d) as f64;
        let mut mean = vec![0.0; d];
        for x in data.chunks_exact(d) {
            for (m, v) in mean.iter_mut().zip(x) {
                *m += v;
            }
        }
        mean.iter_mut().for_each(|m| *m /= rows);
        let mut var = vec![0.0; d];
        for x in data.chunks_exact(d) {
            for ((s, v), m) in var.iter_mut().zip(x).zip(&mean) {
                *s += (v - m) * (v - m);
            }
        }
        let std = var
            .iter()
            .zip(&mean)
            .map(|(s, m)| {
                let sd = (s / rows).sqrt();
                if sd > RELATIVE_FLOOR * (1.0 + m.abs()) {
                    sd
                } else {
                    1.0
                }
            })
            .collect();
        Ok(Self { mean, std })
    }

    pub fn mean(&self) -> &[f64] {
        &self.mean
    }
    pub fn std(&self) -> &[f64] {
        &self.std
    }

    /// `(x - mean) / std` per channel, in place on a row-major series.
    pub fn transform(&self, data: &mut [f64]) -> Result<()> {
        let d = self.mean.len();
        if !data.len().is_multiple_of(d) {
            return Err(Error::shape(
                "X",
                format!("rows of {d} values"),
                format!("{} values in all", data.len()),
            ));
        }
        for x in data.chunks_exact_mut(d) {
            for ((v, m), s) in x.iter_mut().zip(&self.mean).zip(&self.std) {
                *v = (*v - m) / s;
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn standardised_channels_have_zero_mean_unit_variance() {
        let data: Vec<f64> = (0..200)
            .flat_map(|i| [i as f64, 5.0, -(i as f64) * 3.0])
            .collect();
        let s = Standardizer::fit(&data, 3).unwrap();
        let mut x = data.clone();
        s.transform(&mut x).unwrap();
        for c in 0..3 {
            let col: Vec<f64> = x.chunks(3).map(|r| r[c]).collect();
            let m = col.iter().sum::<f64>() / 200.0;
            assert!(m.abs() < 1e-12);
            if c != 1 {
                let v = col.iter().map(|v| v * v).sum::<f64>() / 200.0;
                assert!((v - 1.0).abs() < 1e-12);
            } else {
                assert!(
                    col.iter().all(|v| *v == 0.0),
                    "a constant channel is only centred"
                );
            }
        }
    }

    #[test]
    fn bad_series_are_rejected() {
        assert!(matches!(
            Standardizer::fit(&[], 2),
            Err(Error::Empty { .. })
        ));
        assert!(matches!(
            Standardizer::fit(&[1.0; 3], 2),
            Err(Error::Shape { .. })
        ));
        assert!(matches!(
            Standardizer::fit(&[1.0, f64::NAN, 0.0, 1.0], 2),
            Err(Error::NonFinite { row: 0, col: 1, .. })
        ));
    }
}
