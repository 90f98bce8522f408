//! Contact-state templates (002, METHODS §7): tactile regions at three activation levels,
//! `P(T | E)` by counting over demonstrations, maximum-posterior classification of fixed-length
//! slots with "not recognized" when no template explains a pattern, a Hamming back-off for
//! unseen patterns, and a task grammar of allowed primitive sequences.

use std::collections::{BTreeMap, BTreeSet};

use serde::{Deserialize, Serialize};

use crate::error::{Error, Result, check_rows};

/// Activation of one hand region over a slot.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
pub enum Level {
    NotActive,
    LowActive,
    HighActive,
}

impl Level {
    pub fn symbol(self) -> char {
        match self {
            Level::NotActive => 'N',
            Level::LowActive => 'L',
            Level::HighActive => 'H',
        }
    }

    pub fn from_symbol(s: &str) -> Option<Self> {
        match s {
            "N" => Some(Level::NotActive),
            "L" => Some(Level::LowActive),
            "H" => Some(Level::HighActive),
            _ => None,
        }
    }
}

pub type Pattern = Vec<Level>;

/// The level thresholds on 8-bit sensor outputs (002 §IV-A): NotActive 0-10, LowActive 26-190,
/// HighActive above 190. The paper leaves 11-25 undefined; manigraph splits that gap at its
/// midpoint (`gap_split`, 18): a region averaging up to 18 is NotActive, above it LowActive.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Thresholds {
    pub not_active_max: f64,
    pub low_active_min: f64,
    pub high_active_min: f64,
    pub gap_split: f64,
}

impl Default for Thresholds {
    fn default() -> Self {
        Self {
            not_active_max: 10.0,
            low_active_min: 26.0,
            high_active_min: 190.0,
            gap_split: 18.0,
        }
    }
}

impl Thresholds {
    pub fn level(&self, value: f64) -> Level {
        if value > self.high_active_min {
            Level::HighActive
        } else if value >= self.low_active_min || value > self.gap_split {
            Level::LowActive
        } else {
            Level::NotActive
        }
    }
}

/// Averages each region over consecutive slots of `slot_len` samples (250 = 500 ms at the
/// paper's 500 Hz) of a row-major `samples x regions` array, and maps the averages to levels.
/// A last, shorter slot is kept (the paper's 5000-5250 ms).
pub fn slot_patterns(
    data: &[f64],
    regions: usize,
    slot_len: usize,
    thresholds: &Thresholds,
) -> Result<Vec<Pattern>> {
    if regions == 0 {
        return Err(Error::invalid("regions", 0, "must be >= 1"));
    }
    if slot_len == 0 {
        return Err(Error::invalid("slot_len", 0, "must be >= 1"));
    }
    check_rows("tactile", "the tactile recording", data, regions, true)?;
    Ok(data
        .chunks(slot_len * regions)
        .map(|slot| {
            let rows = (slot.len() / regions) as f64;
            (0..regions)
                .map(|r| {
                    let mean = slot.iter().skip(r).step_by(regions).sum::<f64>() / rows;
                    thresholds.level(mean)
                })
                .collect()
        })
        .collect())
}

/// Templates learned by counting: `P(T = t | E = e)` is the share of e's training patterns
/// equal to t.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ContactTemplates {
    regions: usize,
    labels: Vec<String>,
    /// Per label, pattern -> count.
    counts: Vec<BTreeMap<Pattern, usize>>,
    totals: Vec<usize>,
    prior: Vec<f64>,
}

impl ContactTemplates {
    /// Counts `patterns` per label; `prior` (same order as the labels' first appearance)
    /// defaults to uniform.
    pub fn fit(patterns: &[Pattern], labels: &[String], prior: Option<&[f64]>) -> Result<Self> {
        if patterns.is_empty() {
            return Err(Error::Empty {
                name: "patterns".into(),
                what: "the training set".into(),
            });
        }
        if patterns.len() != labels.len() {
            return Err(Error::shape(
                "labels",
                format!("{} labels (one per pattern)", patterns.len()),
                labels.len(),
            ));
        }
        let regions = patterns[0].len();
        if let Some((i, p)) = patterns
            .iter()
            .enumerate()
            .find(|(_, p)| p.len() != regions)
        {
            return Err(Error::shape(
                format!("patterns[{i}]"),
                format!("{regions} regions, like patterns[0]"),
                p.len(),
            ));
        }
        if regions == 0 {
            return Err(Error::invalid(
                "patterns[0]",
                "()",
                "must name at least one region",
            ));
        }
        let mut names: Vec<String> = Vec::new();
        for l in labels {
            if !names.contains(l) {
                names.push(l.clone());
            }
        }
        let mut counts = vec![BTreeMap::new(); names.len()];
        let mut totals = vec![0; names.len()];
        for (p, l) in patterns.iter().zip(labels) {
            let i = names.iter().position(|n| n == l).expect("collected above");
            *counts[i].entry(p.clone()).or_insert(0) += 1;
            totals[i] += 1;
        }
        let prior = match prior {
            None => vec![1.0 / names.len() as f64; names.len()],
            Some(p) => {
                if p.len() != names.len() {
                    return Err(Error::shape(
                        "prior",
                        format!("{} probabilities (one per label)", names.len()),
                        p.len(),
                    ));
                }
                let sum: f64 = p.iter().sum();
                if p.iter().any(|v| !v.is_finite() || *v < 0.0) || sum <= 0.0 {
                    return Err(Error::invalid(
                        "prior",
                        format!("{p:?}"),
                        "must be finite, non-negative and not all zero",
                    ));
                }
                p.iter().map(|v| v / sum).collect()
            }
        };
        Ok(Self {
            regions,
            labels: names,
            counts,
            totals,
            prior,
        })
    }

    pub fn regions(&self) -> usize {
        self.regions
    }
    pub fn labels(&self) -> &[String] {
        &self.labels
    }

    fn label_index(&self, label: &str) -> Result<usize> {
        self.labels.iter().position(|l| l == label).ok_or_else(|| {
            Error::invalid(
                "label",
                label,
                format!("unknown template; known: {:?}", self.labels),
            )
        })
    }

    fn check_pattern(&self, pattern: &[Level]) -> Result<()> {
        if pattern.len() != self.regions {
            return Err(Error::shape(
                "pattern",
                format!("{} regions", self.regions),
                pattern.len(),
            ));
        }
        Ok(())
    }

    /// `P(T = t | E = label)` for every pattern seen with that label.
    pub fn distribution(&self, label: &str) -> Result<Vec<(Pattern, f64)>> {
        let i = self.label_index(label)?;
        Ok(self.counts[i]
            .iter()
            .map(|(p, c)| (p.clone(), *c as f64 / self.totals[i] as f64))
            .collect())
    }

    fn likelihood(&self, i: usize, pattern: &[Level]) -> f64 {
        self.counts[i].get(pattern).copied().unwrap_or(0) as f64 / self.totals[i] as f64
    }

    /// `P(E | T = pattern)` for every label; None when every likelihood is zero.
    pub fn posterior(&self, pattern: &[Level]) -> Result<Option<Vec<(String, f64)>>> {
        self.check_pattern(pattern)?;
        let joint: Vec<f64> = (0..self.labels.len())
            .map(|i| self.likelihood(i, pattern) * self.prior[i])
            .collect();
        Ok(normalise(&self.labels, &joint))
    }

    /// The label of maximum posterior, or None for "not recognized".
    pub fn classify(&self, pattern: &[Level]) -> Result<Option<String>> {
        Ok(self.posterior(pattern)?.map(best))
    }

    /// The smoothed posterior (beyond the paper, which names a similarity measure as the fix
    /// for its unrecognised slot): each training pattern p of a label contributes
    /// `P(p | E) * lambda^hamming(p, pattern)`, so an unseen pattern is explained by the nearest
    /// templates. Equal to the exact posterior on seen patterns when lambda -> 0.
    pub fn smoothed_posterior(&self, pattern: &[Level], lambda: f64) -> Result<Vec<(String, f64)>> {
        self.check_pattern(pattern)?;
        if !(lambda > 0.0 && lambda < 1.0) {
            return Err(Error::invalid("lambda", lambda, "must lie in (0, 1)"));
        }
        let joint: Vec<f64> = (0..self.labels.len())
            .map(|i| {
                self.counts[i]
                    .iter()
                    .map(|(p, c)| {
                        let h = p.iter().zip(pattern).filter(|(a, b)| a != b).count();
                        *c as f64 / self.totals[i] as f64 * lambda.powi(h as i32)
                    })
                    .sum::<f64>()
                    * self.prior[i]
            })
            .collect();
        Ok(normalise(&self.labels, &joint).expect("lambda > 0 gives every label some mass"))
    }
}

fn normalise(labels: &[String], joint: &[f64]) -> Option<Vec<(String, f64)>> {
    let z: f64 = joint.iter().sum();
    (z > 0.0).then(|| {
        labels
            .iter()
            .cloned()
            .zip(joint.iter().map(|j| j / z))
            .collect()
    })
}

fn best(posterior: Vec<(String, f64)>) -> String {
    posterior
        .into_iter()
        .max_by(|a, b| a.1.total_cmp(&b.1))
        .map(|(l, _)| l)
        .expect("at least one label")
}

/// The allowed primitive sequences of a task, learned from the classified slots of its
/// demonstrations (002 §VI): consecutive repeats collapse into one primitive, and the grammar
/// keeps which primitive may start, follow which, and end.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct TaskGrammar {
    pub starts: BTreeSet<String>,
    pub transitions: BTreeSet<(String, String)>,
    pub ends: BTreeSet<String>,
}

/// Where a sequence leaves the grammar.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Violation {
    Start(String),
    Transition { at: usize, from: String, to: String },
    End(String),
}

/// Consecutive repeats collapsed; unrecognised slots (None) are dropped first.
pub fn collapse(sequence: &[Option<String>]) -> Vec<String> {
    let mut out: Vec<String> = Vec::new();
    for s in sequence.iter().flatten() {
        if out.last() != Some(s) {
            out.push(s.clone());
        }
    }
    out
}

impl TaskGrammar {
    pub fn learn(demonstrations: &[Vec<Option<String>>]) -> Result<Self> {
        let mut g = TaskGrammar::default();
        for d in demonstrations {
            let seq = collapse(d);
            let (Some(first), Some(last)) = (seq.first(), seq.last()) else {
                continue;
            };
            g.starts.insert(first.clone());
            g.ends.insert(last.clone());
            for w in seq.windows(2) {
                g.transitions.insert((w[0].clone(), w[1].clone()));
            }
        }
        if g.starts.is_empty() {
            return Err(Error::Empty {
                name: "demonstrations".into(),
                what: "every demonstration's recognised slots".into(),
            });
        }
        Ok(g)
    }

    /// The first place a sequence leaves the grammar, or None if it is allowed.
    pub fn check(&self, sequence: &[Option<String>]) -> Option<Violation> {
        let seq = collapse(sequence);
        let first = seq.first()?;
        if !self.starts.contains(first) {
            return Some(Violation::Start(first.clone()));
        }
        for (at, w) in seq.windows(2).enumerate() {
            if !self.transitions.contains(&(w[0].clone(), w[1].clone())) {
                return Some(Violation::Transition {
                    at: at + 1,
                    from: w[0].clone(),
                    to: w[1].clone(),
                });
            }
        }
        let last = seq.last().expect("non-empty");
        (!self.ends.contains(last)).then(|| Violation::End(last.clone()))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn p(s: &str) -> Pattern {
        s.chars()
            .map(|c| Level::from_symbol(&c.to_string()).unwrap())
            .collect()
    }

    #[test]
    fn levels_cover_the_gap() {
        let t = Thresholds::default();
        assert_eq!(t.level(0.0), Level::NotActive);
        assert_eq!(t.level(10.0), Level::NotActive);
        assert_eq!(t.level(18.0), Level::NotActive);
        assert_eq!(t.level(18.5), Level::LowActive);
        assert_eq!(t.level(26.0), Level::LowActive);
        assert_eq!(t.level(190.0), Level::LowActive);
        assert_eq!(t.level(191.0), Level::HighActive);
    }

    #[test]
    fn counting_posterior_and_not_recognized() {
        let pats = vec![p("HHN"), p("HHN"), p("LLN"), p("NNN")];
        let labels: Vec<String> = ["a", "a", "a", "b"].iter().map(|s| s.to_string()).collect();
        let t = ContactTemplates::fit(&pats, &labels, None).unwrap();
        let d = t.distribution("a").unwrap();
        assert_eq!(d, vec![(p("LLN"), 1.0 / 3.0), (p("HHN"), 2.0 / 3.0)]);
        assert_eq!(t.classify(&p("NNN")).unwrap().as_deref(), Some("b"));
        assert_eq!(t.classify(&p("NHN")).unwrap(), None);
        let s = t.smoothed_posterior(&p("NHN"), 0.1).unwrap();
        assert!(s.iter().all(|(_, v)| *v > 0.0));
        assert!(matches!(t.classify(&p("NN")), Err(Error::Shape { .. })));
        assert!(matches!(
            t.distribution("zzz"),
            Err(Error::InvalidParameter { .. })
        ));
    }

    #[test]
    fn grammar_accepts_what_it_saw_and_flags_the_rest() {
        let s = |v: &[&str]| v.iter().map(|x| Some(x.to_string())).collect::<Vec<_>>();
        let g = TaskGrammar::learn(&[s(&["7", "7", "5", "3", "3"]), s(&["7", "3"])]).unwrap();
        assert_eq!(g.check(&s(&["7", "5", "5", "3"])), None);
        assert_eq!(
            g.check(&s(&["7", "3", "5"])),
            Some(Violation::Transition {
                at: 2,
                from: "3".into(),
                to: "5".into()
            })
        );
        assert_eq!(g.check(&s(&["5", "3"])), Some(Violation::Start("5".into())));
    }
}
