//! Spectral clustering (000 §III-C, METHODS §3): squared-exponential affinities with a zero
//! diagonal, the random-walk Laplacian `L = I - D^-1 K` through its symmetric form, the number
//! of clusters by the eigengap, and k-means++ on the eigenvector embedding.

use faer::{Mat, MatRef, Side};

use crate::cpu::clear_upper_vector_state;
use crate::error::{Error, Result, check_rows};
use crate::special::exp_nonpositive;

use super::kmeans::kmeans;

// The eigenpairs of large components come from manigraph's own block Krylov solver
// ([`super::krylov`]), with the full self-adjoint decomposition as the fallback when its Ritz
// pairs have not converged. faer 0.24's partial (Lanczos) solver was fast too but never
// returned on the exploration windows of the peg task (1044 points in tight, nearly duplicated
// clusters): on a Krylov breakdown its reorthogonalisation loops forever on the vanishing
// residual. The block solver has a fixed size limit and drops vanishing vectors instead.

/// Components at least this large try the block Krylov solver first. Below, its basis (at most
/// half the component) runs out before the Ritz pairs converge, and the full decomposition
/// (2 ms at 200 points) is the cheaper way.
const PARTIAL_MIN: usize = 300;
/// Residual norm within which Ritz pairs count as converged (it bounds each eigenvalue's error).
const RITZ_TOLERANCE: f64 = 1e-6;

/// Options of [`spectral_clustering`]; `Default` gives the documented defaults.
#[derive(Debug, Clone, PartialEq)]
pub struct SpectralOptions {
    /// A fixed number of clusters; None picks it by the eigengap within the bounds below.
    pub n_clusters: Option<usize>,
    /// Bounds of the eigengap search (the trivial first gap, k = 1, is skipped by default).
    pub min_clusters: usize,
    pub max_clusters: usize,
    /// Kernel width; None uses the median, over points, of the distance to their k-th nearest
    /// neighbour with `k = min(7, max(1, floor(sqrt(n)) - 1))` (Zelnik-Manor & Perona's local
    /// scale, pooled): a within-cluster scale, where the median pairwise distance would be a
    /// between-cluster one and blur the clusters. k shrinks with n so that it stays inside a
    /// cluster of a small data set: 6 demonstrations of 6 skills give 36 points in clusters of
    /// 6, where the 5th neighbour is the farthest one inside a point's own cluster.
    pub sigma: Option<f64>,
    /// With the default width, a floor on it as a fraction of the median pairwise distance.
    /// Near-deterministic data (simulated explorations of one contact state agree to a few
    /// thousandths) makes the local scale the jitter inside a state, and the clustering then
    /// splits states into their near-duplicate sub-blobs; mode discovery sets 0.2.
    pub sigma_floor: Option<f64>,
    /// With the default width, the most the local scale's neighbour may be: the size of the
    /// smallest cluster the caller knows of, less one (mode discovery: a skill's nominal
    /// explorations share one state). Without it, 72 explorations give the 7th neighbour, and
    /// groups of 6 then take their width from the next group.
    pub scale_neighbour: Option<usize>,
    pub seed: u64,
    /// k-means++ restarts; the lowest inertia wins.
    pub n_init: usize,
}

impl Default for SpectralOptions {
    fn default() -> Self {
        Self {
            n_clusters: None,
            min_clusters: 2,
            max_clusters: 10,
            sigma: None,
            sigma_floor: None,
            scale_neighbour: None,
            seed: 0,
            n_init: 10,
        }
    }
}

/// A clustering with what explains it.
#[derive(Debug, Clone, PartialEq)]
pub struct SpectralResult {
    /// Cluster of each point, numbered in order of first appearance.
    pub labels: Vec<usize>,
    pub n_clusters: usize,
    /// The smallest eigenvalues of the random-walk Laplacian, ascending (at least
    /// `max_clusters + 1` of them where n allows): the eigengap that chose k is visible here.
    pub eigenvalues: Vec<f64>,
    /// The affinity matrix K, row-major n x n, zero diagonal.
    pub affinity: Vec<f64>,
    pub sigma: f64,
}

/// The neighbour whose distance sets the default kernel width (see `SpectralOptions::sigma`).
fn neighbour_for_scale(n: usize) -> usize {
    ((n as f64).sqrt().floor() as usize)
        .saturating_sub(1)
        .clamp(1, 7)
}

/// Each point's distance to its k-th nearest distinct point (duplicates carry no scale), or
/// to its farthest one when fewer are distinct; points with no distinct neighbour are skipped.
/// One pass per row keeping the k smallest positive values in order (k is at most 7).
fn knn_distances(d2: &[f64], n: usize, k: usize) -> Vec<f64> {
    let mut nearest = vec![f64::INFINITY; k];
    d2.chunks_exact(n)
        .filter_map(|row| {
            nearest.fill(f64::INFINITY);
            let mut distinct = 0;
            for &v in row {
                if v > 0.0 {
                    distinct += 1;
                    if v < nearest[k - 1] {
                        let mut at = k - 1;
                        while at > 0 && nearest[at - 1] > v {
                            nearest[at] = nearest[at - 1];
                            at -= 1;
                        }
                        nearest[at] = v;
                    }
                }
            }
            (distinct > 0).then(|| nearest[k.min(distinct) - 1].sqrt())
        })
        .collect()
}

/// Squared distances between all points, row-major `n x n`, both triangles (exactly
/// symmetric: `(a - b)^2 = (b - a)^2`). Coordinate by coordinate over a transposed copy, so
/// that the loop runs along a row and vectorises.
fn squared_distances(points: &[f64], dim: usize) -> Vec<f64> {
    #[cfg(target_arch = "x86_64")]
    if crate::cpu::has_avx2_fma() {
        // SAFETY: the CPU has AVX2 and FMA.
        return unsafe { squared_distances_avx2(points, dim) };
    }
    squared_distances_any(points, dim)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn squared_distances_avx2(points: &[f64], dim: usize) -> Vec<f64> {
    squared_distances_any(points, dim)
}

#[inline(always)]
fn squared_distances_any(points: &[f64], dim: usize) -> Vec<f64> {
    let n = points.len() / dim;
    let coords: Vec<Vec<f64>> = (0..dim)
        .map(|c| points.iter().skip(c).step_by(dim).copied().collect())
        .collect();
    let mut d2 = vec![0.0; n * n];
    for (row, p) in d2.chunks_exact_mut(n).zip(points.chunks_exact(dim)) {
        for (&pc, coord) in p.iter().zip(&coords) {
            for (v, &q) in row.iter_mut().zip(coord) {
                *v += (pc - q) * (pc - q);
            }
        }
    }
    d2
}

/// Turns squared distances into the affinities `exp(-d2 / (2 sigma^2))`, zero on the
/// diagonal, in place (an n x n buffer costs about as much to fault in as to fill). Below
/// e^-700 the value is set to 0: exp would give a subnormal there, many times slower, for an
/// affinity nothing can tell from zero.
fn to_affinities(d2: &mut [f64], n: usize, scale: f64) {
    #[cfg(target_arch = "x86_64")]
    if crate::cpu::has_avx2_fma() {
        // SAFETY: the CPU has AVX2 and FMA.
        return unsafe { to_affinities_avx2(d2, n, scale) };
    }
    to_affinities_any(d2, n, scale)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn to_affinities_avx2(d2: &mut [f64], n: usize, scale: f64) {
    to_affinities_any(d2, n, scale)
}

/// Row by row, with the diagonal cleared after: the inner loop stays free of index
/// arithmetic and vectorises.
#[inline(always)]
fn to_affinities_any(d2: &mut [f64], n: usize, scale: f64) {
    for (i, row) in d2.chunks_exact_mut(n).enumerate() {
        for a in row.iter_mut() {
            let e = (*a * scale).max(-745.0);
            let x = exp_nonpositive(e);
            *a = if e < -700.0 { 0.0 } else { x };
        }
        row[i] = 0.0;
    }
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    let n = v.len();
    if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    }
}

/// Clusters `n` points of `dim` coordinates (row-major).
/// The kernel width `spectral_clustering` uses when `options.sigma` is None (see
/// `SpectralOptions::sigma`), or `options.sigma`. Zero when all points coincide.
pub fn kernel_width(points: &[f64], dim: usize, options: &SpectralOptions) -> Result<f64> {
    check_rows("X", "the point set", points, dim, true)?;
    if let Some(s) = options.sigma {
        return Ok(s);
    }
    let n = points.len() / dim;
    let d2 = squared_distances(points, dim);
    if d2.iter().all(|&v| v == 0.0) {
        return Ok(0.0);
    }
    let distances = || -> Vec<f64> {
        (0..n)
            .flat_map(|i| (i + 1..n).map(move |j| (i, j)))
            .map(|(i, j)| d2[i * n + j].sqrt())
            .collect()
    };
    Ok(default_width(&d2, n, options, distances))
}

/// The local-scale kernel width with its optional floor (`SpectralOptions::sigma`);
/// `distances` gives the pairwise distances, built only when needed.
fn default_width(
    d2: &[f64],
    n: usize,
    options: &SpectralOptions,
    distances: impl Fn() -> Vec<f64>,
) -> f64 {
    let cap = options.scale_neighbour.unwrap_or(usize::MAX).max(1);
    let k = neighbour_for_scale(n).min(cap).min(n - 1);
    let m = median(knn_distances(d2, n, k));
    let sigma_floor = options.sigma_floor;
    let all = (m <= 0.0 || sigma_floor.is_some()).then(distances);
    let local = if m > 0.0 {
        m
    } else {
        let all = all.as_deref().expect("built when m is 0");
        median(all.iter().copied().filter(|v| *v > 0.0).collect())
    };
    match (sigma_floor, all) {
        (Some(f), Some(all)) => local.max(f * median(all)),
        _ => local,
    }
}

pub fn spectral_clustering(
    points: &[f64],
    dim: usize,
    options: &SpectralOptions,
) -> Result<SpectralResult> {
    check_rows("X", "the point set", points, dim, true)?;
    clear_upper_vector_state();
    let n = points.len() / dim;
    if let Some(k) = options.n_clusters
        && (k == 0 || k > n)
    {
        return Err(Error::invalid(
            "n_clusters",
            k,
            format!("must lie in 1..={n} (the number of points)"),
        ));
    }
    if options.min_clusters == 0 || options.min_clusters > options.max_clusters {
        return Err(Error::invalid(
            "min_clusters",
            options.min_clusters,
            format!("must lie in 1..={}", options.max_clusters),
        ));
    }
    if let Some(s) = options.sigma
        && !(s.is_finite() && s > 0.0)
    {
        return Err(Error::invalid("sigma", s, "must be finite and > 0"));
    }

    let d2 = squared_distances(points, dim);
    // Pairwise distances, built only where the kernel width needs them.
    let distances = || -> Vec<f64> {
        (0..n)
            .flat_map(|i| (i + 1..n).map(move |j| (i, j)))
            .map(|(i, j)| d2[i * n + j].sqrt())
            .collect()
    };
    if d2.iter().all(|&v| v == 0.0) {
        // One point, or all identical: a single cluster is the only honest answer.
        return match options.n_clusters {
            Some(k) if k > 1 => Err(Error::invalid(
                "n_clusters",
                k,
                "all points are identical: they form one cluster",
            )),
            _ => Ok(SpectralResult {
                labels: vec![0; n],
                n_clusters: 1,
                eigenvalues: vec![0.0],
                affinity: vec![0.0; n * n],
                sigma: options.sigma.unwrap_or(0.0),
            }),
        };
    }
    let sigma = options
        .sigma
        .unwrap_or_else(|| default_width(&d2, n, options, distances));
    let scale = -0.5 / (sigma * sigma);
    clear_upper_vector_state();
    let mut affinity = d2;
    to_affinities(&mut affinity, n, scale);
    let degree: Vec<f64> = affinity.chunks(n).map(|r| r.iter().sum()).collect();
    if let Some(i) = degree.iter().position(|&g| g <= f64::MIN_POSITIVE) {
        return Err(Error::invalid(
            "sigma",
            sigma,
            format!(
                "point {i} has no neighbour at this kernel width (zero degree); \
                 use a larger sigma"
            ),
        ));
    }
    let inv_sqrt_deg: Vec<f64> = degree.iter().map(|g| 1.0 / g.sqrt()).collect();

    // M = D^-1/2 K D^-1/2 has eigenvalues 1 - lambda(L): the smallest of L are the largest
    // of M, shifted to M + I so that all are positive.
    let wanted = (options.n_clusters.unwrap_or(options.max_clusters) + 1).min(n);
    let graph = Normalised {
        affinity: &affinity,
        inv_sqrt_deg: &inv_sqrt_deg,
    };
    let mut spec = spectrum(&graph, wanted)?;
    clear_upper_vector_state();
    let eigenvalues: Vec<f64> = spec.top.iter().map(|t| (2.0 - t.0).max(0.0)).collect();

    let k = match options.n_clusters {
        Some(k) => k,
        None => {
            let hi = options.max_clusters.min(eigenvalues.len() - 1);
            let lo = options.min_clusters.min(hi).max(1);
            (lo..=hi)
                .max_by(|&a, &b| {
                    let ga = eigenvalues[a] - eigenvalues[a - 1];
                    let gb = eigenvalues[b] - eigenvalues[b - 1];
                    ga.total_cmp(&gb).then(b.cmp(&a))
                })
                .unwrap_or(1)
        }
    };
    let vectors = top_eigenvectors(&mut spec, &graph, k, &degree)?;
    clear_upper_vector_state();
    // Random-walk eigenvectors v = D^-1/2 u, as the embedding (Shi & Malik).
    let mut embedding = vec![0.0; n * k];
    for i in 0..n {
        for c in 0..k {
            embedding[i * k + c] = vectors[(i, c)] * inv_sqrt_deg[i];
        }
    }
    let (labels, _) = kmeans(&embedding, k, k, options.n_init, options.seed);
    let n_clusters = labels.iter().max().map_or(0, |m| m + 1);
    Ok(SpectralResult {
        labels,
        n_clusters,
        eigenvalues,
        affinity,
        sigma,
    })
}

/// Normalised affinities below this count as no edge when components are found: the
/// eigenvalues such weak links split apart are degenerate as far as a Krylov solver can tell.
const EDGE_FLOOR: f64 = 1e-8;

/// The matrix `M + I = D^-1/2 K D^-1/2 + I` whose top eigenpairs are wanted, kept as the
/// affinities and the degrees: the whole graph is only ever applied to blocks of vectors,
/// never stored a second time (an n x n buffer costs as much to fault in as to fill).
struct Normalised<'a> {
    /// K, row-major and symmetric.
    affinity: &'a [f64],
    inv_sqrt_deg: &'a [f64],
}

impl Normalised<'_> {
    fn n(&self) -> usize {
        self.inv_sqrt_deg.len()
    }

    /// `M + I` restricted to `members` (sorted), column-major.
    fn dense(&self, members: &[usize]) -> Mat<f64> {
        let n = self.n();
        let mut out = Mat::<f64>::zeros(members.len(), members.len());
        for (c, &j) in members.iter().enumerate() {
            let row = &self.affinity[j * n..(j + 1) * n];
            let g = self.inv_sqrt_deg[j];
            for (m, &i) in out.col_as_slice_mut(c).iter_mut().zip(members) {
                *m = row[i] * self.inv_sqrt_deg[i] * g;
            }
            out[(c, c)] += 1.0;
        }
        out
    }

    /// `(M + I) V = S K S V + V` with `S = D^-1/2`, for the whole graph.
    fn apply(&self, v: MatRef<f64>) -> Mat<f64> {
        let n = self.n();
        let s = self.inv_sqrt_deg;
        let scaled = Mat::<f64>::from_fn(n, v.ncols(), |i, c| s[i] * v[(i, c)]);
        // K is symmetric, so its row-major storage read column-major is K itself.
        let k = MatRef::from_column_major_slice(self.affinity, n, n);
        let mut out = k * &scaled;
        for c in 0..v.ncols() {
            for ((o, &si), &vi) in out
                .col_as_slice_mut(c)
                .iter_mut()
                .zip(s)
                .zip(v.col(c).iter())
            {
                *o = *o * si + vi;
            }
        }
        out
    }
}

/// Connected components of the graph whose edges are the normalised affinities above
/// [`EDGE_FLOOR`], each as its sorted point indices.
fn components(graph: &Normalised) -> Vec<Vec<usize>> {
    let n = graph.n();
    let mut seen = vec![false; n];
    let mut out = Vec::new();
    let mut stack = Vec::new();
    for start in 0..n {
        if seen[start] {
            continue;
        }
        seen[start] = true;
        stack.push(start);
        let mut members = Vec::new();
        while let Some(i) = stack.pop() {
            members.push(i);
            let row = &graph.affinity[i * n..(i + 1) * n];
            let gi = graph.inv_sqrt_deg[i];
            for (j, (&a, &gj)) in row.iter().zip(graph.inv_sqrt_deg).enumerate() {
                if j != i && !seen[j] && a * gi * gj > EDGE_FLOOR {
                    seen[j] = true;
                    stack.push(j);
                }
            }
        }
        members.sort_unstable();
        out.push(members);
    }
    out
}

/// One (nearly) disconnected component of the graph and its share of the spectrum.
struct Component {
    members: Vec<usize>,
    /// `M + I` restricted to the component; None while the component is the whole graph and
    /// no full decomposition has needed it.
    matrix: Option<Mat<f64>>,
    /// Its largest eigenvalues, descending (at most the `m` asked for).
    values: Vec<f64>,
    /// Their eigenvectors, once computed.
    vectors: Option<Mat<f64>>,
}

impl Component {
    fn matrix(&mut self, graph: &Normalised) -> &Mat<f64> {
        self.matrix
            .get_or_insert_with(|| graph.dense(&self.members))
    }
}

/// The top of the spectrum of `M + I`, component by component. A graph of c (nearly)
/// disconnected components has the top eigenvalue 2 about c times over, a multiplicity that a
/// Krylov solver started from one vector cannot resolve; one component at a time it is simple.
/// Eigenvalues alone are computed first: they choose k, and only then are the eigenvectors
/// that the embedding needs computed.
struct Spectrum {
    components: Vec<Component>,
    /// The `m` largest eigenvalues overall, descending, as (value, component, rank in it).
    top: Vec<(f64, usize, usize)>,
}

fn spectrum(graph: &Normalised, m: usize) -> Result<Spectrum> {
    let mut comps = Vec::new();
    let groups = components(graph);
    let whole = groups.len() == 1;
    for members in groups {
        let s = members.len();
        let mut comp = Component {
            matrix: (!whole).then(|| graph.dense(&members)),
            members,
            values: Vec::new(),
            vectors: None,
        };
        let want = m.min(s);
        let partial = if s < PARTIAL_MIN {
            None
        } else if let Some(a) = &comp.matrix {
            super::krylov::top_eigenpairs(|v| a * v, s, want, RITZ_TOLERANCE, s as u64)
        } else {
            super::krylov::top_eigenpairs(|v| graph.apply(v), s, want, RITZ_TOLERANCE, s as u64)
        };
        if let Some((values, vectors)) = partial {
            comp.values = values;
            comp.vectors = Some(vectors);
        } else {
            let mut all = comp
                .matrix(graph)
                .self_adjoint_eigenvalues(Side::Lower)
                .map_err(|e| Error::Config {
                    name: "eigendecomposition".into(),
                    reason: format!("did not converge ({e:?})"),
                })?;
            all.reverse();
            all.truncate(want);
            comp.values = all;
        }
        comps.push(comp);
    }
    let mut top: Vec<(f64, usize, usize)> = comps
        .iter()
        .enumerate()
        .flat_map(|(c, comp)| comp.values.iter().enumerate().map(move |(r, v)| (*v, c, r)))
        .collect();
    top.sort_by(|x, y| y.0.total_cmp(&x.0).then(x.1.cmp(&y.1)).then(x.2.cmp(&y.2)));
    top.truncate(m);
    Ok(Spectrum {
        components: comps,
        top,
    })
}

/// The eigenvectors of the `k` largest eigenvalues, as columns over all points, with
/// deterministic signs. A component that contributes only its top eigenvalue contributes its
/// known eigenvector `D^1/2 1` on its points; others are decomposed.
fn top_eigenvectors(
    spec: &mut Spectrum,
    graph: &Normalised,
    k: usize,
    degree: &[f64],
) -> Result<Mat<f64>> {
    let n = graph.n();
    let mut vectors = Mat::<f64>::zeros(n, k);
    for (c, comp) in spec.components.iter_mut().enumerate() {
        let ranks: Vec<(usize, usize)> = spec.top[..k]
            .iter()
            .enumerate()
            .filter(|(_, t)| t.1 == c)
            .map(|(col, t)| (col, t.2))
            .collect();
        if ranks.is_empty() {
            continue;
        }
        if ranks == [(ranks[0].0, 0)] && comp.vectors.is_none() {
            let norm = comp.members.iter().map(|&i| degree[i]).sum::<f64>().sqrt();
            for &i in &comp.members {
                vectors[(i, ranks[0].0)] = degree[i].sqrt() / norm;
            }
            continue;
        }
        let need = ranks.iter().map(|r| r.1).max().expect("non-empty") + 1;
        if comp.vectors.as_ref().is_none_or(|v| v.ncols() < need) {
            comp.vectors = Some(full_eigenpairs(comp.matrix(graph), need)?.1);
        }
        let v = comp.vectors.as_ref().expect("set above");
        for &(col, rank) in &ranks {
            for (row, &i) in comp.members.iter().enumerate() {
                vectors[(i, col)] = v[(row, rank)];
            }
        }
    }
    // Fix each eigenvector's sign by its largest entry, so results do not flip between solvers.
    for c in 0..k {
        let (mut best, mut idx) = (0.0f64, 0);
        for i in 0..n {
            if vectors[(i, c)].abs() > best {
                best = vectors[(i, c)].abs();
                idx = i;
            }
        }
        if vectors[(idx, c)] < 0.0 {
            for i in 0..n {
                vectors[(i, c)] = -vectors[(i, c)];
            }
        }
    }
    Ok(vectors)
}

/// All of a small matrix's eigenpairs, the `m` largest kept (descending).
fn full_eigenpairs(a: &Mat<f64>, m: usize) -> Result<(Vec<f64>, Mat<f64>)> {
    let n = a.nrows();
    let evd = a
        .self_adjoint_eigen(Side::Lower)
        .map_err(|e| Error::Config {
            name: "eigendecomposition".into(),
            reason: format!("did not converge ({e:?})"),
        })?;
    let s = evd.S().column_vector();
    let u = evd.U();
    let values: Vec<f64> = (0..m).map(|c| s[n - 1 - c]).collect();
    let vectors = Mat::<f64>::from_fn(n, m, |i, c| u[(i, n - 1 - c)]);
    Ok((values, vectors))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::SplitMix64;

    fn blobs(centres: &[[f64; 2]], per: usize, spread: f64, seed: u64) -> (Vec<f64>, Vec<usize>) {
        let mut rng = SplitMix64::new(seed);
        let mut pts = Vec::new();
        let mut truth = Vec::new();
        for (c, centre) in centres.iter().enumerate() {
            for _ in 0..per {
                for v in centre {
                    // Sum of uniforms: roughly normal, bounded.
                    let e: f64 = (0..4).map(|_| rng.next_f64() - 0.5).sum();
                    pts.push(v + spread * e);
                }
                truth.push(c);
            }
        }
        (pts, truth)
    }

    #[test]
    fn finds_three_blobs_and_their_number() {
        let (pts, truth) = blobs(&[[0.0, 0.0], [5.0, 0.0], [0.0, 5.0]], 30, 1.0, 1);
        let r = spectral_clustering(&pts, 2, &SpectralOptions::default()).unwrap();
        assert_eq!(r.n_clusters, 3);
        assert_eq!(r.labels, super::super::kmeans::canonical(truth));
        assert!(r.eigenvalues[0].abs() < 1e-9);
        assert!(r.eigenvalues.windows(2).all(|w| w[0] <= w[1] + 1e-12));
    }

    #[test]
    fn tight_duplicated_clusters_above_a_thousand_points_return() {
        // The shape of the exploration windows that hung faer's Lanczos solver: a thousand
        // points in eight tight clusters, most of them exact duplicates.
        let mut pts = Vec::new();
        let mut rng = SplitMix64::new(11);
        for i in 0..1044 {
            let c = (i % 8) as f64;
            let jitter = if i % 5 == 0 {
                1e-3 * rng.next_f64()
            } else {
                0.0
            };
            pts.extend([c * 3.0 + jitter, (c * 7.0) % 5.0, 0.5 * c]);
        }
        let r = spectral_clustering(&pts, 3, &SpectralOptions::default()).unwrap();
        assert_eq!(r.n_clusters, 8);
    }

    #[test]
    fn large_and_small_sets_find_the_blobs() {
        let (pts, _) = blobs(
            &[[0.0, 0.0], [6.0, 0.0], [0.0, 6.0], [6.0, 6.0]],
            100,
            1.0,
            2,
        );
        let r = spectral_clustering(&pts, 2, &SpectralOptions::default()).unwrap();
        assert_eq!(r.n_clusters, 4);
        let n = pts.len() / 2;
        let (pts_small, _) = blobs(
            &[[0.0, 0.0], [6.0, 0.0], [0.0, 6.0], [6.0, 6.0]],
            50,
            1.0,
            2,
        );
        let small = spectral_clustering(&pts_small, 2, &SpectralOptions::default()).unwrap();
        assert_eq!(small.n_clusters, 4);
        assert_eq!(r.affinity.len(), n * n);
    }

    /// The AVX2 builds of the distance and affinity loops give the portable build's bits (no
    /// fused operations), so a result does not depend on the CPU it ran on.
    #[test]
    fn vector_builds_equal_the_portable_build() {
        let (pts, _) = blobs(&[[0.0, 0.0], [4.0, 1.0], [1.0, 5.0]], 40, 0.7, 3);
        let n = pts.len() / 2;
        let d2 = squared_distances_any(&pts, 2);
        let mut aff = d2.clone();
        to_affinities_any(&mut aff, n, -0.5 / 0.8);
        #[cfg(target_arch = "x86_64")]
        if crate::cpu::has_avx2_fma() {
            // SAFETY: the CPU has AVX2 and FMA.
            let d2_avx = unsafe { squared_distances_avx2(&pts, 2) };
            let mut aff_avx = d2_avx.clone();
            // SAFETY: as above.
            unsafe { to_affinities_avx2(&mut aff_avx, n, -0.5 / 0.8) };
            assert!(
                d2.iter()
                    .zip(&d2_avx)
                    .all(|(a, b)| a.to_bits() == b.to_bits())
            );
            assert!(
                aff.iter()
                    .zip(&aff_avx)
                    .all(|(a, b)| a.to_bits() == b.to_bits())
            );
        }
        // And the exponential is the exponential.
        for (a, v) in aff.iter().zip(&d2).take(n).skip(1) {
            assert!(
                (a - (-0.5 / 0.8 * v).exp()).abs() <= 1e-15 * a.max(1e-300),
                "{a}"
            );
        }
    }

    #[test]
    fn degenerate_inputs_are_errors_or_one_cluster() {
        let same = vec![1.0; 10];
        let r = spectral_clustering(&same, 2, &SpectralOptions::default()).unwrap();
        assert_eq!((r.n_clusters, r.labels), (1, vec![0; 5]));
        let opts = SpectralOptions {
            n_clusters: Some(2),
            ..Default::default()
        };
        assert!(matches!(
            spectral_clustering(&same, 2, &opts),
            Err(Error::InvalidParameter { .. })
        ));
        assert!(matches!(
            spectral_clustering(&[], 2, &SpectralOptions::default()),
            Err(Error::Empty { .. })
        ));
        assert!(matches!(
            spectral_clustering(&[0.0, f64::NAN], 2, &SpectralOptions::default()),
            Err(Error::NonFinite { .. })
        ));
        let too_many = SpectralOptions {
            n_clusters: Some(9),
            ..Default::default()
        };
        assert!(matches!(
            spectral_clustering(&[0.0, 1.0, 2.0, 3.0], 2, &too_many),
            Err(Error::InvalidParameter { .. })
        ));
        let tiny_sigma = SpectralOptions {
            sigma: Some(1e-3),
            ..Default::default()
        };
        assert!(matches!(
            spectral_clustering(&[0.0, 0.0, 100.0, 0.0, 200.0, 0.0], 2, &tiny_sigma),
            Err(Error::InvalidParameter { .. })
        ));
    }
}
