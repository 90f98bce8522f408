//! Adams & MacKay's run-length recursion (001 §3.3 eq. 1) over any conjugate model, in log space.
//!
//! Convention: after `x_1..x_t`, the run length `r_t` counts the earlier observations of the
//! run that `x_t` belongs to, so `r_1 = 0` and `P(r_t = 0 | x_1..t)` is the probability that
//! `x_t` starts a new segment. Runs are stored oldest first, each with the frame it started at,
//! so `r = t - start` and the run that started at a given frame is found by binary search.

use crate::cpu::clear_upper_vector_state;
use crate::error::{Error, Result, check_finite, check_rows};
use crate::special::log_sum_exp;

use super::model::{ConjugateModel, FrameLanes, LANES, Lanes};

/// Values this large overflow the squared deviations of any model: they are rejected rather
/// than silently turning the posterior into NaN.
const MAX_ABS_VALUE: f64 = 1e100;

/// At most this many frames of a series are absorbed at a time (see `Bocpd::absorb`).
const CHUNK: usize = 8;

/// How changepoints are decided from the run-length posterior. A run is *confirmed* once it is
/// at least `lag` frames old; frame s is declared a changepoint at the first step t >= s + lag at
/// which the run that started at s wins by the rule, provided s lies after the last declared
/// changepoint (by at least `min_separation`). The online detector thus decides `lag` frames
/// late or later: weak changes can take a few more frames to win.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum DecisionRule {
    /// The run holds at least this share of the posterior (the most probable such run wins).
    Threshold(f64),
    /// The run is the MAP run.
    MapRunLength,
}

/// Options of a detector; `Default` gives the documented defaults.
#[derive(Debug, Clone, PartialEq)]
pub struct BocpdOptions {
    /// Constant hazard `H = 1/theta_h`; the papers use `theta_h = 250` (001 §4.1).
    pub hazard: f64,
    /// Keep every run length (the full posterior). Otherwise prune.
    pub exact: bool,
    /// Drop run lengths whose posterior mass falls below this after a step; the remaining
    /// mass is renormalised. Per step, at most `prune_below` times the number of dropped runs is
    /// discarded; the running total is reported as `discarded_mass`. A dropped run cannot come
    /// back, so a frame the exact posterior rates at only ~1e-4 may read 0 when pruned.
    pub prune_below: f64,
    /// Keep at most this many of the most probable run lengths.
    pub max_run_lengths: Option<usize>,
    pub rule: DecisionRule,
    /// Frames a run must have before it can be declared. Pruning also spares runs younger
    /// than `lag`: in many dimensions the first frames of a new segment are improbable under the
    /// broad prior predictive too (at d = 50 a run can start at 1e-22 and dominate three frames
    /// later), so a run is kept at least until the frame it started at has been judged.
    pub lag: usize,
    /// Changepoints closer than this to the previous one are not declared.
    pub min_separation: usize,
}

impl Default for BocpdOptions {
    fn default() -> Self {
        Self {
            hazard: 1.0 / 250.0,
            exact: false,
            prune_below: 1e-8,
            max_run_lengths: None,
            rule: DecisionRule::Threshold(0.5),
            lag: 5,
            min_separation: 1,
        }
    }
}

impl BocpdOptions {
    /// Whether the posterior stays short: pruned by mass, with no cap beyond two blocks. The
    /// model may then store runs one by one (`ConjugateModel::expect_few_runs`).
    pub fn keeps_few_runs(&self) -> bool {
        !self.exact
            && self.prune_below > 0.0
            && self.max_run_lengths.is_none_or(|cap| cap <= 2 * LANES)
    }

    pub fn validate(&self) -> Result<()> {
        if !(self.hazard > 0.0 && self.hazard < 1.0) {
            return Err(Error::invalid(
                "hazard",
                self.hazard,
                "must lie in the open interval (0, 1)",
            ));
        }
        if !(self.prune_below >= 0.0 && self.prune_below < 1.0) {
            return Err(Error::invalid(
                "prune_below",
                self.prune_below,
                "must lie in [0, 1)",
            ));
        }
        if self.max_run_lengths == Some(0) {
            return Err(Error::invalid("max_run_lengths", 0, "must be >= 1 or None"));
        }
        if let DecisionRule::Threshold(p) = self.rule
            && !(p > 0.0 && p <= 1.0)
        {
            return Err(Error::invalid("threshold", p, "must lie in (0, 1]"));
        }
        if self.min_separation == 0 {
            return Err(Error::invalid("min_separation", 0, "must be >= 1"));
        }
        Ok(())
    }
}

/// What one online step reports.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Step {
    /// The frame judged at this step, `t - lag` (None during the first `lag` frames).
    pub frame: Option<usize>,
    /// `P(r_t = lag | x_1..t)`: the probability that `frame` started a segment.
    pub changepoint_probability: f64,
    /// The most probable run length now.
    pub map_run_length: usize,
    /// A changepoint this step declared (a frame index), if any.
    pub changepoint: Option<usize>,
}

/// The result of segmenting a whole series.
#[derive(Debug, Clone, PartialEq)]
pub struct Segmentation {
    /// Frames that start a segment, ascending; frame 0 is never listed.
    pub changepoints: Vec<usize>,
    /// Per frame s, the largest posterior mass the run that started at s reached once confirmed
    /// (`max_{t >= s+lag} P(r_t = t - s | x_1..t)`); for the last `lag` frames, the final
    /// posterior's mass at that run. Frame 0 has probability 1 by convention.
    pub changepoint_probability: Vec<f64>,
    /// Per frame, the MAP run length.
    pub map_run_length: Vec<usize>,
    /// Posterior mass discarded by pruning over the whole series.
    pub discarded_mass: f64,
    /// Mean number of run lengths kept per step.
    pub mean_run_lengths: f64,
}

#[derive(Debug, Clone, Copy)]
struct Run {
    start: usize,
    slot: usize,
    log_mass: f64,
    /// The log of the largest mass since the run was confirmed (-inf before): kept in logs so
    /// that a step needs no exponential per run.
    log_peak: f64,
}

/// Bayesian online changepoint detector over a conjugate model.
#[derive(Debug, Clone)]
pub struct Bocpd<M> {
    model: M,
    options: BocpdOptions,
    log_hazard: f64,
    log_continue: f64,
    /// `ln(prune_below)` and the decision threshold's log (None for the MAP rule), taken once.
    log_prune_below: f64,
    log_threshold: Option<f64>,
    /// Blocks of `LANES` runs; slot `s` is lane `s % LANES` of block `s / LANES`.
    arena: Vec<Lanes>,
    /// Per slot, the frame its run starts at (None: free).
    slot_start: Vec<Option<usize>>,
    /// Per frame of the chunk in progress, per slot: `log p(x | run)`.
    log_predictive: Vec<f64>,
    /// Per block, per frame of the chunk in progress: which lanes take part.
    frame_lanes: Vec<FrameLanes>,
    /// Runs per block, so that empty blocks are skipped.
    block_runs: Vec<usize>,
    /// Per block, its free lanes as bits (lane l: bit l). The lowest free slot is taken first,
    /// which keeps the runs packed into few blocks.
    free_lanes: Vec<u8>,
    runs: Vec<Run>,
    t: usize,
    last_changepoint: usize,
    discarded_mass: f64,
    scratch_masses: Vec<f64>,
    keep_flags: Vec<bool>,
    /// `(start, peak)` of runs dropped by pruning, collected only while `run` reports them.
    retired: Vec<(usize, f64)>,
    record_retired: bool,
}

impl<M: ConjugateModel + Clone> Bocpd<M> {
    pub fn new(mut model: M, options: BocpdOptions) -> Result<Self> {
        options.validate()?;
        model.expect_few_runs(options.keeps_few_runs());
        Ok(Self {
            model,
            log_hazard: options.hazard.ln(),
            log_continue: (-options.hazard).ln_1p(),
            log_prune_below: options.prune_below.ln(),
            log_threshold: match options.rule {
                DecisionRule::Threshold(p) => Some(p.ln()),
                DecisionRule::MapRunLength => None,
            },
            options,
            arena: Vec::new(),
            slot_start: Vec::new(),
            log_predictive: Vec::new(),
            frame_lanes: Vec::new(),
            block_runs: Vec::new(),
            free_lanes: Vec::new(),
            runs: Vec::new(),
            t: 0,
            last_changepoint: 0,
            discarded_mass: 0.0,
            scratch_masses: Vec::new(),
            keep_flags: Vec::new(),
            retired: Vec::new(),
            record_retired: false,
        })
    }

    pub fn model(&self) -> &M {
        &self.model
    }
    pub fn options(&self) -> &BocpdOptions {
        &self.options
    }
    pub fn dim(&self) -> usize {
        self.model.dim()
    }
    /// Frames seen since the last reset.
    pub fn time(&self) -> usize {
        self.t
    }
    /// Number of run lengths currently kept.
    pub fn num_run_lengths(&self) -> usize {
        self.runs.len()
    }
    /// Posterior mass discarded by pruning since the last reset.
    pub fn discarded_mass(&self) -> f64 {
        self.discarded_mass
    }

    /// The current run-length posterior as `(run length, probability)`, shortest run first.
    pub fn run_length_distribution(&self) -> Vec<(usize, f64)> {
        let now = self.t.saturating_sub(1);
        self.runs
            .iter()
            .rev()
            .map(|r| (now - r.start, r.log_mass.exp()))
            .collect()
    }

    /// Forgets every observation; options and model stay.
    pub fn reset(&mut self) {
        self.runs.clear();
        self.free_lanes.clear();
        self.arena.clear();
        self.slot_start.clear();
        self.block_runs.clear();
        self.t = 0;
        self.last_changepoint = 0;
        self.discarded_mass = 0.0;
        self.retired.clear();
    }

    /// Takes the lowest free slot, adding a block when none is free. The slot still holds a
    /// stale run: the block pass of the frame it starts at restarts it from the prior (`fresh`).
    fn allocate_slot(&mut self) -> usize {
        let block = match self.free_lanes.iter().position(|&free| free != 0) {
            Some(block) => block,
            None => self.add_block(),
        };
        let lane = self.free_lanes[block].trailing_zeros() as usize;
        self.free_lanes[block] &= !(1 << lane);
        self.block_runs[block] += 1;
        block * LANES + lane
    }

    /// A block of free slots after the others; returns its index.
    fn add_block(&mut self) -> usize {
        const _: () = assert!(LANES == u8::BITS as usize, "one bit per lane");
        let first = self.slot_start.len();
        self.arena
            .resize(self.arena.len() + self.model.block_len(), Lanes::ZERO);
        self.slot_start.resize(first + LANES, None);
        self.block_runs.push(0);
        self.free_lanes.push(u8::MAX);
        // Idle lanes still take part in block updates: give them finite prior statistics.
        for lane in 0..LANES {
            self.write_prior_to(first + lane);
        }
        self.block_runs.len() - 1
    }

    fn write_prior_to(&mut self, slot: usize) {
        let len = self.model.block_len();
        let block = slot / LANES;
        self.model.write_prior(
            &mut self.arena[block * len..(block + 1) * len],
            slot % LANES,
        );
    }

    fn free_slot(&mut self, slot: usize) {
        self.slot_start[slot] = None;
        self.block_runs[slot / LANES] -= 1;
        self.free_lanes[slot / LANES] |= 1 << (slot % LANES);
    }

    fn check_frame(&self, x: &[f64], row: usize) -> Result<()> {
        let d = self.model.dim();
        if x.len() != d {
            return Err(Error::shape(
                format!("X[{row}]"),
                format!("a frame of {d} values"),
                format!("{} values", x.len()),
            ));
        }
        check_finite("X", x, d, row)?;
        if let Some(j) = x.iter().position(|v| v.abs() > MAX_ABS_VALUE) {
            return Err(Error::invalid(
                format!("X[{row}, {j}]"),
                x[j],
                format!("|value| must be below {MAX_ABS_VALUE:e}; rescale the signal"),
            ));
        }
        Ok(())
    }

    /// Absorbs one frame and returns this step's readout.
    pub fn update(&mut self, x: &[f64]) -> Result<Step> {
        self.check_frame(x, self.t)?;
        clear_upper_vector_state();
        let mut step = None;
        self.absorb(x, |det| step = Some(det.readout()));
        Ok(step.expect("one frame absorbed"))
    }

    /// Absorbs the frames `xs` (row-major, a chunk of a series), calling `after_frame` once
    /// each frame's posterior is in place.
    ///
    /// Every block passes all the chunk's frames at once (the model keeps the block in cache
    /// meanwhile), so each frame's run-start hypothesis gets its slot up front, and the
    /// recursion then walks the frames with the predictives already computed. A run that a
    /// frame prunes has been computed for the rest of the chunk in vain, which changes nothing:
    /// lanes are independent, and every run's arithmetic is the same as frame by frame.
    fn absorb(&mut self, xs: &[f64], mut after_frame: impl FnMut(&mut Self)) {
        let d = self.model.dim();
        let frames = xs.len() / d;
        debug_assert!((1..=CHUNK).contains(&frames));
        let t0 = self.t;
        let mut births = [0; CHUNK];
        for (f, birth) in births[..frames].iter_mut().enumerate() {
            *birth = self.allocate_slot();
            self.slot_start[*birth] = Some(t0 + f);
        }
        let births = &births[..frames];
        let slots = self.slot_start.len();
        self.log_predictive.resize(frames * slots, 0.0);
        let len = self.model.block_len();
        let mut out = [[0.0; LANES]; CHUNK];
        for (b, &n_runs) in self.block_runs.iter().enumerate() {
            if n_runs == 0 {
                continue;
            }
            let lanes = &self.slot_start[b * LANES..(b + 1) * LANES];
            self.frame_lanes.clear();
            self.frame_lanes.extend((0..frames).map(|f| {
                let t = t0 + f;
                let mut counts = [None; LANES];
                for (c, start) in counts.iter_mut().zip(lanes) {
                    *c = start.and_then(|s| t.checked_sub(s));
                }
                let fresh = (births[f] / LANES == b).then_some(births[f] % LANES);
                FrameLanes { counts, fresh }
            }));
            let block = &mut self.arena[b * len..(b + 1) * len];
            self.model
                .predict_and_absorb(block, &self.frame_lanes, xs, &mut out[..frames]);
            for (f, o) in out[..frames].iter().enumerate() {
                self.log_predictive[f * slots + b * LANES..f * slots + (b + 1) * LANES]
                    .copy_from_slice(o);
            }
        }
        let predictives = std::mem::take(&mut self.log_predictive);
        for (f, &birth) in births.iter().enumerate() {
            self.advance(birth, &predictives[f * slots..(f + 1) * slots]);
            after_frame(self);
        }
        self.log_predictive = predictives;
    }

    /// Absorbs a whole row-major series, chunk by chunk (see [`Self::chunk_frames`]),
    /// calling `after_frame` after every frame.
    fn absorb_series(&mut self, data: &[f64], mut after_frame: impl FnMut(&mut Self)) {
        let d = self.model.dim();
        let mut rest = data;
        while !rest.is_empty() {
            let (chunk, tail) = rest.split_at(self.chunk_frames().min(rest.len() / d) * d);
            rest = tail;
            self.absorb(chunk, &mut after_frame);
        }
    }

    /// Frames to absorb in one go, at most what the model asks for (see
    /// `ConjugateModel::frames_per_call`). Each of a chunk's run-start hypotheses takes a lane from
    /// the start, so while few blocks are in use the chunk is as long as their free lanes
    /// (at least one frame): a short posterior does not pay for a block it does not need.
    /// With many blocks in use, a whole chunk: one more block is then a small share.
    fn chunk_frames(&self) -> usize {
        let most = self.model.frames_per_call().clamp(1, CHUNK);
        if most == 1 {
            return 1;
        }
        let active = self.block_runs.iter().filter(|&&n| n > 0).count();
        if active >= 4 {
            return most;
        }
        (active * LANES - self.runs.len()).clamp(1, most)
    }

    /// One frame of the recursion, given every slot's log predictive of it; `birth` holds the
    /// hypothesis that the frame starts a run.
    fn advance(&mut self, birth: usize, log_predictive: &[f64]) {
        let t = self.t;
        if t == 0 {
            self.runs.push(Run {
                start: 0,
                slot: birth,
                log_mass: 0.0,
                log_peak: f64::NEG_INFINITY,
            });
            self.t = 1;
            return;
        }
        // Growth: every run continues. Changepoint: x starts a new run, from the whole previous
        // mass (normalised to 1) times the hazard.
        for run in &mut self.runs {
            run.log_mass += self.log_continue + log_predictive[run.slot];
        }
        let new_log_mass = self.log_hazard + log_predictive[birth];
        let log_z = log_sum_exp(
            self.runs
                .iter()
                .map(|r| r.log_mass)
                .chain(std::iter::once(new_log_mass)),
        );
        for run in &mut self.runs {
            run.log_mass -= log_z;
        }
        let mut new_log_mass = new_log_mass - log_z;
        let keep_new = self.options.exact || self.prune(&mut new_log_mass);
        if keep_new {
            self.runs.push(Run {
                start: t,
                slot: birth,
                log_mass: new_log_mass,
                log_peak: f64::NEG_INFINITY,
            });
        } else {
            self.free_slot(birth);
        }
        self.t += 1;
    }

    /// Drops improbable runs (and, with a cap, all but the most probable), renormalises, and
    /// says whether the new run survives. The most probable hypothesis always survives.
    fn prune(&mut self, new_log_mass: &mut f64) -> bool {
        let best = self
            .runs
            .iter()
            .map(|r| r.log_mass)
            .fold(*new_log_mass, f64::max);
        let mut cap_floor = f64::NEG_INFINITY;
        if let Some(cap) = self.options.max_run_lengths
            && self.runs.len() + 1 > cap
        {
            let masses = &mut self.scratch_masses;
            masses.clear();
            masses.extend(self.runs.iter().map(|r| r.log_mass));
            masses.push(*new_log_mass);
            cap_floor = if masses.len() == cap + 1 {
                // One over the cap (every step once the cap is reached): the cap-th largest is
                // the second smallest, found in one pass.
                let (mut lowest, mut second) = (f64::INFINITY, f64::INFINITY);
                for &m in masses.iter() {
                    if m.total_cmp(&lowest).is_lt() {
                        second = lowest;
                        lowest = m;
                    } else if m.total_cmp(&second).is_lt() {
                        second = m;
                    }
                }
                second
            } else {
                let (_, kth, _) = masses.select_nth_unstable_by(cap - 1, |a, b| b.total_cmp(a));
                *kth
            };
        }
        let mass_floor = if self.options.prune_below > 0.0 {
            self.log_prune_below.min(best)
        } else {
            f64::NEG_INFINITY
        };
        let floor = mass_floor.max(cap_floor);
        let now = self.t;
        let grace = self.options.lag.max(1);
        let floor_at = |start: usize| {
            if now - start < grace {
                cap_floor
            } else {
                floor
            }
        };
        // Ties at the floor could keep more than `cap`: the budget counts them out, newest first.
        let mut budget = self.options.max_run_lengths.unwrap_or(usize::MAX);
        let keep_new = *new_log_mass >= floor_at(now);
        if keep_new {
            budget -= 1;
        }
        let mut dropped = if keep_new { 0.0 } else { new_log_mass.exp() };
        let mut keep = std::mem::take(&mut self.keep_flags);
        keep.clear();
        keep.resize(self.runs.len(), false);
        for (flag, run) in keep.iter_mut().zip(&self.runs).rev() {
            if run.log_mass >= floor_at(run.start) && budget > 0 {
                budget -= 1;
                *flag = true;
            } else {
                dropped += run.log_mass.exp();
                self.slot_start[run.slot] = None;
                self.block_runs[run.slot / LANES] -= 1;
                self.free_lanes[run.slot / LANES] |= 1 << (run.slot % LANES);
                if self.record_retired {
                    self.retired.push((run.start, run.log_peak.exp()));
                }
            }
        }
        let mut flags = keep.iter();
        self.runs
            .retain(|_| *flags.next().expect("one flag per run"));
        self.keep_flags = keep;
        if dropped > 0.0 {
            self.discarded_mass += dropped;
            let log_kept = (-dropped).ln_1p();
            for run in &mut self.runs {
                run.log_mass -= log_kept;
            }
            *new_log_mass -= log_kept;
        }
        keep_new
    }

    fn readout(&mut self) -> Step {
        let now = self.t - 1;
        let lag = self.options.lag;
        let last = self.last_changepoint;
        let min_sep = self.options.min_separation;
        let mut map: Option<&Run> = None;
        let mut winner: Option<(usize, f64)> = None;
        // Masses compared in logs: ln is monotone, and the threshold's log is taken once.
        let log_threshold = self.log_threshold;
        for run in self.runs.iter_mut() {
            let confirmed = now - run.start >= lag;
            if confirmed {
                run.log_peak = run.log_peak.max(run.log_mass);
            }
            if map.is_none_or(|m| run.log_mass > m.log_mass) {
                map = Some(run);
            }
            let eligible = confirmed && run.start > last && run.start - last >= min_sep;
            if let Some(log_p) = log_threshold
                && eligible
                && run.log_mass >= log_p
                && winner.is_none_or(|(_, w)| run.log_mass > w)
            {
                winner = Some((run.start, run.log_mass));
            }
        }
        let map = *map.expect("at least one run after a step");
        let map_run_length = now - map.start;
        if self.options.rule == DecisionRule::MapRunLength
            && map_run_length >= lag
            && map.start > last
            && map.start - last >= min_sep
        {
            winner = Some((map.start, map.log_mass));
        }
        let changepoint = winner.map(|(s, _)| s);
        if let Some(s) = changepoint {
            self.last_changepoint = s;
        }
        let frame = now.checked_sub(lag);
        Step {
            frame,
            changepoint_probability: frame.map_or(0.0, |s| self.mass_of_start(s)),
            map_run_length,
            changepoint,
        }
    }

    /// Posterior mass of the run that started at frame `start` (0 if it was pruned).
    fn mass_of_start(&self, start: usize) -> f64 {
        match self.runs.binary_search_by_key(&start, |r| r.start) {
            Ok(i) => self.runs[i].log_mass.exp(),
            Err(_) => 0.0,
        }
    }

    fn check_series(&self, data: &[f64]) -> Result<usize> {
        let d = self.model.dim();
        check_rows("X", "the series (no frames)", data, d, false)?;
        let rows = data.len() / d;
        // One branch-free pass (false for NaN too) finds whether anything is wrong; only then
        // are the frames checked one by one, for the error that names the place.
        let in_range = data
            .iter()
            .fold(0usize, |n, v| n + usize::from(v.abs() <= MAX_ABS_VALUE));
        if in_range != data.len() {
            for (row, x) in data.chunks_exact(d).enumerate() {
                self.check_frame(x, row)?;
            }
        }
        Ok(rows)
    }

    /// Segments a whole row-major `T x d` series from a fresh state.
    pub fn run(&mut self, data: &[f64]) -> Result<Segmentation> {
        let rows = self.check_series(data)?;
        clear_upper_vector_state();
        self.reset();
        let mut probability = vec![0.0; rows];
        let mut map_run_length = Vec::with_capacity(rows);
        let mut changepoints = Vec::new();
        let mut kept = 0usize;
        self.record_retired = true;
        self.absorb_series(data, |det| {
            kept += det.runs.len();
            let step = det.readout();
            map_run_length.push(step.map_run_length);
            changepoints.extend(step.changepoint);
            for (start, peak) in det.retired.drain(..) {
                probability[start] = peak;
            }
        });
        self.record_retired = false;
        let now = rows - 1;
        for run in &self.runs {
            probability[run.start] = if now - run.start >= self.options.lag {
                run.log_peak.exp()
            } else {
                run.log_mass.exp()
            };
        }
        probability[0] = 1.0;
        Ok(Segmentation {
            changepoints,
            changepoint_probability: probability,
            map_run_length,
            discarded_mass: self.discarded_mass,
            mean_run_lengths: kept as f64 / rows as f64,
        })
    }

    /// The exact run-length posterior of a series, row-major `T x T`:
    /// `post[(t-1) * T + r] = P(r_t = r | x_1..t)`. Always computed without pruning.
    pub fn run_length_posterior(&self, data: &[f64]) -> Result<Vec<f64>> {
        let rows = self.check_series(data)?;
        let options = BocpdOptions {
            exact: true,
            ..self.options.clone()
        };
        let mut exact = Bocpd::new(self.model.clone(), options)?;
        let mut post = vec![0.0; rows * rows];
        exact.absorb_series(data, |det| {
            let t = det.t - 1;
            let row = &mut post[t * rows..(t + 1) * rows];
            for run in &det.runs {
                row[t - run.start] = run.log_mass.exp();
            }
        });
        Ok(post)
    }
}
