//! The graph file format: versioned JSON, validated on load, written atomically.
//!
//! ```json
//! {"format": "manigraph", "schema_version": 3, "task": "grasp",
//!  "kind": "manipulation_graph", "data": { ... }}
//! ```
//! `kind` is `skill_graph`, `manipulation_graph` or `mode_detector`; `data` holds the object
//! as its Rust type serialises (field names as in the API). A file from a newer schema, of
//! another format, truncated or inconsistent (an edge to a missing skill, probabilities that
//! do not sum to one) is rejected with a message that names the file and the problem.

use std::io::Write;
use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};

use super::manipulation::ManipulationGraph;
use super::modes::ModeDetector;
use super::skill::SkillGraph;

pub const FORMAT: &str = "manigraph";
/// 2: mode models carry per-feature envelopes (`feature_limits`); manipulation graphs an
/// `exploration_detector` besides the online one. 3: manipulation graphs carry per skill
/// the envelope of its own success (`success_envelopes`).
pub const SCHEMA_VERSION: u32 = 3;

/// The oldest schema this version reads a document of `kind` from: skill graphs and mode
/// detectors are as schema 2 wrote them.
fn oldest_readable(kind: Option<&str>) -> u64 {
    match kind {
        Some("skill_graph" | "mode_detector") => 2,
        _ => SCHEMA_VERSION as u64,
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", content = "data", rename_all = "snake_case")]
pub enum Document {
    SkillGraph(SkillGraph),
    ManipulationGraph(ManipulationGraph),
    ModeDetector(ModeDetector),
}

impl Document {
    pub fn kind(&self) -> &'static str {
        match self {
            Document::SkillGraph(_) => "skill_graph",
            Document::ManipulationGraph(_) => "manipulation_graph",
            Document::ModeDetector(_) => "mode_detector",
        }
    }
}

#[derive(Serialize, Deserialize)]
struct Envelope {
    format: String,
    schema_version: u32,
    task: String,
    #[serde(flatten)]
    document: Document,
}

fn file_error(path: &Path, reason: impl Into<String>) -> Error {
    Error::File {
        path: path.display().to_string(),
        reason: reason.into(),
    }
}

/// Serialises a document as JSON text.
pub fn to_json(task: &str, document: &Document) -> Result<String> {
    validate(document).map_err(|e| Error::Config {
        name: document.kind().into(),
        reason: format!("not saved, it is inconsistent: {e}"),
    })?;
    let env = Envelope {
        format: FORMAT.into(),
        schema_version: SCHEMA_VERSION,
        task: task.into(),
        document: document.clone(),
    };
    serde_json::to_string_pretty(&env).map_err(|e| Error::Config {
        name: document.kind().into(),
        reason: format!("cannot be serialised: {e}"),
    })
}

/// Parses and validates JSON text; `origin` names it in errors.
pub fn from_json(text: &str, origin: &Path) -> Result<(String, Document)> {
    let value: serde_json::Value = serde_json::from_str(text).map_err(|e| {
        file_error(
            origin,
            format!("not a manigraph file: invalid or truncated JSON ({e})"),
        )
    })?;
    let format = value.get("format").and_then(|v| v.as_str());
    if format != Some(FORMAT) {
        return Err(file_error(
            origin,
            format!("not a manigraph file (format is {format:?}, expected \"{FORMAT}\")"),
        ));
    }
    let oldest = oldest_readable(value.get("kind").and_then(|v| v.as_str()));
    match value.get("schema_version").and_then(|v| v.as_u64()) {
        Some(v) if (oldest..=SCHEMA_VERSION as u64).contains(&v) => {}
        Some(v) if v > SCHEMA_VERSION as u64 => {
            return Err(file_error(
                origin,
                format!(
                    "written by a newer manigraph (schema {v}; this one reads {SCHEMA_VERSION}): \
                     upgrade manigraph to load it"
                ),
            ));
        }
        Some(v) => {
            return Err(file_error(
                origin,
                format!(
                    "schema {v} is older than any this manigraph reads for it ({oldest}): \
                     learn the graph again (`manigraph graph TASK`)"
                ),
            ));
        }
        None => return Err(file_error(origin, "no schema_version")),
    }
    let env: Envelope = serde_json::from_value(value)
        .map_err(|e| file_error(origin, format!("malformed content: {e}")))?;
    validate(&env.document).map_err(|e| file_error(origin, format!("inconsistent: {e}")))?;
    Ok((env.task, env.document))
}

/// Writes a document atomically: a temporary file beside `path`, flushed to disk, then renamed
/// over it, so a crash leaves the old file or the new one, never half of one.
pub fn save(path: &Path, task: &str, document: &Document) -> Result<()> {
    let text = to_json(task, document)?;
    let dir = path
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    let name = path
        .file_name()
        .ok_or_else(|| file_error(path, "is not a file path"))?
        .to_string_lossy();
    let tmp = dir.join(format!(".{name}.tmp-{}", std::process::id()));
    let write = || -> std::io::Result<()> {
        let mut f = std::fs::File::create(&tmp)?;
        f.write_all(text.as_bytes())?;
        f.write_all(b"\n")?;
        f.sync_all()?;
        std::fs::rename(&tmp, path)
    };
    write().map_err(|e| {
        let _ = std::fs::remove_file(&tmp);
        file_error(path, format!("cannot be written: {e}"))
    })
}

pub fn load(path: &Path) -> Result<(String, Document)> {
    let text = std::fs::read_to_string(path)
        .map_err(|e| file_error(path, format!("cannot be read: {e}")))?;
    from_json(&text, path)
}

fn check(ok: bool, what: impl FnOnce() -> String) -> std::result::Result<(), String> {
    if ok { Ok(()) } else { Err(what()) }
}

fn probability_sum_ok(sum: f64) -> bool {
    (sum - 1.0).abs() < 1e-9
}

fn validate_skill_graph(g: &SkillGraph) -> std::result::Result<(), String> {
    let n = g.nodes.len();
    check(n > 0, || "a skill graph without skills".into())?;
    for (i, node) in g.nodes.iter().enumerate() {
        check(node.id == i, || format!("skill {i} carries id {}", node.id))?;
        check(node.goal_pose.iter().all(|v| v.is_finite()), || {
            format!("skill {i} has a non-finite goal pose")
        })?;
    }
    check(
        g.start_probability.len() == n && g.end_probability.len() == n,
        || "start/end probabilities do not match the skills".into(),
    )?;
    for e in &g.edges {
        check(e.from < n && e.to < n, || {
            format!("edge {} -> {} names a missing skill", e.from, e.to)
        })?;
        check((0.0..=1.0).contains(&e.probability), || {
            format!(
                "edge {} -> {} has probability {}",
                e.from, e.to, e.probability
            )
        })?;
    }
    for s in 0..n {
        let out: f64 = g
            .edges
            .iter()
            .filter(|e| e.from == s)
            .map(|e| e.probability)
            .sum::<f64>()
            + g.end_probability[s];
        check(out == 0.0 || probability_sum_ok(out), || {
            format!("the departures from skill {s} sum to {out}, not 1")
        })?;
    }
    check(probability_sum_ok(g.start_probability.iter().sum()), || {
        "start probabilities do not sum to 1".into()
    })?;
    check(g.assignments.iter().flatten().all(|&a| a < n), || {
        "a segment is assigned to a missing skill".into()
    })
}

fn validate_detector(d: &ModeDetector) -> std::result::Result<(), String> {
    for (i, m) in d.models.iter().enumerate() {
        check(m.mode == i, || {
            format!("mode model {i} carries mode {}", m.mode)
        })?;
        check(m.mean.len() == d.dim && m.variance.len() == d.dim, || {
            format!(
                "mode model {i} has {} features, the detector {}",
                m.mean.len(),
                d.dim
            )
        })?;
        check(m.variance.iter().all(|v| v.is_finite() && *v > 0.0), || {
            format!("mode model {i} has a variance that is not finite and positive")
        })?;
        check(m.feature_limits.len() == d.dim, || {
            format!(
                "mode model {i} has {} feature limits, the detector {} features",
                m.feature_limits.len(),
                d.dim
            )
        })?;
        check(
            m.mean.iter().all(|v| v.is_finite())
                && m.novelty_threshold.is_finite()
                && m.feature_limits.iter().all(|v| v.is_finite()),
            || format!("mode model {i} has non-finite values"),
        )?;
    }
    Ok(())
}

fn validate(doc: &Document) -> std::result::Result<(), String> {
    match doc {
        Document::SkillGraph(g) => validate_skill_graph(g),
        Document::ModeDetector(d) => validate_detector(d),
        Document::ManipulationGraph(m) => {
            validate_skill_graph(&m.skills)?;
            validate_detector(&m.detector)?;
            validate_detector(&m.exploration_detector)?;
            check(
                m.exploration_detector.models.len() == m.detector.models.len()
                    && m.exploration_detector.dim == m.detector.dim,
                || "the exploration and window detectors disagree on modes or features".into(),
            )?;
            let (n, k) = (m.skills.nodes.len(), m.modes.len());
            check(m.detector.models.len() == k, || {
                format!("{k} modes but {} mode models", m.detector.models.len())
            })?;
            for (i, mode) in m.modes.iter().enumerate() {
                check(mode.id == i, || format!("mode {i} carries id {}", mode.id))?;
                check(mode.skills.iter().all(|&s| s < n), || {
                    format!("mode {i} names a missing skill")
                })?;
            }
            check(
                m.success_mode.len() == n && m.failure_modes.len() == n,
                || "success/failure modes do not match the skills".into(),
            )?;
            check(m.success_mode.iter().flatten().all(|&s| s < k), || {
                "a success mode is missing".into()
            })?;
            check(m.failure_modes.iter().flatten().all(|&s| s < k), || {
                "a failure mode is missing".into()
            })?;
            check(m.success_envelopes.len() == n, || {
                format!(
                    "{} success envelopes for {n} skills",
                    m.success_envelopes.len()
                )
            })?;
            for (s, e) in m.success_envelopes.iter().enumerate() {
                let Some(e) = e else { continue };
                check(m.success_mode[s].is_some(), || {
                    format!("skill {s} has a success envelope but no success mode")
                })?;
                check(
                    e.mean.len() == m.detector.dim && e.limit.len() == m.detector.dim,
                    || {
                        format!(
                            "skill {s}'s success envelope has {} features, the detector {}",
                            e.mean.len(),
                            m.detector.dim
                        )
                    },
                )?;
                check(
                    e.mean.iter().all(|v| v.is_finite())
                        && e.limit.iter().all(|v| v.is_finite() && *v > 0.0),
                    || format!("skill {s}'s success envelope is not finite and positive"),
                )?;
            }
            check(m.goal_skill < n, || {
                format!("goal skill {} is missing", m.goal_skill)
            })?;
            // Files written before the goal was the replay plan's end could name a skill the
            // plan never reaches: no execution of them could ever be judged a success.
            let plan_end = ManipulationGraph::goal_of(&m.skills);
            check(m.goal_skill == plan_end, || {
                format!(
                    "goal skill {} is not where the replay plan ends (skill {plan_end}): the \
                     file predates that rule; rebuild the graph (manigraph graph TASK)",
                    m.goal_skill
                )
            })
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::graph::{Segment, SkillGraphOptions};

    fn graph() -> SkillGraph {
        let seg = |demo, start, x: f64| Segment {
            demo,
            start,
            end: start + 1,
            final_pose: [x, 0.0, 0.0, 0.0, 0.0, 0.0],
            target_pose: None,
            target_force: None,
            target_grip: None,
        };
        let segments: Vec<Segment> = (0..6)
            .flat_map(|d| [seg(d, 0, 0.01 * d as f64), seg(d, 1, 1.0 + 0.01 * d as f64)])
            .collect();
        SkillGraph::build(&segments, &SkillGraphOptions::default()).unwrap()
    }

    #[test]
    fn round_trip_is_exact_and_other_schemas_are_refused() {
        let doc = Document::SkillGraph(graph());
        let text = to_json("t", &doc).unwrap();
        let (task, back) = from_json(&text, Path::new("mem")).unwrap();
        assert_eq!((task.as_str(), &back), ("t", &doc));
        let ours = format!("\"schema_version\": {SCHEMA_VERSION}");
        let newer = text.replace(
            &ours,
            &format!("\"schema_version\": {}", SCHEMA_VERSION + 1),
        );
        let err = from_json(&newer, Path::new("mem")).unwrap_err();
        assert!(err.to_string().contains("newer manigraph"), "{err}");
        let older = |v: u32| text.replace(&ours, &format!("\"schema_version\": {v}"));
        // Skill graphs are as schema 2 wrote them; schema 1 is refused.
        assert_eq!(from_json(&older(2), Path::new("mem")).unwrap().1, doc);
        let err = from_json(&older(1), Path::new("mem")).unwrap_err();
        assert!(err.to_string().contains("learn the graph again"), "{err}");
        let truncated = &text[..text.len() / 3];
        assert!(matches!(
            from_json(truncated, Path::new("mem")),
            Err(Error::File { .. })
        ));
    }
}
