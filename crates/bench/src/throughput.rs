//! A throughput model of a configuration, for extrapolating measured costs to bigger machines
//! (`fulcrum bench scaling`).
//!
//! Env steps/s with `A` actors, each on a core of its own producing `r_a` env steps/s, and a
//! learner on another core doing `r_l` learner steps/s of `k` env steps each:
//!
//! ```text
//! A3C, IMPALA, DQN family (actors and learner overlap):  min(A · r_a, r_l · k)
//! A2C, PPO (a barrier: they take turns):         k / (k / (A · r_a) + 1 / r_l)
//! ```
//!
//! It leaves out IPC and scheduling costs; the benchmark prints its prediction for the machine it
//! ran on beside the measurement, so the gap is visible.

use rl::{Algo, Config};

/// Env steps per learner step: a gradient's rollout (A3C), every actor's rollout (A2C; PPO, whose
/// "learner step" here is a round of passes, one params version), a batch of trajectories
/// (IMPALA), or the rate limiter's ratio (DQN family). REINFORCE: every actor's episodes, unknown in advance, so
/// `None`.
pub fn env_steps_per_learner_step(config: &Config) -> Option<f64> {
    let per_rollout = (config.pg.rollout_len * config.envs_per_actor) as f64;
    match config.algo {
        Algo::A3c if config.pg.rollout_len > 0 => Some(per_rollout),
        Algo::A2c | Algo::Ppo if config.pg.rollout_len > 0 => {
            Some(per_rollout * config.actors as f64)
        }
        Algo::Impala => config
            .impala
            .map(|i| per_rollout * i.batch_trajectories as f64),
        Algo::Dqn | Algo::Per | Algo::Ddqn | Algo::D3qn => {
            Some(config.dqn.batch_size as f64 / config.dqn.samples_per_insert)
        }
        _ => None,
    }
}

/// What limits the predicted rate.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Bound {
    /// The actors produce less than the learner could take.
    Actors,
    /// The learner takes less than the actors could produce.
    Learner,
    /// A2C: actors and learner take turns; acting takes longer than learning.
    TurnsActing,
    /// A2C: actors and learner take turns; learning takes longer than acting.
    TurnsLearning,
}

impl Bound {
    /// The name in benchmark lines.
    pub fn name(self) -> &'static str {
        match self {
            Bound::Actors => "actors",
            Bound::Learner => "learner",
            Bound::TurnsActing => "turns_acting",
            Bound::TurnsLearning => "turns_learning",
        }
    }
}

/// Whether the actors and the learner of `algo` take turns (a barrier: A2C, PPO), so that acting
/// and learning add up, instead of overlapping.
pub fn takes_turns(algo: Algo) -> bool {
    matches!(algo, Algo::A2c | Algo::Ppo)
}

/// Predicted env steps/s of `algo` with `actors` actors at `actor_rate` env steps/s each and a
/// learner at `learner_steps_per_s` steps of `env_steps_per_step` env steps each.
pub fn predict(
    algo: Algo,
    actors: usize,
    actor_rate: f64,
    learner_steps_per_s: f64,
    env_steps_per_step: f64,
) -> (f64, Bound) {
    if takes_turns(algo) {
        let acting_s = env_steps_per_step / (actors as f64 * actor_rate);
        let learning_s = 1.0 / learner_steps_per_s;
        let bound = if acting_s >= learning_s {
            Bound::TurnsActing
        } else {
            Bound::TurnsLearning
        };
        return (env_steps_per_step / (acting_s + learning_s), bound);
    }
    let produce = actors as f64 * actor_rate;
    let consume = learner_steps_per_s * env_steps_per_step;
    if produce <= consume {
        (produce, Bound::Actors)
    } else {
        (consume, Bound::Learner)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rl::Preset;
    use rl::presets::preset;

    #[test]
    fn env_steps_per_learner_step_follow_each_data_flow() {
        let mut a3c = preset(Algo::A3c, Preset::Tuned, 32);
        a3c.envs_per_actor = 4;
        assert_eq!(
            env_steps_per_learner_step(&a3c),
            Some((a3c.pg.rollout_len * 4) as f64)
        );
        let mut a2c = preset(Algo::A2c, Preset::Tuned, 32);
        (a2c.actors, a2c.envs_per_actor) = (3, 2);
        assert_eq!(
            env_steps_per_learner_step(&a2c),
            Some((a2c.pg.rollout_len * 2 * 3) as f64)
        );
        let mut ddqn = preset(Algo::Ddqn, Preset::Tuned, 32);
        ddqn.dqn.samples_per_insert = 128.0;
        assert_eq!(env_steps_per_learner_step(&ddqn), Some(0.5));
        let mut ppo = preset(Algo::Ppo, Preset::Tuned, 32);
        (ppo.actors, ppo.envs_per_actor) = (3, 2);
        assert_eq!(
            env_steps_per_learner_step(&ppo),
            Some((ppo.pg.rollout_len * 2 * 3) as f64)
        );
        let impala = preset(Algo::Impala, Preset::Tuned, 32);
        assert_eq!(
            env_steps_per_learner_step(&impala),
            Some((impala.pg.rollout_len * impala.envs_per_actor) as f64)
        );
        let reinforce = preset(Algo::Reinforce, Preset::Tuned, 32);
        assert_eq!(env_steps_per_learner_step(&reinforce), None);
    }

    #[test]
    fn the_slower_side_sets_the_pace_or_a2c_adds_the_turns() {
        // Actors make 3 × 1000 = 3000/s; the learner takes 1000 × 8 = 8000/s.
        assert_eq!(
            predict(Algo::A3c, 3, 1000.0, 1000.0, 8.0),
            (3000.0, Bound::Actors)
        );
        assert_eq!(
            predict(Algo::Ddqn, 30, 1000.0, 1000.0, 8.0),
            (8000.0, Bound::Learner)
        );
        // A2C: 8 env steps over 3 actors at 1000/s each (2.67 ms), then 1 ms of learning.
        let (rate, bound) = predict(Algo::A2c, 3, 1000.0, 1000.0, 8.0);
        let expected = 8.0 / (8.0 / 3000.0 + 1e-3);
        assert!((rate - expected).abs() < 1e-9, "{rate} vs {expected}");
        assert_eq!(bound, Bound::TurnsActing);
        let (_, bound) = predict(Algo::A2c, 3, 1e6, 1000.0, 8.0);
        assert_eq!(bound, Bound::TurnsLearning);
    }
}
