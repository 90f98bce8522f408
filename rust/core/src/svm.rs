//! Linear SVM by dual coordinate descent (Hsieh et al. 2008, as in liblinear), for goal
//! detection on ST-HMP features (001 §3.4): squared-hinge loss, one-vs-rest for more than two
//! classes, dense or CSR input. Only the weight vector and the dual variables are kept, never a
//! Gram matrix of the (very wide) features.

use crate::error::{Error, Result, check_finite};
use crate::rng::SplitMix64;

/// Training rows, dense (row-major) or compressed sparse rows.
#[derive(Debug, Clone, Copy)]
pub enum Rows<'a> {
    Dense {
        data: &'a [f64],
        rows: usize,
        cols: usize,
    },
    /// Column indices as `u32` (scipy's int32 indices reinterpret as they are, without a
    /// copy: the training matrices of goal detection hold tens of millions of entries).
    Csr {
        data: &'a [f64],
        indices: &'a [u32],
        indptr: &'a [usize],
        rows: usize,
        cols: usize,
    },
}

impl<'a> Rows<'a> {
    pub fn rows(&self) -> usize {
        match self {
            Rows::Dense { rows, .. } | Rows::Csr { rows, .. } => *rows,
        }
    }
    pub fn cols(&self) -> usize {
        match self {
            Rows::Dense { cols, .. } | Rows::Csr { cols, .. } => *cols,
        }
    }

    fn validate(&self) -> Result<()> {
        match *self {
            Rows::Dense { data, rows, cols } => {
                if rows == 0 || cols == 0 {
                    return Err(Error::Empty {
                        name: "X".into(),
                        what: "the training set".into(),
                    });
                }
                if data.len() != rows * cols {
                    return Err(Error::shape("X", format!("{rows} x {cols}"), data.len()));
                }
                check_finite("X", data, cols, 0)
            }
            Rows::Csr {
                data,
                indices,
                indptr,
                rows,
                cols,
            } => {
                if rows == 0 || cols == 0 {
                    return Err(Error::Empty {
                        name: "X".into(),
                        what: "the training set".into(),
                    });
                }
                if indptr.len() != rows + 1
                    || indptr[0] != 0
                    || indptr[rows] != data.len()
                    || indices.len() != data.len()
                    || indptr.windows(2).any(|w| w[0] > w[1])
                {
                    return Err(Error::shape(
                        "X",
                        "a valid CSR matrix (indptr of rows + 1 increasing offsets)",
                        "inconsistent indptr / indices / data",
                    ));
                }
                if let Some(&j) = indices.iter().find(|&&j| j as usize >= cols) {
                    return Err(Error::shape("X", format!("column indices below {cols}"), j));
                }
                if let Some(p) = data.iter().position(|v| !v.is_finite()) {
                    let row = indptr.partition_point(|&o| o <= p) - 1;
                    return Err(Error::NonFinite {
                        name: "X".into(),
                        row,
                        col: indices[p] as usize,
                        value: data[p],
                    });
                }
                Ok(())
            }
        }
    }

    /// `w . x_i` (without the bias).
    #[inline]
    fn dot(&self, i: usize, w: &[f64]) -> f64 {
        match *self {
            Rows::Dense { data, cols, .. } => data[i * cols..(i + 1) * cols]
                .iter()
                .zip(w)
                .map(|(a, b)| a * b)
                .sum(),
            Rows::Csr {
                data,
                indices,
                indptr,
                ..
            } => {
                let (lo, hi) = (indptr[i], indptr[i + 1]);
                let (values, cols) = (&data[lo..hi], &indices[lo..hi]);
                // Four running sums: one would chain every add on the one before (a row has
                // ~17,000 entries in the goal detectors' features).
                let mut acc = [0.0; 4];
                let mut chunks = values.chunks_exact(4).zip(cols.chunks_exact(4));
                for (v, c) in &mut chunks {
                    for k in 0..4 {
                        acc[k] += v[k] * w[c[k] as usize];
                    }
                }
                let tail = values.len() - values.len() % 4;
                let rest: f64 = values[tail..]
                    .iter()
                    .zip(&cols[tail..])
                    .map(|(v, &c)| v * w[c as usize])
                    .sum();
                (acc[0] + acc[1]) + (acc[2] + acc[3]) + rest
            }
        }
    }

    /// `w += scale * x_i`.
    #[inline]
    fn axpy(&self, i: usize, scale: f64, w: &mut [f64]) {
        match *self {
            Rows::Dense { data, cols, .. } => {
                for (wv, x) in w.iter_mut().zip(&data[i * cols..(i + 1) * cols]) {
                    *wv += scale * x;
                }
            }
            Rows::Csr {
                data,
                indices,
                indptr,
                ..
            } => {
                let (lo, hi) = (indptr[i], indptr[i + 1]);
                for (v, &c) in data[lo..hi].iter().zip(&indices[lo..hi]) {
                    w[c as usize] += scale * v;
                }
            }
        }
    }

    fn norm2(&self, i: usize) -> f64 {
        match *self {
            Rows::Dense { data, cols, .. } => {
                data[i * cols..(i + 1) * cols].iter().map(|v| v * v).sum()
            }
            Rows::Csr { data, indptr, .. } => {
                data[indptr[i]..indptr[i + 1]].iter().map(|v| v * v).sum()
            }
        }
    }
}

/// Options of [`LinearSvm::fit`]; the defaults are scikit-learn's `LinearSVC`'s.
#[derive(Debug, Clone, PartialEq)]
pub struct SvmOptions {
    pub c: f64,
    pub tol: f64,
    pub max_iter: usize,
    pub seed: u64,
    /// The constant feature appended for the intercept (liblinear's bias; 0 for none).
    pub bias: f64,
}

impl Default for SvmOptions {
    fn default() -> Self {
        Self {
            c: 1.0,
            tol: 1e-4,
            max_iter: 1000,
            seed: 0,
            bias: 1.0,
        }
    }
}

/// A fitted linear SVM: one weight vector (and intercept) per class, or one for two classes.
#[derive(Debug, Clone, PartialEq)]
pub struct LinearSvm {
    pub classes: Vec<i64>,
    /// Row-major `models x cols`.
    pub weights: Vec<f64>,
    pub intercepts: Vec<f64>,
    /// Epochs the solver ran, per model.
    pub iterations: Vec<usize>,
    cols: usize,
}

/// Dual coordinate descent for the squared-hinge SVM with labels y in {-1, +1}.
fn solve(x: &Rows<'_>, y: &[f64], opt: &SvmOptions) -> (Vec<f64>, f64, usize) {
    let (n, d) = (x.rows(), x.cols());
    let diag = 0.5 / opt.c;
    let mut w = vec![0.0; d];
    let mut b = 0.0;
    let mut alpha = vec![0.0; n];
    let qii: Vec<f64> = (0..n)
        .map(|i| x.norm2(i) + opt.bias * opt.bias + diag)
        .collect();
    let mut order: Vec<usize> = (0..n).collect();
    let mut rng = SplitMix64::new(opt.seed);
    let mut epochs = 0;
    while epochs < opt.max_iter {
        epochs += 1;
        for i in (1..n).rev() {
            order.swap(i, rng.below(i + 1));
        }
        let (mut pg_max, mut pg_min) = (f64::NEG_INFINITY, f64::INFINITY);
        for &i in &order {
            let g = y[i] * (x.dot(i, &w) + b * opt.bias) - 1.0 + diag * alpha[i];
            let pg = if alpha[i] == 0.0 { g.min(0.0) } else { g };
            pg_max = pg_max.max(pg);
            pg_min = pg_min.min(pg);
            if pg.abs() > 1e-12 {
                let old = alpha[i];
                alpha[i] = (old - g / qii[i]).max(0.0);
                let delta = (alpha[i] - old) * y[i];
                x.axpy(i, delta, &mut w);
                b += delta * opt.bias;
            }
        }
        if pg_max - pg_min <= opt.tol {
            break;
        }
    }
    (w, b * opt.bias, epochs)
}

impl LinearSvm {
    pub fn fit(x: Rows<'_>, labels: &[i64], options: &SvmOptions) -> Result<Self> {
        x.validate()?;
        if labels.len() != x.rows() {
            return Err(Error::shape(
                "y",
                format!("{} labels (one per row of X)", x.rows()),
                labels.len(),
            ));
        }
        if !(options.c.is_finite() && options.c > 0.0) {
            return Err(Error::invalid("C", options.c, "must be finite and > 0"));
        }
        let mut classes = labels.to_vec();
        classes.sort_unstable();
        classes.dedup();
        if classes.len() < 2 {
            return Err(Error::invalid(
                "y",
                format!("{classes:?}"),
                "needs at least two classes",
            ));
        }
        let positive: Vec<i64> = if classes.len() == 2 {
            vec![classes[1]]
        } else {
            classes.clone()
        };
        let mut weights = Vec::new();
        let mut intercepts = Vec::new();
        let mut iterations = Vec::new();
        for &c in &positive {
            let y: Vec<f64> = labels
                .iter()
                .map(|&l| if l == c { 1.0 } else { -1.0 })
                .collect();
            let (w, b, it) = solve(&x, &y, options);
            weights.extend(w);
            intercepts.push(b);
            iterations.push(it);
        }
        Ok(Self {
            classes,
            weights,
            intercepts,
            iterations,
            cols: x.cols(),
        })
    }

    /// Decision values, row-major `rows x models` (one column for two classes).
    pub fn decision_function(&self, x: Rows<'_>) -> Result<Vec<f64>> {
        x.validate()?;
        if x.cols() != self.cols {
            return Err(Error::shape(
                "X",
                format!("{} features, as in training", self.cols),
                x.cols(),
            ));
        }
        let models = self.intercepts.len();
        let mut out = Vec::with_capacity(x.rows() * models);
        for i in 0..x.rows() {
            for m in 0..models {
                out.push(
                    x.dot(i, &self.weights[m * self.cols..(m + 1) * self.cols])
                        + self.intercepts[m],
                );
            }
        }
        Ok(out)
    }

    pub fn predict(&self, x: Rows<'_>) -> Result<Vec<i64>> {
        let models = self.intercepts.len();
        let scores = self.decision_function(x)?;
        Ok(scores
            .chunks(models)
            .map(|s| {
                if models == 1 {
                    self.classes[usize::from(s[0] > 0.0)]
                } else {
                    let best = (0..models)
                        .max_by(|&a, &b| s[a].total_cmp(&s[b]))
                        .expect("at least one model");
                    self.classes[best]
                }
            })
            .collect())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn separates_two_blobs_dense_and_sparse_alike() {
        let mut rng = SplitMix64::new(2);
        let (n, d) = (200, 5);
        let mut data = Vec::new();
        let mut y = Vec::new();
        for i in 0..n {
            let label = (i % 2) as i64;
            for j in 0..d {
                let centre = if label == 1 && j < 2 { 2.0 } else { 0.0 };
                data.push(centre + rng.next_f64() - 0.5);
            }
            y.push(label);
        }
        let dense = Rows::Dense {
            data: &data,
            rows: n,
            cols: d,
        };
        let svm = LinearSvm::fit(dense, &y, &SvmOptions::default()).unwrap();
        let acc = svm
            .predict(dense)
            .unwrap()
            .iter()
            .zip(&y)
            .filter(|(a, b)| a == b)
            .count();
        assert_eq!(acc, n);
        let indptr: Vec<usize> = (0..=n).map(|i| i * d).collect();
        let indices: Vec<u32> = (0..n * d).map(|p| (p % d) as u32).collect();
        let csr = Rows::Csr {
            data: &data,
            indices: &indices,
            indptr: &indptr,
            rows: n,
            cols: d,
        };
        let svm2 = LinearSvm::fit(csr, &y, &SvmOptions::default()).unwrap();
        for (a, b) in svm.weights.iter().zip(&svm2.weights) {
            assert!((a - b).abs() < 1e-12);
        }
        assert!(matches!(
            LinearSvm::fit(dense, &vec![0; n], &SvmOptions::default()),
            Err(Error::InvalidParameter { .. })
        ));
    }
}
