//! The top eigenpairs of a symmetric matrix by block Krylov iteration with Rayleigh-Ritz, for
//! spectral clustering's few largest eigenvalues of `M + I` (n x n, eigenvalues in [0, 2]).
//!
//! A fixed-size method that cannot loop: the basis `[V, AV, A^2 V, ...]` of a seeded random block
//! `V` grows block by block (each orthogonalised twice against the basis, vectors that vanish
//! dropped: the space is then invariant), the Ritz pairs of `Q^T A Q` are checked by their
//! residuals `||A x - theta x||` (a bound on each Ritz value's error), and the caller falls back
//! to the full decomposition when they have not converged within the size limit.

use faer::{Mat, MatRef, Side};

use crate::rng::SplitMix64;

/// Extra vectors in the block beyond the eigenpairs asked for (they speed convergence).
const OVERSAMPLE: usize = 8;
/// The basis grows to at most this many blocks.
const MAX_BLOCKS: usize = 20;
/// A new basis vector whose norm falls below this share of its norm before orthogonalisation
/// adds nothing new.
const BREAKDOWN: f64 = 1e-10;
/// Ritz values that moved by at most this times the residual tolerance over one block have
/// settled, and their vectors are worth checking.
const SETTLED: f64 = 1e-3;

/// Ritz pairs of the `m` largest eigenvalues of a symmetric n x n matrix, given as `apply`
/// (a block of vectors to the matrix times it), descending, once every residual is at most
/// `tol`; None when they do not converge within `MAX_BLOCKS` blocks (or the matrix is too
/// small for the method to pay).
pub fn top_eigenpairs(
    mut apply: impl FnMut(MatRef<f64>) -> Mat<f64>,
    n: usize,
    m: usize,
    tol: f64,
    seed: u64,
) -> Option<(Vec<f64>, Mat<f64>)> {
    let b = m + OVERSAMPLE;
    if m == 0 || 3 * b > n {
        return None;
    }
    let mut rng = SplitMix64::new(seed);
    let mut block = Mat::<f64>::from_fn(n, b, |_, _| rng.next_f64() - 0.5);
    // The basis Q, A Q and the projection T = Q^T A Q grow in place: each block adds columns,
    // and T only the products of the new columns (the old ones do not change).
    let cap = (MAX_BLOCKS * b).min(n / 2 + b);
    let mut basis = Mat::<f64>::zeros(n, cap);
    let mut a_basis = Mat::<f64>::zeros(n, cap);
    let mut projected = Mat::<f64>::zeros(cap, cap);
    let mut s = 0;
    let mut previous: Vec<f64> = Vec::new();
    for _ in 0..MAX_BLOCKS {
        let new = orthogonalise(basis.subcols(0, s), block);
        let added = new.ncols();
        if added == 0 {
            break; // an invariant subspace: the Ritz pairs are exact
        }
        if s + added > cap {
            return None;
        }
        let a_new = apply(new.as_ref());
        basis.subcols_mut(s, added).copy_from(&new);
        a_basis.subcols_mut(s, added).copy_from(&a_new);
        s += added;
        let cross = basis.subcols(0, s).transpose() * &a_new;
        for j in 0..added {
            for i in 0..s {
                projected[(i, s - added + j)] = cross[(i, j)];
                projected[(s - added + j, i)] = cross[(i, j)];
            }
        }
        if s >= m + OVERSAMPLE {
            // Ritz values settle before the vectors do (their error is about the residual
            // squared over the gap), and the values alone cost half a decomposition: the
            // vectors and residuals are only computed once the values stop moving.
            let t = projected.submatrix(0, 0, s, s);
            let values = top_values(t, m)?;
            let settled = previous
                .iter()
                .zip(&values)
                .all(|(a, b)| (a - b).abs() <= SETTLED * tol);
            if previous.len() == m
                && settled
                && let Some(pairs) = ritz(basis.subcols(0, s), a_basis.subcols(0, s), t, m, tol)
            {
                return Some(pairs);
            }
            previous = values;
        }
        if s + b > n / 2 {
            return None;
        }
        block = a_new;
    }
    ritz(
        basis.subcols(0, s),
        a_basis.subcols(0, s),
        projected.submatrix(0, 0, s, s),
        m,
        tol,
    )
}

/// The `m` largest eigenvalues of the symmetric `t`, descending.
fn top_values(t: MatRef<f64>, m: usize) -> Option<Vec<f64>> {
    let mut values = t.self_adjoint_eigenvalues(Side::Lower).ok()?;
    values.reverse();
    values.truncate(m);
    Some(values)
}

/// The Ritz pairs of the basis `q` (with `aq = A q` and `t = q^T A q`), if their residuals
/// are all within `tol`.
fn ritz(
    q: MatRef<f64>,
    aq: MatRef<f64>,
    t: MatRef<f64>,
    m: usize,
    tol: f64,
) -> Option<(Vec<f64>, Mat<f64>)> {
    let s = q.ncols();
    if s < m {
        return None;
    }
    let evd = t.self_adjoint_eigen(Side::Lower).ok()?;
    let theta = evd.S().column_vector();
    let y = evd.U();
    let top = Mat::<f64>::from_fn(s, m, |i, c| y[(i, s - 1 - c)]);
    let x = q * &top;
    let ax = aq * &top;
    let mut values = Vec::with_capacity(m);
    for c in 0..m {
        let th = theta[s - 1 - c];
        let r2: f64 = x
            .col_as_slice(c)
            .iter()
            .zip(ax.col_as_slice(c))
            .map(|(xi, axi)| (axi - th * xi).powi(2))
            .sum();
        // A NaN residual fails the test too.
        if r2.is_nan() || r2.sqrt() > tol {
            return None;
        }
        values.push(th);
    }
    Some((values, x))
}

/// The columns of `w` orthogonalised against the orthonormal `q` (twice, as classical
/// Gram-Schmidt needs) and among themselves; columns that vanish are dropped.
fn orthogonalise(q: MatRef<f64>, mut w: Mat<f64>) -> Mat<f64> {
    let n = w.nrows();
    let before: Vec<f64> = (0..w.ncols()).map(|c| norm(&w, c)).collect();
    if q.ncols() > 0 {
        for _ in 0..2 {
            let coef = q.transpose() * &w;
            w -= q * &coef;
        }
    }
    let mut kept: Vec<Vec<f64>> = Vec::new();
    for (c, norm_before) in before.iter().enumerate() {
        let mut v: Vec<f64> = w.col_as_slice(c).to_vec();
        for _ in 0..2 {
            for u in &kept {
                let d: f64 = u.iter().zip(&v).map(|(a, b)| a * b).sum();
                v.iter_mut().zip(u).for_each(|(x, y)| *x -= d * y);
            }
        }
        let nv = v.iter().map(|x| x * x).sum::<f64>().sqrt();
        if nv > BREAKDOWN * norm_before.max(f64::MIN_POSITIVE) {
            v.iter_mut().for_each(|x| *x /= nv);
            kept.push(v);
        }
    }
    let mut out = Mat::<f64>::zeros(n, kept.len());
    for (c, v) in kept.iter().enumerate() {
        out.col_as_slice_mut(c).copy_from_slice(v);
    }
    out
}

fn norm(w: &Mat<f64>, c: usize) -> f64 {
    w.col_as_slice(c).iter().map(|v| v * v).sum::<f64>().sqrt()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn matches_the_full_decomposition_and_handles_repeated_eigenvalues() {
        // A = U diag(lambda) U^T with a known spectrum: three eigenvalues 2 (three components'
        // worth of multiplicity), two more, then a gap, then a bulk.
        let n = 400;
        let mut rng = SplitMix64::new(1);
        let g = Mat::<f64>::from_fn(n, n, |_, _| rng.next_f64() - 0.5);
        let u = g.qr().compute_Q();
        let lambda: Vec<f64> = (0..n)
            .map(|i| match i {
                0..3 => 2.0,
                3 => 1.5,
                4 => 1.3,
                _ => 0.8 * (1.0 - i as f64 / n as f64),
            })
            .collect();
        let d = Mat::<f64>::from_fn(n, n, |i, j| if i == j { lambda[i] } else { 0.0 });
        let a = &u * &d * u.transpose();
        let (values, vectors) = top_eigenpairs(|v| &a * v, n, 5, 1e-7, 7).expect("converges");
        let expect = [2.0, 2.0, 2.0, lambda[3], lambda[4]];
        for (v, e) in values.iter().zip(expect) {
            assert!((v - e).abs() < 1e-7, "{values:?}");
        }
        // Orthonormal eigenvectors with small residuals.
        let gram = vectors.transpose() * &vectors;
        for i in 0..5 {
            for j in 0..5 {
                let want = if i == j { 1.0 } else { 0.0 };
                assert!((gram[(i, j)] - want).abs() < 1e-7);
            }
        }
        // Too small a matrix for the method: the caller decomposes fully.
        assert!(top_eigenpairs(|v| v.to_owned(), 20, 5, 1e-8, 7).is_none());
    }
}
