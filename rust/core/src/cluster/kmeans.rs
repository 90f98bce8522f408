//! k-means with k-means++ seeding and seeded restarts, on row-major points.

use crate::rng::SplitMix64;

/// The best of `n_init` seeded k-means++ / Lloyd runs: labels and inertia.
pub fn kmeans(points: &[f64], dim: usize, k: usize, n_init: usize, seed: u64) -> (Vec<usize>, f64) {
    let n = points.len() / dim;
    let mut rng = SplitMix64::new(seed);
    let mut best: Option<(Vec<usize>, f64)> = None;
    for _ in 0..n_init.max(1) {
        let centres = plus_plus(points, dim, k, &mut rng);
        let (labels, inertia) = lloyd(points, dim, centres, 300);
        if best.as_ref().is_none_or(|(_, b)| inertia < *b) {
            best = Some((labels, inertia));
        }
    }
    let (labels, inertia) = best.expect("at least one run");
    debug_assert_eq!(labels.len(), n);
    (canonical(labels), inertia)
}

fn dist2(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| (x - y) * (x - y)).sum()
}

fn plus_plus(points: &[f64], dim: usize, k: usize, rng: &mut SplitMix64) -> Vec<f64> {
    let n = points.len() / dim;
    let mut centres = Vec::with_capacity(k * dim);
    let first = rng.below(n);
    centres.extend_from_slice(&points[first * dim..(first + 1) * dim]);
    let mut d2: Vec<f64> = points
        .chunks(dim)
        .map(|p| dist2(p, &centres[..dim]))
        .collect();
    for _ in 1..k {
        let total: f64 = d2.iter().sum();
        let pick = if total > 0.0 {
            let mut r = rng.next_f64() * total;
            let mut idx = n - 1;
            for (i, v) in d2.iter().enumerate() {
                if r < *v {
                    idx = i;
                    break;
                }
                r -= v;
            }
            idx
        } else {
            rng.below(n)
        };
        let c = &points[pick * dim..(pick + 1) * dim];
        centres.extend_from_slice(c);
        for (v, p) in d2.iter_mut().zip(points.chunks(dim)) {
            *v = v.min(dist2(p, c));
        }
    }
    centres
}

fn lloyd(points: &[f64], dim: usize, mut centres: Vec<f64>, max_iter: usize) -> (Vec<usize>, f64) {
    let k = centres.len() / dim;
    let n = points.len() / dim;
    let mut labels = vec![usize::MAX; n];
    let mut inertia = 0.0;
    for _ in 0..max_iter {
        let mut changed = false;
        inertia = 0.0;
        for (label, p) in labels.iter_mut().zip(points.chunks(dim)) {
            let (best, d) = centres
                .chunks(dim)
                .enumerate()
                .map(|(j, c)| (j, dist2(p, c)))
                .min_by(|a, b| a.1.total_cmp(&b.1))
                .expect("k >= 1");
            inertia += d;
            if *label != best {
                *label = best;
                changed = true;
            }
        }
        if !changed {
            break;
        }
        let mut sums = vec![0.0; k * dim];
        let mut counts = vec![0usize; k];
        for (label, p) in labels.iter().zip(points.chunks(dim)) {
            counts[*label] += 1;
            for (s, v) in sums[label * dim..(label + 1) * dim].iter_mut().zip(p) {
                *s += v;
            }
        }
        for j in 0..k {
            // An emptied cluster keeps its centre rather than becoming NaN.
            if counts[j] > 0 {
                for (c, s) in centres[j * dim..(j + 1) * dim]
                    .iter_mut()
                    .zip(&sums[j * dim..])
                {
                    *c = s / counts[j] as f64;
                }
            }
        }
    }
    (labels, inertia)
}

/// Relabels clusters in order of first appearance, so equal partitions get equal labels.
pub fn canonical(labels: Vec<usize>) -> Vec<usize> {
    let mut map = std::collections::HashMap::new();
    labels
        .into_iter()
        .map(|l| {
            let next = map.len();
            *map.entry(l).or_insert(next)
        })
        .collect()
}
