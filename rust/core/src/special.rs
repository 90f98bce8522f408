//! Small numerical helpers shared by the models: log-gamma and log-sum-exp.

/// Natural log of the gamma function for positive arguments.
#[inline]
pub fn ln_gamma(x: f64) -> f64 {
    libm::lgamma(x)
}

/// `exp(x)` for `x` in [-700, 0], in plain arithmetic (no libm call), so that loops over it
/// vectorise. `x = k ln 2 + r` with `|r| <= ln 2 / 2`, a degree-13 Taylor polynomial for
/// `e^r` (error below 1e-16 relative), and `2^k` assembled in the exponent bits.
#[inline(always)]
pub fn exp_nonpositive(x: f64) -> f64 {
    const LN2_HI: f64 = 6.931_471_803_691_238e-1;
    const LN2_LO: f64 = 1.908_214_929_270_587_7e-10;
    // Round to nearest by the 1.5 * 2^52 trick: no libm call, so the loop vectorises.
    const SHIFT: f64 = 6_755_399_441_055_744.0;
    let shifted = x * std::f64::consts::LOG2_E + SHIFT;
    let k = shifted - SHIFT;
    let r = (x - k * LN2_HI) - k * LN2_LO;
    let mut p = 1.0 / 6_227_020_800.0;
    for c in [
        1.0 / 479_001_600.0,
        1.0 / 39_916_800.0,
        1.0 / 3_628_800.0,
        1.0 / 362_880.0,
        1.0 / 40_320.0,
        1.0 / 5_040.0,
        1.0 / 720.0,
        1.0 / 120.0,
        1.0 / 24.0,
        1.0 / 6.0,
        0.5,
        1.0,
        1.0,
    ] {
        p = p * r + c;
    }
    // k sits in the low mantissa bits of `shifted` (its unit is 1): integer arithmetic on
    // those bits vectorises, where a float-to-int conversion would not without AVX-512.
    let bits = shifted.to_bits().wrapping_add(1023) << 52;
    p * f64::from_bits(bits)
}

/// `log(sum(exp(values)))`, stable for any finite or `-inf` entries; `-inf` for an empty slice.
pub fn log_sum_exp(values: impl Iterator<Item = f64> + Clone) -> f64 {
    let max = values.clone().fold(f64::NEG_INFINITY, f64::max);
    if max == f64::NEG_INFINITY {
        return max;
    }
    max + values.map(|v| (v - max).exp()).sum::<f64>().ln()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ln_gamma_matches_factorials() {
        assert!((ln_gamma(5.0) - 24f64.ln()).abs() < 1e-13);
        assert!((ln_gamma(0.5) - std::f64::consts::PI.sqrt().ln()).abs() < 1e-13);
    }

    #[test]
    fn exp_nonpositive_matches_libm() {
        for i in 0..=70_000 {
            let x = -(i as f64) * 0.01;
            let (a, b) = (exp_nonpositive(x), x.exp());
            assert!(((a - b) / b).abs() < 4e-16, "x = {x}: {a} vs {b}");
        }
    }

    #[test]
    fn log_sum_exp_is_stable() {
        let v = [-1000.0, -1000.0];
        assert!((log_sum_exp(v.iter().copied()) - (-1000.0 + 2f64.ln())).abs() < 1e-12);
        assert_eq!(log_sum_exp([].iter().copied()), f64::NEG_INFINITY);
    }
}
