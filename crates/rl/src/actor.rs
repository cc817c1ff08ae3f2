//! The actor side: step a batch of envs with the current params and produce transitions.
//!
//! An actor owns `envs_per_actor` envs of the run's kind, a copy of the params and its own RNG stream. It
//! never learns; it only acts and reports. [`ValueActor`] is ε-greedy on a Q head (DQN family) and
//! emits n-step transitions when `dqn.n_step` > 1;
//! [`PolicyActor`] samples from a softmax policy head (REINFORCE, A2C, A3C). Both infer the whole
//! batch of envs in one forward pass.

use envs::{EnvBatch, Observation};
use nn::{Network, Workspace};
use rand::RngExt;
use rand_pcg::Pcg64Mcg;

use crate::adder::NStepAdder;
use crate::config::{EpsilonConfig, ScheduleClock};
use crate::schedule::epsilon;
use crate::seeds::{self, Stream};
use crate::transition::{EpisodeStats, Transition};
use crate::valid_config::ValidConfig;

/// Which process of an actor index this is, in a run that may have been resumed and whose actors
/// may have been replaced. The first process of a new run is `Life::default()`; any other draws
/// random streams and env seeds of its own, so no episode of the run is played twice.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Life {
    /// Times the run had been resumed when this actor started.
    pub generation: u64,
    /// Processes of this index before this one, in this generation.
    pub restart: u64,
    /// Env steps of the whole run when this actor started (its ε clock starts there).
    pub run_env_steps: u64,
}

impl Life {
    /// The stream index of actor `actor_idx` in this life: the actor index itself for a first
    /// life (so a new run's streams do not depend on this), otherwise the index with the
    /// generation and restart count above bit 32 and 48 (each below 2^16 in any real run).
    pub fn stream_index(&self, actor_idx: usize) -> u64 {
        actor_idx as u64 | (self.generation & 0xffff) << 32 | (self.restart & 0xffff) << 48
    }
}

/// What every actor has: envs, a network with params, an RNG.
#[derive(Debug, Clone)]
struct ActorCore {
    actor_idx: usize,
    envs: EnvBatch,
    obs_dim: usize,
    n_actions: usize,
    net: Network,
    ws: Workspace,
    params: Vec<f32>,
    params_version: u64,
    rng: Pcg64Mcg,
    failure_reward: Option<f32>,
    env_steps: u64,
    actions: Vec<u8>,
    /// Log-probability of each env's action under the behaviour policy.
    log_probs: Vec<f32>,
    obs_before: Vec<f32>,
}

impl ActorCore {
    fn new(config: &ValidConfig, actor_idx: usize, initial_params: &[f32], life: Life) -> Self {
        let net = config.network().clone();
        let n_envs = config.envs_per_actor;
        let stream = life.stream_index(actor_idx);
        Self {
            actor_idx,
            envs: config
                .env
                .batch(n_envs, seeds::env_seed(config.seed, stream)),
            obs_dim: config.env.obs_dim(),
            n_actions: config.env.n_actions(),
            ws: net.workspace(n_envs),
            net,
            params: initial_params.to_vec(),
            params_version: 0,
            rng: seeds::rng(config.seed, Stream::Actor, stream),
            failure_reward: config.failure_reward,
            env_steps: 0,
            actions: vec![0; n_envs],
            log_probs: vec![0.0; n_envs],
            obs_before: vec![0.0; n_envs * config.env.obs_dim()],
        }
    }

    fn set_params(&mut self, params: &[f32], version: u64) {
        self.params.copy_from_slice(params);
        self.params_version = version;
    }

    /// Runs the network on the current observations (output of head 0 in `ws`).
    fn infer(&mut self) {
        let n = self.envs.len();
        self.net
            .forward(&self.params, self.envs.obs(), n, &mut self.ws);
    }

    /// Steps every env with `self.actions`, appending one transition per env and the stats of
    /// every episode that ended.
    fn step_envs(&mut self, out: &mut Vec<Transition>, episodes: &mut Vec<EpisodeStats>) {
        self.obs_before.copy_from_slice(self.envs.obs());
        self.envs.step(envs::Actions::Discrete(&self.actions));
        let n = self.envs.len();
        self.env_steps += n as u64;
        let record = StepRecord {
            envs: &self.envs,
            obs_before: &self.obs_before,
            obs_dim: self.obs_dim,
            failure_reward: self.failure_reward,
            actor_idx: self.actor_idx,
            params_version: self.params_version,
        };
        for e in 0..n {
            out.push(record.transition(e, self.actions[e], self.log_probs[e]));
        }
        record.finished(episodes);
    }
}

/// What an actor records of the step its envs just took (from `obs_before`): each env's
/// transition and the stats of every episode that ended — the discrete actors' and the
/// continuous one's alike.
pub(crate) struct StepRecord<'a> {
    pub envs: &'a EnvBatch,
    pub obs_before: &'a [f32],
    pub obs_dim: usize,
    /// The reward of a terminating step, in place of the env's (`failure_reward`).
    pub failure_reward: Option<f32>,
    pub actor_idx: usize,
    pub params_version: u64,
}

impl StepRecord<'_> {
    /// Env `e`'s transition, taken with `action` of log-probability `log_prob`.
    #[inline]
    pub fn transition<A>(&self, e: usize, action: A, log_prob: f32) -> Transition<A> {
        let terminated = self.envs.terminated()[e];
        let reward = match self.failure_reward {
            Some(r) if terminated => r,
            _ => self.envs.rewards()[e],
        };
        let span = e * self.obs_dim..(e + 1) * self.obs_dim;
        Transition {
            obs: Observation::new(&self.obs_before[span.clone()]),
            action,
            log_prob,
            reward,
            discount: if terminated { 0.0 } else { 1.0 },
            next_obs: Observation::new(&self.envs.final_obs()[span]),
            episode_end: terminated || self.envs.truncated()[e],
        }
    }

    /// The stats of every episode that ended in the step, into `episodes`.
    pub fn finished(&self, episodes: &mut Vec<EpisodeStats>) {
        for finished in self.envs.finished() {
            episodes.push(EpisodeStats {
                actor_idx: self.actor_idx,
                env_idx: finished.env_idx,
                episode_return: finished.episode_return,
                length: finished.length,
                params_version: self.params_version,
            });
        }
    }
}

/// ε-greedy actor on a Q network. With `dqn.n_step` > 1 its transitions go through an
/// [`NStepAdder`]: n-step returns, each transition `n - 1` env steps late.
#[derive(Debug, Clone)]
pub struct ValueActor {
    core: ActorCore,
    epsilon: EpsilonConfig,
    n_actors: u64,
    /// Env steps of the run before this actor started.
    epsilon_start: u64,
    /// The n-step adder (n-step only).
    adder: Option<NStepAdder>,
    /// One step's one-step transitions (n-step only).
    scratch: Vec<Transition>,
}

impl ValueActor {
    /// Actor `actor_idx` of a run, acting with `initial_params` (version 0).
    pub fn new(config: &ValidConfig, actor_idx: usize, initial_params: &[f32]) -> Self {
        Self::in_life(config, actor_idx, initial_params, Life::default())
    }

    /// Actor `actor_idx` in `life`.
    pub fn in_life(
        config: &ValidConfig,
        actor_idx: usize,
        initial_params: &[f32],
        life: Life,
    ) -> Self {
        let n_step = config.dqn.n_step;
        Self {
            core: ActorCore::new(config, actor_idx, initial_params, life),
            epsilon: config.dqn.epsilon,
            n_actors: config.actors as u64,
            epsilon_start: life.run_env_steps,
            adder: (n_step > 1)
                .then(|| NStepAdder::new(config.envs_per_actor, n_step, config.gamma)),
            scratch: Vec::new(),
        }
    }

    /// Takes new params.
    pub fn set_params(&mut self, params: &[f32], version: u64) {
        self.core.set_params(params, version);
    }

    /// Params version the actor acts with.
    pub fn params_version(&self) -> u64 {
        self.core.params_version
    }

    /// Env steps this actor has taken.
    pub fn env_steps(&self) -> u64 {
        self.core.env_steps
    }

    /// ε for the next step. On the env-step clock a tick is an env step of the whole run,
    /// estimated as this actor's own steps times the number of actors (actors step at about the
    /// same rate), so a schedule means the same thing whatever the actor count; an actor that
    /// joined a run under way starts at the run's env steps then.
    pub fn current_epsilon(&self) -> f64 {
        let ticks = match self.epsilon.clock {
            ScheduleClock::EnvSteps => self.epsilon_start + self.core.env_steps * self.n_actors,
            ScheduleClock::LearnerSteps => self.core.params_version,
        };
        epsilon(&self.epsilon, ticks)
    }

    /// One step of every env: appends one transition per env to `out` (n-step: the transitions
    /// that became complete, between none and all of an env's pending ones).
    pub fn step(&mut self, out: &mut Vec<Transition>, episodes: &mut Vec<EpisodeStats>) {
        let Some(mut adder) = self.adder.take() else {
            return self.step_one(out, episodes);
        };
        let mut scratch = std::mem::take(&mut self.scratch);
        scratch.clear();
        self.step_one(&mut scratch, episodes);
        adder.add_step(&scratch, out);
        (self.adder, self.scratch) = (Some(adder), scratch);
    }

    fn step_one(&mut self, out: &mut Vec<Transition>, episodes: &mut Vec<EpisodeStats>) {
        let n = self.core.envs.len();
        // ε is fixed for the whole batch step; each env draws its own coin.
        let eps = self.current_epsilon();
        self.core.infer();
        let n_actions = self.core.n_actions;
        for e in 0..n {
            let explore = self.core.rng.random::<f64>() < eps;
            let q = &self.core.ws.output(0)[e * n_actions..(e + 1) * n_actions];
            let best = match n_actions {
                2 => greedy(&q[..2]),
                3 => greedy(&q[..3]),
                _ => greedy(q),
            };
            let action = if explore {
                self.core.rng.random_range(0..n_actions as u8)
            } else {
                best
            };
            self.core.actions[e] = action;
            // ε-greedy: the greedy action 1 - ε + ε/n, any other ε/n.
            let uniform = eps / n_actions as f64;
            let p = if action == best {
                1.0 - eps + uniform
            } else {
                uniform
            };
            self.core.log_probs[e] = p.ln() as f32;
        }
        self.core.step_envs(out, episodes);
    }
}

/// The action with the largest value (the first on ties). Inlined, so a caller that slices a
/// length known at compile time gets the loop unrolled.
#[inline]
pub fn greedy(values: &[f32]) -> u8 {
    let mut best = 0;
    for (a, v) in values.iter().enumerate() {
        if *v > values[best] {
            best = a;
        }
    }
    best as u8
}

/// An actor: its envs, the params it acts with, the steps it took — what the local trainer and
/// the actor role step, whatever the algorithm ([`ValueActor`], [`PolicyActor`],
/// [`crate::continuous::ContinuousActor`]).
pub trait Actor: Sized {
    /// Its actions, as its transitions hold them.
    type Action: crate::transition::BatchedAction;
    /// Actor `actor_idx` in `life`, acting with `initial_params` (version 0).
    fn in_life(config: &ValidConfig, actor_idx: usize, initial_params: &[f32], life: Life) -> Self;
    /// One step of every env: a transition per env into `out`, the episodes that ended into
    /// `episodes`.
    fn step(&mut self, out: &mut Vec<Transition<Self::Action>>, episodes: &mut Vec<EpisodeStats>);
    /// Takes new params.
    fn set_params(&mut self, params: &[f32], version: u64);
    /// Params version the actor acts with.
    fn params_version(&self) -> u64;
    /// Envs in the actor's batch.
    fn n_envs(&self) -> usize;
    /// Env steps this actor has taken.
    fn env_steps(&self) -> u64;
    /// The actor's params (for computing its own gradients, A3C).
    fn params(&self) -> &[f32];
}

/// An actor a policy-gradient trainer steps: one whose actions a policy head emits — a softmax
/// policy's ([`PolicyActor`], discrete actions) or a Gaussian one's
/// ([`crate::continuous::ContinuousActor`], a box env's).
pub trait PgActor: Actor<Action: crate::pg::PolicyAction> {}

impl<T: Actor<Action: crate::pg::PolicyAction>> PgActor for T {}

impl Actor for PolicyActor {
    type Action = u8;

    fn in_life(config: &ValidConfig, actor_idx: usize, initial_params: &[f32], life: Life) -> Self {
        PolicyActor::in_life(config, actor_idx, initial_params, life)
    }

    fn step(&mut self, out: &mut Vec<Transition>, episodes: &mut Vec<EpisodeStats>) {
        PolicyActor::step(self, out, episodes);
    }

    fn set_params(&mut self, params: &[f32], version: u64) {
        PolicyActor::set_params(self, params, version);
    }

    fn params_version(&self) -> u64 {
        PolicyActor::params_version(self)
    }

    fn n_envs(&self) -> usize {
        PolicyActor::n_envs(self)
    }

    fn env_steps(&self) -> u64 {
        PolicyActor::env_steps(self)
    }

    fn params(&self) -> &[f32] {
        PolicyActor::params(self)
    }
}

impl Actor for ValueActor {
    type Action = u8;

    fn in_life(config: &ValidConfig, actor_idx: usize, initial_params: &[f32], life: Life) -> Self {
        ValueActor::in_life(config, actor_idx, initial_params, life)
    }

    fn step(&mut self, out: &mut Vec<Transition>, episodes: &mut Vec<EpisodeStats>) {
        ValueActor::step(self, out, episodes);
    }

    fn set_params(&mut self, params: &[f32], version: u64) {
        ValueActor::set_params(self, params, version);
    }

    fn params_version(&self) -> u64 {
        ValueActor::params_version(self)
    }

    fn n_envs(&self) -> usize {
        self.core.envs.len()
    }

    fn env_steps(&self) -> u64 {
        ValueActor::env_steps(self)
    }

    fn params(&self) -> &[f32] {
        &self.core.params
    }
}

/// Actor that samples from a softmax policy.
#[derive(Debug, Clone)]
pub struct PolicyActor {
    core: ActorCore,
    /// One env's log-probabilities (scratch, for action counts without a fixed-size path).
    log_pi: Vec<f32>,
}

/// The action a softmax policy with `logits` takes for the uniform draw `u`: the first whose
/// cumulative probability exceeds `u` (the last if rounding leaves none), with its
/// log-probability. `log_pi` is scratch of the logits' length.
#[inline]
fn sample_softmax(logits: &[f32], u: f32, log_pi: &mut [f32]) -> (u8, f32) {
    nn::loss::log_softmax(logits, log_pi);
    let mut cumulative = 0.0;
    for (a, lp) in log_pi.iter().enumerate() {
        cumulative += lp.exp();
        if u < cumulative {
            return (a as u8, *lp);
        }
    }
    let last = logits.len() - 1;
    (last as u8, log_pi[last])
}

/// [`sample_softmax`] for `N` actions known at compile time: the same arithmetic, unrolled (a
/// loop over a run-time action count cost a batched actor a tenth of its throughput).
#[inline]
fn sample_softmax_of<const N: usize>(logits: &[f32], u: f32) -> (u8, f32) {
    let mut log_pi = [0.0f32; N];
    sample_softmax(&logits[..N], u, &mut log_pi)
}

impl PolicyActor {
    /// Actor `actor_idx` of a run, acting with `initial_params` (version 0).
    pub fn new(config: &ValidConfig, actor_idx: usize, initial_params: &[f32]) -> Self {
        Self::in_life(config, actor_idx, initial_params, Life::default())
    }

    /// Actor `actor_idx` in `life`.
    pub fn in_life(
        config: &ValidConfig,
        actor_idx: usize,
        initial_params: &[f32],
        life: Life,
    ) -> Self {
        Self {
            core: ActorCore::new(config, actor_idx, initial_params, life),
            log_pi: vec![0.0; config.env.n_actions()],
        }
    }

    /// Takes new params.
    pub fn set_params(&mut self, params: &[f32], version: u64) {
        self.core.set_params(params, version);
    }

    /// Params version the actor acts with.
    pub fn params_version(&self) -> u64 {
        self.core.params_version
    }

    /// Envs in the actor's batch.
    pub fn n_envs(&self) -> usize {
        self.core.envs.len()
    }

    /// Env steps this actor has taken.
    pub fn env_steps(&self) -> u64 {
        self.core.env_steps
    }

    /// The actor's params (for computing its own gradients, A3C).
    pub fn params(&self) -> &[f32] {
        &self.core.params
    }

    /// One step of every env: appends one transition per env to `out`.
    pub fn step(&mut self, out: &mut Vec<Transition>, episodes: &mut Vec<EpisodeStats>) {
        let n = self.core.envs.len();
        self.core.infer();
        let n_actions = self.core.n_actions;
        for e in 0..n {
            let logits = &self.core.ws.output(0)[e * n_actions..(e + 1) * n_actions];
            let u = self.core.rng.random::<f32>();
            (self.core.actions[e], self.core.log_probs[e]) = match n_actions {
                2 => sample_softmax_of::<2>(logits, u),
                3 => sample_softmax_of::<3>(logits, u),
                _ => sample_softmax(logits, u, &mut self.log_pi),
            };
        }
        self.core.step_envs(out, episodes);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::{Algo, Preset};
    use crate::presets::preset;
    use crate::valid_config::valid;

    #[test]
    fn value_actor_marks_terminations_and_shapes_failures() {
        let mut config = preset(Algo::Dqn, Preset::Paper, 24);
        config.envs_per_actor = 3;
        let net = Network::new(config.net_spec()).expect("valid");
        let params = net.init_params(&mut seeds::rng(0, Stream::Init, 0));
        let mut actor = ValueActor::new(&valid(&config), 0, &params);
        let (mut out, mut episodes) = (Vec::new(), Vec::new());
        for _ in 0..200 {
            actor.step(&mut out, &mut episodes);
        }
        assert_eq!(out.len(), 600);
        assert!(!episodes.is_empty());
        let ends: Vec<&Transition> = out.iter().filter(|t| t.episode_end).collect();
        assert_eq!(ends.len(), episodes.len());
        for t in &out {
            if t.discount == 0.0 {
                assert!(t.episode_end);
                assert_eq!(t.reward, -100.0);
            } else {
                assert_eq!(t.reward, 1.0);
            }
        }
        // Consecutive transitions of one env chain obs -> next_obs except across episode ends.
        for e in 0..3 {
            let env_steps: Vec<&Transition> = out.iter().skip(e).step_by(3).collect();
            for pair in env_steps.windows(2) {
                if !pair[0].episode_end {
                    assert_eq!(pair[0].next_obs, pair[1].obs);
                }
            }
        }
        assert_eq!(actor.env_steps(), 600);
    }

    #[test]
    fn n_step_transitions_equal_a_naive_sum_over_one_step_ones() {
        let mut config = preset(Algo::Ddqn, Preset::Tuned, 24);
        config.envs_per_actor = 3;
        config.gamma = 0.9;
        config.dqn.n_step = 1;
        let net = Network::new(config.net_spec()).expect("valid");
        let params = net.init_params(&mut seeds::rng(0, Stream::Init, 0));
        // The same seed acts the same whatever n_step: the one-step actor is the reference.
        let mut one = ValueActor::new(&valid(&config), 0, &params);
        config.dqn.n_step = 3;
        let mut three = ValueActor::new(&valid(&config), 0, &params);
        let (mut steps, mut out, mut episodes) = (Vec::new(), Vec::new(), Vec::new());
        for _ in 0..400 {
            let mut step = Vec::new();
            one.step(&mut step, &mut episodes);
            steps.push(step);
            three.step(&mut out, &mut episodes);
        }
        for e in 0..3 {
            let env: Vec<Transition> = steps.iter().map(|s| s[e]).collect();
            let mut expected = Vec::new();
            // Only complete windows are expected: the last ones are still pending in `three`.
            for t in 0..env.len() {
                let window: Vec<&Transition> = env[t..]
                    .iter()
                    .take(3)
                    .scan(false, |ended, tr| {
                        (!*ended).then(|| {
                            *ended = tr.episode_end;
                            tr
                        })
                    })
                    .collect();
                if window.len() < 3 && !window.last().is_some_and(|w| w.episode_end) {
                    break;
                }
                let m = window.len();
                let reward: f32 = (0..m)
                    .map(|k| 0.9f32.powi(k as i32) * window[k].reward)
                    .sum();
                expected.push(Transition {
                    obs: env[t].obs,
                    action: env[t].action,
                    log_prob: env[t].log_prob,
                    reward,
                    discount: 0.9f32.powi(m as i32 - 1) * window[m - 1].discount,
                    next_obs: window[m - 1].next_obs,
                    episode_end: env[t].episode_end,
                });
            }
            // `three` emits env by env within a step, so its transitions of env e, in order, are
            // those whose obs came from env e's sequence: match them by start observation.
            let got: Vec<&Transition> = out
                .iter()
                .filter(|t| env.iter().any(|s| s.obs == t.obs && s.action == t.action))
                .collect();
            assert_eq!(got.len(), expected.len(), "env {e}");
            for (g, x) in got.iter().zip(&expected) {
                assert_eq!(g.obs, x.obs);
                assert_eq!(g.next_obs, x.next_obs);
                assert_eq!(g.discount, x.discount);
                assert_eq!(g.episode_end, x.episode_end);
                assert!(
                    (g.reward - x.reward).abs() < 1e-4,
                    "{} vs {}",
                    g.reward,
                    x.reward
                );
            }
        }
        // Every episode end emitted exactly once; every env step accounted for once its episode ended.
        let ends = out.iter().filter(|t| t.episode_end).count();
        assert_eq!(ends, episodes.len() / 2);
        assert!(ends > 5, "the test covers episode ends");
    }

    #[test]
    fn the_fixed_size_sampling_takes_the_actions_of_the_general_one() {
        let mut rng = seeds::rng(3, Stream::Actor, 0);
        for _ in 0..10_000 {
            let logits: [f32; 3] = std::array::from_fn(|_| rng.random_range(-30.0f32..30.0));
            let u = rng.random::<f32>();
            let mut scratch = [0.0; 3];
            assert_eq!(
                sample_softmax_of::<2>(&logits, u),
                sample_softmax(&logits[..2], u, &mut scratch[..2])
            );
            assert_eq!(
                sample_softmax_of::<3>(&logits, u),
                sample_softmax(&logits, u, &mut scratch)
            );
        }
    }

    #[test]
    fn same_seed_same_actions() {
        let config = preset(Algo::A2c, Preset::Tuned, 32);
        let net = Network::new(config.net_spec()).expect("valid");
        let params = net.init_params(&mut seeds::rng(0, Stream::Init, 0));
        let run = || {
            let mut actor = PolicyActor::new(&valid(&config), 1, &params);
            let (mut out, mut episodes) = (Vec::new(), Vec::new());
            for _ in 0..100 {
                actor.step(&mut out, &mut episodes);
            }
            out
        };
        assert_eq!(run(), run());
    }
}
