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

/// `ln(x)` for positive normal `x`, in plain arithmetic (no libm call), so that loops over it
/// vectorise: `x = 2^e m` with `m` in `[sqrt(1/2), sqrt(2))`, `ln m = 2 atanh(f)` with
/// `f = (m - 1) / (m + 1)` (|f| < 0.172) by its series to `f^21` (truncation below 1e-18
/// relative), and `e ln 2` in two parts. Within 2 ulp of libm's.
#[inline(always)]
pub fn ln_positive(x: f64) -> f64 {
    const LN2_HI: f64 = 6.931_471_803_691_238e-1;
    const LN2_LO: f64 = 1.908_214_929_270_587_7e-10;
    const MANTISSA: u64 = (1 << 52) - 1;
    let bits = x.to_bits();
    let exponent = ((bits >> 52) as i64 - 1023) as f64;
    let m = f64::from_bits((bits & MANTISSA) | 1.0f64.to_bits());
    // Above sqrt(2), halve m (exactly) and count one more power of two.
    let high = m > std::f64::consts::SQRT_2;
    let (m, e) = if high {
        (0.5 * m, exponent + 1.0)
    } else {
        (m, exponent)
    };
    let f = (m - 1.0) / (m + 1.0);
    let s = f * f;
    // 2 atanh f = 2 f (1 + s/3 + s^2/5 + ... + s^10/21).
    let mut p: f64 = 1.0 / 21.0;
    for c in [
        1.0 / 19.0,
        1.0 / 17.0,
        1.0 / 15.0,
        1.0 / 13.0,
        1.0 / 11.0,
        1.0 / 9.0,
        1.0 / 7.0,
        1.0 / 5.0,
        1.0 / 3.0,
    ] {
        p = p * s + c;
    }
    // Plain products and sums (as in `exp_nonpositive`): `mul_add` is a slow library call where
    // the target has no FMA instruction.
    let two_f = 2.0 * f;
    e * LN2_HI + ((two_f * (s * p) + e * LN2_LO) + two_f)
}

/// `log(sum(exp(values)))`, stable for any finite or `-inf` entries; `-inf` for an empty slice.
///
/// Terms below `e^-50` (2e-22) of the largest are left out: a million of them could not move
/// the sum by one rounding step. A posterior in many dimensions is mostly such terms beside one
/// dominant run, which then costs no exponential at all.
pub fn log_sum_exp(values: impl Iterator<Item = f64> + Clone) -> f64 {
    const NEGLIGIBLE: f64 = -50.0;
    let max = values.clone().fold(f64::NEG_INFINITY, f64::max);
    if max == f64::NEG_INFINITY {
        return max;
    }
    // The sum less the largest term's 1 (another term equal to the max counts in full).
    let mut seen_max = false;
    let mut rest = 0.0;
    for v in values {
        let e = v - max;
        if e == 0.0 && !seen_max {
            seen_max = true;
        } else if e > NEGLIGIBLE {
            rest += e.exp();
        }
    }
    max + rest.ln_1p()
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
    fn ln_positive_matches_libm() {
        // Around sqrt(2), where the mantissa is halved.
        let (below, above) = (
            std::f64::consts::SQRT_2 * (1.0 - 1e-9),
            std::f64::consts::SQRT_2 * (1.0 + 1e-9),
        );
        let mut x = 1e-300;
        while x < 1e300 {
            for y in [x, x * 1.000_000_1, x * below, x * above, x * 1.9] {
                let (a, b) = (ln_positive(y), y.ln());
                assert!(
                    (a - b).abs() <= 4.5e-16 * b.abs().max(1e-300),
                    "{y}: {a} vs {b}"
                );
            }
            x *= 1.37;
        }
        for i in 0..100_000 {
            let y = 1.0 + i as f64 * 1e-5;
            let (a, b) = (ln_positive(y), y.ln());
            assert!((a - b).abs() <= 4.5e-16 * b.abs(), "{y}: {a} vs {b}");
        }
        assert_eq!(ln_positive(1.0), 0.0);
    }

    #[test]
    fn log_sum_exp_is_stable() {
        let v = [-1000.0, -1000.0];
        assert!((log_sum_exp(v.iter().copied()) - (-1000.0 + 2f64.ln())).abs() < 1e-12);
        assert_eq!(log_sum_exp([].iter().copied()), f64::NEG_INFINITY);
        let w: Vec<f64> = (0..11)
            .map(|i| -0.7 * i as f64)
            .chain([-60.0, -1e4])
            .collect();
        let direct = w.iter().map(|x| x.exp()).sum::<f64>().ln();
        assert!((log_sum_exp(w.iter().copied()) - direct).abs() < 1e-15);
        let tied = [-3.0, -3.0, f64::NEG_INFINITY];
        assert!((log_sum_exp(tied.iter().copied()) - (-3.0 + 2f64.ln())).abs() < 1e-15);
    }
}
