//! What a trainer reports while a run goes on: one record per finished episode, and periodic
//! learner metrics. The local trainer and the distributed learner report the same records; the
//! run's files (`episodes.jsonl`, `learner.jsonl`) are them with times added, so the records are
//! defined once, with the files' schema (`runfiles`).

pub use runfiles::{EpisodeRecord, LearnerRecord};

/// Learner records are reported every this many learner steps (DQN family).
pub const VALUE_LOG_EVERY: u64 = 250;
/// Learner records are reported every this many updates (policy-gradient family).
pub const PG_LOG_EVERY: u64 = 10;
