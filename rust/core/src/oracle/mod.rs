//! The oracle: a learned manipulation graph, online BOCPD and the mode detector as the reward and
//! termination of reinforcement-learning environments (manigraph's step beyond 000 §V).
//!
//! It reads only what a real robot has, the raw frames of [`features`] (wrist F/T and electrodes),
//! and what was learned: the graph's skills, their success and failure modes and the mode detector.
//! Per environment it keeps the online changepoint detector, a window of contact descriptors, the
//! current skill (its graph position) and the belief over modes. One call consumes a batch of
//! frames for many environments.
//!
//! # Judging modes
//! Every frame, the window's mode features are classified. A mode counts as *entered* once the
//! verdict has named it for `confirm` consecutive frames (a sliding contact flickers). A declared
//! changepoint trims the window to the frames after it, so a judgement never mixes two contact
//! states; it waits until the window has refilled.
//!
//! # Confirming a success by exploration (`verify`)
//! A sliding window sees the contact state while the robot moves, and a few signals can look
//! alike in states a robot tells apart only by probing: the peg hovering just above the board
//! and the peg in the hole's mouth both show no force. With `verify`, entering a success mode
//! pays nothing yet: the judgement asks for an exploration (`verify` is set), the environment
//! runs the exploratory movements of mode discovery (000 §III-D) and hands their frames to
//! [`Oracle::confirm`]. Where the graph has a skill after the pending one, the probe runs that
//! skill first: a real success is one the next skill builds on, and a state that only looked
//! like it (the peg hovering above the board, or resting in the groove beside the hole) ends
//! in one of the next skill's failure modes. The oracle classifies the exploration as mode
//! discovery saw them (the mean of their window features, on the features of the object's
//! contact with the world, [`features::WORLD_CONTACT_FEATURES`], by the detector
//! [`OracleConfig::probe_detector`] names; where those leave modes open, the fingertips choose
//! among them: [`crate::graph::ModeDetector::classify_among_on_resolving`]) and pays the
//! success only when it shows the expected success mode; otherwise
//! the exploration's mode is entered (a failure, or novel). A rejected success is asked about
//! again only after another mode was entered in between.
//!
//! # Reward (weights in [`RewardWeights`], all configurable)
//! - `success`: the success mode of the current skill is entered (with `skip_ahead`, also that of
//!   a skill further along the graph, which the oracle then moves to, unless that mode is a
//!   failure of the current skill or the success of one at or before it; with `advance` it goes
//!   on to the most probable next skill);
//! - `goal`: that skill is the graph's goal skill;
//! - `progress`: times the decrease of the graph distance to the goal when the oracle advances;
//! - `failure`: another known mode is entered (a failure mode of this skill, or another skill's
//!   success mode: the contact state is not the one this skill should reach);
//! - `novel`: the signals resemble no known mode (entered like a mode);
//! - `force`: per newton of wrist force above `force_limit` (mean over the call's frames);
//! - `time`: once per call (per environment step).

pub mod features;

use serde::{Deserialize, Serialize};

use crate::bocpd::{Bocpd, BocpdOptions, NormalGammaModel, NormalGammaPrior};
use crate::error::{Error, Result};
use crate::graph::{MIN_CONFIDENCE, ManipulationGraph};

use features::{DESCRIPTOR_DIM, FEATURE_DIM, FRAME_DIM, Window, check_frames, descriptor};

/// Reward weights; see the module documentation for when each is paid.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RewardWeights {
    pub success: f64,
    pub goal: f64,
    pub progress: f64,
    pub failure: f64,
    pub novel: f64,
    pub force: f64,
    pub time: f64,
}

impl Default for RewardWeights {
    fn default() -> Self {
        Self {
            success: 5.0,
            goal: 10.0,
            progress: 1.0,
            failure: -1.0,
            novel: -0.5,
            force: -0.05,
            time: -0.01,
        }
    }
}

/// When an episode ends.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Termination {
    /// When the skill the episode started at reaches its success mode (recovery episodes).
    SkillSuccess,
    /// When the goal skill reaches its success mode (whole-task episodes).
    Goal,
}

/// Which of the graph's detectors judges a probe's exploration ([`Oracle::confirm`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ProbeDetector {
    /// The window detector, whose spread covers how a skill's windows vary while it runs (the
    /// probe's own force and grasp vary with where the policy left the hand).
    Window,
    /// The exploration detector, learned on the explorations themselves as mode discovery
    /// ran them: tighter, for a task whose replays are judged by exploration too.
    Exploration,
}

/// The oracle's settings.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct OracleConfig {
    /// Frames of the window whose statistics are classified (must match mode discovery's).
    pub window: usize,
    /// Consecutive frames a verdict must hold before a mode counts as entered.
    pub confirm: usize,
    /// A verdict counts only when the mode's posterior is at least this (below it, the frame
    /// counts as an unsure one, like a novel one).
    pub min_confidence: f64,
    /// Constant hazard of the online changepoint detector.
    pub hazard: f64,
    /// Wrist force (N) above which the `force` term is paid.
    pub force_limit: f64,
    pub termination: Termination,
    /// On success, move to the most probable next skill of the graph.
    pub advance: bool,
    /// Also count the success mode of a skill further along the graph as success (and jump
    /// there). Off by default: a state that looks like a later skill's success can also be a
    /// state no skill was explored in.
    pub skip_ahead: bool,
    /// Pay a success only after an exploration confirms it (see the module documentation).
    pub verify: bool,
    /// The detector that judges the confirming exploration.
    pub probe_detector: ProbeDetector,
    pub weights: RewardWeights,
}

impl Default for OracleConfig {
    fn default() -> Self {
        Self {
            window: 20,
            confirm: 5,
            min_confidence: MIN_CONFIDENCE,
            hazard: 1.0 / 250.0,
            force_limit: 25.0,
            termination: Termination::Goal,
            advance: true,
            skip_ahead: false,
            verify: false,
            probe_detector: ProbeDetector::Window,
            weights: RewardWeights::default(),
        }
    }
}

impl OracleConfig {
    pub fn validate(&self) -> Result<()> {
        if self.window < 2 {
            return Err(Error::invalid("window", self.window, "must be >= 2 frames"));
        }
        if self.confirm == 0 || self.confirm > self.window {
            return Err(Error::invalid(
                "confirm",
                self.confirm,
                format!("must be in 1..={} (the window)", self.window),
            ));
        }
        if !(self.hazard > 0.0 && self.hazard < 1.0) {
            return Err(Error::invalid("hazard", self.hazard, "must lie in (0, 1)"));
        }
        if !(0.0..=1.0).contains(&self.min_confidence) {
            return Err(Error::invalid(
                "min_confidence",
                self.min_confidence,
                "must lie in [0, 1]",
            ));
        }
        if !(self.force_limit.is_finite() && self.force_limit > 0.0) {
            return Err(Error::invalid(
                "force_limit",
                self.force_limit,
                "must be finite and > 0",
            ));
        }
        let w = &self.weights;
        for (name, v) in [
            ("weights.success", w.success),
            ("weights.goal", w.goal),
            ("weights.progress", w.progress),
            ("weights.failure", w.failure),
            ("weights.novel", w.novel),
            ("weights.force", w.force),
            ("weights.time", w.time),
        ] {
            if !v.is_finite() {
                return Err(Error::invalid(name, v, "must be finite"));
            }
        }
        Ok(())
    }
}

/// The reward of one call, term by term (their sum is the reward).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct RewardTerms {
    pub success: f64,
    pub goal: f64,
    pub progress: f64,
    pub failure: f64,
    pub novel: f64,
    pub force: f64,
    pub time: f64,
}

impl RewardTerms {
    pub const NAMES: [&'static str; 7] = [
        "success", "goal", "progress", "failure", "novel", "force", "time",
    ];

    pub fn total(&self) -> f64 {
        self.as_array().iter().sum()
    }

    pub fn as_array(&self) -> [f64; 7] {
        [
            self.success,
            self.goal,
            self.progress,
            self.failure,
            self.novel,
            self.force,
            self.time,
        ]
    }
}

/// What the oracle says about one environment after a call.
#[derive(Debug, Clone, PartialEq)]
pub struct Judgement {
    pub terms: RewardTerms,
    pub terminated: bool,
    /// The largest changepoint probability among the call's frames.
    pub changepoint_probability: f64,
    /// Whether a changepoint was declared during the call.
    pub changepoint: bool,
    /// The mode the last verdict named (None: novel, or the window is not full yet).
    pub mode: Option<usize>,
    pub confidence: f64,
    pub novel: bool,
    /// The current skill's success mode was entered during the call.
    pub success: bool,
    /// A mode other than the current skill's success mode was entered during the call.
    pub failure: bool,
    /// A success mode was entered and awaits an exploration ([`Oracle::confirm`]); with
    /// `verify` only.
    pub verify: bool,
    /// The skill the environment is at after the call (its graph position).
    pub skill: usize,
    pub distance_to_goal: Option<usize>,
    /// Posterior over modes of the last full window (uniform before).
    pub belief: Vec<f64>,
}

impl Judgement {
    pub fn reward(&self) -> f64 {
        self.terms.total()
    }
}

/// Per-environment state.
#[derive(Debug, Clone)]
struct Tracker {
    bocpd: Bocpd<NormalGammaModel>,
    window: Window,
    skill: usize,
    /// The verdict of the previous frame and for how many frames it has held.
    streak: (Option<Option<usize>>, usize),
    /// The mode (or novelty, as None) last entered.
    entered: Option<Option<usize>>,
    belief: Vec<f64>,
    last: (Option<usize>, f64, bool),
    done: bool,
    /// With `verify`: the skill whose success mode was entered and awaits confirmation.
    pending: Option<usize>,
}

/// The batched oracle over one manipulation graph.
#[derive(Debug, Clone)]
pub struct Oracle {
    graph: ManipulationGraph,
    config: OracleConfig,
    /// Descriptor scales for the changepoint detector: the modes' pooled spread.
    scale: [f64; DESCRIPTOR_DIM],
    distance: Vec<Option<usize>>,
    /// `reach[a][b]`: skill transitions from a to b (None: unreachable).
    reach: Vec<Vec<Option<usize>>>,
    envs: Vec<Tracker>,
}

/// Breadth-first skill transitions from every skill to every other.
fn reachability(graph: &ManipulationGraph) -> Vec<Vec<Option<usize>>> {
    let n = graph.skills.num_skills();
    (0..n)
        .map(|from| {
            let mut dist = vec![None; n];
            dist[from] = Some(0);
            let mut queue = std::collections::VecDeque::from([from]);
            while let Some(s) = queue.pop_front() {
                for e in graph.skills.edges.iter().filter(|e| e.from == s) {
                    if dist[e.to].is_none() {
                        dist[e.to] = dist[s].map(|d| d + 1);
                        queue.push_back(e.to);
                    }
                }
            }
            dist
        })
        .collect()
}

impl Oracle {
    pub fn new(graph: ManipulationGraph, config: OracleConfig, num_envs: usize) -> Result<Self> {
        config.validate()?;
        if num_envs == 0 {
            return Err(Error::invalid("num_envs", 0, "must be >= 1"));
        }
        if graph.detector.dim != FEATURE_DIM {
            return Err(Error::Config {
                name: "graph".into(),
                reason: format!(
                    "its mode detector reads {} features, the oracle's window features are {}: \
                     learn the graph with manigraph's exploration features (manigraph.window_features)",
                    graph.detector.dim, FEATURE_DIM
                ),
            });
        }
        let mut scale = [0.0; DESCRIPTOR_DIM];
        let k = graph.detector.models.len() as f64;
        for (j, s) in scale.iter_mut().enumerate() {
            let pooled = graph
                .detector
                .models
                .iter()
                .map(|m| m.variance[j])
                .sum::<f64>()
                / k;
            *s = pooled.sqrt().max(1e-9);
        }
        let reach = reachability(&graph);
        let distance = reach.iter().map(|row| row[graph.goal_skill]).collect();
        let mut oracle = Self {
            graph,
            config,
            scale,
            distance,
            reach,
            envs: Vec::new(),
        };
        let start = oracle.graph.skills.start_skill();
        oracle.envs = (0..num_envs)
            .map(|_| oracle.tracker(start))
            .collect::<Result<_>>()?;
        Ok(oracle)
    }

    fn tracker(&self, skill: usize) -> Result<Tracker> {
        let options = BocpdOptions {
            hazard: self.config.hazard,
            max_run_lengths: Some(64),
            ..BocpdOptions::default()
        };
        let prior = NormalGammaPrior::new(
            vec![0.0; DESCRIPTOR_DIM],
            0.1,
            3.0,
            vec![0.5; DESCRIPTOR_DIM],
        )?;
        let k = self.graph.modes.len();
        Ok(Tracker {
            bocpd: Bocpd::new(NormalGammaModel::new(prior), options)?,
            window: Window::new(self.config.window)?,
            skill,
            streak: (None, 0),
            entered: None,
            belief: vec![1.0 / k.max(1) as f64; k],
            last: (None, 0.0, false),
            done: false,
            pending: None,
        })
    }

    pub fn graph(&self) -> &ManipulationGraph {
        &self.graph
    }
    pub fn config(&self) -> &OracleConfig {
        &self.config
    }
    pub fn num_envs(&self) -> usize {
        self.envs.len()
    }

    fn check_env(&self, env: usize) -> Result<()> {
        if env >= self.envs.len() {
            return Err(Error::invalid(
                "env",
                env,
                format!("the oracle tracks environments 0..{}", self.envs.len()),
            ));
        }
        Ok(())
    }

    /// Starts a new episode of `env` at `skill` (None: the graph's start skill).
    pub fn reset(&mut self, env: usize, skill: Option<usize>) -> Result<()> {
        self.check_env(env)?;
        let skill = match skill {
            Some(s) => {
                self.graph.skills.check_skill(s)?;
                s
            }
            None => self.graph.skills.start_skill(),
        };
        self.envs[env] = self.tracker(skill)?;
        Ok(())
    }

    /// Moves `env` to `skill` without resetting its signals (a controller that moved on).
    pub fn set_skill(&mut self, env: usize, skill: usize) -> Result<()> {
        self.check_env(env)?;
        self.graph.skills.check_skill(skill)?;
        let t = &mut self.envs[env];
        t.skill = skill;
        t.entered = None;
        t.streak = (None, 0);
        t.pending = None;
        Ok(())
    }

    pub fn skill(&self, env: usize) -> Result<usize> {
        self.check_env(env)?;
        Ok(self.envs[env].skill)
    }

    /// Consumes `frames_per_env` raw frames for every environment (row-major
    /// `num_envs x frames_per_env x FRAME_DIM`) and judges each environment.
    pub fn step(&mut self, frames: &[f64], frames_per_env: usize) -> Result<Vec<Judgement>> {
        let n = self.envs.len();
        if frames_per_env == 0 {
            return Err(Error::invalid("frames_per_env", 0, "must be >= 1"));
        }
        let rows = check_frames("frames", frames)?;
        if rows != n * frames_per_env {
            return Err(Error::shape(
                "frames",
                format!("{n} environments x {frames_per_env} frames x {FRAME_DIM} values"),
                format!("{rows} frames"),
            ));
        }
        let per_env = frames_per_env * FRAME_DIM;
        (0..n)
            .map(|e| self.step_env(e, &frames[e * per_env..(e + 1) * per_env]))
            .collect()
    }

    fn step_env(&mut self, env: usize, frames: &[f64]) -> Result<Judgement> {
        let cfg = self.config;
        let w = cfg.weights;
        let mut terms = RewardTerms::default();
        let (mut success, mut failure, mut changepoint) = (false, false, false);
        let mut cp_max: f64 = 0.0;
        let mut force_excess = 0.0;
        let n_frames = frames.len() / FRAME_DIM;
        let mut terminated = self.envs[env].done;
        for frame in frames.chunks_exact(FRAME_DIM) {
            let d = descriptor(frame);
            let force = (frame[0] * frame[0] + frame[1] * frame[1] + frame[2] * frame[2]).sqrt();
            force_excess += (force - cfg.force_limit).max(0.0);
            let mut scaled = [0.0; DESCRIPTOR_DIM];
            for j in 0..DESCRIPTOR_DIM {
                scaled[j] = d[j] / self.scale[j];
            }
            let t = &mut self.envs[env];
            let step = t.bocpd.update(&scaled)?;
            cp_max = cp_max.max(step.changepoint_probability);
            t.window.push(d);
            if let Some(c) = step.changepoint {
                changepoint = true;
                // Keep only the frames of the new segment (c .. now).
                let keep = t.bocpd.time().saturating_sub(c);
                t.window.keep_last(keep);
                t.streak = (None, 0);
            }
            if terminated || t.pending.is_some() || !t.window.is_full() {
                continue;
            }
            let x = t.window.features().expect("window is full");
            let verdict = self.graph.detector.classify(&x)?;
            let t = &mut self.envs[env];
            t.belief = self.graph.detector.posterior(&x);
            t.last = (verdict.mode, verdict.confidence, verdict.novel);
            // An unsure verdict counts like a novel one: neither success nor a known failure.
            let sure = verdict.confidence >= cfg.min_confidence;
            let key = Some(verdict.mode.filter(|_| sure));
            t.streak = if t.streak.0 == key {
                (key, t.streak.1 + 1)
            } else {
                (key, 1)
            };
            if t.streak.1 != cfg.confirm || t.entered == key {
                continue;
            }
            t.entered = key;
            let skill = t.skill;
            match key.flatten() {
                Some(m) => match self.success_of(skill, m) {
                    Some(at) if cfg.verify => {
                        // Judging waits for the exploration; the frames still feed the detector.
                        self.envs[env].pending = Some(at);
                    }
                    Some(at) => {
                        success = true;
                        terminated |= self.succeed(env, at, &mut terms)?;
                    }
                    None => {
                        failure = true;
                        terms.failure += w.failure;
                    }
                },
                None => terms.novel += w.novel,
            }
        }
        terms.force = w.force * force_excess / n_frames.max(1) as f64;
        terms.time = w.time;
        Ok(self.judgement(
            env,
            terms,
            terminated,
            success,
            failure,
            (cp_max, changepoint),
        ))
    }

    /// The skill whose success mode `mode` is, seen from `skill`: that skill itself, or with
    /// `skip_ahead` the nearest one further along the graph (a recovery may skip ahead, e.g.
    /// the peg drops straight into the hole). Not ahead into a mode that shows no progress:
    /// how `skill` itself fails, or the success of a skill at or before it. The grasp ends as
    /// it starts, the hand empty beside the cylinder on the table: a recovery that lets go of
    /// the cylinder would otherwise have "skipped ahead" to the release. Nor to a skill whose
    /// success is a failure mode of a skill between (PPO learned to knock the off-centre
    /// cylinder over and retreat: the retreat's success, and the lift's failure).
    fn success_of(&self, skill: usize, mode: usize) -> Option<usize> {
        let n = self.graph.skills.num_skills();
        let no_progress = self.graph.failure_modes[skill].contains(&mode)
            || (0..n).any(|s| {
                self.graph.success_mode[s] == Some(mode) && self.reach[s][skill].is_some()
            });
        // Nor ahead to a skill whose success is how a skill on the way there fails: the
        // grasp's retreat ends with the hand empty, as a lift that drops the cylinder does.
        let failed_on_the_way = |target: usize| {
            (0..n).any(|t| {
                t != target
                    && self.reach[skill][t].is_some()
                    && self.reach[t][target].is_some()
                    && self.graph.failure_modes[t].contains(&mode)
            })
        };
        (0..n)
            .filter(|&s| self.graph.success_mode[s] == Some(mode))
            .filter(|&s| {
                s == skill || (self.config.skip_ahead && !no_progress && !failed_on_the_way(s))
            })
            .filter_map(|s| self.reach[skill][s].map(|d| (d, s)))
            .min()
            .map(|(_, s)| s)
    }

    /// Pays the success of skill `at` for `env` and moves it on; returns whether the episode
    /// terminates.
    fn succeed(&mut self, env: usize, at: usize, terms: &mut RewardTerms) -> Result<bool> {
        let cfg = self.config;
        let w = cfg.weights;
        let skill = self.envs[env].skill;
        let mut terminated = false;
        terms.success += w.success;
        if let (Some(b), Some(a)) = (self.distance[skill], self.distance[at])
            && a < b
        {
            terms.progress += w.progress * (b - a) as f64;
        }
        if at == self.graph.goal_skill {
            terms.goal += w.goal;
            terminated |= cfg.termination == Termination::Goal;
        }
        terminated |= cfg.termination == Termination::SkillSuccess;
        let mut now = at;
        if cfg.advance && !terminated {
            // Move on to the most probable next skill after the one reached.
            let next = self
                .graph
                .next_skills(at)?
                .into_iter()
                .max_by(|a, b| a.1.total_cmp(&b.1).then(b.0.cmp(&a.0)));
            if let Some((next, _)) = next {
                if let (Some(b), Some(a)) = (self.distance[at], self.distance[next])
                    && a < b
                {
                    terms.progress += w.progress * (b - a) as f64;
                }
                now = next;
            }
        }
        let t = &mut self.envs[env];
        if now != skill {
            t.skill = now;
            t.entered = None;
            t.streak = (None, 0);
        }
        Ok(terminated)
    }

    /// The skill whose success `env` awaits confirmation of ([`Self::confirm`]), if any.
    pub fn pending_skill(&self, env: usize) -> Result<Option<usize>> {
        self.check_env(env)?;
        Ok(self.envs[env].pending)
    }

    /// Judges the exploration `frames` (row-major `n x FRAME_DIM`, at least one window) that
    /// `env` ran after a judgement with `verify` set: the success is paid when the exploration
    /// shows the success mode of `shown`, otherwise the exploration's mode (or novelty) is
    /// entered instead. `shown` is the pending skill itself (None), or a skill the graph leads
    /// to from it when the environment ran the skills up to it before exploring: a success is
    /// real when the next skill can build on it (000 §III-E's transitions), and the next
    /// skill's failure modes are what a state that only looked like success leads to. On
    /// success the environment is at `shown` afterwards.
    pub fn confirm(
        &mut self,
        env: usize,
        frames: &[f64],
        shown: Option<usize>,
    ) -> Result<Judgement> {
        self.check_env(env)?;
        let Some(at) = self.envs[env].pending else {
            return Err(Error::invalid(
                "env",
                env,
                "has no success awaiting confirmation: call confirm only after a judgement \
                 with verify set",
            ));
        };
        let shown = shown.unwrap_or(at);
        if shown != at && !self.graph.skills.leads_to(at, shown)? {
            return Err(Error::invalid(
                "shown",
                shown,
                format!("must be the pending skill {at} or a skill the graph leads to from it"),
            ));
        }
        let rows = check_frames("frames", frames)?;
        let window = self.config.window;
        if rows < window {
            return Err(Error::shape(
                "frames",
                format!("an exploration of at least {window} frames (one window)"),
                format!("{rows} frames"),
            ));
        }
        let x = features::exploration_features(frames, window)?;
        let detector = match self.config.probe_detector {
            ProbeDetector::Window => &self.graph.detector,
            ProbeDetector::Exploration => &self.graph.exploration_detector,
        };
        // Among `shown`'s own modes, as the graph judges a skill's end (`judge_on`): a mode
        // that pools several skills' ends (unscrewing's insert and twists) spreads over
        // their forces, and on the world contact alone the last twist's end read as the
        // landing's success (another skill's mode) at the papers' sizes: every probe refused.
        let own = self.graph.own_modes(shown)?;
        let verdict = detector.classify_among_on_resolving(
            &x,
            &own,
            &features::WORLD_CONTACT_FEATURES,
            self.config.min_confidence,
        )?;
        // Held to where `shown`'s own explorations ended in its success mode: a pooled
        // mode also spans other skills' ends.
        let verdict = self.graph.held_to_success_envelope(
            shown,
            &x,
            &features::WORLD_CONTACT_FEATURES,
            verdict,
        )?;
        let w = self.config.weights;
        let mut terms = RewardTerms::default();
        let (mut success, mut failure, mut terminated) = (false, false, false);
        {
            let t = &mut self.envs[env];
            t.pending = None;
            t.belief = self.graph.detector.posterior(&x);
            t.last = (verdict.mode, verdict.confidence, verdict.novel);
            // The window restarts after the exploration; the success mode stays "entered", so
            // a rejected success is asked about again only after another mode.
            t.window.clear();
            t.streak = (None, 0);
        }
        let shows = verdict
            .mode
            .filter(|_| verdict.confidence >= self.config.min_confidence);
        match shows {
            Some(m) if self.graph.success_mode[shown] == Some(m) => {
                success = true;
                terminated = self.succeed(env, at, &mut terms)?;
                self.envs[env].skill = shown;
            }
            Some(_) => {
                failure = true;
                terms.failure += w.failure;
            }
            None => terms.novel += w.novel,
        }
        terms.time = w.time;
        Ok(self.judgement(env, terms, terminated, success, failure, (0.0, false)))
    }

    fn judgement(
        &mut self,
        env: usize,
        mut terms: RewardTerms,
        terminated: bool,
        success: bool,
        failure: bool,
        (changepoint_probability, changepoint): (f64, bool),
    ) -> Judgement {
        let t = &mut self.envs[env];
        if t.done {
            terms = RewardTerms::default();
        }
        t.done |= terminated;
        Judgement {
            terms,
            terminated: t.done,
            changepoint_probability,
            changepoint,
            mode: t.last.0,
            confidence: t.last.1,
            novel: t.last.2,
            success,
            failure,
            verify: t.pending.is_some(),
            skill: t.skill,
            distance_to_goal: self.distance[t.skill],
            belief: t.belief.clone(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::features::{ELECTRODES_PER_FINGER, FINGERS, FT_DIM, window_features};
    use super::*;
    use crate::graph::{
        Exploration, Mode, ModeKind, ModeOptions, ModeSet, Segment, SkillGraph, SkillGraphOptions,
        discover_modes,
    };
    use crate::rng::SplitMix64;

    /// A contact state: the world's (wrench and height) and the fingertips' levels, which
    /// differ where the hand holds the object another way (by its edge) under the same load.
    #[derive(Clone, Copy)]
    struct Contact {
        world: f64,
        fingers: f64,
    }

    impl Contact {
        fn both(level: f64) -> Self {
            Contact {
                world: level,
                fingers: level,
            }
        }
    }

    /// A raw frame of a contact state (levels 0: free, 1: light contact, 2: pressed hard).
    fn frame_of(c: Contact, rng: &mut SplitMix64) -> Vec<f64> {
        let mut f = vec![0.0; FRAME_DIM];
        f[2] = -4.0 * c.world + 0.1 * (rng.next_f64() - 0.5);
        for k in 0..FINGERS * ELECTRODES_PER_FINGER {
            f[FT_DIM + k] = 20.0 * c.fingers + (rng.next_f64() - 0.5);
        }
        f[FRAME_DIM - 1] = 0.1 - 0.01 * c.world;
        f
    }

    /// Two skills (reach -> contact, press -> pressed); pressing perturbed stays in light
    /// contact (skill 1's failure mode is skill 0's success mode, as a slip would be).
    fn graph() -> ManipulationGraph {
        graph_with(0.0)
    }

    /// [`graph`] with the contact level a perturbed reach ends in.
    fn graph_with(reach_failure: f64) -> ManipulationGraph {
        chain(&[1.0, 2.0], &[(1, 1.0), (0, reach_failure)])
    }

    /// A chain of skills, skill `i`'s demonstrated segments ending 0.1 m lower than skill
    /// `i - 1`'s and its nominal explorations at contact level `nominal[i]`; `perturbed` lists
    /// (skill, level) of failed explorations.
    fn chain(nominal: &[f64], perturbed: &[(usize, f64)]) -> ManipulationGraph {
        let nominal: Vec<Contact> = nominal.iter().map(|&l| Contact::both(l)).collect();
        let perturbed: Vec<(usize, Contact)> = perturbed
            .iter()
            .map(|&(i, l)| (i, Contact::both(l)))
            .collect();
        chain_of(&nominal, &perturbed)
    }

    /// [`chain`] with the world's and the fingertips' levels given apart.
    fn chain_of(nominal: &[Contact], perturbed: &[(usize, Contact)]) -> ManipulationGraph {
        let mut segs = Vec::new();
        for demo in 0..6 {
            for i in 0..nominal.len() {
                segs.push(Segment {
                    demo,
                    start: i * 10,
                    end: i * 10 + 10,
                    final_pose: [
                        0.0,
                        0.0,
                        0.1 * (1.0 - i as f64) + 0.001 * demo as f64,
                        0.0,
                        0.0,
                        0.0,
                    ],
                    target_pose: None,
                    target_force: None,
                    target_grip: None,
                });
            }
        }
        let skills = SkillGraph::build(
            &segs,
            &SkillGraphOptions {
                n_skills: Some(nominal.len()),
                ..SkillGraphOptions::default()
            },
        )
        .unwrap();
        let id: Vec<usize> = (0..nominal.len())
            .map(|i| skills.assignments[i].unwrap())
            .collect();
        let mut rng = SplitMix64::new(1);
        let mut feats = Vec::new();
        let mut ex = Vec::new();
        let runs = nominal
            .iter()
            .enumerate()
            .map(|(i, l)| (id[i], *l, true))
            .chain(perturbed.iter().map(|&(i, l)| (id[i], l, false)));
        for (skill, contact, nominal) in runs {
            for _ in 0..8 {
                let frames: Vec<f64> = (0..40).flat_map(|_| frame_of(contact, &mut rng)).collect();
                let f = window_features(&frames, 20, 20).unwrap();
                for row in f.chunks(FEATURE_DIM) {
                    feats.extend_from_slice(row);
                    ex.push(Exploration { skill, nominal });
                }
            }
        }
        let n_skills = nominal.len();
        let modes =
            discover_modes(&feats, FEATURE_DIM, &ex, n_skills, &ModeOptions::default()).unwrap();
        ManipulationGraph::new(skills, modes, &feats, FEATURE_DIM).unwrap()
    }

    fn batch(levels: &[f64], frames: usize, rng: &mut SplitMix64) -> Vec<f64> {
        levels
            .iter()
            .flat_map(|&l| frames_of(Contact::both(l), frames, rng))
            .collect()
    }

    fn frames_of(c: Contact, frames: usize, rng: &mut SplitMix64) -> Vec<f64> {
        (0..frames).flat_map(|_| frame_of(c, rng)).collect()
    }

    #[test]
    fn pays_success_advances_and_terminates_at_the_goal() {
        let g = graph();
        let start = g.skills.start_skill();
        let goal = g.goal_skill;
        assert_ne!(start, goal);
        let mut o = Oracle::new(g, OracleConfig::default(), 2).unwrap();
        let mut rng = SplitMix64::new(7);
        // env 0 reaches contact then presses; env 1 stays in light contact.
        let mut total = [0.0, 0.0];
        let mut skill0 = Vec::new();
        for step in 0..30 {
            let l0 = if step < 10 { 1.0 } else { 2.0 };
            let j = o.step(&batch(&[l0, 1.0], 5, &mut rng), 5).unwrap();
            total[0] += j[0].reward();
            total[1] += j[1].reward();
            skill0.push(j[0].skill);
            if j[0].terminated {
                assert!(j[0].terms.goal > 0.0 && j[0].success);
                break;
            }
            assert!(!j[1].terminated);
        }
        assert_eq!(skill0[0], start);
        assert!(skill0.contains(&goal));
        assert!(o.envs[0].done, "env 0 should have reached the goal");
        assert!(total[0] > total[1]);
        // env 1 advanced to the press skill, where light contact is a failure.
        assert_eq!(o.skill(1).unwrap(), goal);
    }

    #[test]
    fn recovery_terminates_on_the_skill_success() {
        let g = graph();
        let goal = g.goal_skill;
        let config = OracleConfig {
            termination: Termination::SkillSuccess,
            ..OracleConfig::default()
        };
        let mut o = Oracle::new(g, config, 1).unwrap();
        o.reset(0, Some(goal)).unwrap();
        let mut rng = SplitMix64::new(9);
        let mut saw_failure = false;
        for _ in 0..10 {
            let j = o.step(&batch(&[1.0], 5, &mut rng), 5).unwrap().remove(0);
            saw_failure |= j.failure;
            assert!(!j.terminated);
        }
        assert!(
            saw_failure,
            "light contact is the press skill's failure mode"
        );
        let mut end = None;
        for k in 0..20 {
            let j = o.step(&batch(&[2.0], 5, &mut rng), 5).unwrap().remove(0);
            if j.terminated {
                end = Some(k);
                assert!(j.success && j.terms.success > 0.0);
                break;
            }
        }
        assert!(end.is_some());
    }

    /// A recovery oracle over `g` that may skip ahead, at `skill`.
    fn skipping_oracle(g: ManipulationGraph, skill: usize) -> Oracle {
        let config = OracleConfig {
            termination: Termination::SkillSuccess,
            skip_ahead: true,
            ..OracleConfig::default()
        };
        oracle_at(g, config, skill)
    }

    /// One environment of an oracle over `g`, reset at `skill`.
    fn oracle_at(g: ManipulationGraph, config: OracleConfig, skill: usize) -> Oracle {
        let mut o = Oracle::new(g, config, 1).unwrap();
        o.reset(0, Some(skill)).unwrap();
        o
    }

    #[test]
    fn skipping_ahead_never_lands_in_a_failure_of_the_skill_itself() {
        // A perturbed reach presses hard: that state is the press's success and the reach's
        // failure. Seen from the reach, even a recovery that may skip ahead must fail there.
        let g = graph_with(2.0);
        let reach = g.skills.start_skill();
        let pressed = g.success_mode[g.goal_skill].unwrap();
        assert!(g.failure_modes[reach].contains(&pressed));
        let mut o = skipping_oracle(g, reach);
        let mut rng = SplitMix64::new(3);
        let mut saw_failure = false;
        for _ in 0..10 {
            let j = o.step(&batch(&[2.0], 5, &mut rng), 5).unwrap().remove(0);
            assert!(!j.terminated && !j.success && j.terms.success == 0.0);
            saw_failure |= j.failure;
        }
        assert!(saw_failure);
    }

    #[test]
    fn skipping_ahead_never_lands_where_a_skill_on_the_way_fails() {
        // Four skills; a perturbed third one ends where the fourth one succeeds (the grasp's
        // lift that drops the cylinder, the retreat that leaves it). From the second skill,
        // that state must not read as having skipped ahead to the fourth's success.
        let g = chain(&[1.0, 2.0, 3.0, 0.0], &[(2, 0.0)]);
        let order = chain_order(&g, 4);
        let dropped = g.success_mode[order[3]].unwrap();
        assert!(g.failure_modes[order[2]].contains(&dropped));
        assert!(
            order[..3]
                .iter()
                .all(|&s| g.success_mode[s] != Some(dropped))
        );
        let mut o = skipping_oracle(g, order[1]);
        let mut rng = SplitMix64::new(7);
        never_succeeds_at(&mut o, 0.0, &mut rng);
        // Its own success still counts.
        assert!(succeeds_at(&mut o, 2.0, &mut rng));
    }

    #[test]
    fn skipping_ahead_never_lands_in_the_success_of_an_earlier_skill() {
        // Free, pressed, free again (the grasp's reach, pinch, release): from the press, the
        // hand let go reads as the release's success, but it is where the task began.
        let g = chain(&[0.0, 2.0, 0.0], &[(1, 1.0)]);
        let order = chain_order(&g, 3);
        let free = g.success_mode[order[0]].unwrap();
        assert_eq!(g.success_mode[order[2]], Some(free));
        let mut o = skipping_oracle(g, order[1]);
        let mut rng = SplitMix64::new(5);
        never_succeeds_at(&mut o, 0.0, &mut rng);
        // Pressing again is the press's own success.
        assert!(succeeds_at(&mut o, 2.0, &mut rng));
    }

    /// The first `n` skills of a chain built by `chain`, in order from the start.
    fn chain_order(g: &ManipulationGraph, n: usize) -> Vec<usize> {
        let mut order = vec![g.skills.start_skill()];
        while order.len() < n {
            let last = *order.last().unwrap();
            order.push(g.skills.next_skills(last).unwrap()[0].0);
        }
        order
    }

    /// Ten steps at `level`: no success, no termination, nothing paid.
    fn never_succeeds_at(o: &mut Oracle, level: f64, rng: &mut SplitMix64) {
        for _ in 0..10 {
            let j = o.step(&batch(&[level], 5, rng), 5).unwrap().remove(0);
            assert!(!j.terminated && !j.success && j.terms.success == 0.0);
        }
    }

    /// Up to twenty steps at `level`: whether the episode ends, and ends in success.
    fn succeeds_at(o: &mut Oracle, level: f64, rng: &mut SplitMix64) -> bool {
        for _ in 0..20 {
            let j = o.step(&batch(&[level], 5, rng), 5).unwrap().remove(0);
            if j.terminated {
                assert!(j.success);
                return true;
            }
        }
        false
    }

    #[test]
    fn bad_input_is_a_typed_error() {
        let g = graph();
        let mut o = Oracle::new(g.clone(), OracleConfig::default(), 2).unwrap();
        assert!(matches!(
            o.step(&[0.0; FRAME_DIM], 1),
            Err(Error::Shape { .. })
        ));
        let mut f = vec![0.0; 2 * FRAME_DIM];
        f[3] = f64::NAN;
        assert!(matches!(o.step(&f, 1), Err(Error::NonFinite { .. })));
        assert!(matches!(
            o.reset(5, None),
            Err(Error::InvalidParameter { .. })
        ));
        assert!(o.reset(0, Some(99)).is_err());
        let bad = OracleConfig {
            confirm: 0,
            ..OracleConfig::default()
        };
        assert!(Oracle::new(g, bad, 1).is_err());
    }

    /// A recovery oracle over [`graph`] that confirms successes (`verify`), at the skill
    /// `at` picks.
    fn verifying_oracle(at: impl Fn(&ManipulationGraph) -> usize) -> Oracle {
        let g = graph();
        let skill = at(&g);
        let config = OracleConfig {
            termination: Termination::SkillSuccess,
            verify: true,
            ..OracleConfig::default()
        };
        oracle_at(g, config, skill)
    }

    /// Steps frames of contact `level` until the oracle asks for a confirmation (at most 20
    /// calls); nothing may be paid or ended before.
    fn step_until_verify(o: &mut Oracle, level: f64, rng: &mut SplitMix64) -> bool {
        for _ in 0..20 {
            let j = o.step(&batch(&[level], 5, rng), 5).unwrap().remove(0);
            assert!(!j.terminated && j.terms.success == 0.0);
            if j.verify {
                return true;
            }
        }
        false
    }

    #[test]
    fn verify_pays_a_success_only_when_the_exploration_shows_it() {
        let mut o = verifying_oracle(|g| g.goal_skill);
        let mut rng = SplitMix64::new(11);
        assert!(matches!(
            o.confirm(0, &batch(&[2.0], 40, &mut rng), None),
            Err(Error::InvalidParameter { .. })
        ));
        // Steps in the success state until the oracle asks for an exploration.
        let until_verify = |o: &mut Oracle, rng: &mut SplitMix64| step_until_verify(o, 2.0, rng);
        assert!(until_verify(&mut o, &mut rng));
        assert!(o.pending_skill(0).unwrap().is_some());
        assert!(matches!(
            o.confirm(0, &batch(&[2.0], 5, &mut rng), None),
            Err(Error::Shape { .. })
        ));
        // The exploration shows light contact: a failure, not the success.
        let j = o.confirm(0, &batch(&[1.0], 40, &mut rng), None).unwrap();
        assert!(!j.success && j.failure && !j.terminated && !j.verify);
        assert!(j.terms.failure < 0.0 && j.terms.success == 0.0);
        // The same success verdict is not asked about again until another mode came between.
        assert!(!until_verify(&mut o, &mut rng));
        for _ in 0..10 {
            o.step(&batch(&[1.0], 5, &mut rng), 5).unwrap();
        }
        assert!(until_verify(&mut o, &mut rng));
        let j = o.confirm(0, &batch(&[2.0], 40, &mut rng), None).unwrap();
        assert!(j.success && j.terminated && j.terms.success > 0.0);
    }

    #[test]
    fn the_probe_is_judged_by_the_detector_the_config_names() {
        for (detector, confirmed) in [
            (ProbeDetector::Window, true),
            (ProbeDetector::Exploration, false),
        ] {
            let mut g = graph();
            // An exploration detector with the two modes' means the other way round: it reads
            // the success's pressing as the light contact of the other mode.
            let models = &mut g.exploration_detector.models;
            let first = models[0].mean.clone();
            models[0].mean = std::mem::replace(&mut models[1].mean, first);
            let skill = g.goal_skill;
            let config = OracleConfig {
                termination: Termination::SkillSuccess,
                verify: true,
                probe_detector: detector,
                ..OracleConfig::default()
            };
            let mut o = oracle_at(g, config, skill);
            let mut rng = SplitMix64::new(11);
            assert!(step_until_verify(&mut o, 2.0, &mut rng));
            let j = o.confirm(0, &batch(&[2.0], 40, &mut rng), None).unwrap();
            assert_eq!(j.success, confirmed, "{detector:?}");
        }
    }

    #[test]
    fn a_success_is_confirmed_by_the_next_skill_building_on_it() {
        let mut o = verifying_oracle(|g| g.skills.start_skill());
        let (start, goal) = (o.graph().skills.start_skill(), o.graph().goal_skill);
        let mut rng = SplitMix64::new(13);
        assert!(step_until_verify(&mut o, 1.0, &mut rng));
        assert_eq!(o.pending_skill(0).unwrap(), Some(start));
        // Only the pending skill or one the graph leads to from it can be shown.
        assert!(matches!(
            o.confirm(0, &batch(&[2.0], 40, &mut rng), Some(99)),
            Err(Error::InvalidParameter { .. })
        ));
        // The next skill (press) ran and its exploration shows its success: confirmed, and the
        // environment is at the press skill now.
        let j = o
            .confirm(0, &batch(&[2.0], 40, &mut rng), Some(goal))
            .unwrap();
        assert!(j.success && j.terminated && j.skill == goal);
    }

    #[test]
    fn the_fingertips_decide_a_probe_the_world_contact_cannot() {
        // The press's failure loads the world as its success does, the fingertips lighter
        // (the grasp's lift holding the cylinder by its edge on two fingers).
        let pressed = Contact::both(2.0);
        let by_the_edge = Contact {
            world: 2.0,
            fingers: 0.5,
        };
        let g = chain_of(&[Contact::both(1.0), pressed], &[(1, by_the_edge)]);
        let press = g.goal_skill;
        let success = g.success_mode[press].unwrap();
        let mut rng = SplitMix64::new(17);
        // As `confirm` reads an exploration.
        let probe = |c: Contact, rng: &mut SplitMix64| {
            super::features::exploration_features(&frames_of(c, 40, rng), 20).unwrap()
        };
        // The tie is there: on the world contact alone, no mode holds MIN_CONFIDENCE.
        let on_world = g
            .detector
            .classify_on(&probe(pressed, &mut rng), &features::WORLD_CONTACT_FEATURES)
            .unwrap();
        assert!(on_world.confidence < MIN_CONFIDENCE, "{on_world:?}");
        let edge = g
            .detector
            .classify(&probe(by_the_edge, &mut rng))
            .unwrap()
            .mode
            .unwrap();
        assert!(g.failure_modes[press].contains(&edge) && edge != success);

        let config = OracleConfig {
            termination: Termination::SkillSuccess,
            verify: true,
            ..OracleConfig::default()
        };
        for (probed, confirmed) in [(by_the_edge, false), (pressed, true)] {
            let mut o = oracle_at(g.clone(), config, press);
            assert!(step_until_verify(&mut o, 2.0, &mut rng));
            let j = o
                .confirm(0, &frames_of(probed, 40, &mut rng), None)
                .unwrap();
            assert_eq!(j.success, confirmed);
            assert_eq!(j.terminated, confirmed);
            assert_eq!(j.failure, !confirmed, "the edge hold is a known failure");
        }
    }

    #[test]
    fn a_pooled_success_mode_is_held_to_where_each_skill_ended_in_it() {
        // Two skills end in one mode (pressing, Fz -2 N), skill 0 at 50 mm, skill 1 at
        // 52 mm, each within 0.1 mm; the free hand's height spreads over 20 mm, and the
        // pooled variance with it (unscrewing's insert and twists in one mode, the blade on
        // the block beside the head 2 mm lower than any twist ended).
        let skills = graph().skills;
        let mut features = Vec::new();
        let (mut labels, mut of_skill) = (Vec::new(), Vec::new());
        for i in 0..20 {
            let t = i as f64 / 19.0;
            features.extend_from_slice(&[0.05 * (t - 0.5), 0.05 + 0.02 * t]);
            labels.push(0);
            of_skill.push(i % 2);
        }
        for (skill, height) in [(0, 0.050), (1, 0.052)] {
            for i in 0..10 {
                let d = 1e-5 * (i as f64 - 4.5);
                features.extend_from_slice(&[-2.0 + 10.0 * d, height + d]);
                labels.push(1);
                of_skill.push(skill);
            }
        }
        let mode = |id, kind, support| Mode {
            id,
            kind,
            skills: vec![0, 1],
            support,
        };
        let modes = ModeSet {
            modes: vec![
                mode(0, ModeKind::Failure, 20),
                mode(1, ModeKind::Success, 20),
            ],
            labels,
            skills: of_skill,
            success_mode: vec![Some(1), Some(1)],
            failure_modes: vec![vec![0], vec![0]],
            eigenvalues: vec![0.0, 0.5],
        };
        let g = ManipulationGraph::new(skills, modes, &features, 2).unwrap();
        let both = [0, 1];
        // Skill 1's end, read after skill 0: the pooled mode takes it (its envelope, three
        // pooled sd, is far wider than the 2 mm between the skills), skill 0's own does not.
        let at_52 = [-2.0, 0.052];
        let verdict = g
            .exploration_detector
            .classify_among(&at_52, &[0, 1])
            .unwrap();
        assert_eq!(verdict.mode, Some(1), "{verdict:?}");
        assert!(!g.within_success_envelope(0, &at_52, &both).unwrap());
        assert!(g.within_success_envelope(1, &at_52, &both).unwrap());
        assert!(
            g.within_success_envelope(0, &[-2.0, 0.0501], &both)
                .unwrap()
        );
        // The graph's judge of an exploration after a recovery holds it there too; one
        // online window (no exploration) is not held to it.
        let judged = g.judge_on(0, &at_52, &both).unwrap();
        assert!(!judged.success && !judged.failure, "{judged:?}");
        assert!(judged.verdict.novel && judged.verdict.mode.is_none());
        assert!(g.judge_window_on(0, &at_52, &both).unwrap().success);
        assert!(g.judge_on(1, &at_52, &both).unwrap().success);
        assert!(g.judge_on(0, &[-2.0, 0.0501], &both).unwrap().success);
        // On the force alone both skills' ends agree.
        assert!(g.within_success_envelope(0, &at_52, &[0]).unwrap());
        assert!(g.judge_on(0, &at_52, &[0]).unwrap().success);
        assert!(matches!(
            g.within_success_envelope(0, &at_52, &[2]),
            Err(Error::InvalidParameter { .. })
        ));
        assert!(matches!(
            g.within_success_envelope(2, &at_52, &both),
            Err(Error::InvalidParameter { .. })
        ));
        assert!(matches!(
            g.within_success_envelope(0, &[-2.0], &both),
            Err(Error::Shape { .. })
        ));
    }

    #[test]
    fn a_probe_outside_the_shown_skills_own_success_is_novel_not_confirmed() {
        let config = OracleConfig {
            termination: Termination::SkillSuccess,
            verify: true,
            ..OracleConfig::default()
        };
        let height = FEATURE_DIM - 1;
        for (shift, confirmed) in [(0.0, true), (3.0, false)] {
            let mut g = graph();
            let press = g.goal_skill;
            // The press's own explorations ended `shift` envelope widths higher than this
            // probe presses; the pooled detector still reads the probe as the press's success.
            let envelope = g.success_envelopes[press].as_mut().unwrap();
            envelope.mean[height] += shift * envelope.limit[height];
            let mut o = oracle_at(g, config, press);
            let mut rng = SplitMix64::new(19);
            assert!(step_until_verify(&mut o, 2.0, &mut rng));
            let j = o.confirm(0, &batch(&[2.0], 40, &mut rng), None).unwrap();
            assert_eq!((j.success, j.terminated), (confirmed, confirmed));
            assert!(!j.failure, "no known failure either");
            assert_eq!(j.novel, !confirmed);
            assert_eq!(j.terms.novel < 0.0, !confirmed);
        }
    }
}
