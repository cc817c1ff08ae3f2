//! What a trainer reports while a run goes on: one record per finished episode, and periodic
//! learner metrics. The local trainer and the distributed learner report the same records; the
//! run's files (`episodes.jsonl`, `learner.jsonl`) are them with times added.

/// One finished episode, as written to `episodes.jsonl` (minus the wall time).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EpisodeRecord {
    /// Actor that ran it.
    pub actor: usize,
    /// Index among all episodes of the run, in order of completion.
    pub episode: u64,
    /// The env's return.
    pub episode_return: f32,
    /// Steps.
    pub length: u32,
    /// Env steps of the whole run when it ended.
    pub env_steps: u64,
    /// Params version the actor held.
    pub params_version: u64,
}

/// Periodic learner metrics, as written to `learner.jsonl` (minus times and rates).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct LearnerRecord {
    /// Learner steps so far (the params version).
    pub learner_steps: u64,
    /// Env steps so far.
    pub env_steps: u64,
    /// Episodes so far.
    pub episodes: u64,
    /// Loss of the last learner step (policy loss for the policy-gradient family).
    pub loss: f32,
    /// Value loss of the last step (actor-critic, baseline), else 0.
    pub value_loss: f32,
    /// Mean policy entropy of the last step (policy-gradient family), else 0.
    pub entropy: f32,
    /// ε of actor 0 (DQN family).
    pub epsilon: Option<f64>,
    /// Mean Q(s, a) of the last batch (DQN family).
    pub mean_q: Option<f32>,
    /// Gradient norm of the last step, before clipping (DQN family).
    pub grad_norm: Option<f32>,
    /// Mean policy lag of the data in the last learner step (0 in the local trainer's
    /// synchronous families).
    pub policy_lag: f64,
}

/// Learner records are reported every this many learner steps (DQN family).
pub const VALUE_LOG_EVERY: u64 = 250;
/// Learner records are reported every this many updates (policy-gradient family).
pub const PG_LOG_EVERY: u64 = 10;
