//! Greedy evaluation: a policy's return over episodes of its own seed stream, one env, the
//! action with the largest output (Q value or logit) at every step. Every backend evaluates
//! through it, so a run's figure does not depend on how it was trained.
//!
//! Two sets of episodes, from two streams no actor draws from: the **validation** episodes that
//! evaluation during training plays (the same `eval.episodes` start states every time, so two
//! evaluations of one run compare params, not luck), and the **final** episodes of the
//! evaluation at the end of a run (`eval.final_episodes`), which no choice made during training
//! has seen — the best params are chosen on the first set and reported on the second.

use envs::{EnvKind, SingleEnv};
use nn::{Network, Workspace};

use crate::actor::greedy;
use crate::seeds::{self, Stream};
use crate::valid_config::ValidConfig;

/// Which episodes an evaluation plays.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum EpisodeSet {
    /// The evaluation at the end of a run (and `fulcrum eval`).
    Final,
    /// Evaluation during training.
    Validation,
}

impl EpisodeSet {
    /// The seed of the set's first episode (the others continue its stream).
    pub fn seed(self, run_seed: u64) -> u64 {
        let index = match self {
            EpisodeSet::Final => 0,
            EpisodeSet::Validation => 1,
        };
        seeds::derive_seed(run_seed, Stream::Eval, index) & 0xffff_ffff
    }
}

/// Mean, minimum and maximum of an evaluation's returns.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Returns {
    /// Mean return.
    pub mean: f64,
    /// Lowest return.
    pub min: f32,
    /// Highest return.
    pub max: f32,
}

impl Returns {
    /// The figures of `returns` (all zero when there are none).
    pub fn of(returns: &[f32]) -> Self {
        if returns.is_empty() {
            return Self {
                mean: 0.0,
                min: 0.0,
                max: 0.0,
            };
        }
        Self {
            mean: returns.iter().map(|&r| f64::from(r)).sum::<f64>() / returns.len() as f64,
            min: returns.iter().copied().fold(f32::INFINITY, f32::min),
            max: returns.iter().copied().fold(f32::NEG_INFINITY, f32::max),
        }
    }
}

/// Plays greedy episodes of one set with one network, reusing its buffers and its env (reset
/// with the set's seed at each evaluation: a Gymnasium env keeps its Python worker).
#[derive(Debug)]
pub struct GreedyEvaluator {
    net: Network,
    ws: Workspace,
    env: EnvKind,
    seed: u64,
    /// The env of the last evaluation.
    played: Option<SingleEnv>,
}

impl GreedyEvaluator {
    /// An evaluator of `config`'s network on `set`.
    pub fn new(config: &ValidConfig, set: EpisodeSet) -> Self {
        let net = config.network().clone();
        let ws = net.workspace(1);
        Self {
            net,
            ws,
            env: config.env,
            seed: set.seed(config.seed),
            played: None,
        }
    }

    /// An evaluator of `config`'s network whose episodes come from the stream of `seed` (an env
    /// made with `seed`, each episode then reset from its continuing stream).
    pub fn with_seed(config: &ValidConfig, seed: u64) -> Self {
        Self {
            seed,
            ..Self::new(config, EpisodeSet::Final)
        }
    }

    /// The returns of `params` over the set's first `episodes` episodes.
    pub fn returns(&mut self, params: &[f32], episodes: u32) -> Vec<f32> {
        let mut env = match self.played.take() {
            Some(mut env) => {
                env.reset(self.seed);
                env
            }
            None => self.env.single(self.seed),
        };
        let returns = (0..episodes)
            .map(|_| {
                env.reset_unseeded();
                self.play(params, &mut env, u32::MAX, |_, _, _| {}).0
            })
            .collect();
        self.played = Some(env);
        returns
    }

    /// Plays one greedy episode of `params` in `env` (just reset), at most `max_steps` steps;
    /// `visit` sees every state with the action taken from it and the return before it, and
    /// the last state with no action. Returns the return and whether the episode terminated
    /// (rather than reaching the time limit or `max_steps`).
    pub fn play(
        &mut self,
        params: &[f32],
        env: &mut SingleEnv,
        max_steps: u32,
        mut visit: impl FnMut(&[f64], Option<envs::Action>, f32),
    ) -> (f32, bool) {
        let mut obs = env.obs();
        let mut total = 0.0;
        let space = env.kind().action_space();
        for _ in 0..max_steps {
            self.net.forward(params, &obs, 1, &mut self.ws);
            let action = match space {
                envs::ActionSpace::Discrete(_) => envs::Action::Discrete(greedy(self.ws.output(0))),
                // The policy's mode in the env's units.
                envs::ActionSpace::Box(b) => {
                    let mut action = [0.0; envs::MAX_ACTION_DIM];
                    let action = &mut action[..b.dim()];
                    let kind = self.net.head_kind(0);
                    crate::continuous::greedy_action(kind, self.ws.output(0), &b, action);
                    envs::Action::Continuous(envs::Continuous::new(action))
                }
            };
            visit(env.state(), Some(action), total);
            let step = env.step(action);
            total += step.reward;
            obs = step.obs;
            if step.done() {
                visit(env.state(), None, total);
                return (total, step.terminated);
            }
        }
        visit(env.state(), None, total);
        (total, false)
    }
}

/// Greedy evaluation of `params` on the final set: each of the first `episodes` episodes' return.
pub fn evaluate(config: &ValidConfig, params: &[f32], episodes: u32) -> Vec<f32> {
    GreedyEvaluator::new(config, EpisodeSet::Final).returns(params, episodes)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::{Algo, Preset};
    use crate::init::initial_params;
    use crate::valid_config::valid;

    #[test]
    fn the_two_sets_are_different_episodes_and_each_is_the_same_every_time() {
        let config = crate::presets::preset(Algo::Dqn, Preset::Tuned, 32);
        let params = initial_params(&valid(&config));
        let final_set = evaluate(&valid(&config), &params, 20);
        assert_eq!(final_set, evaluate(&valid(&config), &params, 20));
        let mut validation = GreedyEvaluator::new(&valid(&config), EpisodeSet::Validation);
        let v = validation.returns(&params, 20);
        assert_eq!(
            v,
            validation.returns(&params, 20),
            "the same start states each time"
        );
        assert_ne!(v, final_set, "another stream");
        assert_ne!(
            EpisodeSet::Final.seed(config.seed),
            EpisodeSet::Validation.seed(config.seed)
        );
    }

    #[test]
    fn returns_of_a_set() {
        let r = Returns::of(&[10.0, 30.0, 20.0]);
        assert_eq!((r.mean, r.min, r.max), (20.0, 10.0, 30.0));
        assert_eq!(Returns::of(&[]).mean, 0.0);
    }
}
