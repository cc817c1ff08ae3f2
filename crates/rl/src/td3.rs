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

use crate::continuous::{TwinCritics, box_space, polyak, standard_normal};
use crate::off_policy_state::{AdamMoments, OffPolicyState};
use crate::replay::SampledBatch;
use crate::seeds::{self, Stream};
use crate::valid_config::ValidConfig;

/// TD3's critic target `r + γd·Q̄` (`discount` is `γd`, `next_q` the pessimistic of the two
/// target critics at the smoothed action).
pub fn td3_target(reward: f32, discount: f32, next_q: f32) -> f32 {
    reward + discount * next_q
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
/// critics, the actor's Adam, a batch's buffers, its own random stream.
#[derive(Debug, Clone)]
pub struct Td3Learner {
    actor: Network,
    actor_params: Vec<f32>,
    actor_target: Vec<f32>,
    critics: TwinCritics,
    actor_adam: Adam,
    ws_actor: Workspace,
    ws_next: Workspace,
    actor_grads: Vec<f32>,
    actions: Vec<f32>,
    next_q: Vec<f32>,
    q: Vec<f32>,
    targets: Vec<f32>,
    d_actions: Vec<f32>,
    d_pre: Vec<f32>,
    rng: Pcg64Mcg,
    gamma: f32,
    tau: f32,
    policy_delay: u64,
    target_noise: f32,
    target_noise_clip: f32,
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
        let batch = td3.batch_size.max(1);
        let dim = box_space(config).dim();
        let buf = |width: usize| vec![0.0; batch * width];
        Self {
            critics: TwinCritics::new(config, &actor_adam, batch),
            actor_adam,
            ws_actor: actor.workspace(batch),
            ws_next: actor.workspace(batch),
            actor_grads: vec![0.0; actor.n_params()],
            actions: buf(dim),
            next_q: buf(1),
            q: buf(1),
            targets: buf(1),
            d_actions: buf(dim),
            d_pre: buf(dim),
            rng: seeds::rng(config.seed, Stream::Learner, 0),
            gamma: config.gamma,
            tau: td3.tau,
            policy_delay: td3.policy_delay as u64,
            target_noise: td3.target_noise,
            target_noise_clip: td3.target_noise_clip,
            dim,
            learner_steps: 0,
            actor_loss: 0.0,
            actor_target: params.clone(),
            actor_params: params,
            actor,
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

    /// The actor's Adam.
    pub fn actor_adam(&self) -> &Adam {
        &self.actor_adam
    }

    /// The learner's random stream.
    pub fn rng(&self) -> &Pcg64Mcg {
        &self.rng
    }

    /// The critics with their Adam, and the target actor.
    pub fn state(&self) -> OffPolicyState {
        self.critics.state(Some(self.actor_target.clone()), None)
    }

    /// Goes on from a checkpoint ([`crate::off_policy::OffPolicyLearner::restore`]). The last
    /// actor loss (a figure of the log only) starts at 0 again.
    pub fn restore(
        &mut self,
        params: &[f32],
        adam: &AdamMoments,
        rng: Pcg64Mcg,
        learner_steps: u64,
        state: &OffPolicyState,
    ) {
        self.actor_params.copy_from_slice(params);
        adam.restore_into(&mut self.actor_adam);
        self.rng = rng;
        self.learner_steps = learner_steps;
        self.critics.restore(state);
        if let Some(target) = &state.actor_target {
            self.actor_target.copy_from_slice(target);
        }
    }

    /// One learner step on `batch` (at most the configured batch size).
    pub fn step(&mut self, batch: &SampledBatch<Continuous>) -> Td3StepStats {
        let n = batch.len();
        assert!(n > 0 && n <= self.targets.len(), "batch size");
        let (dim, inv_n) = (self.dim, 1.0 / n as f32);
        let nd = n * dim;
        self.learner_steps += 1;

        // 1. The target from the target critics at the target actor's smoothed action.
        self.actor
            .forward(&self.actor_target, &batch.next_obs, n, &mut self.ws_next);
        for (k, a) in self.actions[..nd].iter_mut().enumerate() {
            let noise = self.target_noise * standard_normal(&mut self.rng);
            *a = smoothed(
                self.ws_next.output(0)[k].tanh(),
                noise,
                self.target_noise_clip,
            );
        }
        self.critics
            .target_min(&batch.next_obs, &self.actions[..nd], n, &mut self.next_q);
        for i in 0..n {
            self.targets[i] = td3_target(
                batch.rewards[i],
                self.gamma * batch.discounts[i],
                self.next_q[i],
            );
        }

        // 2. The critics on the batch's own actions.
        let (critic_loss, mean_q) =
            self.critics
                .regress(&batch.obs, &batch.actions, &self.targets[..n], 1.0);

        // 3. The delayed actor step through the first critic, then the targets.
        if self.learner_steps.is_multiple_of(self.policy_delay) {
            self.actor
                .forward(&self.actor_params, &batch.obs, n, &mut self.ws_actor);
            let pre = &self.ws_actor.output(0)[..nd];
            for (a, u) in self.actions[..nd].iter_mut().zip(pre) {
                *a = u.tanh();
            }
            self.d_pre[..nd].copy_from_slice(pre);
            self.critics.action_gradient(
                &batch.obs,
                &self.actions[..nd],
                false,
                &mut self.q[..n],
                &mut self.d_actions[..nd],
            );
            self.actor_loss = -self.q[..n].iter().sum::<f32>() * inv_n;
            let (_, d_out) = self.ws_actor.output_and_grad_mut(0);
            loss::tanh_action_backward(&self.d_pre[..nd], &self.d_actions[..nd], d_out);
            self.actor.backward(
                &self.actor_params,
                &mut self.ws_actor,
                &mut self.actor_grads,
            );
            self.actor_adam
                .step(&mut self.actor_params, &self.actor_grads);
            self.critics.update_targets(self.tau);
            polyak(&mut self.actor_target, &self.actor_params, self.tau);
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
    use crate::presets::preset_for;
    use envs::EnvKind;

    #[test]
    fn the_target_is_the_pessimistic_critic_and_the_smoothing_is_clipped() {
        assert_eq!(td3_target(1.0, 0.9, 2.0), 1.0 + 0.9 * 2.0);
        assert_eq!(td3_target(-4.0, 0.0, 2.0), -4.0);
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
        let mut rng = crate::continuous::learn_one_step_problem(4000, |batch| {
            learner.step(batch).critic_loss
        });
        crate::continuous::assert_acts_near_half(&config, learner.params(), &mut rng);
    }
}
