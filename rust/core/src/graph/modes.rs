//! Modes (000 §III-D, METHODS §4): contact states found by clustering the tactile signals of
//! the explorations that follow skill replays, and a detector that recognises them, or says
//! that a new signal resembles none of them.

use serde::{Deserialize, Serialize};

use crate::cluster::{SpectralOptions, kernel_width, spectral_clustering};
use crate::error::{Error, Result, check_finite};

/// What the replay protocol knows about one exploration: the skill it followed and whether
/// that execution was nominal (no perturbation injected). Ground truth of the outcome is not
/// needed: a failure mode is a cluster that the skill's nominal executions do not reach.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct Exploration {
    pub skill: usize,
    pub nominal: bool,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ModeKind {
    Success,
    Failure,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Mode {
    pub id: usize,
    pub kind: ModeKind,
    /// Skills whose explorations fell into this mode.
    pub skills: Vec<usize>,
    pub support: usize,
}

/// Modes discovered from explorations.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ModeSet {
    pub modes: Vec<Mode>,
    /// Per exploration, its mode.
    pub labels: Vec<usize>,
    /// Per exploration, the skill it explored after.
    pub skills: Vec<usize>,
    /// Per skill, the mode holding most of its nominal explorations.
    pub success_mode: Vec<Option<usize>>,
    /// Per skill, the other modes its explorations reached.
    pub failure_modes: Vec<Vec<usize>>,
    pub eigenvalues: Vec<f64>,
}

/// Kernel-width floor of mode discovery, as a fraction of the median pairwise distance of the
/// standardised features (see `SpectralOptions::sigma_floor`): explorations of one contact
/// state agree closely, and the local scale alone split states into sub-blobs of 3.
pub const MODE_SIGMA_FLOOR: f64 = 0.2;

/// k-means++ restarts of mode discovery (the spectral default is 10): explorations come in
/// groups of very different sizes (a grasp at the papers' sizes: 189 of 300 with the hand
/// empty, 20 with the cylinder up), and with 10 restarts the best of k = 11 clusterings merged
/// the cylinder up in the hand into the empty hand while splitting small groups; 100 restarts
/// find the clustering that keeps it apart. Cheap: k-means on an n x k embedding.
pub const MODE_KMEANS_RESTARTS: usize = 100;

/// Options of [`discover_modes`].
#[derive(Debug, Clone, PartialEq)]
pub struct ModeOptions {
    pub n_modes: Option<usize>,
    pub max_modes: usize,
    pub seed: u64,
}

impl Default for ModeOptions {
    fn default() -> Self {
        Self {
            n_modes: None,
            max_modes: 12,
            seed: 0,
        }
    }
}

/// Per-feature mean and (population) variance of row-major `n x dim` features.
fn column_moments(features: &[f64], dim: usize) -> (Vec<f64>, Vec<f64>) {
    let n = (features.len() / dim) as f64;
    let mean: Vec<f64> = (0..dim)
        .map(|j| features.iter().skip(j).step_by(dim).sum::<f64>() / n)
        .collect();
    let var = (0..dim)
        .map(|j| {
            features
                .iter()
                .skip(j)
                .step_by(dim)
                .map(|v| (v - mean[j]) * (v - mean[j]))
                .sum::<f64>()
                / n
        })
        .collect();
    (mean, var)
}

/// Per-feature z-scores, so that electrodes and vibration weigh alike in the affinities.
fn standardise(features: &[f64], dim: usize) -> Vec<f64> {
    let (mean, var) = column_moments(features, dim);
    let mut out = features.to_vec();
    for row in out.chunks_mut(dim) {
        for ((v, m), s2) in row.iter_mut().zip(&mean).zip(&var) {
            let sd = if *s2 > 1e-24 { s2.sqrt() } else { 1.0 };
            *v = (*v - m) / sd;
        }
    }
    out
}

fn check_features(features: &[f64], dim: usize, rows: usize) -> Result<()> {
    if dim == 0 {
        return Err(Error::invalid("dim", 0, "must be >= 1"));
    }
    if features.is_empty() {
        return Err(Error::Empty {
            name: "features".into(),
            what: "the exploration set".into(),
        });
    }
    if features.len() != rows * dim {
        return Err(Error::shape(
            "features",
            format!("{rows} rows of {dim} values (one row per exploration)"),
            format!("{} values", features.len()),
        ));
    }
    check_finite("features", features, dim, 0)
}

/// Explorations with (next to) no affinity to any other at kernel width `sigma` (a replay
/// that knocked the object over, say), if there are any and at least two others.
fn isolated_points(z: &[f64], dim: usize, sigma: f64) -> Option<Vec<bool>> {
    if sigma <= 0.0 {
        return None;
    }
    let n = z.len() / dim;
    let scale = -0.5 / (sigma * sigma);
    let degree: Vec<f64> = z
        .chunks(dim)
        .enumerate()
        .map(|(i, a)| {
            z.chunks(dim)
                .enumerate()
                .filter(|(j, _)| *j != i)
                .map(|(_, b)| {
                    let d2: f64 = a.iter().zip(b).map(|(x, y)| (x - y) * (x - y)).sum();
                    (scale * d2).exp()
                })
                .sum()
        })
        .collect();
    let mut sorted = degree.clone();
    sorted.sort_by(f64::total_cmp);
    let median = sorted[n / 2];
    let isolated: Vec<bool> = degree.iter().map(|&g| g <= ISOLATED * median).collect();
    let count = isolated.iter().filter(|&&i| i).count();
    (count > 0 && count + 2 <= n).then_some(isolated)
}

/// An exploration whose affinity to all others sums to at most this share of the median
/// exploration's is isolated.
const ISOLATED: f64 = 1e-9;

/// Modes with the isolated explorations set apart: each one a mode of its own, the eigengap
/// and k-means run on the rest (with the same kernel width). Left in, each isolated point adds
/// a near-zero eigenvalue, so the eigengap counts it as a state, yet k-means on the embedding
/// can spend the real states' clusters elsewhere and merge two of them (on a grasp run, the
/// placed cylinder's pinch with the empty hand). Returns the number of modes, the labels (the
/// rest's modes first) and the rest's spectrum.
fn set_isolated_apart(
    z: &[f64],
    dim: usize,
    isolated: &[bool],
    sigma: f64,
    spectral: &SpectralOptions,
) -> Result<(usize, Vec<usize>, Vec<f64>)> {
    let rest: Vec<f64> = z
        .chunks(dim)
        .zip(isolated)
        .filter(|(_, i)| !**i)
        .flat_map(|(row, _)| row.iter().copied())
        .collect();
    let n_rest = rest.len() / dim;
    let apart = isolated.len() - n_rest;
    let max = spectral.max_clusters.saturating_sub(apart).clamp(1, n_rest);
    let inner = spectral_clustering(
        &rest,
        dim,
        &SpectralOptions {
            sigma: Some(sigma),
            min_clusters: spectral.min_clusters.min(max),
            max_clusters: max,
            ..spectral.clone()
        },
    )?;
    let mut next = inner.n_clusters;
    let mut inner_labels = inner.labels.iter().copied();
    let labels = isolated
        .iter()
        .map(|&i| {
            if i {
                next += 1;
                next - 1
            } else {
                inner_labels
                    .next()
                    .expect("one label per point of the rest")
            }
        })
        .collect();
    Ok((next, labels, inner.eigenvalues))
}

/// Per mode of `labels`, how many of `skill`'s nominal explorations it holds.
fn nominal_counts(
    k: usize,
    labels: &[usize],
    explorations: &[Exploration],
    skill: usize,
) -> Vec<usize> {
    let mut nominal = vec![0usize; k];
    for (e, &l) in explorations.iter().zip(labels) {
        if e.skill == skill && e.nominal {
            nominal[l] += 1;
        }
    }
    nominal
}

/// The mode among `candidates` holding most of the `nominal` counts (ties to the lower id;
/// none holding any: None).
fn most_of(nominal: &[usize], candidates: impl Iterator<Item = usize>) -> Option<usize> {
    candidates
        .filter(|&m| nominal[m] > 0)
        .max_by(|&a, &b| nominal[a].cmp(&nominal[b]).then(b.cmp(&a)))
}

/// The mode of `labels` holding most of `skill`'s nominal explorations (ties to the lower id).
fn most_nominal(
    k: usize,
    labels: &[usize],
    explorations: &[Exploration],
    skill: usize,
) -> Option<usize> {
    most_of(&nominal_counts(k, labels, explorations, skill), 0..k)
}

/// A cluster made only of one skill's nominal explorations is a variant of that skill's
/// success, not a failure: the demonstrated world is where the skill succeeds. With few
/// explorations the eigengap can split a success state (a grasp run of 6 nominal pinches: 4
/// and 2, and the placed cylinder alike), and the smaller parts, labelled failure modes, had
/// the oracle judge 6 of 10 held-out nominal executions failed. Such clusters are merged into
/// the skill's success mode, and the modes renumbered in order.
///
/// The success mode itself can be such a cluster, the skill's other nominal explorations in a
/// state other skills succeed in too: with seed 1, 4 of a grasp's 6 nominal reaches formed a
/// cluster of their own and 2 joined the release's success mode (the hand open at the cylinder
/// on the table, which seed 0 gave the reach and the release alike): that mode became a
/// failure of the reach (its 6 perturbed reaches went there too), and the oracle judged the
/// reach failed in 4 of 10 held-out nominal executions. Then the skill's
/// nominal-only clusters merge into that shared success mode (the one holding most of its
/// nominal explorations).
///
/// A cluster of several skills' nominal explorations only merges likewise where those skills
/// share one success mode: unscrewing with seed 2 had one of 6 nominal executions end its last
/// two twists with the blade walked 1.3-2.8 mm out of the slot, the screw turning on; their
/// two explorations formed a cluster, a failure mode of both twists, and the oracle judged 7
/// of 10 held-out nominal executions, which did the same, failed.
///
/// A cluster of no skill's success whose members are mostly (more than half) nominal
/// explorations merges likewise, where their skills share one home: a grasp at the papers'
/// sizes had 6 of its 20 nominal pinches, a finger pressing more lightly, in a cluster with 3
/// perturbed pinches, a failure mode of the pinch, into which 6 of 20 held-out nominal pinches
/// fell. The majority is the demonstrated world's: a state its executions mostly reach is a
/// success the skill has. Returns the number of modes and the labels.
fn merge_nominal_splits(
    k: usize,
    mut labels: Vec<usize>,
    explorations: &[Exploration],
    n_skills: usize,
) -> (usize, Vec<usize>) {
    let success: Vec<Option<usize>> = (0..n_skills)
        .map(|s| most_nominal(k, &labels, explorations, s))
        .collect();
    // Per mode, in one pass: how many members, how many of them nominal, and the nominal
    // members' skills (sorted, once each).
    let mut members = vec![0usize; k];
    let mut nominal = vec![0usize; k];
    let mut skills_of: Vec<Vec<usize>> = vec![Vec::new(); k];
    for (e, &l) in explorations.iter().zip(&labels) {
        members[l] += 1;
        if e.nominal {
            nominal[l] += 1;
            skills_of[l].push(e.skill);
        }
    }
    for skills in skills_of.iter_mut() {
        skills.sort_unstable();
        skills.dedup();
    }
    let skills_if =
        |m: usize, enough: bool| (members[m] > 0 && enough).then(|| skills_of[m].clone());
    let nominal_only: Vec<Option<Vec<usize>>> = (0..k)
        .map(|m| skills_if(m, nominal[m] == members[m]))
        .collect();
    // What merges: a success mode only when nominal-only (every success mode is mostly its
    // skill's nominal explorations), any other cluster when mostly nominal.
    let mergeable: Vec<Option<Vec<usize>>> = (0..k)
        .map(|m| {
            if success.contains(&Some(m)) {
                nominal_only[m].clone()
            } else {
                skills_if(m, 2 * nominal[m] > members[m])
            }
        })
        .collect();
    let alone = |m: usize, s: usize| nominal_only[m].as_deref() == Some(&[s][..]);
    // Per skill, the mode its nominal-only clusters merge into.
    let home: Vec<Option<usize>> = (0..n_skills)
        .map(|s| {
            let own = success[s]?;
            if !alone(own, s) {
                return Some(own);
            }
            // Another skill's success mode holding the rest of this skill's nominal ones.
            let nominal = nominal_counts(k, &labels, explorations, s);
            let shared = (0..k)
                .filter(|&b| b != own && (0..n_skills).any(|t| t != s && success[t] == Some(b)));
            Some(most_of(&nominal, shared).unwrap_or(own))
        })
        .collect();
    // A cluster merges where all its skills have one home. A home is its own target (the
    // skill's own success mode, which its skills call home, or one holding other skills'
    // explorations too), so every target is kept.
    let target: Vec<usize> = (0..k)
        .map(|m| {
            let skills = mergeable[m].as_deref().unwrap_or(&[]);
            let mut homes = skills.iter().map(|&s| home[s]);
            match homes.next() {
                Some(Some(h)) if homes.all(|o| o == Some(h)) => h,
                _ => m,
            }
        })
        .collect();
    let kept: Vec<usize> = (0..k).filter(|&m| target[m] == m).collect();
    let renumber = |m: usize| kept.binary_search(&target[m]).expect("a kept mode");
    for l in labels.iter_mut() {
        *l = renumber(*l);
    }
    (kept.len(), labels)
}

/// The fewest nominal explorations any skill has (skills with none aside): a skill's nominal
/// executions end in one contact state, so no state is smaller, and the kernel's local scale
/// is taken inside such a group. Unscrewing with seed 1 (72 explorations, 6 nominal per skill)
/// took the 7th neighbour, in the next state: the width (2.2) blurred the blade above the slot
/// with the blade in it into one mode (7 modes; 11 with the scale inside a group).
fn smallest_nominal_group(explorations: &[Exploration], n_skills: usize) -> Option<usize> {
    let mut count = vec![0usize; n_skills];
    for e in explorations.iter().filter(|e| e.nominal) {
        count[e.skill] += 1;
    }
    count.into_iter().filter(|&c| c > 0).min()
}

/// Clusters exploration features (row-major `n x dim`) into modes and labels them success or
/// failure from the skills' nominal executions. Explorations isolated from all others become
/// modes of their own, apart from the eigengap's count (see `set_isolated_apart`).
pub fn discover_modes(
    features: &[f64],
    dim: usize,
    explorations: &[Exploration],
    n_skills: usize,
    options: &ModeOptions,
) -> Result<ModeSet> {
    check_features(features, dim, explorations.len())?;
    if let Some(e) = explorations.iter().find(|e| e.skill >= n_skills) {
        return Err(Error::invalid(
            "explorations",
            e.skill,
            format!("names an unknown skill: the graph has skills 0..{n_skills}"),
        ));
    }
    let z = standardise(features, dim);
    let max = options.max_modes.min(explorations.len()).max(1);
    let spectral = SpectralOptions {
        n_clusters: options.n_modes,
        min_clusters: max.min(2),
        max_clusters: max,
        seed: options.seed,
        sigma_floor: Some(MODE_SIGMA_FLOOR),
        scale_neighbour: smallest_nominal_group(explorations, n_skills).map(|g| g - 1),
        n_init: MODE_KMEANS_RESTARTS,
        ..SpectralOptions::default()
    };
    let isolated = match options.n_modes {
        None => {
            let sigma = kernel_width(&z, dim, &spectral)?;
            isolated_points(&z, dim, sigma).map(|i| (i, sigma))
        }
        Some(_) => None,
    };
    let (k, labels, eigenvalues) = match isolated {
        Some((isolated, sigma)) => set_isolated_apart(&z, dim, &isolated, sigma, &spectral)?,
        None => {
            let c = spectral_clustering(&z, dim, &spectral)?;
            (c.n_clusters, c.labels, c.eigenvalues)
        }
    };
    let (k, labels) = merge_nominal_splits(k, labels, explorations, n_skills);
    let mut success_mode = vec![None; n_skills];
    let mut failure_modes = vec![Vec::new(); n_skills];
    for (skill, success) in success_mode.iter_mut().enumerate() {
        *success = most_nominal(k, &labels, explorations, skill);
    }
    for (skill, failures) in failure_modes.iter_mut().enumerate() {
        let mut reached: Vec<usize> = explorations
            .iter()
            .zip(&labels)
            .filter(|(e, _)| e.skill == skill)
            .map(|(_, &l)| l)
            .filter(|&l| Some(l) != success_mode[skill])
            .collect();
        reached.sort_unstable();
        reached.dedup();
        *failures = reached;
    }
    let modes = (0..k)
        .map(|id| {
            let mut skills: Vec<usize> = explorations
                .iter()
                .zip(&labels)
                .filter(|(_, l)| **l == id)
                .map(|(e, _)| e.skill)
                .collect();
            let support = skills.len();
            skills.sort_unstable();
            skills.dedup();
            let kind = if success_mode.contains(&Some(id)) {
                ModeKind::Success
            } else {
                ModeKind::Failure
            };
            Mode {
                id,
                kind,
                skills,
                support,
            }
        })
        .collect();
    Ok(ModeSet {
        modes,
        labels,
        skills: explorations.iter().map(|e| e.skill).collect(),
        success_mode,
        failure_modes,
        eigenvalues,
    })
}

/// One mode's model in the detector: per-feature mean and variance.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ModeModel {
    pub mode: usize,
    pub mean: Vec<f64>,
    pub variance: Vec<f64>,
    /// Distances above this (per feature, squared, variance-scaled) are novel for this mode.
    pub novelty_threshold: f64,
    /// Per feature, the largest standardised deviation `|x - mean| / sqrt(variance)` that is
    /// still this mode: the envelope of its training signals.
    pub feature_limits: Vec<f64>,
}

/// The verdict on one exploration.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Verdict {
    /// The nearest known mode, or None when the signal resembles none (novel).
    pub mode: Option<usize>,
    /// The nearest mode regardless of novelty.
    pub nearest: usize,
    /// Posterior of the nearest mode among the known ones.
    pub confidence: f64,
    pub novel: bool,
    /// Mean squared standardised distance to the nearest mode.
    pub distance: f64,
}

/// Recognises modes: a Gaussian per mode with one diagonal covariance pooled over all modes,
/// and novelty tests per mode learned from the training data.
///
/// Novelty rule, two tests; a signal is novel for its nearest mode when either fails:
/// - with `d` the mean squared standardised distance of a signal to a mode, `d` exceeds
///   `NOVELTY_MARGIN` times the largest `d` of that mode's own training signals (at least
///   [`min_novelty_threshold`]);
/// - one feature alone lies outside the mode's envelope: its standardised deviation exceeds
///   `ENVELOPE_MARGIN` times the largest one of the mode's training signals on that feature (at
///   least `MIN_FEATURE_LIMIT`). The mean over features dilutes one deviating feature; the
///   envelope does not: with no contact force, the peg hovering 4 mm above the board differs
///   from the peg in the hole's mouth by its height alone (5 standard deviations, but a mean
///   distance of 2.3, well inside the first test).
///
/// The papers' missed detections came from failure modes absent in training; these flag them
/// instead of forcing a wrong label.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ModeDetector {
    pub dim: usize,
    pub models: Vec<ModeModel>,
}

pub const NOVELTY_MARGIN: f64 = 2.0;
/// Variance floor of every feature, as a share of its variance over all training signals. At
/// 1e-2 the tool height's floor was 2 mm, wider than the 3 mm between "in the hole" and
/// "hovering above the board".
pub const VARIANCE_FLOOR: f64 = 1e-3;
/// The least novelty threshold of a mode over `dim` features: the 99th percentile of `d`
/// under the mode's own model. There `d * dim` is chi-square with `dim` degrees of freedom, so
/// a threshold of 1 (as until session 23) refused 44% of the signals that model gives over 11
/// features: a held-out exploration of the blade on the screw head's end, within 2.3 sd on
/// every feature (d 1.78), was novel because that mode's 5 training signals lay within 1.2 sd.
/// Wilson-Hilferty's approximation of the quantile, within 0.3% from 3 degrees of freedom.
pub fn min_novelty_threshold(dim: usize) -> f64 {
    const Z_99: f64 = 2.326_347_874_040_841;
    let k = dim.max(1) as f64;
    let a = 2.0 / (9.0 * k);
    (1.0 - a + Z_99 * a.sqrt()).powi(3)
}
/// The posterior a verdict needs to be sure of its mode: the oracle's default
/// `min_confidence`, and what a skill's judge on some features asks of them before the others
/// decide ([`ModeDetector::classify_among_on_resolving`]).
pub const MIN_CONFIDENCE: f64 = 0.6;
pub const ENVELOPE_MARGIN: f64 = 2.0;
/// Standard deviations (of the pooled variance) any mode's envelope allows at least.
pub const MIN_FEATURE_LIMIT: f64 = 3.0;

/// Per feature, the least variance a model of some of `features` (row-major, `dim` columns)
/// gets: `VARIANCE_FLOOR` of that feature's variance over all of them, so signals that agree
/// exactly on a feature do not make a model infinitely strict.
pub(crate) fn variance_floor(features: &[f64], dim: usize) -> Vec<f64> {
    column_moments(features, dim)
        .1
        .iter()
        .map(|v| VARIANCE_FLOOR * v + 1e-12)
        .collect()
}

impl ModeDetector {
    /// Fits on labelled exploration features (row-major `n x dim`).
    pub fn fit(features: &[f64], dim: usize, labels: &[usize]) -> Result<Self> {
        Self::fit_with_floor(features, dim, labels, None)
    }

    /// Like [`Self::fit`], with the pooled variance of feature `j` at least `min_variance[j]`
    /// (a spread the training signals are known to understate).
    pub fn fit_with_floor(
        features: &[f64],
        dim: usize,
        labels: &[usize],
        min_variance: Option<&[f64]>,
    ) -> Result<Self> {
        check_features(features, dim, labels.len())?;
        if let Some(m) = min_variance
            && m.len() != dim
        {
            return Err(Error::shape(
                "min_variance",
                format!("{dim} values"),
                format!("{} values", m.len()),
            ));
        }
        let k = labels.iter().max().map_or(0, |m| m + 1);
        let floor = variance_floor(features, dim);
        let mut models = Vec::new();
        for mode in 0..k {
            let rows: Vec<&[f64]> = features
                .chunks(dim)
                .zip(labels)
                .filter(|(_, l)| **l == mode)
                .map(|(r, _)| r)
                .collect();
            if rows.is_empty() {
                return Err(Error::invalid(
                    "labels",
                    mode,
                    "modes must be numbered 0..k with every mode present",
                ));
            }
            let m = rows.len() as f64;
            let mean: Vec<f64> = (0..dim)
                .map(|j| rows.iter().map(|r| r[j]).sum::<f64>() / m)
                .collect();
            let variance: Vec<f64> = (0..dim)
                .map(|j| rows.iter().map(|r| (r[j] - mean[j]).powi(2)).sum::<f64>() / m + floor[j])
                .collect();
            let model = ModeModel {
                mode,
                mean,
                variance,
                novelty_threshold: 0.0,
                feature_limits: Vec::new(),
            };
            models.push((model, rows));
        }
        // One variance for all modes, pooled over their members (an equal-covariance
        // discriminant): with a variance of their own, modes learned from explorations that
        // moved a lot became broad enough to claim any signal far from all of them.
        let total: f64 = models.iter().map(|(_, r)| r.len() as f64).sum();
        let pooled: Vec<f64> = (0..dim)
            .map(|j| {
                let pooled = models
                    .iter()
                    .map(|(m, r)| m.variance[j] * r.len() as f64)
                    .sum::<f64>()
                    / total;
                pooled.max(min_variance.map_or(0.0, |m| m[j]))
            })
            .collect();
        let models = models
            .into_iter()
            .map(|(mut model, rows)| {
                model.variance = pooled.clone();
                let worst = rows.iter().map(|r| distance(&model, r)).fold(0.0, f64::max);
                model.novelty_threshold = (NOVELTY_MARGIN * worst).max(min_novelty_threshold(dim));
                model.feature_limits = (0..dim)
                    .map(|j| {
                        let widest = rows
                            .iter()
                            .map(|r| deviation(&model, r, j))
                            .fold(0.0, f64::max);
                        (ENVELOPE_MARGIN * widest).max(MIN_FEATURE_LIMIT)
                    })
                    .collect();
                model
            })
            .collect();
        Ok(Self { dim, models })
    }

    /// Posterior over the modes (equal priors) from the per-mode Gaussian log-likelihoods,
    /// ordered by mode id; `x` must have `dim` finite values (checked by [`Self::classify`]).
    pub fn posterior(&self, x: &[f64]) -> Vec<f64> {
        let (_, log_lik) = self.scores(x, 0..self.dim);
        let mut p = relative_likelihoods(&log_lik);
        let z: f64 = p.iter().sum();
        p.iter_mut().for_each(|v| *v /= z);
        let mut out = vec![0.0; p.len()];
        for (m, v) in self.models.iter().zip(p) {
            out[m.mode] = v;
        }
        out
    }

    /// Per model, over the features `features`: the mean squared standardised distance of `x`
    /// and the Gaussian log-likelihood (up to a constant shared by all models).
    fn scores(
        &self,
        x: &[f64],
        features: impl Iterator<Item = usize> + Clone,
    ) -> (Vec<f64>, Vec<f64>) {
        let n = features.clone().count().max(1) as f64;
        let d: Vec<f64> = self
            .models
            .iter()
            .map(|m| distance_on(m, x, features.clone()))
            .collect();
        let log_lik = self
            .models
            .iter()
            .zip(&d)
            .map(|(m, di)| {
                -0.5 * (di * n + features.clone().map(|j| m.variance[j].ln()).sum::<f64>())
            })
            .collect();
        (d, log_lik)
    }

    /// Classifies one signal on the features `subset` only (indices into the `dim` features):
    /// nearest mode, posterior and the envelope test over those features (the mean-distance
    /// test's thresholds belong to all features, so it is left out).
    pub fn classify_on(&self, x: &[f64], subset: &[usize]) -> Result<Verdict> {
        self.classify_among_on(x, &[], subset)
    }

    /// [`Self::classify_on`] among the modes `modes` only (empty: all), as
    /// [`Self::classify_among`] restricts [`Self::classify`].
    pub fn classify_among_on(
        &self,
        x: &[f64],
        modes: &[usize],
        subset: &[usize],
    ) -> Result<Verdict> {
        Ok(self.scored_among_on(x, modes, subset)?.0)
    }

    /// [`Self::classify_among_on`]'s verdict with the log-likelihoods per model it came from.
    fn scored_among_on(
        &self,
        x: &[f64],
        modes: &[usize],
        subset: &[usize],
    ) -> Result<(Verdict, Vec<f64>)> {
        self.check_signal(x)?;
        // On no features every mode is at distance 0: the first would always be named.
        self.check_subset(subset)?;
        let (d, log_lik) = self.scores_among(x, modes, subset.iter().copied())?;
        let verdict = self.verdict(&d, &log_lik, |m| {
            subset
                .iter()
                .any(|&j| deviation(m, x, j) > m.feature_limits[j])
        })?;
        Ok((verdict, log_lik))
    }

    /// [`Self::classify_among_on`], with all features deciding what `subset` leaves open.
    /// Where the posterior on `subset` names no mode with `min_confidence`, the fewest modes
    /// that together hold that much of it are the candidates (`subset` is that sure the state
    /// is one of them), and the verdict is [`Self::classify_among`] them, on all features with
    /// both novelty tests. A grasp's lift holding the cylinder by its edge, with two fingers,
    /// carries the weight as one holding it with three does (the wrist reads them alike,
    /// posterior 0.52), while the fingertips differ by 13 sd. Novelty on `subset` alone let a
    /// learned retry be paid for a grip like neither (one finger's electrodes 8 sd off the
    /// lift's success): with it among other ways, PPO was confirmed in 20 of 20 failure starts
    /// that ground truth had all fail.
    pub fn classify_among_on_resolving(
        &self,
        x: &[f64],
        modes: &[usize],
        subset: &[usize],
        min_confidence: f64,
    ) -> Result<Verdict> {
        let (verdict, log_lik) = self.scored_among_on(x, modes, subset)?;
        if verdict.novel || verdict.confidence >= min_confidence {
            return Ok(verdict);
        }
        let weight = relative_likelihoods(&log_lik);
        let total: f64 = weight.iter().sum();
        let mut order: Vec<usize> = (0..weight.len()).collect();
        order.sort_by(|&a, &b| weight[b].total_cmp(&weight[a]));
        let mut candidates = Vec::new();
        let mut held = 0.0;
        for k in order {
            if held >= min_confidence * total {
                break;
            }
            held += weight[k];
            candidates.push(self.models[k].mode);
        }
        self.classify_among(x, &candidates)
    }

    /// `subset` names some of the `dim` mode features, at least one.
    pub(crate) fn check_subset(&self, subset: &[usize]) -> Result<()> {
        if subset.is_empty() {
            return Err(Error::Empty {
                name: "features".into(),
                what: "the features to read".into(),
            });
        }
        if let Some(&j) = subset.iter().find(|&&j| j >= self.dim) {
            return Err(Error::invalid(
                "features",
                j,
                format!(
                    "not one of the {} mode features (0 to {})",
                    self.dim,
                    self.dim - 1
                ),
            ));
        }
        Ok(())
    }

    pub(crate) fn check_signal(&self, x: &[f64]) -> Result<()> {
        if x.len() != self.dim {
            return Err(Error::shape(
                "x",
                format!("{} features", self.dim),
                format!("{} features", x.len()),
            ));
        }
        check_finite("x", x, self.dim, 0)
    }

    /// The verdict from distances and log-likelihoods per model; `novel_for` tests the nearest.
    fn verdict(
        &self,
        d: &[f64],
        log_lik: &[f64],
        novel_for: impl Fn(&ModeModel) -> bool,
    ) -> Result<Verdict> {
        let nearest = (0..d.len())
            .min_by(|&a, &b| d[a].total_cmp(&d[b]))
            .ok_or_else(|| Error::Empty {
                name: "detector".into(),
                what: "the set of modes".into(),
            })?;
        let weight = relative_likelihoods(log_lik);
        let confidence = weight[nearest] / weight.iter().sum::<f64>();
        let novel = novel_for(&self.models[nearest]);
        Ok(Verdict {
            mode: (!novel).then_some(self.models[nearest].mode),
            nearest: self.models[nearest].mode,
            confidence,
            novel,
            distance: d[nearest],
        })
    }

    /// Classifies one exploration signal.
    pub fn classify(&self, x: &[f64]) -> Result<Verdict> {
        self.classify_among(x, &[])
    }

    /// Classifies one exploration signal among the modes `modes` only (the outcomes one skill
    /// can have): the nearest of them, the posterior over them and the novelty tests of
    /// [`Self::classify`]. Empty `modes` classifies among all; a mode the detector does not
    /// have is an error.
    pub fn classify_among(&self, x: &[f64], modes: &[usize]) -> Result<Verdict> {
        self.check_signal(x)?;
        let (d, log_lik) = self.scores_among(x, modes, 0..self.dim)?;
        // Novel: the nearest mode's distance beyond its threshold, or a feature beyond its limit.
        let nearest_d = d.iter().copied().fold(f64::INFINITY, f64::min);
        self.verdict(&d, &log_lik, |m| {
            nearest_d > m.novelty_threshold
                || (0..self.dim).any(|j| deviation(m, x, j) > m.feature_limits[j])
        })
    }

    /// [`Self::scores`] with the models outside `modes` (unless empty) out of reach; a mode
    /// the detector does not have is an error.
    fn scores_among(
        &self,
        x: &[f64],
        modes: &[usize],
        features: impl Iterator<Item = usize> + Clone,
    ) -> Result<(Vec<f64>, Vec<f64>)> {
        if let Some(&m) = modes
            .iter()
            .find(|&&m| !self.models.iter().any(|model| model.mode == m))
        {
            return Err(Error::invalid("modes", m, "not a mode of the detector"));
        }
        let (mut d, mut log_lik) = self.scores(x, features);
        if !modes.is_empty() {
            for (k, model) in self.models.iter().enumerate() {
                if !modes.contains(&model.mode) {
                    d[k] = f64::INFINITY;
                    log_lik[k] = f64::NEG_INFINITY;
                }
            }
        }
        Ok((d, log_lik))
    }
}

/// Likelihoods relative to the largest (`exp(l - max)`), from log-likelihoods: a posterior
/// once normalised (equal priors), without overflow.
fn relative_likelihoods(log_lik: &[f64]) -> Vec<f64> {
    let best = log_lik.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    log_lik.iter().map(|l| (l - best).exp()).collect()
}

/// Standardised deviation of feature `j` of `x` from the mode's mean.
fn deviation(model: &ModeModel, x: &[f64], j: usize) -> f64 {
    (x[j] - model.mean[j]).abs() / model.variance[j].sqrt()
}

/// The mean squared standardised distance of `x` from the mode over all features: what the
/// novelty thresholds are learned on, and what [`ModeDetector::classify`] tests.
fn distance(model: &ModeModel, x: &[f64]) -> f64 {
    distance_on(model, x, 0..x.len())
}

/// The same over the features `features` only.
fn distance_on(model: &ModeModel, x: &[f64], features: impl Iterator<Item = usize> + Clone) -> f64 {
    let n = features.clone().count().max(1) as f64;
    features
        .map(|j| (x[j] - model.mean[j]) * (x[j] - model.mean[j]) / model.variance[j])
        .sum::<f64>()
        / n
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::SplitMix64;

    fn cloud(centre: &[f64], n: usize, rng: &mut SplitMix64) -> Vec<f64> {
        (0..n)
            .flat_map(|_| {
                centre
                    .iter()
                    .map(|c| c + 0.2 * (rng.next_f64() - 0.5))
                    .collect::<Vec<_>>()
            })
            .collect()
    }

    /// Each skill's nominal explorations keep a mode of their own when a neighbouring state lies
    /// closer than the other states (the blade above the slot and in it, on an unscrewing run):
    /// the kernel's local scale is taken inside a group of 6, not at the 7th neighbour that 72
    /// explorations would give, which lies in the next state and merges the pairs (6 modes).
    #[test]
    fn nominal_groups_set_the_kernel_scale() {
        let mut rng = SplitMix64::new(3);
        let (pairs, dim) = (6, 7);
        let mut f = Vec::new();
        let mut ex = Vec::new();
        for p in 0..pairs {
            for side in [-0.75, 0.75] {
                let mut centre = vec![0.0; dim];
                centre[p] = 4.0 / 2f64.sqrt();
                centre[dim - 1] = side;
                f.extend(cloud(&centre, 6, &mut rng));
                let skill = ex.len() / 6;
                ex.extend((0..6).map(|_| Exploration {
                    skill,
                    nominal: true,
                }));
            }
        }
        let m = discover_modes(&f, dim, &ex, 2 * pairs, &ModeOptions::default()).unwrap();
        assert_eq!(m.modes.len(), 2 * pairs, "eigenvalues {:?}", m.eigenvalues);
        let mut success: Vec<usize> = m.success_mode.iter().map(|s| s.unwrap()).collect();
        success.sort_unstable();
        success.dedup();
        assert_eq!(success.len(), 2 * pairs, "a mode shared by two skills");
    }

    /// Explorations isolated from all others (three replays gone far astray) become modes of
    /// their own, and the states among the rest are found as they would be without them: here
    /// a small state beside a large one (the placed cylinder's pinch beside the empty hand on
    /// a grasp run) keeps its own mode instead of being merged into the large one.
    #[test]
    fn isolated_explorations_are_set_apart() {
        let mut rng = SplitMix64::new(5);
        let states: [(&[f64], usize); 4] = [
            (&[0.0, 0.0, 0.0], 30),
            (&[1.2, 0.0, 0.0], 6),
            (&[0.0, 4.0, 0.0], 6),
            (&[0.0, 0.0, 4.0], 6),
        ];
        let mut f = Vec::new();
        for (centre, n) in states {
            f.extend(cloud(centre, n, &mut rng));
        }
        let strays: [[f64; 3]; 3] = [[60.0, 0.0, 0.0], [0.0, -60.0, 0.0], [-40.0, 40.0, 40.0]];
        for stray in &strays {
            f.extend(stray);
        }
        let n = f.len() / 3;
        let ex: Vec<Exploration> = (0..n)
            .map(|i| Exploration {
                skill: 0,
                nominal: i < 30,
            })
            .collect();
        let set = discover_modes(&f, 3, &ex, 1, &ModeOptions::default()).unwrap();
        let support: Vec<usize> = set.modes.iter().map(|m| m.support).collect();
        assert_eq!(
            support,
            vec![30, 6, 6, 6, 1, 1, 1],
            "labels {:?}",
            set.labels
        );
        // Each state's explorations share one mode, and no two states share one.
        let mut seen = Vec::new();
        let mut start = 0;
        for (_, count) in states {
            let label = set.labels[start];
            assert!(set.labels[start..start + count].iter().all(|&l| l == label));
            assert!(!seen.contains(&label));
            seen.push(label);
            start += count;
        }
        // Without isolated explorations nothing is set apart.
        let set = discover_modes(&f[..3 * 48], 3, &ex[..48], 1, &ModeOptions::default()).unwrap();
        assert_eq!(set.modes.len(), 4);
    }

    /// A cluster of only one skill's nominal explorations joins that skill's success mode;
    /// one that also holds a perturbed execution stays a mode of its own.
    #[test]
    fn a_split_of_nominal_explorations_joins_the_success_mode() {
        let e = |skill, nominal| Exploration { skill, nominal };
        // Modes 0-4: skill 0's success, the rest of its nominal explorations, skill 0
        // perturbed, skill 1's success, skill 1 nominal beside a perturbed one.
        #[rustfmt::skip]
        let ex = [
            e(0, true), e(0, true), e(0, true),
            e(0, true), e(0, true),
            e(0, false), e(0, false),
            e(1, true), e(1, true),
            e(1, true), e(1, false),
        ];
        let labels = vec![0, 0, 0, 1, 1, 2, 2, 3, 3, 4, 4];
        let (k, merged) = merge_nominal_splits(5, labels, &ex, 2);
        assert_eq!(k, 4);
        assert_eq!(merged, vec![0, 0, 0, 0, 0, 1, 1, 2, 2, 3, 3]);
        // Nothing to merge: the labels are kept as they are.
        let labels = vec![0, 0, 0, 1, 1, 2, 2, 3, 3, 4, 4];
        let ex2: Vec<Exploration> = ex
            .iter()
            .enumerate()
            .map(|(i, x)| e(x.skill, x.nominal && i != 4))
            .collect();
        assert_eq!(
            merge_nominal_splits(5, labels.clone(), &ex2, 2),
            (5, labels)
        );
    }

    /// A cluster of several skills' nominal explorations joins their success mode where they
    /// share one (an unscrewing run's last two twists, the blade walked out of the slot in one
    /// execution); where their successes lie in different modes it stays a mode of its own.
    #[test]
    fn several_skills_nominal_explorations_join_the_success_they_share() {
        let e = |skill, nominal| Exploration { skill, nominal };
        // Mode 0: the two skills' shared success; mode 1: one nominal exploration of each;
        // mode 2: their perturbed ones.
        #[rustfmt::skip]
        let ex = [
            e(0, true), e(0, true), e(0, true), e(0, true),
            e(1, true), e(1, true), e(1, true), e(1, true),
            e(0, true), e(1, true),
            e(0, false), e(1, false),
        ];
        let labels = vec![0, 0, 0, 0, 0, 0, 0, 0, 1, 1, 2, 2];
        let (k, merged) = merge_nominal_splits(3, labels, &ex, 2);
        assert_eq!(k, 2);
        assert_eq!(merged, vec![0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 1, 1]);
        // Skill 1 succeeding in mode 3: mode 1 has no one home and stays.
        let labels = vec![0, 0, 0, 0, 3, 3, 3, 3, 1, 1, 2, 2];
        assert_eq!(merge_nominal_splits(4, labels.clone(), &ex, 2), (4, labels));
    }

    /// A cluster of no skill's success whose members are mostly one skill's nominal
    /// explorations joins that skill's success mode, its perturbed members with it; one where
    /// they are half or fewer stays a failure mode.
    #[test]
    fn a_cluster_mostly_of_nominal_explorations_joins_the_success_mode() {
        let e = |skill, nominal| Exploration { skill, nominal };
        // Mode 0: skill 0's success (4 nominal); mode 1: 3 of its nominal explorations and 2
        // perturbed; mode 2: its other perturbed ones.
        #[rustfmt::skip]
        let ex = [
            e(0, true), e(0, true), e(0, true), e(0, true),
            e(0, true), e(0, true), e(0, true), e(0, false), e(0, false),
            e(0, false), e(0, false),
        ];
        let labels = vec![0, 0, 0, 0, 1, 1, 1, 1, 1, 2, 2];
        let (k, merged) = merge_nominal_splits(3, labels, &ex, 1);
        assert_eq!(k, 2);
        assert_eq!(merged, vec![0, 0, 0, 0, 0, 0, 0, 0, 0, 1, 1]);
        assert_eq!(most_nominal(2, &merged, &ex, 0), Some(0));
        // Half nominal (2 of 4): mode 1 stays.
        let labels = vec![0, 0, 0, 0, 0, 1, 1, 1, 1, 2, 2];
        assert_eq!(merge_nominal_splits(3, labels.clone(), &ex, 1), (3, labels));
    }

    #[test]
    fn a_nominal_only_success_mode_joins_the_success_state_it_shares() {
        let e = |skill, nominal| Exploration { skill, nominal };
        // Mode 0: 4 of skill 0's nominal explorations alone; mode 1: its other 2, its
        // perturbed ones and skill 1's nominal ones (skill 1's success); mode 2: skill 0
        // perturbed.
        #[rustfmt::skip]
        let ex = [
            e(0, true), e(0, true), e(0, true), e(0, true),
            e(0, true), e(0, true), e(0, false), e(1, true), e(1, true), e(1, true),
            e(0, false),
        ];
        let labels = vec![0, 0, 0, 0, 1, 1, 1, 1, 1, 1, 2];
        let (k, merged) = merge_nominal_splits(3, labels, &ex, 2);
        assert_eq!(k, 2);
        assert_eq!(merged, vec![0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 1]);
        // Shared with no other skill's success (skill 1 succeeding elsewhere), mode 0 stays
        // skill 0's success.
        let labels = vec![0, 0, 0, 0, 1, 1, 1, 2, 2, 2, 1];
        assert_eq!(merge_nominal_splits(3, labels.clone(), &ex, 2), (3, labels));
    }

    #[test]
    fn success_and_failure_modes_and_novelty() {
        let mut rng = SplitMix64::new(3);
        // Skill 0 nominal -> mode A; skill 1 nominal -> mode B; skill 1 perturbed -> mode C.
        let mut f = cloud(&[0.0, 0.0, 0.0], 10, &mut rng);
        f.extend(cloud(&[3.0, 0.0, 1.0], 10, &mut rng));
        f.extend(cloud(&[0.0, 3.0, -1.0], 10, &mut rng));
        let mut ex = vec![
            Exploration {
                skill: 0,
                nominal: true
            };
            10
        ];
        ex.extend(vec![
            Exploration {
                skill: 1,
                nominal: true
            };
            10
        ]);
        ex.extend(vec![
            Exploration {
                skill: 1,
                nominal: false
            };
            10
        ]);
        let set = discover_modes(&f, 3, &ex, 2, &ModeOptions::default()).unwrap();
        assert_eq!(set.modes.len(), 3);
        let a = set.success_mode[0].unwrap();
        let b = set.success_mode[1].unwrap();
        assert_ne!(a, b);
        assert_eq!(set.failure_modes[1].len(), 1);
        let c = set.failure_modes[1][0];
        assert_eq!(set.modes[c].kind, ModeKind::Failure);
        let det = ModeDetector::fit(&f, 3, &set.labels).unwrap();
        let v = det.classify(&[3.0, 0.05, 1.0]).unwrap();
        assert_eq!(v.mode, Some(b));
        assert!(v.confidence > 0.99);
        let far = det.classify(&[10.0, 10.0, 10.0]).unwrap();
        assert!(far.novel && far.mode.is_none());
        assert!(matches!(det.classify(&[0.0; 2]), Err(Error::Shape { .. })));
    }

    #[test]
    fn a_signal_is_classified_among_the_modes_asked_for() {
        // Two modes over 11 features, 0.2 apart in the first (about 3.5 sd): a signal 0.12
        // along is nearer mode 1, and among mode 0 alone it is mode 0, within its tests.
        let mut rng = SplitMix64::new(7);
        let mut centre = [0.0; 11];
        let mut f = cloud(&centre, 20, &mut rng);
        centre[0] = 0.2;
        f.extend(cloud(&centre, 20, &mut rng));
        let labels: Vec<usize> = (0..40).map(|i| i / 20).collect();
        let det = ModeDetector::fit(&f, 11, &labels).unwrap();
        let mut x = [0.0; 11];
        x[0] = 0.12;
        assert_eq!(det.classify(&x).unwrap().mode, Some(1));
        let v = det.classify_among(&x, &[0]).unwrap();
        assert_eq!(v.mode, Some(0), "{v:?}");
        assert!((v.confidence - 1.0).abs() < 1e-12, "{v:?}");
        assert_eq!(det.classify_among(&x, &[]).unwrap().mode, Some(1));
        // Far from mode 0 it is novel among mode 0, not forced into it.
        x[0] = 1.0;
        assert!(det.classify_among(&x, &[0]).unwrap().novel);
        assert!(matches!(
            det.classify_among(&x, &[2]),
            Err(Error::InvalidParameter { .. })
        ));
        // Off in the first feature only: among mode 0 on the others it is mode 0 still.
        let others: Vec<usize> = (1..11).collect();
        assert_eq!(
            det.classify_among_on(&x, &[0], &others).unwrap().mode,
            Some(0)
        );
        assert!(det.classify_among_on(&x, &[0], &[0, 1]).unwrap().novel);
        assert!(det.classify_among_on(&x, &[2], &others).is_err());
        assert!(det.classify_among_on(&x, &[0], &[11]).is_err());
        assert!(matches!(
            det.classify_among_on(&x, &[0], &[]),
            Err(Error::Empty { .. })
        ));
    }

    /// Two modes alike on the judged features (a lift holding the cylinder with two fingers
    /// or with three: the same weight at the wrist) are told apart by the others; a signal
    /// like neither of them there is novel.
    #[test]
    fn the_other_features_decide_what_the_subset_leaves_open() {
        let mut rng = SplitMix64::new(9);
        let mut centre = [0.0; 11];
        let mut f = cloud(&centre, 20, &mut rng);
        centre[6] = 5.0; // mode 1: like mode 0 but for feature 6
        f.extend(cloud(&centre, 20, &mut rng));
        centre = [0.0; 11];
        centre[0] = 5.0; // mode 2: apart on the judged features
        f.extend(cloud(&centre, 20, &mut rng));
        let labels: Vec<usize> = (0..60).map(|i| i / 20).collect();
        let det = ModeDetector::fit(&f, 11, &labels).unwrap();
        let sd = det.models[0].variance[6].sqrt();
        let subset = [0, 1, 2, 3, 10];
        let mut x = [0.0; 11];
        x[6] = 2.0 * sd;
        let open = det.classify_on(&x, &subset).unwrap();
        assert!(open.confidence < MIN_CONFIDENCE, "{open:?}");
        let v = det
            .classify_among_on_resolving(&x, &[], &subset, MIN_CONFIDENCE)
            .unwrap();
        assert_eq!(v.mode, Some(0), "{v:?}");
        assert!(v.confidence > 0.99, "{v:?}");
        // Like neither (beyond mode 0's envelope on feature 6): novel, not the nearer one.
        x[6] = 8.0 * sd;
        let v = det
            .classify_among_on_resolving(&x, &[], &subset, MIN_CONFIDENCE)
            .unwrap();
        assert!(v.novel && v.mode.is_none() && v.nearest == 0, "{v:?}");
        assert!(!det.classify_on(&x, &subset).unwrap().novel);
        x[6] = 5.0 - 2.0 * sd;
        let v = det
            .classify_among_on_resolving(&x, &[], &subset, MIN_CONFIDENCE)
            .unwrap();
        assert_eq!(v.mode, Some(1), "{v:?}");
        // Among mode 0 and 2 only, the subset is sure already: the same as classify_among_on.
        assert_eq!(
            det.classify_among_on_resolving(&x, &[0, 2], &subset, MIN_CONFIDENCE)
                .unwrap(),
            det.classify_among_on(&x, &[0, 2], &subset).unwrap()
        );
        // Novel on the subset stays novel, whatever the other features say.
        x[10] = 10.0 * sd;
        let v = det
            .classify_among_on_resolving(&x, &[], &subset, MIN_CONFIDENCE)
            .unwrap();
        assert!(v.novel && v.mode.is_none(), "{v:?}");
        assert!(
            det.classify_among_on_resolving(&x, &[3], &subset, MIN_CONFIDENCE)
                .is_err()
        );
    }

    #[test]
    fn one_feature_outside_the_envelope_is_novel() {
        // Two modes over 11 features that differ in the first one; a signal like mode 0 in
        // all features but the last, which lies 5 standard deviations away, is still close on
        // average (mean distance 25 / 11 < the first test's threshold) but novel.
        let mut rng = SplitMix64::new(5);
        let mut centre = [0.0; 11];
        let mut f = cloud(&centre, 20, &mut rng);
        centre[0] = 5.0;
        f.extend(cloud(&centre, 20, &mut rng));
        let labels: Vec<usize> = (0..40).map(|i| i / 20).collect();
        let det = ModeDetector::fit(&f, 11, &labels).unwrap();
        let sd = det.models[0].variance[10].sqrt();
        let mut x = [0.0; 11];
        assert_eq!(det.classify(&x).unwrap().mode, Some(0));
        x[10] = 5.0 * sd;
        let v = det.classify(&x).unwrap();
        assert!(v.distance < det.models[0].novelty_threshold, "{v:?}");
        assert!(v.novel && v.mode.is_none(), "{v:?}");
        // Judged on the other features only, the signal is mode 0.
        let others: Vec<usize> = (0..10).collect();
        assert_eq!(det.classify_on(&x, &others).unwrap().mode, Some(0));
        assert!(det.classify_on(&x, &[3, 10]).unwrap().novel);
        assert!(det.classify_on(&x, &[11]).is_err());
        x[10] = 2.0 * sd;
        assert_eq!(det.classify(&x).unwrap().mode, Some(0));
        // A variance floor widens the envelope: the same signal 5 sd away is mode 0 again.
        let floor = vec![4.0 * sd * sd; 11];
        let wide = ModeDetector::fit_with_floor(&f, 11, &labels, Some(&floor)).unwrap();
        x[10] = 5.0 * sd;
        assert_eq!(wide.classify(&x).unwrap().mode, Some(0));
        assert!(ModeDetector::fit_with_floor(&f, 11, &labels, Some(&[1.0])).is_err());
    }

    #[test]
    fn the_least_threshold_is_the_chi_square_99th_percentile() {
        // Tables: chi-square 0.99 quantiles for 3, 11 and 30 degrees of freedom.
        for (k, q) in [(3, 11.345), (11, 24.725), (30, 50.892)] {
            let t = min_novelty_threshold(k) * k as f64;
            assert!((t - q).abs() / q < 3e-3, "{k}: {t} vs {q}");
        }
    }

    #[test]
    fn a_tight_mode_keeps_a_signal_typical_of_its_model() {
        // A mode whose few training signals agree closely (the pooled variance belongs mostly
        // to a broad mode) still takes a signal 1.3 pooled sd off on every feature (d 1.69),
        // which its Gaussian model calls typical.
        let mut rng = SplitMix64::new(9);
        let mut f = Vec::new();
        for _ in 0..5 {
            f.extend((0..11).map(|_| 0.1 * (rng.next_f64() - 0.5)));
        }
        for _ in 0..30 {
            f.extend((0..11).map(|_| 8.0 + 2.0 * (rng.next_f64() - 0.5)));
        }
        let labels: Vec<usize> = (0..35).map(|i| usize::from(i >= 5)).collect();
        let det = ModeDetector::fit(&f, 11, &labels).unwrap();
        let m = &det.models[0];
        let x: Vec<f64> = (0..11)
            .map(|j| m.mean[j] + 1.3 * m.variance[j].sqrt())
            .collect();
        let v = det.classify(&x).unwrap();
        assert!(v.distance > 1.0, "{v:?}");
        assert_eq!(v.mode, Some(0), "{v:?}");
        // 2 sd off on every feature (d 4) is novel.
        let far: Vec<f64> = (0..11)
            .map(|j| m.mean[j] + 2.0 * m.variance[j].sqrt())
            .collect();
        assert!(det.classify(&far).unwrap().novel);
    }
}
