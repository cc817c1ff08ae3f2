//! The policy-gradient family: actor-critic gradients (A2C, A3C) and REINFORCE.
//!
//! **Actor-critic** on rollouts (time-major, `n_envs` per step), with GAE(λ):
//!
//! ```text
//! δ_t = r_t + γ d_t V(s'_t) - V(s_t)           (d_t = 0 after termination; s'_t is the true final
//!                                                observation when the episode was truncated)
//! A_t = δ_t + γ λ d_t (1 - end_t) A_{t+1}       (advantages never flow across an episode end)
//! R_t = A_t + V(s_t)
//! L   = 1/B Σ [ -A_t log π(a_t|s_t) - β H(π(·|s_t)) + c (V(s_t) - R_t)² ]
//! ```
//!
//! λ = 1 gives n-step (Monte-Carlo within the rollout) returns. A2C's learner computes this on the
//! union of all actors' rollouts at one params version; an A3C actor computes it on its own rollout
//! and sends the gradient. The same function serves both.
//!
//! **PPO** on the same rollouts and the same GAE targets, computed at the params that acted:
//! `ppo.epochs` passes, each shuffled and split into batches, one Adam step per batch on the
//! clipped surrogate `-min(ρ A, clip(ρ, 1 ± ε) A) - β H(π)` (ρ = π(a|s) / π_old(a|s)) and the
//! value loss (optionally clipped around the old values); advantages normalised per batch.
//!
//! **IMPALA** on trajectories from any actors at any params versions: V-trace targets and
//! advantages ([`crate::vtrace`]) at the learner's params against the behaviour policy's
//! log-probabilities the actors recorded, then one Adam step on `-ρ A log π(a|s) - β H(π)` and the
//! value regression on the targets.
//!
//! **REINFORCE** on complete episodes: `G_t = Σ_k γ^k r_{t+k}` (bootstrapped from V(final
//! observation) at a truncation when there is a value head), optionally standardised per episode
//! (the chapter's code); with a baseline, `A_t = G_t - V(s_t)` and the value head regresses on
//! `G_t`. The update's steps are optionally shuffled and split into batches of `batch_size`, one
//! Adam step each (Keras' `fit` in the chapter's code).

use nn::loss;
use nn::{Adam, Network, Workspace};
use rand::Rng;
use rand::seq::SliceRandom;

use crate::config::{Config, ImpalaConfig, PpoConfig};
use crate::transition::{BatchedAction, Rollout, Transition};
use crate::valid_config::ValidConfig;
use crate::vtrace::{self, Truncation, VtraceStep};

/// What a policy-gradient computation measured.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct PgStats {
    /// Policy loss (with the entropy bonus).
    pub policy_loss: f32,
    /// Value loss (0 without a value head).
    pub value_loss: f32,
    /// Mean policy entropy (nats).
    pub entropy: f32,
    /// Samples in the computation.
    pub samples: usize,
}

/// PPO's surrogate terms of a batch, whatever its actions are.
#[derive(Debug, Clone, Copy)]
pub struct PolicySurrogate<'a, E> {
    /// Actions taken (a column of [`BatchedAction::Elem`]s).
    pub actions: &'a [E],
    /// Their advantages.
    pub advantages: &'a [f32],
    /// `log π_old(a|s)`.
    pub old_log_probs: &'a [f32],
    /// ε: the ratio is clipped to [1 − ε, 1 + ε].
    pub clip: f32,
    /// Entropy bonus β.
    pub entropy_coef: f32,
}

/// A policy's actions as the policy-gradient losses see them: a discrete action's index under a
/// softmax over the head's logits (`u8`), or a box action's components under a diagonal Gaussian
/// whose head gives the means and then the log standard deviations ([`envs::Continuous`]: the
/// sample the actor drew, before the env clipped it). `width` is the space's: its action count,
/// or its components.
pub trait PolicyAction: BatchedAction {
    /// Values of the policy head's output per sample.
    fn head_width(width: usize) -> usize;
    /// Values of one action in a column of them.
    fn action_width(width: usize) -> usize;
    /// `log π(a|s)` of one sample's head output `out` at its action.
    fn log_prob(out: &[f32], action: &[Self::Elem]) -> f32;
    /// `−A log π(a|s) − β H(π)` over a batch, dL/d(head output) into `d_out`.
    fn policy_gradient(
        out: &[f32],
        width: usize,
        actions: &[Self::Elem],
        advantages: &[f32],
        entropy_coef: f32,
        d_out: &mut [f32],
    ) -> loss::PolicyLoss;
    /// PPO's clipped surrogate over a batch, dL/d(head output) into `d_out`.
    fn clipped_surrogate(
        out: &[f32],
        width: usize,
        s: &PolicySurrogate<'_, Self::Elem>,
        d_out: &mut [f32],
    ) -> loss::SurrogateLoss;
}

impl PolicyAction for u8 {
    fn head_width(n_actions: usize) -> usize {
        n_actions
    }

    fn action_width(_: usize) -> usize {
        1
    }

    fn log_prob(logits: &[f32], action: &[u32]) -> f32 {
        let mut log_pi = [0.0f32; loss::MAX_ACTIONS];
        loss::log_softmax(logits, &mut log_pi[..logits.len()]);
        log_pi[action[0] as usize]
    }

    fn policy_gradient(
        logits: &[f32],
        n_actions: usize,
        actions: &[u32],
        advantages: &[f32],
        entropy_coef: f32,
        d_logits: &mut [f32],
    ) -> loss::PolicyLoss {
        loss::policy_gradient(
            logits,
            n_actions,
            actions,
            advantages,
            entropy_coef,
            d_logits,
        )
    }

    fn clipped_surrogate(
        logits: &[f32],
        n_actions: usize,
        s: &PolicySurrogate<'_, u32>,
        d_logits: &mut [f32],
    ) -> loss::SurrogateLoss {
        let s = loss::Surrogate {
            actions: s.actions,
            advantages: s.advantages,
            old_log_probs: s.old_log_probs,
            clip: s.clip,
            entropy_coef: s.entropy_coef,
        };
        loss::clipped_surrogate(logits, n_actions, &s, d_logits)
    }
}

impl PolicyAction for envs::Continuous {
    fn head_width(dim: usize) -> usize {
        2 * dim
    }

    fn action_width(dim: usize) -> usize {
        dim
    }

    fn log_prob(out: &[f32], action: &[f32]) -> f32 {
        nn::gaussian::log_prob(out, action)
    }

    fn policy_gradient(
        out: &[f32],
        dim: usize,
        actions: &[f32],
        advantages: &[f32],
        entropy_coef: f32,
        d_out: &mut [f32],
    ) -> loss::PolicyLoss {
        nn::gaussian::policy_gradient(out, dim, actions, advantages, entropy_coef, d_out)
    }

    fn clipped_surrogate(
        out: &[f32],
        dim: usize,
        s: &PolicySurrogate<'_, f32>,
        d_out: &mut [f32],
    ) -> loss::SurrogateLoss {
        let s = nn::gaussian::GaussianSurrogate {
            actions: s.actions,
            advantages: s.advantages,
            old_log_probs: s.old_log_probs,
            clip: s.clip,
            entropy_coef: s.entropy_coef,
        };
        nn::gaussian::clipped_surrogate(out, dim, &s, d_out)
    }
}

/// Buffers for policy-gradient computations over actions `A`; grows with the largest batch seen.
#[derive(Debug, Clone)]
pub struct PgWorkspace<A: PolicyAction = u8> {
    net: Network,
    /// The action space's width: its action count, or its components.
    width: usize,
    ws: Workspace,
    ws_next: Workspace,
    obs: Vec<f32>,
    next_obs: Vec<f32>,
    actions: Vec<A::Elem>,
    advantages: Vec<f32>,
    returns: Vec<f32>,
}

impl<A: PolicyAction> PgWorkspace<A> {
    /// Buffers for the network of `config`.
    pub fn new(config: &ValidConfig) -> Self {
        let net = config.network().clone();
        Self {
            ws: net.workspace(64),
            ws_next: net.workspace(64),
            net,
            width: match config.env.action_space() {
                envs::ActionSpace::Discrete(n) => n,
                envs::ActionSpace::Box(b) => b.dim(),
            },
            obs: Vec::new(),
            next_obs: Vec::new(),
            actions: Vec::new(),
            advantages: Vec::new(),
            returns: Vec::new(),
        }
    }

    /// The network.
    pub fn net(&self) -> &Network {
        &self.net
    }

    fn ensure_capacity(&mut self, n: usize) {
        if self.ws.capacity() < n {
            let capacity = n.next_power_of_two();
            self.ws = self.net.workspace(capacity);
            self.ws_next = self.net.workspace(capacity);
        }
    }

    /// Forward on `obs`, then the policy-gradient and value losses into the output gradients,
    /// then backward into `grads`.
    fn loss_and_backward(
        &mut self,
        params: &[f32],
        settings: &LossSettings,
        grads: &mut [f32],
    ) -> PgStats {
        let n = self.advantages.len();
        self.net.forward(params, &self.obs, n, &mut self.ws);
        let (logits, d_logits) = self.ws.output_and_grad_mut(0);
        let policy = A::policy_gradient(
            logits,
            self.width,
            &self.actions,
            &self.advantages,
            settings.entropy_coef,
            d_logits,
        );
        let mut value_loss = 0.0;
        if self.net.n_heads() > 1 {
            let (values, d_values) = self.ws.output_and_grad_mut(1);
            value_loss =
                loss::value_regression(values, &self.returns, settings.value_coef, d_values);
        }
        self.net.backward(params, &mut self.ws, grads);
        PgStats {
            policy_loss: policy.loss,
            value_loss,
            entropy: policy.entropy,
            samples: n,
        }
    }
}

#[derive(Debug, Clone, Copy)]
struct LossSettings {
    entropy_coef: f32,
    value_coef: f32,
}

fn standardize(values: &mut [f32]) {
    let n = values.len() as f32;
    if values.len() < 2 {
        return;
    }
    let mean = values.iter().sum::<f32>() / n;
    let var = values.iter().map(|v| (v - mean) * (v - mean)).sum::<f32>() / n;
    // A guard the chapter's code lacked: an episode of equal returns would divide by zero.
    let std = var.sqrt().max(1e-8);
    for v in values {
        *v = (*v - mean) / std;
    }
}

/// What an update changes: the params, and the Adam that steps them.
#[derive(Debug)]
pub struct Trained<'a> {
    /// The params, stepped in place.
    pub params: &'a mut [f32],
    /// Their optimiser.
    pub adam: &'a mut Adam,
}

/// Actor-critic gradient of `rollouts` (in the given order) under `params`, written into `grads`.
pub fn actor_critic_gradient<A: PolicyAction>(
    config: &Config,
    pw: &mut PgWorkspace<A>,
    params: &[f32],
    rollouts: &[&Rollout<A>],
    grads: &mut [f32],
) -> PgStats {
    gae_targets(config, pw, params, rollouts);
    if config.pg.normalize_advantages {
        standardize(&mut pw.advantages);
    }
    let settings = LossSettings {
        entropy_coef: config.pg.entropy_coef,
        value_coef: config.pg.value_coef,
    };
    pw.loss_and_backward(params, &settings, grads)
}

/// The synchronous update of a round's `rollouts` (in actor order): A2C's one Adam step on their
/// actor-critic gradient, or PPO's passes ([`ppo_update`]). `rng` is the learner's own stream
/// (PPO shuffles with it).
pub fn rollout_update<A: PolicyAction>(
    config: &Config,
    pw: &mut PgWorkspace<A>,
    Trained { params, adam }: Trained<'_>,
    rollouts: &[&Rollout<A>],
    rng: &mut impl Rng,
    grads: &mut [f32],
) -> PgStats {
    match &config.ppo {
        Some(ppo) => ppo_update(
            config,
            ppo,
            pw,
            Trained { params, adam },
            rollouts,
            rng,
            grads,
        ),
        None => {
            let stats = actor_critic_gradient(config, pw, params, rollouts, grads);
            adam.step(params, grads);
            stats
        }
    }
}

/// PPO's round on `rollouts`: GAE targets, the acting policy's log-probabilities and values at
/// `params`, then `ppo.epochs` shuffled passes of batches of `ppo.batch_size`, one Adam step
/// each; the passes stop early once one's mean approximate KL exceeds `ppo.target_kl`. ε falls
/// with the learning rate when `ppo.anneal_clip`. Returns the mean over the steps taken.
pub fn ppo_update<A: PolicyAction>(
    config: &Config,
    ppo: &PpoConfig,
    pw: &mut PgWorkspace<A>,
    Trained { params, adam }: Trained<'_>,
    rollouts: &[&Rollout<A>],
    rng: &mut impl Rng,
    grads: &mut [f32],
) -> PgStats {
    let values = gae_targets(config, pw, params, rollouts);
    let n = pw.advantages.len();
    let width = pw.width;
    let (head, action) = (A::head_width(width), A::action_width(width));
    let obs_dim = pw.obs.len() / n;
    // The acting policy: the params every actor of the round acted with (gae_targets' last pass
    // was over the round's observations at them, so its head's output is in ws_next).
    let out = pw.ws_next.output(0);
    let old_log_probs: Vec<f32> = (0..n)
        .map(|i| {
            A::log_prob(
                &out[i * head..(i + 1) * head],
                &pw.actions[i * action..(i + 1) * action],
            )
        })
        .collect();
    let clip = match (ppo.anneal_clip, config.adam().lr_decay) {
        (true, Some(decay)) => ppo.clip * decay.factor(adam.t),
        _ => ppo.clip,
    };
    let mut batch = PpoBatch::<A>::default();
    let mut order: Vec<usize> = (0..n).collect();
    let (mut total, mut steps) = (PgStats::default(), 0usize);
    for _ in 0..ppo.epochs {
        order.shuffle(rng);
        let mut kl_sum = 0.0f32;
        let mut batches = 0usize;
        for indices in order.chunks(ppo.batch_size) {
            batch.gather(pw, indices, obs_dim, &old_log_probs, &values);
            if config.pg.normalize_advantages {
                standardize(&mut batch.advantages);
            }
            let m = indices.len();
            pw.net.forward(params, &batch.obs, m, &mut pw.ws);
            let (logits, d_logits) = pw.ws.output_and_grad_mut(0);
            let surrogate = A::clipped_surrogate(
                logits,
                width,
                &PolicySurrogate {
                    actions: &batch.actions,
                    advantages: &batch.advantages,
                    old_log_probs: &batch.old_log_probs,
                    clip,
                    entropy_coef: config.pg.entropy_coef,
                },
                d_logits,
            );
            let (v, d_v) = pw.ws.output_and_grad_mut(1);
            let coef = config.pg.value_coef;
            let value_loss = match ppo.value_clip {
                Some(c) => loss::clipped_value_regression(
                    v,
                    &batch.old_values,
                    &batch.returns,
                    coef,
                    c,
                    d_v,
                ),
                None => loss::value_regression(v, &batch.returns, coef, d_v),
            };
            pw.net.backward(params, &mut pw.ws, grads);
            adam.step(params, grads);
            total.policy_loss += surrogate.loss;
            total.value_loss += value_loss;
            total.entropy += surrogate.entropy;
            kl_sum += surrogate.approx_kl;
            batches += 1;
            steps += 1;
        }
        if ppo
            .target_kl
            .is_some_and(|target| kl_sum / batches as f32 > target)
        {
            break;
        }
    }
    let k = steps as f32;
    PgStats {
        policy_loss: total.policy_loss / k,
        value_loss: total.value_loss / k,
        entropy: total.entropy / k,
        samples: n,
    }
}

/// One PPO batch, gathered from the round.
#[derive(Debug)]
struct PpoBatch<A: PolicyAction> {
    obs: Vec<f32>,
    actions: Vec<A::Elem>,
    advantages: Vec<f32>,
    returns: Vec<f32>,
    old_log_probs: Vec<f32>,
    old_values: Vec<f32>,
}

impl<A: PolicyAction> Default for PpoBatch<A> {
    fn default() -> Self {
        Self {
            obs: Vec::new(),
            actions: Vec::new(),
            advantages: Vec::new(),
            returns: Vec::new(),
            old_log_probs: Vec::new(),
            old_values: Vec::new(),
        }
    }
}

impl<A: PolicyAction> PpoBatch<A> {
    /// The round's samples at `indices` (the round's arrays are `pw`'s, with the acting
    /// policy's log-probabilities and values).
    fn gather(
        &mut self,
        pw: &PgWorkspace<A>,
        indices: &[usize],
        obs_dim: usize,
        old_log_probs: &[f32],
        old_values: &[f32],
    ) {
        self.obs.clear();
        self.actions.clear();
        self.advantages.clear();
        self.returns.clear();
        self.old_log_probs.clear();
        self.old_values.clear();
        let k = A::action_width(pw.width);
        for &i in indices {
            self.obs
                .extend_from_slice(&pw.obs[i * obs_dim..(i + 1) * obs_dim]);
            self.actions
                .extend_from_slice(&pw.actions[i * k..(i + 1) * k]);
            self.advantages.push(pw.advantages[i]);
            self.returns.push(pw.returns[i]);
            self.old_log_probs.push(old_log_probs[i]);
            self.old_values.push(old_values[i]);
        }
    }
}

/// GAE(λ) advantages and returns of `rollouts` at `params`, with their observations and actions,
/// into `pw` (advantages not normalised); returns V(s) of every sample.
fn gae_targets<A: PolicyAction>(
    config: &Config,
    pw: &mut PgWorkspace<A>,
    params: &[f32],
    rollouts: &[&Rollout<A>],
) -> Vec<f32> {
    let n = fill_samples(pw, rollouts);
    // Values of s and s' at the current params.
    pw.net.forward(params, &pw.next_obs, n, &mut pw.ws_next);
    let next_values: Vec<f32> = pw.ws_next.output(1).to_vec();
    pw.net.forward(params, &pw.obs, n, &mut pw.ws_next);
    let values: Vec<f32> = pw.ws_next.output(1).to_vec();

    let gamma = config.gamma;
    let lambda = config.pg.gae_lambda;
    pw.advantages.clear();
    pw.advantages.resize(n, 0.0);
    let mut offset = 0;
    for rollout in rollouts {
        let m = rollout.n_envs;
        let steps = rollout.n_steps();
        for e in 0..m {
            let mut next_advantage = 0.0f32;
            for t in (0..steps).rev() {
                let i = offset + t * m + e;
                let tr = &rollout.transitions[t * m + e];
                let delta = tr.reward + gamma * tr.discount * next_values[i] - values[i];
                let carry = if tr.episode_end { 0.0 } else { 1.0 };
                next_advantage = delta + gamma * lambda * tr.discount * carry * next_advantage;
                pw.advantages[i] = next_advantage;
            }
        }
        offset += rollout.transitions.len();
    }
    pw.returns.clear();
    pw.returns
        .extend(pw.advantages.iter().zip(&values).map(|(a, v)| a + v));
    values
}

/// IMPALA's learner step on `trajectories` (in arrival order, each acted on at its own params
/// version): V-trace targets and advantages at `params` against the actors' recorded behaviour
/// log-probabilities, then one Adam step on the policy gradient (advantages normalised when
/// `pg.normalize_advantages`), the value regression on the targets and the entropy bonus.
pub fn impala_update<A: PolicyAction>(
    config: &Config,
    impala: &ImpalaConfig,
    pw: &mut PgWorkspace<A>,
    Trained { params, adam }: Trained<'_>,
    trajectories: &[&Rollout<A>],
    grads: &mut [f32],
) -> PgStats {
    vtrace_targets(config, impala, pw, params, trajectories);
    if config.pg.normalize_advantages {
        standardize(&mut pw.advantages);
    }
    let settings = LossSettings {
        entropy_coef: config.pg.entropy_coef,
        value_coef: config.pg.value_coef,
    };
    let stats = pw.loss_and_backward(params, &settings, grads);
    adam.step(params, grads);
    stats
}

/// V-trace targets (into `pw.returns`) and policy-gradient advantages (into `pw.advantages`) of
/// `trajectories` at `params`, with their observations and actions.
fn vtrace_targets<A: PolicyAction>(
    config: &Config,
    impala: &ImpalaConfig,
    pw: &mut PgWorkspace<A>,
    params: &[f32],
    trajectories: &[&Rollout<A>],
) {
    let n = fill_samples(pw, trajectories);
    pw.net.forward(params, &pw.next_obs, n, &mut pw.ws_next);
    let next_values: Vec<f32> = pw.ws_next.output(1).to_vec();
    pw.net.forward(params, &pw.obs, n, &mut pw.ws_next);
    let values = pw.ws_next.output(1);
    let out = pw.ws_next.output(0);
    let (head, action) = (A::head_width(pw.width), A::action_width(pw.width));
    let truncation = Truncation {
        rho_bar: impala.rho_bar,
        c_bar: impala.c_bar,
        lambda: config.pg.gae_lambda,
    };
    pw.advantages.clear();
    pw.advantages.resize(n, 0.0);
    pw.returns.clear();
    pw.returns.resize(n, 0.0);
    let (mut steps, mut targets, mut advantages) = (Vec::new(), Vec::new(), Vec::new());
    let mut offset = 0;
    for trajectory in trajectories {
        let m = trajectory.n_envs;
        let len = trajectory.n_steps();
        for e in 0..m {
            steps.clear();
            for t in 0..len {
                let i = offset + t * m + e;
                let tr = &trajectory.transitions[t * m + e];
                let log_pi = A::log_prob(
                    &out[i * head..(i + 1) * head],
                    &pw.actions[i * action..(i + 1) * action],
                );
                steps.push(VtraceStep {
                    value: values[i],
                    next_value: next_values[i],
                    reward: tr.reward,
                    discount: config.gamma * tr.discount,
                    log_ratio: log_pi - tr.log_prob,
                    episode_end: tr.episode_end,
                });
            }
            targets.resize(len, 0.0);
            advantages.resize(len, 0.0);
            vtrace::vtrace(&steps, truncation, &mut targets, &mut advantages);
            for t in 0..len {
                let i = offset + t * m + e;
                pw.returns[i] = targets[t];
                pw.advantages[i] = advantages[t];
            }
        }
        offset += trajectory.transitions.len();
    }
}

/// The observations, next observations and actions of `rollouts` (in order) into `pw`, which
/// grows to hold them; returns their number.
fn fill_samples<A: PolicyAction>(pw: &mut PgWorkspace<A>, rollouts: &[&Rollout<A>]) -> usize {
    let n: usize = rollouts.iter().map(|r| r.transitions.len()).sum();
    assert!(n > 0, "empty rollouts");
    pw.ensure_capacity(n);
    pw.obs.clear();
    pw.next_obs.clear();
    pw.actions.clear();
    for t in rollouts.iter().flat_map(|r| &r.transitions) {
        pw.obs.extend_from_slice(&t.obs);
        pw.next_obs.extend_from_slice(&t.next_obs);
        t.action.push_into(&mut pw.actions);
    }
    n
}

/// A complete episode as REINFORCE consumes it.
pub type Episode<A = u8> = Vec<Transition<A>>;

/// One REINFORCE update on `episodes` (in the given order): Adam steps on `params`.
pub fn reinforce_update<A: PolicyAction>(
    config: &Config,
    pw: &mut PgWorkspace<A>,
    params: &mut [f32],
    adam: &mut Adam,
    episodes: &[Episode<A>],
    rng: &mut impl Rng,
    grads: &mut [f32],
) -> PgStats {
    let n: usize = episodes.iter().map(Vec::len).sum();
    assert!(n > 0, "no steps");
    pw.ensure_capacity(n);
    let has_value = pw.net.n_heads() > 1;
    let gamma = config.gamma;

    // Values of s (baseline) and of the final observation of truncated episodes (bootstrap).
    let mut all_obs = Vec::with_capacity(n * config.env.obs_dim());
    for t in episodes.iter().flatten() {
        all_obs.extend_from_slice(&t.obs);
    }
    let (values, final_values): (Vec<f32>, Vec<f32>) = if has_value {
        pw.net.forward(params, &all_obs, n, &mut pw.ws_next);
        let values = pw.ws_next.output(1).to_vec();
        // One batched pass over the episodes' final observations (fewer than `n`, so they fit).
        let mut final_obs = Vec::with_capacity(episodes.len() * config.env.obs_dim());
        for e in episodes {
            final_obs.extend_from_slice(&e.last().expect("episodes are not empty").next_obs);
        }
        pw.net
            .forward(params, &final_obs, episodes.len(), &mut pw.ws);
        (values, pw.ws.output(1).to_vec())
    } else {
        (vec![0.0; n], vec![0.0; episodes.len()])
    };

    let mut returns = Vec::with_capacity(n);
    for (episode, &final_value) in episodes.iter().zip(&final_values) {
        let start = returns.len();
        returns.resize(start + episode.len(), 0.0);
        let mut future = final_value;
        for (t, tr) in episode.iter().enumerate().rev() {
            future = tr.reward + gamma * tr.discount * future;
            returns[start + t] = future;
        }
        if config.pg.standardize_returns {
            standardize(&mut returns[start..]);
        }
    }
    let mut advantages: Vec<f32> = if config.pg.baseline {
        returns.iter().zip(&values).map(|(g, v)| g - v).collect()
    } else {
        returns.clone()
    };
    if config.pg.normalize_advantages {
        standardize(&mut advantages);
    }

    let mut order: Vec<usize> = (0..n).collect();
    let chunk = if config.pg.batch_size == 0 {
        n
    } else {
        order.shuffle(rng);
        config.pg.batch_size
    };
    let settings = LossSettings {
        entropy_coef: config.pg.entropy_coef,
        value_coef: config.pg.value_coef,
    };
    let transitions: Vec<&Transition<A>> = episodes.iter().flatten().collect();
    let mut total = PgStats::default();
    let mut chunks = 0;
    for indices in order.chunks(chunk) {
        pw.obs.clear();
        pw.actions.clear();
        pw.advantages.clear();
        pw.returns.clear();
        for &i in indices {
            pw.obs.extend_from_slice(&transitions[i].obs);
            transitions[i].action.push_into(&mut pw.actions);
            pw.advantages.push(advantages[i]);
            pw.returns.push(returns[i]);
        }
        let stats = pw.loss_and_backward(params, &settings, grads);
        adam.step(params, grads);
        total.policy_loss += stats.policy_loss;
        total.value_loss += stats.value_loss;
        total.entropy += stats.entropy;
        chunks += 1;
    }
    let k = chunks as f32;
    PgStats {
        policy_loss: total.policy_loss / k,
        value_loss: total.value_loss / k,
        entropy: total.entropy / k,
        samples: n,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::{Algo, Preset};
    use crate::presets::preset;
    use crate::seeds::{self, Stream};
    use crate::valid_config::valid;

    fn step(reward: f32, discount: f32, end: bool, x: f32) -> Transition {
        Transition {
            obs: [x, 0.0, 0.0, 0.0].into(),
            action: 0,
            log_prob: 0.0,
            reward,
            discount,
            next_obs: [x + 0.01, 0.0, 0.0, 0.0].into(),
            episode_end: end,
        }
    }

    /// GAE against a naive loop over explicit n-step sums (λ = 1, values from the same params).
    #[test]
    fn advantages_match_a_naive_return_computation() {
        let mut config = preset(Algo::A2c, Preset::Tuned, 24);
        config.pg.gae_lambda = 1.0;
        config.pg.normalize_advantages = false;
        config.gamma = 0.9;
        let mut pw = PgWorkspace::<u8>::new(&valid(&config));
        let params = pw.net().init_params(&mut seeds::rng(5, Stream::Init, 0));
        // One env: a termination at t=1, a truncation at t=3, then two steps cut by the rollout.
        let transitions = vec![
            step(1.0, 1.0, false, 0.00),
            step(-1.0, 0.0, true, 0.01),
            step(1.0, 1.0, false, 0.02),
            step(1.0, 1.0, true, 0.03),
            step(1.0, 1.0, false, 0.04),
            step(1.0, 1.0, false, 0.05),
        ];
        let rollout = Rollout {
            actor_idx: 0,
            params_version: 0,
            n_envs: 1,
            transitions: transitions.clone(),
        };
        let mut grads = vec![0.0; pw.net().n_params()];
        actor_critic_gradient(&config, &mut pw, &params, &[&rollout], &mut grads);

        let value = |x: &[f32]| {
            let mut ws = pw.net().workspace(1);
            pw.net().forward(&params, x, 1, &mut ws);
            ws.output(1)[0]
        };
        let g = 0.9f32;
        let v: Vec<f32> = transitions.iter().map(|t| value(&t.obs)).collect();
        let boot_3 = value(&transitions[3].next_obs);
        let boot_5 = value(&transitions[5].next_obs);
        let expected_returns = [
            1.0 - g,
            -1.0,
            1.0 + g * (1.0 + g * boot_3),
            1.0 + g * boot_3,
            1.0 + g * (1.0 + g * boot_5),
            1.0 + g * boot_5,
        ];
        for t in 0..6 {
            let expected_advantage = expected_returns[t] - v[t];
            assert!(
                (pw.advantages[t] - expected_advantage).abs() < 1e-5,
                "t={t}: {} vs {expected_advantage}",
                pw.advantages[t]
            );
            assert!((pw.returns[t] - expected_returns[t]).abs() < 1e-5);
        }
    }

    /// A round of two envs with mixed actions, rewards, a termination and a truncation.
    fn mixed_rollout() -> Rollout {
        let transitions = (0..12)
            .map(|i| {
                let x = i as f32 * 0.07 - 0.4;
                Transition {
                    obs: [x, -x, 0.5 * x, 0.1].into(),
                    action: (i % 3 % 2) as u8,
                    log_prob: 0.0,
                    reward: if i == 7 { -1.0 } else { 1.0 },
                    discount: if i == 7 { 0.0 } else { 1.0 },
                    next_obs: [x + 0.01, -x, 0.5 * x, 0.1].into(),
                    episode_end: i == 7 || i == 10,
                }
            })
            .collect();
        Rollout {
            actor_idx: 0,
            params_version: 0,
            n_envs: 2,
            transitions,
        }
    }

    /// PPO's first step is A2C's: at the acting params every ratio is exactly 1, inside the
    /// clip, so one pass of one batch of the whole round takes A2C's step (up to the order in
    /// which the shuffled batch sums its samples) — for a softmax policy and a Gaussian one.
    #[test]
    fn one_ppo_pass_of_one_batch_is_the_a2c_step() {
        let a2c = preset(Algo::A2c, Preset::Tuned, 24);
        first_ppo_pass_is_the_a2c_step(a2c, mixed_rollout());
        let a2c = crate::presets::preset_for(envs::EnvKind::Pendulum, Algo::A2c, Preset::Tuned, 24);
        first_ppo_pass_is_the_a2c_step(a2c, gaussian_rollout());
    }

    /// [`mixed_rollout`] on Pendulum's three observation values, with torques sampled around 0
    /// (some outside the box: the sample is what the loss sees).
    fn gaussian_rollout() -> Rollout<envs::Continuous> {
        let discrete = mixed_rollout();
        Rollout {
            actor_idx: 0,
            params_version: 0,
            n_envs: 2,
            transitions: discrete
                .transitions
                .iter()
                .enumerate()
                .map(|(i, t)| Transition {
                    obs: envs::Observation::new(&t.obs[..3]),
                    action: envs::Continuous::new(&[(i as f32 - 5.5) * 0.45]),
                    log_prob: 0.0,
                    reward: t.reward,
                    discount: t.discount,
                    next_obs: envs::Observation::new(&t.next_obs[..3]),
                    episode_end: t.episode_end,
                })
                .collect(),
        }
    }

    fn first_ppo_pass_is_the_a2c_step<A: PolicyAction>(mut a2c: Config, rollout: Rollout<A>) {
        a2c.pg.entropy_coef = 0.01;
        a2c.pg.normalize_advantages = true;
        a2c.optim.value_lr = None;
        // One round is the 12-transition rollout, PPO's one batch.
        (a2c.actors, a2c.envs_per_actor, a2c.pg.rollout_len) = (1, 2, 6);
        let mut ppo = a2c.clone();
        ppo.algo = Algo::Ppo;
        ppo.ppo = Some(PpoConfig {
            clip: 0.2,
            epochs: 1,
            batch_size: 12,
            value_clip: Some(0.5),
            target_kl: None,
            // ε falls with the rate where the preset has a falling one (CartPole's).
            anneal_clip: a2c.optim.lr_decay.is_some(),
        });
        let init = PgWorkspace::<A>::new(&valid(&a2c))
            .net()
            .init_params(&mut seeds::rng(5, Stream::Init, 0));
        let mut after = Vec::new();
        for config in [&a2c, &ppo] {
            let mut pw = PgWorkspace::<A>::new(&valid(config));
            let mut params = init.clone();
            let mut adam = Adam::new(params.len(), config.adam()).expect("valid");
            let mut grads = vec![0.0; params.len()];
            let mut rng = seeds::rng(1, Stream::Learner, 0);
            rollout_update(
                config,
                &mut pw,
                Trained {
                    params: &mut params,
                    adam: &mut adam,
                },
                &[&rollout],
                &mut rng,
                &mut grads,
            );
            after.push(params);
        }
        assert_ne!(after[0], init, "the step moved the params");
        for (j, (a, p)) in after[0].iter().zip(&after[1]).enumerate() {
            assert!(
                (a - p).abs() <= 1e-6 * (1.0 + a.abs()),
                "param {j}: A2C {a}, PPO {p}"
            );
        }
    }

    /// The Gaussian policy's actor-critic gradient where the network's outputs meet the losses
    /// (the means, the free log σ, the value) is the central difference of its loss, the round's
    /// advantages and returns held fixed: every param of both heads' last layers, which no ReLU
    /// follows (the losses themselves are checked against f64 finite differences in `nn`, the
    /// backward pass through the hidden layers by `nn`'s network checks).
    #[test]
    fn the_gaussian_actor_critic_gradient_is_its_loss_s_finite_difference() {
        let mut config =
            crate::presets::preset_for(envs::EnvKind::Pendulum, Algo::A2c, Preset::Tuned, 8);
        config.pg.entropy_coef = 0.05;
        (config.actors, config.envs_per_actor, config.pg.rollout_len) = (1, 2, 6);
        let mut pw = PgWorkspace::<envs::Continuous>::new(&valid(&config));
        let params = pw.net().init_params(&mut seeds::rng(3, Stream::Init, 0));
        let rollout = gaussian_rollout();
        let net = pw.net().clone();
        let last = |head: usize| net.head_layers(head).last().expect("a layer").range();
        let checked: Vec<usize> = last(0)
            .chain(net.head_free_params(0))
            .chain(last(1))
            .collect();
        assert_eq!(checked.len(), (8 + 1) + 1 + (8 + 1));
        let mut grads = vec![0.0; params.len()];
        actor_critic_gradient(&config, &mut pw, &params, &[&rollout], &mut grads);
        let settings = LossSettings {
            entropy_coef: config.pg.entropy_coef,
            value_coef: config.pg.value_coef,
        };
        let mut scratch = vec![0.0; params.len()];
        let mut loss_at = |p: &[f32]| {
            let stats = pw.loss_and_backward(p, &settings, &mut scratch);
            f64::from(stats.policy_loss) + f64::from(stats.value_loss)
        };
        let h = 1e-2f32;
        for &j in &checked {
            let (mut up, mut down) = (params.clone(), params.clone());
            up[j] += h;
            down[j] -= h;
            let numeric = (loss_at(&up) - loss_at(&down)) / (2.0 * f64::from(h));
            let analytic = f64::from(grads[j]);
            assert!(
                (numeric - analytic).abs() <= 1e-3 * analytic.abs().max(1e-1),
                "param {j}: analytic {analytic}, numeric {numeric}"
            );
        }
    }

    /// Later passes move the policy away from the acting one; a target KL cuts them short.
    #[test]
    fn ppo_passes_stay_near_the_acting_policy_and_stop_at_the_target_kl() {
        let mut config = preset(Algo::Ppo, Preset::Tuned, 24);
        config.actors = 1;
        config.envs_per_actor = 2;
        config.pg.rollout_len = 6;
        let base = PpoConfig {
            clip: 0.2,
            epochs: 30,
            batch_size: 4,
            value_clip: None,
            target_kl: None,
            anneal_clip: false,
        };
        let rollout = mixed_rollout();
        let kl_after = |ppo: PpoConfig| {
            let mut config = config.clone();
            config.ppo = Some(ppo);
            let mut pw = PgWorkspace::<u8>::new(&valid(&config));
            let mut params = pw.net().init_params(&mut seeds::rng(2, Stream::Init, 0));
            let before = params.clone();
            let mut adam = Adam::new(params.len(), config.adam()).expect("valid");
            let mut grads = vec![0.0; params.len()];
            let mut rng = seeds::rng(1, Stream::Learner, 0);
            rollout_update(
                &config,
                &mut pw,
                Trained {
                    params: &mut params,
                    adam: &mut adam,
                },
                &[&rollout],
                &mut rng,
                &mut grads,
            );
            // KL(π_before ‖ π_after) over the round's states.
            let n_actions = 2;
            let mut ws = pw.net().workspace(rollout.transitions.len());
            let mut kl = 0.0f32;
            let obs: Vec<f32> = rollout
                .transitions
                .iter()
                .flat_map(|t| t.obs.iter().copied())
                .collect();
            let n = rollout.transitions.len();
            let mut logits = Vec::new();
            for p in [&before, &params] {
                pw.net().forward(p, &obs, n, &mut ws);
                logits.push(ws.output(0).to_vec());
            }
            for i in 0..n {
                let (mut lp, mut lq) = ([0.0f32; 2], [0.0f32; 2]);
                loss::log_softmax(&logits[0][i * n_actions..(i + 1) * n_actions], &mut lp);
                loss::log_softmax(&logits[1][i * n_actions..(i + 1) * n_actions], &mut lq);
                kl += (0..n_actions)
                    .map(|k| lp[k].exp() * (lp[k] - lq[k]))
                    .sum::<f32>();
            }
            kl / n as f32
        };
        let free = kl_after(base);
        let early = kl_after(PpoConfig {
            target_kl: Some(1e-4),
            ..base
        });
        assert!(free > 0.0 && early > 0.0, "{free} {early}");
        assert!(
            early < free,
            "the target KL stops the passes early: {early} against {free}"
        );
    }

    /// `rollout` with every log-probability the one `params` give its action (on-policy data).
    fn acted_on(config: &Config, params: &[f32], mut rollout: Rollout) -> Rollout {
        let pw = PgWorkspace::<u8>::new(&valid(config));
        let mut ws = pw.net().workspace(1);
        for t in &mut rollout.transitions {
            pw.net().forward(params, &t.obs, 1, &mut ws);
            let mut log_pi = [0.0f32; 2];
            loss::log_softmax(ws.output(0), &mut log_pi);
            t.log_prob = log_pi[usize::from(t.action)];
        }
        rollout
    }

    /// On-policy data: V-trace's targets are GAE(λ)'s returns, for any λ.
    #[test]
    fn on_policy_vtrace_targets_are_the_gae_returns() {
        let mut config = preset(Algo::Impala, Preset::Tuned, 24);
        config.gamma = 0.9;
        config.pg.gae_lambda = 0.8;
        let impala = config.impala.expect("IMPALA's settings");
        let params = PgWorkspace::<u8>::new(&valid(&config))
            .net()
            .init_params(&mut seeds::rng(3, Stream::Init, 0));
        let rollout = acted_on(&config, &params, mixed_rollout());
        let mut gae = PgWorkspace::<u8>::new(&valid(&config));
        gae_targets(&config, &mut gae, &params, &[&rollout]);
        let mut vt = PgWorkspace::<u8>::new(&valid(&config));
        vtrace_targets(&config, &impala, &mut vt, &params, &[&rollout]);
        for (i, (g, v)) in gae.returns.iter().zip(&vt.returns).enumerate() {
            assert!(
                (g - v).abs() <= 1e-5 * (1.0 + g.abs()),
                "sample {i}: GAE {g}, V-trace {v}"
            );
        }
    }

    /// On-policy data with λ = 1: IMPALA's learner step is A2C's (the same advantages, targets
    /// and loss).
    #[test]
    fn an_on_policy_impala_step_is_the_a2c_step() {
        let mut a2c = preset(Algo::A2c, Preset::Tuned, 24);
        a2c.pg.entropy_coef = 0.01;
        a2c.pg.gae_lambda = 1.0;
        let mut impala = a2c.clone();
        impala.algo = Algo::Impala;
        impala.impala = Some(ImpalaConfig {
            rho_bar: 1.0,
            c_bar: 1.0,
            batch_trajectories: 1,
        });
        let init = PgWorkspace::<u8>::new(&valid(&a2c))
            .net()
            .init_params(&mut seeds::rng(5, Stream::Init, 0));
        let rollout = acted_on(&a2c, &init, mixed_rollout());
        let mut after = Vec::new();
        for config in [&a2c, &impala] {
            let mut pw = PgWorkspace::<u8>::new(&valid(config));
            let mut params = init.clone();
            let mut adam = Adam::new(params.len(), config.adam()).expect("valid");
            let mut grads = vec![0.0; params.len()];
            match &config.impala {
                Some(settings) => {
                    impala_update(
                        config,
                        settings,
                        &mut pw,
                        Trained {
                            params: &mut params,
                            adam: &mut adam,
                        },
                        &[&rollout],
                        &mut grads,
                    );
                }
                None => {
                    let mut rng = seeds::rng(1, Stream::Learner, 0);
                    rollout_update(
                        config,
                        &mut pw,
                        Trained {
                            params: &mut params,
                            adam: &mut adam,
                        },
                        &[&rollout],
                        &mut rng,
                        &mut grads,
                    );
                }
            }
            after.push(params);
        }
        assert_ne!(after[0], init, "the step moved the params");
        for (j, (a, p)) in after[0].iter().zip(&after[1]).enumerate() {
            assert!(
                (a - p).abs() <= 1e-6 * (1.0 + a.abs()),
                "param {j}: A2C {a}, IMPALA {p}"
            );
        }
    }

    /// Off-policy data: a behaviour policy that made the actions likelier than π does weighs
    /// them less (ratios below 1, which ρ̄ = 1 leaves as they are); one that made them less
    /// likely has its ratios truncated back to 1 (the on-policy step).
    #[test]
    fn impala_reads_the_behaviour_log_probabilities() {
        let config = preset(Algo::Impala, Preset::Tuned, 24);
        let impala = config.impala.expect("IMPALA's settings");
        let init = PgWorkspace::<u8>::new(&valid(&config))
            .net()
            .init_params(&mut seeds::rng(5, Stream::Init, 0));
        let on = acted_on(&config, &init, mixed_rollout());
        let shifted = |by: f32| {
            let mut r = on.clone();
            for t in &mut r.transitions {
                t.log_prob += by;
            }
            r
        };
        let step = |rollout: &Rollout| {
            let mut pw = PgWorkspace::<u8>::new(&valid(&config));
            let mut params = init.clone();
            let mut adam = Adam::new(params.len(), config.adam()).expect("valid");
            let mut grads = vec![0.0; params.len()];
            impala_update(
                &config,
                &impala,
                &mut pw,
                Trained {
                    params: &mut params,
                    adam: &mut adam,
                },
                &[rollout],
                &mut grads,
            );
            grads
        };
        assert_ne!(step(&on), step(&shifted(0.7)));
        assert_eq!(step(&on), step(&shifted(-0.7)));
    }

    #[test]
    fn reinforce_standardises_returns_per_episode() {
        let mut config = preset(Algo::Reinforce, Preset::Paper, 24);
        config.pg.batch_size = 0;
        let mut pw = PgWorkspace::<u8>::new(&valid(&config));
        let mut params = pw.net().init_params(&mut seeds::rng(0, Stream::Init, 0));
        let mut adam = Adam::new(params.len(), config.adam()).expect("valid");
        let episode: Episode = vec![
            step(1.0, 1.0, false, 0.0),
            step(1.0, 1.0, false, 0.01),
            step(-100.0, 0.0, true, 0.02),
        ];
        let mut grads = vec![0.0; params.len()];
        let before = params.clone();
        let stats = reinforce_update(
            &config,
            &mut pw,
            &mut params,
            &mut adam,
            &[episode],
            &mut seeds::rng(0, Stream::Learner, 0),
            &mut grads,
        );
        assert_eq!(stats.samples, 3);
        let mean: f32 = pw.advantages.iter().sum::<f32>() / 3.0;
        assert!(
            mean.abs() < 1e-5,
            "standardised advantages have mean 0: {:?}",
            pw.advantages
        );
        assert_ne!(before, params);
    }
}
