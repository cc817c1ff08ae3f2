//! TD3 (Fujimoto et al. 2018): the learner's step on a sampled batch; its actor is
//! [`crate::continuous`]'s, adding Gaussian noise to the deterministic action.
//!
//! The networks: the actor (a trunk, then a deterministic head: `a = tanh(u)` in (−1, 1)) and
//! the twin critics `Q₁, Q₂(s, a)` as SAC's, each with a Polyak target. One learner step, in
//! Stable-Baselines3's order:
//!
//! 1. the target `y = r + γ·d·min Q̄(s', ã')`, `ã' = clip(tanh(ū(s')) + clip(ε, ±c), ±1)` with
//!    `ε ~ N(0, σ̃²)` (target policy smoothing);
//! 2. the critics: `Σ_k mean (Q_k(s, a) − y)²`, one Adam step;
//! 3. every `policy_delay` steps: the actor, `−mean Q₁(s, tanh(u(s)))` through the updated
//!    first critic, one Adam step; then the targets (critics and actor) move: `θ̄ ← (1 − τ) θ̄ + τ θ`.

use envs::Continuous;
use nn::{Adam, Network, Workspace, loss};
use rand_pcg::Pcg64Mcg;

use crate::continuous::{box_space, standard_normal};
use crate::replay::SampledBatch;
use crate::seeds::{self, Stream};
use crate::valid_config::ValidConfig;

/// TD3's critic target `r + γd·min(Q̄₁, Q̄₂)` (`discount` is `γd`).
pub fn td3_target(reward: f32, discount: f32, next_q: [f32; 2]) -> f32 {
    reward + discount * next_q[0].min(next_q[1])
}

/// The target actor's smoothed action: `clip(a + clip(σ̃·ξ, ±c), ±1)`.
pub fn smoothed(action: f32, noise: f32, clip: f32) -> f32 {
    (action + noise.clamp(-clip, clip)).clamp(-1.0, 1.0)
}

/// What one learner step measured.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Td3StepStats {
    /// `Σ_k mean (Q_k − y)²`.
    pub critic_loss: f32,
    /// `−mean Q₁(s, π(s))` of the last actor step.
    pub actor_loss: f32,
    /// Mean of `Q₁(s, a)` on the batch's own actions.
    pub mean_q: f32,
}

/// The learner of a TD3 run: the actor's params (what it publishes) and its target, the twin
/// critics and their targets, two Adams, a batch's buffers, its own random stream.
#[derive(Debug, Clone)]
pub struct Td3Learner {
    actor: Network,
    critic: Network,
    actor_params: Vec<f32>,
    actor_target: Vec<f32>,
    critic_params: Vec<f32>,
    critic_target: Vec<f32>,
    actor_adam: Adam,
    critic_adam: Adam,
    ws_actor: Workspace,
    ws_next: Workspace,
    ws_critic: Workspace,
    ws_target: Workspace,
    actor_grads: Vec<f32>,
    critic_grads: Vec<f32>,
    input: Vec<f32>,
    actions: Vec<f32>,
    targets: Vec<f32>,
    d_actions: Vec<f32>,
    rng: Pcg64Mcg,
    gamma: f32,
    tau: f32,
    policy_delay: u64,
    target_noise: f32,
    target_noise_clip: f32,
    obs_dim: usize,
    dim: usize,
    learner_steps: u64,
    actor_loss: f32,
}

impl Td3Learner {
    /// A learner starting from the actor's `params` (its target equal), the critics from the
    /// run's `Init` stream after the actor's (their targets equal).
    pub fn new(config: &ValidConfig, params: Vec<f32>) -> Self {
        let td3 = config.td3.unwrap_or_default();
        let actor_adam = config.fresh_adam();
        let actor = config.network().clone();
        let critic = config
            .critic()
            .cloned()
            .unwrap_or_else(|| config.network().clone());
        let critic_params = critic.init_params(&mut seeds::rng(config.seed, Stream::Init, 1));
        let batch = td3.batch_size.max(1);
        let dim = box_space(config).dim();
        Self {
            critic_adam: actor_adam.fresh_like(critic.n_params()),
            actor_adam,
            ws_actor: actor.workspace(batch),
            ws_next: actor.workspace(batch),
            ws_critic: critic.workspace(batch),
            ws_target: critic.workspace(batch),
            actor_grads: vec![0.0; actor.n_params()],
            critic_grads: vec![0.0; critic.n_params()],
            input: Vec::with_capacity(batch * (config.env.obs_dim() + dim)),
            actions: vec![0.0; batch * dim],
            targets: vec![0.0; batch],
            d_actions: vec![0.0; batch * dim],
            rng: seeds::rng(config.seed, Stream::Learner, 0),
            gamma: config.gamma,
            tau: td3.tau,
            policy_delay: td3.policy_delay as u64,
            target_noise: td3.target_noise,
            target_noise_clip: td3.target_noise_clip,
            obs_dim: config.env.obs_dim(),
            dim,
            learner_steps: 0,
            actor_loss: 0.0,
            critic_target: critic_params.clone(),
            critic_params,
            actor_target: params.clone(),
            actor_params: params,
            actor,
            critic,
        }
    }

    /// The actor's params.
    pub fn params(&self) -> &[f32] {
        &self.actor_params
    }

    /// Learner (critic) steps taken.
    pub fn learner_steps(&self) -> u64 {
        self.learner_steps
    }

    /// `[obs, action]` per sample into `self.input` (the critics' input).
    fn critic_input(&mut self, obs: &[f32], actions: &[f32], n: usize) {
        self.input.clear();
        for i in 0..n {
            self.input
                .extend_from_slice(&obs[i * self.obs_dim..(i + 1) * self.obs_dim]);
            self.input
                .extend_from_slice(&actions[i * self.dim..(i + 1) * self.dim]);
        }
    }

    /// One learner step on `batch` (at most the configured batch size).
    pub fn step(&mut self, batch: &SampledBatch<Continuous>) -> Td3StepStats {
        let n = batch.len();
        assert!(n > 0 && n <= self.targets.len(), "batch size");
        let (dim, inv_n) = (self.dim, 1.0 / n as f32);
        self.learner_steps += 1;

        // 1. The target from the target critics at the target actor's smoothed action.
        self.actor
            .forward(&self.actor_target, &batch.next_obs, n, &mut self.ws_next);
        for (k, a) in self.actions[..n * dim].iter_mut().enumerate() {
            let noise = self.target_noise * standard_normal(&mut self.rng);
            *a = smoothed(
                self.ws_next.output(0)[k].tanh(),
                noise,
                self.target_noise_clip,
            );
        }
        let next_actions = self.actions[..n * dim].to_vec();
        self.critic_input(&batch.next_obs, &next_actions, n);
        self.critic
            .forward(&self.critic_target, &self.input, n, &mut self.ws_target);
        for i in 0..n {
            self.targets[i] = td3_target(
                batch.rewards[i],
                self.gamma * batch.discounts[i],
                [self.ws_target.output(0)[i], self.ws_target.output(1)[i]],
            );
        }

        // 2. The critics on the batch's own actions.
        self.critic_input(&batch.obs, &batch.actions, n);
        self.critic
            .forward(&self.critic_params, &self.input, n, &mut self.ws_critic);
        let mean_q = self.ws_critic.output(0).iter().sum::<f32>() * inv_n;
        let mut critic_loss = 0.0;
        for head in 0..2 {
            let (out, d_out) = self.ws_critic.output_and_grad_mut(head);
            critic_loss += loss::value_regression(out, &self.targets[..n], 1.0, d_out);
        }
        self.critic.backward(
            &self.critic_params,
            &mut self.ws_critic,
            &mut self.critic_grads,
        );
        self.critic_adam
            .step(&mut self.critic_params, &self.critic_grads);

        // 3. The delayed actor step through the first critic, then the targets.
        if self.learner_steps.is_multiple_of(self.policy_delay) {
            self.actor
                .forward(&self.actor_params, &batch.obs, n, &mut self.ws_actor);
            let pre = self.ws_actor.output(0)[..n * dim].to_vec();
            let pi_actions: Vec<f32> = pre.iter().map(|u| u.tanh()).collect();
            self.critic_input(&batch.obs, &pi_actions, n);
            self.critic
                .forward(&self.critic_params, &self.input, n, &mut self.ws_critic);
            self.actor_loss = -self.ws_critic.output(0).iter().sum::<f32>() * inv_n;
            self.ws_critic.output_grad_mut(0).fill(-inv_n);
            self.critic.backward_to_input(
                &self.critic_params,
                &mut self.ws_critic,
                &mut self.critic_grads,
            );
            let width = self.obs_dim + dim;
            let input_grad = self.ws_critic.input_grad();
            for i in 0..n {
                let from = i * width + self.obs_dim;
                self.d_actions[i * dim..(i + 1) * dim]
                    .copy_from_slice(&input_grad[from..from + dim]);
            }
            let (_, d_out) = self.ws_actor.output_and_grad_mut(0);
            loss::tanh_action_backward(&pre, &self.d_actions[..n * dim], d_out);
            self.actor.backward(
                &self.actor_params,
                &mut self.ws_actor,
                &mut self.actor_grads,
            );
            self.actor_adam
                .step(&mut self.actor_params, &self.actor_grads);
            for (t, &p) in self.critic_target.iter_mut().zip(&self.critic_params) {
                *t += self.tau * (p - *t);
            }
            for (t, &p) in self.actor_target.iter_mut().zip(&self.actor_params) {
                *t += self.tau * (p - *t);
            }
        }
        Td3StepStats {
            critic_loss,
            actor_loss: self.actor_loss,
            mean_q,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::{Algo, Preset};
    use crate::continuous::deterministic_action;
    use crate::presets::preset_for;
    use crate::transition::Transition;
    use envs::{EnvKind, Observation};
    use rand::RngExt;

    #[test]
    fn the_target_is_the_pessimistic_critic_and_the_smoothing_is_clipped() {
        assert_eq!(td3_target(1.0, 0.9, [3.0, 2.0]), 1.0 + 0.9 * 2.0);
        assert_eq!(td3_target(-4.0, 0.0, [3.0, 2.0]), -4.0);
        assert_eq!(smoothed(0.2, 0.9, 0.5), 0.7);
        assert_eq!(smoothed(0.9, 0.3, 0.5), 1.0);
        assert_eq!(smoothed(-0.2, -0.1, 0.5), -0.3);
    }

    /// The one-step problem of SAC's test: the best action is 0.5 whatever the state; the actor,
    /// through the first critic's gradient in the action, moves there.
    #[test]
    fn the_learner_finds_the_best_action_of_a_one_step_problem() {
        let mut config = preset_for(EnvKind::Pendulum, Algo::Td3, Preset::Tuned, 32);
        if let Some(td3) = &mut config.td3 {
            td3.batch_size = 64;
        }
        let config = ValidConfig::new(config).expect("a valid TD3 config");
        let mut learner = Td3Learner::new(&config, crate::init::initial_params(&config));
        let mut rng = seeds::rng(3, Stream::Replay, 0);
        let mut batch = SampledBatch::<Continuous>::default();
        let mut first = None;
        let mut last = None;
        for _ in 0..4000 {
            batch.clear();
            for _ in 0..64 {
                let obs: Vec<f32> = (0..3).map(|_| rng.random::<f32>() * 2.0 - 1.0).collect();
                let a = rng.random::<f32>() * 2.0 - 1.0;
                let t = Transition {
                    obs: Observation::new(&obs),
                    action: Continuous::new(&[a]),
                    log_prob: 0.0,
                    reward: -(a - 0.5) * (a - 0.5),
                    discount: 0.0,
                    next_obs: Observation::new(&obs),
                    episode_end: true,
                };
                batch.push(
                    crate::replay::SampleKey {
                        slot: 0,
                        insertion: 0,
                    },
                    &t,
                    1.0,
                );
            }
            let stats = learner.step(&batch);
            first.get_or_insert(stats.critic_loss);
            last = Some(stats);
        }
        let last = last.expect("steps");
        assert!(
            last.critic_loss < first.expect("a first step") / 10.0,
            "the critics fit the rewards: {first:?} then {last:?}"
        );
        let net = config.network();
        let mut ws = net.workspace(8);
        let obs: Vec<f32> = (0..24).map(|_| rng.random::<f32>() * 2.0 - 1.0).collect();
        net.forward(learner.params(), &obs, 8, &mut ws);
        for i in 0..8 {
            let mut action = [0.0];
            deterministic_action(&ws.output(0)[i..i + 1], &mut action);
            assert!(
                (action[0] - 0.5).abs() < 0.15,
                "state {i}: action {}",
                action[0]
            );
        }
    }
}
