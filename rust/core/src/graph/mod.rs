//! Skill graphs, modes and manipulation graphs (000 §III-C to §III-E, METHODS §3-§5), and their
//! versioned file format.

mod document;
mod manipulation;
mod modes;
mod skill;
mod success_envelope;

pub use document::{Document, FORMAT, SCHEMA_VERSION, load, save};
pub use manipulation::{ManipulationGraph, Outcome};
pub use modes::{
    Exploration, MIN_CONFIDENCE, Mode, ModeDetector, ModeKind, ModeModel, ModeOptions, ModeSet,
    NOVELTY_MARGIN, Verdict, discover_modes, min_novelty_threshold,
};
pub use skill::{
    Pose, REPLAY_MAX_SKILLS, Segment, SkillEdge, SkillGraph, SkillGraphOptions, SkillNode,
    segments_from_changepoints,
};
pub use success_envelope::SuccessEnvelope;
