//! What actors produce: transitions, rollouts and episode statistics.
//!
//! `Transition { obs, action, log_prob, reward, discount, next_obs, episode_end }` with `discount = 0` when
//! the step terminated the episode (no bootstrap) and 1 otherwise. When the 500-step limit
//! truncated the episode (the time limit), `discount` stays 1 and `next_obs` is the true final observation, so a
//! learner bootstraps through it. `episode_end` marks the last step of an episode for either
//! reason; returns and advantages never flow across it.

use envs::Observation;

/// One env step as a learner sees it; `A` is the action: a discrete one's index (`u8`, every
/// algorithm but SAC), or a box one's components ([`envs::Continuous`]: SAC's, in the policy's
/// (−1, 1) before they are scaled to the env's bounds).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Transition<A = u8> {
    /// Observation the action was chosen on.
    pub obs: Observation,
    /// Action taken (a discrete one below the env's action count).
    pub action: A,
    /// Log-probability of the action under the policy that chose it (the behaviour policy: the
    /// softmax of the acting params, or the DQN family's ε-greedy one). IMPALA's learner weighs
    /// its correction for the policy lag by it; the others do not read it.
    pub log_prob: f32,
    /// Reward used for learning (the env's, or the failure reward on termination).
    pub reward: f32,
    /// 0 after a termination, 1 otherwise (γ is applied by the learner).
    pub discount: f32,
    /// Observation after the step (the true final one when the episode ended).
    pub next_obs: Observation,
    /// This was the last step of an episode (terminated or truncated).
    pub episode_end: bool,
}

/// How a batch of transitions holds their actions: one column of `Elem` values, a discrete
/// action as its index, a box action as its components one after another.
pub trait BatchedAction: Copy + PartialEq + std::fmt::Debug {
    /// One value of the column.
    type Elem: Copy + PartialEq + std::fmt::Debug;
    /// Appends this action to `column`.
    fn push_into(&self, column: &mut Vec<Self::Elem>);
}

impl BatchedAction for u8 {
    type Elem = u32;
    fn push_into(&self, column: &mut Vec<u32>) {
        column.push(u32::from(*self));
    }
}

impl BatchedAction for envs::Continuous {
    type Elem = f32;
    fn push_into(&self, column: &mut Vec<f32>) {
        column.extend_from_slice(self);
    }
}

/// Consecutive transitions of one actor, `n_envs` per time step (time-major: step `t` of env `e`
/// is `transitions[t * n_envs + e]`).
#[derive(Debug, Clone, PartialEq)]
pub struct Rollout<A = u8> {
    /// Which actor.
    pub actor_idx: usize,
    /// Params version the actions were chosen with.
    pub params_version: u64,
    /// Envs per time step.
    pub n_envs: usize,
    /// The transitions, time-major.
    pub transitions: Vec<Transition<A>>,
}

impl<A> Rollout<A> {
    /// Time steps in the rollout.
    pub fn n_steps(&self) -> usize {
        self.transitions.len().checked_div(self.n_envs).unwrap_or(0)
    }
}

/// An episode that ended on an actor.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EpisodeStats {
    /// Which actor.
    pub actor_idx: usize,
    /// Which env of the actor's batch.
    pub env_idx: usize,
    /// The env's own return (the sum of its rewards; never shaped).
    pub episode_return: f32,
    /// Steps in the episode.
    pub length: u32,
    /// Params version the actor held when the episode ended.
    pub params_version: u64,
}
