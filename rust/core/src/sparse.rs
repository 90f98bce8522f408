//! Sparse coding for ST-HMP features (001 §3.4, METHODS §6): Batch orthogonal matching
//! pursuit over a fixed dictionary, and K-SVD dictionary learning with unit-norm atoms.
//!
//! Layouts follow scikit-learn: signals are rows of `X` (`n x f`), atoms rows of the
//! dictionary (`m x f`), codes rows of `n x m`.

use faer::Mat;

use crate::error::{Error, Result, check_finite};
use crate::rng::SplitMix64;

fn check_matrix(name: &str, data: &[f64], rows: usize, cols: usize) -> Result<()> {
    if rows == 0 || cols == 0 {
        return Err(Error::Empty {
            name: name.into(),
            what: format!("{name} ({rows} x {cols})"),
        });
    }
    if data.len() != rows * cols {
        return Err(Error::shape(
            name,
            format!("{rows} x {cols} values"),
            data.len(),
        ));
    }
    check_finite(name, data, cols, 0)
}

fn as_mat(data: &[f64], rows: usize, cols: usize) -> Mat<f64> {
    Mat::from_fn(rows, cols, |i, j| data[i * cols + j])
}

/// Batch-OMP (Rubinstein, Zibulevsky & Elad 2008): codes of `n` signals with at most `k`
/// nonzeros each over `m` atoms. The Gram matrix `D D^T` and the correlations `X D^T` are
/// computed once by matrix products; each signal then costs `O(k m + k^3)`: greedy selection
/// on the updated correlations and a growing Cholesky factor of the selected atoms' Gram.
///
/// Atoms should have unit norm (as K-SVD keeps them); returns row-major `n x m` codes.
pub fn batch_omp(
    x: &[f64],
    n: usize,
    dictionary: &[f64],
    m: usize,
    f: usize,
    k: usize,
) -> Result<Vec<f64>> {
    check_matrix("X", x, n, f)?;
    check_matrix("dictionary", dictionary, m, f)?;
    if k == 0 || k > m.min(f) {
        return Err(Error::invalid(
            "n_nonzero_coefs",
            k,
            format!("must lie in 1..={} (atoms and features bound it)", m.min(f)),
        ));
    }
    crate::cpu::clear_upper_vector_state();
    let d = as_mat(dictionary, m, f);
    let xm = as_mat(x, n, f);
    let gram_mat = &d * d.transpose();
    // Row-major copy: the updates below walk whole rows of the (symmetric) Gram matrix.
    let gram: Vec<f64> = (0..m * m).map(|i| gram_mat[(i / m, i % m)]).collect();
    let corr0 = &xm * d.transpose(); // n x m
    let mut codes = vec![0.0; n * m];
    let mut alpha = vec![0.0; m];
    let mut alpha0 = vec![0.0; m];
    let mut selected: Vec<usize> = Vec::with_capacity(k);
    let mut chol = vec![0.0; k * k]; // lower triangular, row-major k x k
    let mut gamma = vec![0.0; k];
    let mut tmp = vec![0.0; k];
    for s in 0..n {
        for (j, a) in alpha.iter_mut().enumerate() {
            *a = corr0[(s, j)];
        }
        alpha0.copy_from_slice(&alpha);
        selected.clear();
        for it in 0..k {
            let (best, mag) = alpha
                .iter()
                .enumerate()
                .filter(|(j, _)| !selected.contains(j))
                .map(|(j, a)| (j, a.abs()))
                .fold(
                    (usize::MAX, -1.0),
                    |acc, v| if v.1 > acc.1 { v } else { acc },
                );
            if best == usize::MAX || mag <= 1e-12 {
                break;
            }
            // Grow the Cholesky factor of G[selected, selected] by one row.
            let mut diag = gram[best * m + best];
            for (c, &j) in selected.iter().enumerate() {
                let mut v = gram[best * m + j];
                for q in 0..c {
                    v -= chol[it * k + q] * chol[c * k + q];
                }
                v /= chol[c * k + c];
                chol[it * k + c] = v;
                diag -= v * v;
            }
            if diag <= 1e-12 {
                break; // the atom is (numerically) in the span of those selected
            }
            chol[it * k + it] = diag.sqrt();
            selected.push(best);
            let r = selected.len();
            // gamma = G_I^-1 alpha0_I by two triangular solves.
            for i in 0..r {
                let mut v = alpha0[selected[i]];
                for q in 0..i {
                    v -= chol[i * k + q] * tmp[q];
                }
                tmp[i] = v / chol[i * k + i];
            }
            for i in (0..r).rev() {
                let mut v = tmp[i];
                for q in i + 1..r {
                    v -= chol[q * k + i] * gamma[q];
                }
                gamma[i] = v / chol[i * k + i];
            }
            // alpha = alpha0 - G[:, I] gamma, one contiguous Gram row per selected atom.
            alpha.copy_from_slice(&alpha0);
            for (q, &sel) in selected.iter().enumerate() {
                let g = gamma[q];
                for (a, gr) in alpha.iter_mut().zip(&gram[sel * m..(sel + 1) * m]) {
                    *a -= g * gr;
                }
            }
        }
        for (q, &j) in selected.iter().enumerate() {
            codes[s * m + j] = gamma[q];
        }
    }
    Ok(codes)
}

/// Power steps per atom update (1 is Rubinstein's approximate K-SVD).
const POWER_STEPS: usize = 3;

/// Options of [`ksvd`].
#[derive(Debug, Clone, PartialEq)]
pub struct KsvdOptions {
    pub atoms: usize,
    pub sparsity: usize,
    pub iterations: usize,
    pub seed: u64,
}

impl Default for KsvdOptions {
    /// The papers' M = 100 atoms and K = 4 nonzeros.
    fn default() -> Self {
        Self {
            atoms: 100,
            sparsity: 4,
            iterations: 10,
            seed: 0,
        }
    }
}

/// K-SVD dictionary learning (Aharon, Elad & Bruckstein 2006), in the approximate form of
/// Rubinstein et al.: each atom's rank-one update takes a few power steps instead of an SVD.
/// Atoms start as seeded random signals, stay unit-norm, and an atom no signal uses is
/// replaced by the worst-represented signal. Returns the `atoms x f` dictionary and the
/// reconstruction error (RMS) after each iteration.
pub fn ksvd(x: &[f64], n: usize, f: usize, options: &KsvdOptions) -> Result<(Vec<f64>, Vec<f64>)> {
    check_matrix("X", x, n, f)?;
    let m = options.atoms;
    if m == 0 || m > n {
        return Err(Error::invalid(
            "n_atoms",
            m,
            format!("must lie in 1..={n}: a dictionary larger than the data cannot be learned"),
        ));
    }
    let mut rng = SplitMix64::new(options.seed);
    let mut order: Vec<usize> = (0..n).collect();
    for i in (1..n).rev() {
        order.swap(i, rng.below(i + 1));
    }
    let mut dict = vec![0.0; m * f];
    let mut filled = 0;
    for &s in &order {
        let row = &x[s * f..(s + 1) * f];
        let norm = row.iter().map(|v| v * v).sum::<f64>().sqrt();
        if norm > 1e-12 {
            for (d, v) in dict[filled * f..(filled + 1) * f].iter_mut().zip(row) {
                *d = v / norm;
            }
            filled += 1;
            if filled == m {
                break;
            }
        }
    }
    if filled < m {
        return Err(Error::invalid(
            "X",
            "mostly zero",
            format!("only {filled} nonzero signals to start {m} atoms from"),
        ));
    }
    let mut errors = Vec::with_capacity(options.iterations);
    for _ in 0..options.iterations {
        let mut codes = batch_omp(x, n, &dict, m, f, options.sparsity.min(m).min(f))?;
        for j in 0..m {
            let users: Vec<usize> = (0..n).filter(|&s| codes[s * m + j] != 0.0).collect();
            if users.is_empty() {
                continue;
            }
            // The users' residuals without atom j, E; one power step: d = E^T g, g = E d.
            let mut residuals = Vec::with_capacity(users.len() * f);
            for &s in &users {
                let start = residuals.len();
                residuals.extend_from_slice(&x[s * f..(s + 1) * f]);
                for a in (0..m).filter(|&a| a != j) {
                    let c = codes[s * m + a];
                    if c != 0.0 {
                        for (rv, dv) in residuals[start..].iter_mut().zip(&dict[a * f..(a + 1) * f])
                        {
                            *rv -= c * dv;
                        }
                    }
                }
            }
            // Rank-one approximation of E by a few power steps from the current code: close
            // to the SVD that exact K-SVD takes, at O(users x f) each.
            let mut g: Vec<f64> = users.iter().map(|&s| codes[s * m + j]).collect();
            let mut atom = vec![0.0; f];
            for _ in 0..POWER_STEPS {
                atom.iter_mut().for_each(|v| *v = 0.0);
                for (r, gv) in residuals.chunks(f).zip(&g) {
                    for (av, rv) in atom.iter_mut().zip(r) {
                        *av += rv * gv;
                    }
                }
                let norm = atom.iter().map(|v| v * v).sum::<f64>().sqrt();
                if norm <= 1e-12 {
                    break;
                }
                atom.iter_mut().for_each(|v| *v /= norm);
                for (r, gv) in residuals.chunks(f).zip(g.iter_mut()) {
                    *gv = r.iter().zip(&atom).map(|(a, b)| a * b).sum();
                }
            }
            if atom.iter().all(|v| *v == 0.0) {
                continue;
            }
            for (&s, gv) in users.iter().zip(&g) {
                codes[s * m + j] = *gv;
            }
            dict[j * f..(j + 1) * f].copy_from_slice(&atom);
        }
        // Replace atoms nobody used by the worst-represented signals.
        let codes = batch_omp(x, n, &dict, m, f, options.sparsity.min(m).min(f))?;
        let mut err: Vec<(f64, usize)> = (0..n)
            .map(|s| {
                let mut e = 0.0;
                for c in 0..f {
                    let mut v = x[s * f + c];
                    for a in 0..m {
                        v -= codes[s * m + a] * dict[a * f + c];
                    }
                    e += v * v;
                }
                (e, s)
            })
            .collect();
        let total: f64 = err.iter().map(|e| e.0).sum();
        errors.push((total / (n * f) as f64).sqrt());
        err.sort_by(|a, b| b.0.total_cmp(&a.0));
        let mut worst = err.into_iter();
        for j in 0..m {
            if (0..n).all(|s| codes[s * m + j] == 0.0)
                && let Some((_, s)) = worst.next()
            {
                let row = &x[s * f..(s + 1) * f];
                let norm = row.iter().map(|v| v * v).sum::<f64>().sqrt();
                if norm > 1e-12 {
                    for (d, v) in dict[j * f..(j + 1) * f].iter_mut().zip(row) {
                        *d = v / norm;
                    }
                }
            }
        }
    }
    Ok((dict, errors))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn omp_recovers_an_exact_sparse_code() {
        // An orthonormal-ish dictionary of 6 atoms in 4-D plus two extra atoms.
        let dict = vec![
            1.0, 0.0, 0.0, 0.0, //
            0.0, 1.0, 0.0, 0.0, //
            0.0, 0.0, 1.0, 0.0, //
            0.0, 0.0, 0.0, 1.0, //
            0.5, 0.5, 0.5, 0.5, //
            0.5, -0.5, 0.5, -0.5,
        ];
        // x = 2 * atom1 - 3 * atom4
        let x: Vec<f64> = (0..4)
            .map(|c| 2.0 * dict[4 + c] - 3.0 * dict[16 + c])
            .collect();
        let codes = batch_omp(&x, 1, &dict, 6, 4, 2).unwrap();
        let expected = [0.0, 2.0, 0.0, 0.0, -3.0, 0.0];
        for (c, e) in codes.iter().zip(expected) {
            assert!((c - e).abs() < 1e-12, "{codes:?}");
        }
        assert!(matches!(
            batch_omp(&x, 1, &dict, 6, 4, 5),
            Err(Error::InvalidParameter { .. })
        ));
    }

    #[test]
    fn ksvd_lowers_the_error_recovers_atoms_and_keeps_them_unit() {
        let mut rng = SplitMix64::new(5);
        let mut normal = || (0..6).map(|_| rng.next_f64()).sum::<f64>() - 3.0;
        let (f, hidden_n, n) = (16, 20, 1000);
        let mut hidden: Vec<f64> = (0..hidden_n * f).map(|_| normal()).collect();
        for a in hidden.chunks_mut(f) {
            let norm = a.iter().map(|v| v * v).sum::<f64>().sqrt();
            a.iter_mut().for_each(|v| *v /= norm);
        }
        let mut rng = SplitMix64::new(6);
        let mut x = vec![0.0; n * f];
        for s in 0..n {
            for _ in 0..3 {
                let (a, c) = (rng.below(hidden_n), 1.0 + rng.next_f64());
                let sign = if rng.next_f64() < 0.5 { -1.0 } else { 1.0 };
                for k in 0..f {
                    x[s * f + k] += sign * c * hidden[a * f + k];
                }
            }
        }
        let opts = KsvdOptions {
            atoms: hidden_n,
            sparsity: 3,
            iterations: 20,
            seed: 1,
        };
        let (dict, errors) = ksvd(&x, n, f, &opts).unwrap();
        assert!(errors.last().unwrap() < &(0.6 * errors[0]), "{errors:?}");
        for a in dict.chunks(f) {
            let norm: f64 = a.iter().map(|v| v * v).sum::<f64>().sqrt();
            assert!((norm - 1.0).abs() < 1e-9);
        }
        let recovered = hidden
            .chunks(f)
            .filter(|h| {
                dict.chunks(f)
                    .any(|d| d.iter().zip(*h).map(|(a, b)| a * b).sum::<f64>().abs() > 0.99)
            })
            .count();
        assert!(
            recovered >= hidden_n / 2,
            "{recovered} of {hidden_n} atoms recovered"
        );
        let too_many = KsvdOptions {
            atoms: n + 1,
            ..opts
        };
        assert!(matches!(
            ksvd(&x, n, f, &too_many),
            Err(Error::InvalidParameter { .. })
        ));
    }
}
