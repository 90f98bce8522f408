//! The skill graph (000 §III-C, METHODS §3): segments of several demonstrations clustered by
//! their final poses, oversegmentations removed, clusters as nodes with mean goal poses, and
//! transitions between skills demonstrated consecutively.

use serde::{Deserialize, Serialize};

use crate::cluster::{SpectralOptions, spectral_clustering};
use crate::error::{Error, Result, check_finite};
use crate::rng::SplitMix64;

/// Position (3, metres) and Euler angles (3, radians).
pub type Pose = [f64; 6];

/// One segment of one demonstration, as BOCPD found it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Segment {
    pub demo: usize,
    /// Frames `[start, end)`.
    pub start: usize,
    pub end: usize,
    /// The end-effector pose at the segment's last frame.
    pub final_pose: Pose,
    /// Controller targets: pose and wrist force/torque shortly after the segment's end event
    /// (100 ms in the papers), when known.
    pub target_pose: Option<Pose>,
    pub target_force: Option<[f64; 6]>,
    /// Gripper (finger) targets at the same time, when known.
    #[serde(default)]
    pub target_grip: Option<Vec<f64>>,
}

/// Cuts demonstrations at their changepoints. `pose` and `force` are row-major `T x 6`;
/// targets are read `target_delay` frames after each segment's last frame (clamped to the end).
pub fn segments_from_changepoints(
    demo: usize,
    changepoints: &[usize],
    pose: &[f64],
    force: Option<&[f64]>,
    target_delay: usize,
) -> Result<Vec<Segment>> {
    if pose.is_empty() {
        return Err(Error::Empty {
            name: format!("pose of demonstration {demo}"),
            what: "the demonstration (no frames)".into(),
        });
    }
    if !pose.len().is_multiple_of(6) {
        return Err(Error::shape(
            "pose",
            "rows of 6 values",
            format!("{} values", pose.len()),
        ));
    }
    check_finite("pose", pose, 6, 0)?;
    let frames = pose.len() / 6;
    if let Some(f) = force {
        if f.len() != pose.len() {
            return Err(Error::shape(
                "force",
                format!("{frames} rows of 6 values, like pose"),
                format!("{} values", f.len()),
            ));
        }
        check_finite("force", f, 6, 0)?;
    }
    let mut bounds = vec![0];
    for &c in changepoints {
        if c == 0 || c >= frames || c <= *bounds.last().expect("non-empty") {
            return Err(Error::invalid(
                "changepoints",
                c,
                format!("must be increasing frame indices in 1..{frames}"),
            ));
        }
        bounds.push(c);
    }
    bounds.push(frames);
    let row = |data: &[f64], t: usize| -> [f64; 6] {
        let mut r = [0.0; 6];
        r.copy_from_slice(&data[t * 6..t * 6 + 6]);
        r
    };
    Ok(bounds
        .windows(2)
        .map(|w| {
            let last = w[1] - 1;
            let target = (last + target_delay).min(frames - 1);
            Segment {
                demo,
                start: w[0],
                end: w[1],
                final_pose: row(pose, last),
                target_pose: Some(row(pose, target)),
                target_force: force.map(|f| row(f, target)),
                target_grip: None,
            }
        })
        .collect())
}

/// Options of [`SkillGraph::build`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SkillGraphOptions {
    /// Metres that one radian of orientation counts as when poses are compared. Angles enter
    /// as `angle_weight * (cos a, sin a)`, so a pose at +pi and one at -pi are neighbours.
    pub angle_weight: f64,
    /// A fixed number of skills; None lets the eigengap choose.
    pub n_skills: Option<usize>,
    pub max_skills: usize,
    pub seed: u64,
}

impl Default for SkillGraphOptions {
    fn default() -> Self {
        Self {
            angle_weight: 0.05,
            n_skills: None,
            max_skills: 12,
            seed: 0,
        }
    }
}

/// A skill: a cluster of segment ends.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SkillNode {
    pub id: usize,
    /// Mean final position and circular-mean Euler angles of its segments.
    pub goal_pose: Pose,
    /// Mean controller targets, where the segments had them.
    pub target_pose: Option<Pose>,
    pub target_force: Option<[f64; 6]>,
    /// Mean gripper targets, where the segments had them (all of one length).
    #[serde(default)]
    pub target_grip: Option<Vec<f64>>,
    /// Mean length of its segments, in frames: how long a replay of the skill takes.
    #[serde(default)]
    pub duration: f64,
    /// Segments kept for this skill (after oversegmentation removal).
    pub support: usize,
}

/// A transition between skills demonstrated one after the other.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SkillEdge {
    pub from: usize,
    pub to: usize,
    pub count: usize,
    /// `count` over all departures from `from` (the demonstrations that ended there included).
    pub probability: f64,
}

/// The skill graph of a task.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SkillGraph {
    pub nodes: Vec<SkillNode>,
    pub edges: Vec<SkillEdge>,
    /// Per node, the probability that a demonstration starts there.
    pub start_probability: Vec<f64>,
    /// Per node, the probability that a demonstration ends there (its departures to "done").
    pub end_probability: Vec<f64>,
    /// Per input segment, its skill, or None when removed as an oversegmentation.
    pub assignments: Vec<Option<usize>>,
    /// The clustering's Laplacian eigenvalues, ascending.
    pub eigenvalues: Vec<f64>,
}

/// Metres that one metre of gripper target counts as when segments are compared: the grasp's
/// reach, close and pinch end at one pose and differ only in the fingers' commands.
pub const GRIP_WEIGHT: f64 = 5.0;

/// The most skills a replay plan runs ([`SkillGraph::replay_path`]).
pub const REPLAY_MAX_SKILLS: usize = 16;

fn features(seg: &Segment, angle_weight: f64, grip_len: usize) -> Vec<f64> {
    let p = seg.final_pose;
    let mut f = vec![0.0; 9 + grip_len];
    if let Some(g) = &seg.target_grip {
        for (o, v) in f[9..].iter_mut().zip(g) {
            *o = GRIP_WEIGHT * v;
        }
    }
    f[..3].copy_from_slice(&p[..3]);
    for a in 0..3 {
        f[3 + 2 * a] = angle_weight * p[3 + a].cos();
        f[4 + 2 * a] = angle_weight * p[3 + a].sin();
    }
    f
}

fn mean_pose(poses: &[Pose]) -> Pose {
    let n = poses.len() as f64;
    let mut out = [0.0; 6];
    for i in 0..3 {
        out[i] = poses.iter().map(|p| p[i]).sum::<f64>() / n;
    }
    for i in 3..6 {
        let (s, c) = poses
            .iter()
            .fold((0.0, 0.0), |(s, c), p| (s + p[i].sin(), c + p[i].cos()));
        out[i] = s.atan2(c);
    }
    out
}

/// The mean gripper target of segments that all have one of the same length.
fn mean_grip(members: &[&Segment]) -> Option<Vec<f64>> {
    let grips: Vec<&Vec<f64>> = members
        .iter()
        .filter_map(|s| s.target_grip.as_ref())
        .collect();
    let first = grips.first()?;
    if grips.len() != members.len() || grips.iter().any(|g| g.len() != first.len()) {
        return None;
    }
    Some(
        (0..first.len())
            .map(|j| grips.iter().map(|g| g[j]).sum::<f64>() / grips.len() as f64)
            .collect(),
    )
}

impl SkillGraph {
    /// Clusters the segments' final poses into skills and links consecutive skills.
    ///
    /// Oversegmentation (000 §IV-B): within one demonstration, the first segment assigned to a
    /// skill is kept and later segments assigned to the same skill are rejected.
    pub fn build(segments: &[Segment], options: &SkillGraphOptions) -> Result<Self> {
        if segments.is_empty() {
            return Err(Error::Empty {
                name: "segments".into(),
                what: "the segment set".into(),
            });
        }
        if !(options.angle_weight.is_finite() && options.angle_weight >= 0.0) {
            return Err(Error::invalid(
                "angle_weight",
                options.angle_weight,
                "must be finite and >= 0",
            ));
        }
        for (i, s) in segments.iter().enumerate() {
            check_finite(&format!("segments[{i}].final_pose"), &s.final_pose, 6, 0)?;
        }
        // Gripper targets join the clustering when every segment has them, all of one length.
        let grip_len = match segments[0].target_grip.as_ref().map(Vec::len) {
            Some(n)
                if segments
                    .iter()
                    .all(|s| s.target_grip.as_ref().map(Vec::len) == Some(n)) =>
            {
                n
            }
            _ => 0,
        };
        let points: Vec<f64> = segments
            .iter()
            .flat_map(|s| features(s, options.angle_weight, grip_len))
            .collect();
        let max = options.max_skills.min(segments.len()).max(1);
        let clustering = spectral_clustering(
            &points,
            9 + grip_len,
            &SpectralOptions {
                n_clusters: options.n_skills,
                min_clusters: 1.max(max.min(2)),
                max_clusters: max,
                seed: options.seed,
                ..SpectralOptions::default()
            },
        )?;
        let k = clustering.n_clusters;

        // Oversegmentation removal, demonstration by demonstration in segment order.
        let mut order: Vec<usize> = (0..segments.len()).collect();
        order.sort_by_key(|&i| (segments[i].demo, segments[i].start));
        let mut assignments = vec![None; segments.len()];
        let mut sequences: Vec<Vec<usize>> = Vec::new();
        let mut last_demo = None;
        let mut seen = vec![false; k];
        for &i in &order {
            if last_demo != Some(segments[i].demo) {
                last_demo = Some(segments[i].demo);
                seen = vec![false; k];
                sequences.push(Vec::new());
            }
            let label = clustering.labels[i];
            if !seen[label] {
                seen[label] = true;
                assignments[i] = Some(label);
                sequences.last_mut().expect("pushed above").push(label);
            }
        }

        let mut nodes = Vec::with_capacity(k);
        for id in 0..k {
            let members: Vec<&Segment> = segments
                .iter()
                .zip(&assignments)
                .filter(|(_, a)| **a == Some(id))
                .map(|(s, _)| s)
                .collect();
            let poses: Vec<Pose> = members.iter().map(|s| s.final_pose).collect();
            let targets: Vec<Pose> = members.iter().filter_map(|s| s.target_pose).collect();
            let forces: Vec<[f64; 6]> = members.iter().filter_map(|s| s.target_force).collect();
            let mean6 = |v: &[[f64; 6]]| -> [f64; 6] {
                let mut out = [0.0; 6];
                for r in v {
                    for (o, x) in out.iter_mut().zip(r) {
                        *o += x / v.len() as f64;
                    }
                }
                out
            };
            nodes.push(SkillNode {
                id,
                goal_pose: mean_pose(&poses),
                target_pose: (!targets.is_empty()).then(|| mean_pose(&targets)),
                target_force: (!forces.is_empty()).then(|| mean6(&forces)),
                target_grip: mean_grip(&members),
                duration: members
                    .iter()
                    .map(|s| (s.end - s.start) as f64)
                    .sum::<f64>()
                    / members.len().max(1) as f64,
                support: members.len(),
            });
        }

        let mut counts = vec![vec![0usize; k]; k];
        let mut starts = vec![0usize; k];
        let mut ends = vec![0usize; k];
        for seq in &sequences {
            if let (Some(&first), Some(&last)) = (seq.first(), seq.last()) {
                starts[first] += 1;
                ends[last] += 1;
            }
            for w in seq.windows(2) {
                counts[w[0]][w[1]] += 1;
            }
        }
        let mut edges = Vec::new();
        let mut end_probability = vec![0.0; k];
        for from in 0..k {
            let departures: usize = counts[from].iter().sum::<usize>() + ends[from];
            if departures == 0 {
                continue;
            }
            end_probability[from] = ends[from] as f64 / departures as f64;
            for (to, &count) in counts[from].iter().enumerate() {
                if count > 0 {
                    edges.push(SkillEdge {
                        from,
                        to,
                        count,
                        probability: count as f64 / departures as f64,
                    });
                }
            }
        }
        let n_seq = sequences.len() as f64;
        Ok(Self {
            nodes,
            edges,
            start_probability: starts.iter().map(|&c| c as f64 / n_seq).collect(),
            end_probability,
            assignments,
            eigenvalues: clustering.eigenvalues,
        })
    }

    pub fn num_skills(&self) -> usize {
        self.nodes.len()
    }

    /// Skills reachable from `skill` in one transition, with their probabilities.
    pub fn next_skills(&self, skill: usize) -> Result<Vec<(usize, f64)>> {
        self.check_skill(skill)?;
        Ok(self
            .edges
            .iter()
            .filter(|e| e.from == skill)
            .map(|e| (e.to, e.probability))
            .collect())
    }

    /// Whether a path of one or more edges leads from `from` to `to`.
    pub fn leads_to(&self, from: usize, to: usize) -> Result<bool> {
        self.check_skill(from)?;
        self.check_skill(to)?;
        let mut seen = vec![false; self.nodes.len()];
        let mut frontier = vec![from];
        while let Some(at) = frontier.pop() {
            for e in self.edges.iter().filter(|e| e.from == at) {
                if e.to == to {
                    return Ok(true);
                }
                if !seen[e.to] {
                    seen[e.to] = true;
                    frontier.push(e.to);
                }
            }
        }
        Ok(false)
    }

    pub(crate) fn check_skill(&self, skill: usize) -> Result<()> {
        if skill >= self.nodes.len() {
            return Err(Error::invalid(
                "skill",
                skill,
                format!(
                    "unknown skill: the graph has skills 0..{}",
                    self.nodes.len()
                ),
            ));
        }
        Ok(())
    }

    /// The most probable start skill.
    pub fn start_skill(&self) -> usize {
        (0..self.nodes.len())
            .max_by(|&a, &b| {
                self.start_probability[a]
                    .total_cmp(&self.start_probability[b])
                    .then(b.cmp(&a))
            })
            .unwrap_or(0)
    }

    /// The path a replay of the graph runs, the most probable one taken greedily: from the
    /// likeliest start skill, each time the likeliest next skill (ties to the lower index),
    /// until ending is likelier than going on, a skill would repeat, or `max_len` skills.
    /// Its last skill is the task's goal ([`super::ManipulationGraph::goal_skill`]).
    pub fn replay_path(&self, max_len: usize) -> Vec<usize> {
        if self.nodes.is_empty() || max_len == 0 {
            return Vec::new();
        }
        let mut path = vec![self.start_skill()];
        while path.len() < max_len {
            let at = *path.last().expect("non-empty");
            let best = self.edges.iter().filter(|e| e.from == at).max_by(|a, b| {
                a.probability
                    .total_cmp(&b.probability)
                    .then(b.to.cmp(&a.to))
            });
            match best {
                Some(e) if e.probability > self.end_probability[at] && !path.contains(&e.to) => {
                    path.push(e.to)
                }
                _ => break,
            }
        }
        path
    }

    /// A traversal sampled by edge probabilities from a sampled start, ending where a
    /// demonstration would end, or after `max_len` skills.
    pub fn sample_traversal(&self, seed: u64, max_len: usize) -> Vec<usize> {
        let mut rng = SplitMix64::new(seed);
        let pick = |weights: &[(Option<usize>, f64)], rng: &mut SplitMix64| {
            let total: f64 = weights.iter().map(|w| w.1).sum();
            let mut r = rng.next_f64() * total;
            for (item, w) in weights {
                if r < *w {
                    return *item;
                }
                r -= w;
            }
            weights.last().and_then(|w| w.0)
        };
        let starts: Vec<(Option<usize>, f64)> = self
            .start_probability
            .iter()
            .enumerate()
            .map(|(i, p)| (Some(i), *p))
            .collect();
        let mut path = Vec::new();
        let mut current = pick(&starts, &mut rng);
        while let Some(s) = current {
            path.push(s);
            if path.len() >= max_len {
                break;
            }
            let mut options: Vec<(Option<usize>, f64)> = self
                .edges
                .iter()
                .filter(|e| e.from == s)
                .map(|e| (Some(e.to), e.probability))
                .collect();
            options.push((None, self.end_probability[s]));
            current = pick(&options, &mut rng);
        }
        path
    }

    /// The probability of one traversal (start, transitions and the end).
    pub fn traversal_probability(&self, path: &[usize]) -> f64 {
        let Some(&first) = path.first() else {
            return 0.0;
        };
        if path.iter().any(|&s| s >= self.nodes.len()) {
            return 0.0;
        }
        let mut p = self.start_probability[first];
        for w in path.windows(2) {
            p *= self
                .edges
                .iter()
                .find(|e| e.from == w[0] && e.to == w[1])
                .map_or(0.0, |e| e.probability);
        }
        p * self.end_probability[*path.last().expect("non-empty")]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn seg(demo: usize, start: usize, pose: Pose) -> Segment {
        Segment {
            demo,
            start,
            end: start + 10,
            final_pose: pose,
            target_pose: Some(pose),
            target_force: Some([0.0, 0.0, 1.0, 0.0, 0.0, 0.0]),
            target_grip: None,
        }
    }

    fn jitter(p: Pose, seed: f64) -> Pose {
        let mut rng = SplitMix64::new((seed * 1e6) as u64);
        let mut q = p;
        for v in &mut q {
            *v += 0.004 * (rng.next_f64() - 0.5);
        }
        q
    }

    #[test]
    fn a_chain_of_three_with_oversegmentation() {
        let goals = [
            [0.0, 0.0, 0.2, 0.0, 0.0, 0.0],
            [0.3, 0.0, 0.2, 0.0, 0.0, 0.0],
            [0.3, 0.3, 0.1, 0.0, 0.0, 0.0],
        ];
        let mut segments = Vec::new();
        for demo in 0..10 {
            let j = 1.0 + demo as f64 * 0.1;
            segments.push(seg(demo, 0, jitter(goals[0], j)));
            segments.push(seg(demo, 10, jitter(goals[1], j)));
            if demo % 3 == 0 {
                // An oversegmentation: a second segment ending near skill 2's goal.
                segments.push(seg(demo, 15, jitter(goals[1], j + 0.05)));
            }
            segments.push(seg(demo, 20, jitter(goals[2], j)));
        }
        let g = SkillGraph::build(&segments, &SkillGraphOptions::default()).unwrap();
        assert_eq!(g.num_skills(), 3);
        assert_eq!(g.assignments.iter().filter(|a| a.is_none()).count(), 4);
        assert_eq!(g.edges.len(), 2);
        for e in &g.edges {
            assert_eq!(e.probability, 1.0);
        }
        let path = g.sample_traversal(1, 10);
        assert_eq!(path.len(), 3);
        assert_eq!(g.traversal_probability(&path), 1.0);
        // Along the chain, not back, not to itself; an unknown skill is an error.
        let (a, b, c) = (path[0], path[1], path[2]);
        assert!(g.leads_to(a, b).unwrap() && g.leads_to(a, c).unwrap());
        assert!(!g.leads_to(c, a).unwrap() && !g.leads_to(a, a).unwrap());
        assert!(g.leads_to(a, 7).is_err());
    }

    #[test]
    fn the_replay_runs_the_likeliest_branch_and_its_end_is_the_goal() {
        // Every demonstration reaches and leaves `b`; four then end at `c`, six run on through
        // `d` to `e`. Both `c` and `e` end every demonstration reaching them (end probability
        // 1: a tie, which the lower index, `c`'s, once broke); the replay takes the likelier
        // branch, so the goal is `e`, the skill the plan reaches.
        let at = |x: f64, y: f64| [x, y, 0.2, 0.0, 0.0, 0.0];
        let (a, b, c, d, e) = (
            at(0.0, 0.0),
            at(0.3, 0.0),
            at(0.3, 0.3),
            at(0.0, 0.3),
            at(-0.3, 0.3),
        );
        let mut segments = Vec::new();
        for demo in 0..10 {
            let j = 1.0 + demo as f64 * 0.1;
            let branch: &[Pose] = if demo < 4 { &[c] } else { &[d, e] };
            for (i, p) in [a, b].iter().chain(branch).enumerate() {
                segments.push(seg(demo, 10 * i, jitter(*p, j + i as f64)));
            }
        }
        let g = SkillGraph::build(&segments, &SkillGraphOptions::default()).unwrap();
        assert_eq!(g.num_skills(), 5);
        let skill_at = |p: Pose| {
            (0..5)
                .min_by(|&i, &k| {
                    let dist = |s: usize| {
                        (g.nodes[s].goal_pose[0] - p[0]).hypot(g.nodes[s].goal_pose[1] - p[1])
                    };
                    dist(i).total_cmp(&dist(k))
                })
                .unwrap()
        };
        let path = g.replay_path(REPLAY_MAX_SKILLS);
        assert_eq!(
            path,
            vec![skill_at(a), skill_at(b), skill_at(d), skill_at(e)]
        );
        assert!(skill_at(c) < skill_at(e));
        assert_eq!(g.end_probability[skill_at(c)], 1.0);
        assert_eq!(g.end_probability[skill_at(e)], 1.0);
        assert_eq!(crate::graph::ManipulationGraph::goal_of(&g), skill_at(e));
        assert_eq!(g.replay_path(2), path[..2].to_vec());
        assert!(g.replay_path(0).is_empty());
    }

    #[test]
    fn angles_that_wrap_do_not_split_a_skill() {
        let mut segments = Vec::new();
        let mut rng = SplitMix64::new(4);
        let mut noise = |scale: f64| scale * (rng.next_f64() - 0.5);
        for demo in 0..8 {
            // Yaw just below +pi or just above -pi: one orientation.
            let yaw = if demo % 2 == 0 { 3.13 } else { -3.13 } + noise(0.01);
            let p = [
                noise(0.01),
                noise(0.01),
                0.2 + noise(0.01),
                noise(0.02),
                noise(0.02),
                yaw,
            ];
            segments.push(seg(demo, 0, p));
            let q = [
                0.4 + noise(0.01),
                noise(0.01),
                0.2,
                noise(0.02),
                noise(0.02),
                noise(0.02),
            ];
            segments.push(seg(demo, 10, q));
        }
        let g = SkillGraph::build(&segments, &SkillGraphOptions::default()).unwrap();
        assert_eq!(g.num_skills(), 2);
        assert!(g.nodes[0].goal_pose[5].abs() > 3.1);
    }

    #[test]
    fn bad_segments() {
        assert!(matches!(
            SkillGraph::build(&[], &SkillGraphOptions::default()),
            Err(Error::Empty { .. })
        ));
        let mut s = seg(0, 0, [0.0; 6]);
        s.final_pose[2] = f64::NAN;
        assert!(matches!(
            SkillGraph::build(&[s], &SkillGraphOptions::default()),
            Err(Error::NonFinite { .. })
        ));
        assert!(matches!(
            segments_from_changepoints(0, &[5, 3], &[0.0; 60], None, 10),
            Err(Error::InvalidParameter { .. })
        ));
        let segs = segments_from_changepoints(0, &[4], &[0.0; 60], None, 10).unwrap();
        assert_eq!((segs[0].start, segs[0].end, segs[1].end), (0, 4, 10));
    }
}
