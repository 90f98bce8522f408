//! The manipulation graph (000 §III-E, METHODS §5): the skill graph with, per skill, its
//! success mode and the failure modes its executions reached, and the queries a planner or
//! an oracle asks of it.

use std::collections::VecDeque;

use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};

use super::modes::{
    MIN_CONFIDENCE, Mode, ModeDetector, ModeKind, ModeSet, Verdict, variance_floor,
};
use super::skill::{REPLAY_MAX_SKILLS, SkillGraph};
use super::success_envelope::SuccessEnvelope;

/// The exploration detector's variance is at least this share of the window detector's
/// (a third of its standard deviation).
pub const EXPLORATION_VARIANCE_SHARE: f64 = 1.0 / 9.0;

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ManipulationGraph {
    pub skills: SkillGraph,
    pub modes: Vec<Mode>,
    pub success_mode: Vec<Option<usize>>,
    pub failure_modes: Vec<Vec<usize>>,
    /// The task's goal: the last skill of the replay plan ([`SkillGraph::replay_path`]).
    pub goal_skill: usize,
    /// The detector of the short windows an oracle judges online, while the robot moves.
    pub detector: ModeDetector,
    /// The detector of whole explorations, one signal each as modes were discovered from: it
    /// judges end-of-skill explorations (mode detection, 000 §III-D) and an oracle's
    /// confirmations. An exploration's mean spreads far less than a window, so this one is the
    /// stricter judge of the two.
    pub exploration_detector: ModeDetector,
    /// Per skill with a success mode, where its own explorations lay in it (the window
    /// detector's rows): what an oracle's probe of that skill must show to be confirmed.
    pub success_envelopes: Vec<Option<SuccessEnvelope>>,
}

/// How one end-of-skill signal reads against the graph.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Outcome {
    pub verdict: Verdict,
    /// The signal fell into the skill's success mode.
    pub success: bool,
    /// It fell into a known failure mode (of any skill), or a success mode of another skill.
    pub failure: bool,
}

impl ManipulationGraph {
    /// Joins a skill graph with the modes discovered after its replays; `features` are the
    /// explorations' signals the modes were learned from (row-major `n x dim`).
    /// Both detectors are fitted on these signals.
    pub fn new(skills: SkillGraph, modes: ModeSet, features: &[f64], dim: usize) -> Result<Self> {
        let detector = ModeDetector::fit(features, dim, &modes.labels)?;
        let envelopes = success_envelopes(
            &modes.success_mode,
            features,
            dim,
            &modes.labels,
            &modes.skills,
        );
        Self::assemble(skills, modes, detector.clone(), detector, envelopes)
    }

    fn assemble(
        skills: SkillGraph,
        modes: ModeSet,
        detector: ModeDetector,
        exploration_detector: ModeDetector,
        success_envelopes: Vec<Option<SuccessEnvelope>>,
    ) -> Result<Self> {
        if modes.success_mode.len() != skills.num_skills() {
            return Err(Error::invalid(
                "modes",
                modes.success_mode.len(),
                format!(
                    "were discovered for {} skills but the skill graph has {}",
                    modes.success_mode.len(),
                    skills.num_skills()
                ),
            ));
        }
        let goal_skill = Self::goal_of(&skills);
        Ok(Self {
            skills,
            modes: modes.modes,
            success_mode: modes.success_mode,
            failure_modes: modes.failure_modes,
            goal_skill,
            detector,
            exploration_detector,
            success_envelopes,
        })
    }

    /// Where the replay plan ends: the skill an execution of the graph reaches last. (Not
    /// the skill most demonstrations end with: two terminal skills can tie, and the one the
    /// plan never runs would have no success mode, so no execution could succeed.)
    pub fn goal_of(skills: &SkillGraph) -> usize {
        skills
            .replay_path(REPLAY_MAX_SKILLS)
            .last()
            .copied()
            .unwrap_or(0)
    }

    /// Like [`Self::new`], with the online detector fitted on other rows than the modes were
    /// discovered from: `detector_features` (row-major `m x dim`), each row belonging to the
    /// exploration `detector_rows[i]` and so to its mode. Modes are discovered from one row per
    /// exploration, `features` (000 §III-D), which also fit the exploration detector; the
    /// online detector learns the spread of the short windows the oracle judges.
    pub fn with_detector_rows(
        skills: SkillGraph,
        modes: ModeSet,
        features: &[f64],
        detector_features: &[f64],
        dim: usize,
        detector_rows: &[usize],
    ) -> Result<Self> {
        if let Some(i) = detector_rows.iter().position(|&e| e >= modes.labels.len()) {
            return Err(Error::invalid(
                format!("detector_rows[{i}]"),
                detector_rows[i],
                format!("must name an exploration 0..{}", modes.labels.len()),
            ));
        }
        let labels: Vec<usize> = detector_rows.iter().map(|&e| modes.labels[e]).collect();
        let detector = ModeDetector::fit(detector_features, dim, &labels)?;
        let row_skills: Vec<usize> = detector_rows.iter().map(|&e| modes.skills[e]).collect();
        let envelopes = success_envelopes(
            &modes.success_mode,
            detector_features,
            dim,
            &labels,
            &row_skills,
        );
        // Explorations of one mode in simulation agree more closely than executions on a
        // robot (or under a recovery policy's own grip and force) do: their spread is floored
        // at a share of the windows'.
        let floor: Vec<f64> = (0..dim)
            .map(|j| EXPLORATION_VARIANCE_SHARE * detector.models[0].variance[j])
            .collect();
        let exploration_detector =
            ModeDetector::fit_with_floor(features, dim, &modes.labels, Some(&floor))?;
        Self::assemble(skills, modes, detector, exploration_detector, envelopes)
    }

    /// Whether the mode features `x` lie, on the features `subset`, where `skill`'s own
    /// explorations of its success mode did ([`SuccessEnvelope`]); true for a skill without
    /// a success mode.
    pub fn within_success_envelope(
        &self,
        skill: usize,
        x: &[f64],
        subset: &[usize],
    ) -> Result<bool> {
        self.skills.check_skill(skill)?;
        self.detector.check_signal(x)?;
        self.detector.check_subset(subset)?;
        Ok(self.success_envelopes[skill]
            .as_ref()
            .is_none_or(|e| e.contains_on(x, subset)))
    }

    fn check_mode(&self, mode: usize) -> Result<()> {
        if mode >= self.modes.len() {
            return Err(Error::invalid(
                "mode",
                mode,
                format!("unknown mode: the graph has modes 0..{}", self.modes.len()),
            ));
        }
        Ok(())
    }

    pub fn success_mode(&self, skill: usize) -> Result<Option<usize>> {
        self.skills.check_skill(skill)?;
        Ok(self.success_mode[skill])
    }

    /// Whether ending `skill` in `mode` is a failure: any mode but the skill's success mode.
    pub fn is_failure(&self, skill: usize, mode: usize) -> Result<bool> {
        self.skills.check_skill(skill)?;
        self.check_mode(mode)?;
        Ok(self.success_mode[skill] != Some(mode))
    }

    pub fn mode_kind(&self, mode: usize) -> Result<ModeKind> {
        self.check_mode(mode)?;
        Ok(self.modes[mode].kind)
    }

    pub fn next_skills(&self, skill: usize) -> Result<Vec<(usize, f64)>> {
        self.skills.next_skills(skill)
    }

    /// Skill transitions from `skill` to the goal skill (0 at the goal), None if unreachable.
    pub fn distance_to_goal(&self, skill: usize) -> Result<Option<usize>> {
        self.skills.check_skill(skill)?;
        let n = self.skills.num_skills();
        let mut dist = vec![usize::MAX; n];
        let mut queue = VecDeque::from([skill]);
        dist[skill] = 0;
        while let Some(s) = queue.pop_front() {
            if s == self.goal_skill {
                return Ok(Some(dist[s]));
            }
            for e in self.skills.edges.iter().filter(|e| e.from == s) {
                if dist[e.to] == usize::MAX {
                    dist[e.to] = dist[s] + 1;
                    queue.push_back(e.to);
                }
            }
        }
        Ok(None)
    }

    /// Reads an end-of-skill exploration signal against the skill's modes: its success mode
    /// and the failure modes discovered after it, the outcomes the graph knows for it (a
    /// skill without any is read against all modes).
    pub fn judge(&self, skill: usize, features: &[f64]) -> Result<Outcome> {
        let own = self.own_modes(skill)?;
        let verdict = self.exploration_detector.classify_among(features, &own)?;
        Ok(self.outcome(skill, verdict))
    }

    /// [`Self::judge`] on the features `subset` only (as
    /// [`ModeDetector::classify_on`]): after a recovery whose grip and pushing changed the
    /// grasp, the held object's contact with the world tells the outcome, the electrodes no
    /// longer do, except between modes the world contact leaves open (posterior below
    /// [`MIN_CONFIDENCE`]; [`ModeDetector::classify_among_on_resolving`]). The success
    /// mode counts only within the skill's success envelope on `subset`
    /// ([`Self::held_to_success_envelope`]), as it does for an oracle's probe: both read
    /// explorations.
    pub fn judge_on(&self, skill: usize, features: &[f64], subset: &[usize]) -> Result<Outcome> {
        let verdict = self.verdict_on(&self.exploration_detector, skill, features, subset)?;
        let verdict = self.held_to_success_envelope(skill, features, subset, verdict)?;
        Ok(self.outcome(skill, verdict))
    }

    /// [`Self::judge_on`] by the window detector: a skill's last window after a recovery, as
    /// an oracle judging online reads it, on the features `subset` only (a grasp retried from
    /// a displaced start holds the cylinder elsewhere in the hand, which the electrodes read).
    /// Not held to the success envelope, which spans explorations, whose pushes and turns
    /// one window at rest does not show. Held to it, a lift after a random pinch retry read
    /// novel (its height 1.13 and 1.82 of the envelope's limit out), and a random retry of
    /// the lift then broke two grasps that had succeeded (seeds 1 and 2 at `--quick`).
    pub fn judge_window_on(
        &self,
        skill: usize,
        features: &[f64],
        subset: &[usize],
    ) -> Result<Outcome> {
        let verdict = self.verdict_on(&self.detector, skill, features, subset)?;
        Ok(self.outcome(skill, verdict))
    }

    fn verdict_on(
        &self,
        detector: &ModeDetector,
        skill: usize,
        features: &[f64],
        subset: &[usize],
    ) -> Result<Verdict> {
        let own = self.own_modes(skill)?;
        detector.classify_among_on_resolving(features, &own, subset, MIN_CONFIDENCE)
    }

    /// `verdict` on the mode features `x`, read on `subset`, with a reading of `skill`'s
    /// success mode outside the skill's [`SuccessEnvelope`] made novel: the mode may pool
    /// other skills' ends (a blade pressed on the block beside the screw head, 2 mm below
    /// where every twist ended, read as the last twist's success), so it is no state the
    /// graph knows for this skill.
    pub fn held_to_success_envelope(
        &self,
        skill: usize,
        x: &[f64],
        subset: &[usize],
        mut verdict: Verdict,
    ) -> Result<Verdict> {
        if verdict.mode.is_some()
            && verdict.mode == self.success_mode(skill)?
            && !self.within_success_envelope(skill, x, subset)?
        {
            verdict.mode = None;
            verdict.novel = true;
        }
        Ok(verdict)
    }

    /// The modes the graph knows for `skill`: its success mode and the failure modes its
    /// explorations reached (empty: none; callers then read against all modes).
    pub fn own_modes(&self, skill: usize) -> Result<Vec<usize>> {
        self.skills.check_skill(skill)?;
        // After a corrective retry the screwdriver sits anew in the hand: a twist that turned
        // the screw explored nearer a failure of the landing (one finger's electrodes, the
        // lateral force) than its own success, though within that mode's novelty tests.
        Ok(self.success_mode[skill]
            .into_iter()
            .chain(self.failure_modes[skill].iter().copied())
            .collect())
    }

    fn outcome(&self, skill: usize, verdict: Verdict) -> Outcome {
        let success = verdict.mode.is_some() && verdict.mode == self.success_mode[skill];
        Outcome {
            verdict,
            success,
            failure: verdict.mode.is_some() && !success,
        }
    }

    /// Graphviz DOT: skills as nodes inside clusters of their success modes, edges labelled
    /// with transition probabilities, failure modes as red boxes linked from their skills.
    pub fn to_dot(&self) -> String {
        let mut out = String::from("digraph manipulation_graph {\n  rankdir=LR;\n");
        for mode in &self.modes {
            if mode.kind == ModeKind::Success {
                out += &format!(
                    "  subgraph cluster_mode_{0} {{\n    label=\"mode {0}\";\n    style=rounded;\n",
                    mode.id
                );
                for (s, m) in self.success_mode.iter().enumerate() {
                    if *m == Some(mode.id) {
                        let shape = if s == self.goal_skill {
                            "doublecircle"
                        } else {
                            "circle"
                        };
                        out += &format!("    skill_{s} [label=\"skill {s}\", shape={shape}];\n");
                    }
                }
                out += "  }\n";
            } else {
                out += &format!(
                    "  mode_{0} [label=\"failure mode {0}\", shape=box, color=red];\n",
                    mode.id
                );
            }
        }
        for (s, m) in self.success_mode.iter().enumerate() {
            if m.is_none() {
                out += &format!("  skill_{s} [label=\"skill {s}\", shape=circle];\n");
            }
        }
        for e in &self.skills.edges {
            out += &format!(
                "  skill_{} -> skill_{} [label=\"{:.2}\"];\n",
                e.from, e.to, e.probability
            );
        }
        for (s, fails) in self.failure_modes.iter().enumerate() {
            for f in fails {
                if self.modes[*f].kind == ModeKind::Failure {
                    out += &format!("  skill_{s} -> mode_{f} [style=dashed, color=red];\n");
                }
            }
        }
        out + "}\n"
    }
}

/// Per skill with a success mode (`success_mode`), the envelope of the `rows` (row-major,
/// `dim` columns; row `i` of mode `labels[i]`, explored after skill `skills[i]`) in which that
/// skill ended in its success mode; the floor is the detector's, from all the rows.
fn success_envelopes(
    success_mode: &[Option<usize>],
    rows: &[f64],
    dim: usize,
    labels: &[usize],
    skills: &[usize],
) -> Vec<Option<SuccessEnvelope>> {
    let floor = variance_floor(rows, dim);
    success_mode
        .iter()
        .enumerate()
        .map(|(skill, mode)| {
            let mode = (*mode)?;
            let own: Vec<&[f64]> = rows
                .chunks_exact(dim)
                .zip(labels.iter().zip(skills))
                .filter(|(_, (l, s))| **l == mode && **s == skill)
                .map(|(r, _)| r)
                .collect();
            (!own.is_empty()).then(|| SuccessEnvelope::fit(&own, &floor))
        })
        .collect()
}
