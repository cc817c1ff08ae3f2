//! Soft actor-critic (Haarnoja et al. 2018, with the temperature learned as in their second
//! paper): the learner's step on a sampled batch (its actor is [`crate::continuous`]'s, sampling
//! a tanh-squashed Gaussian).
//!
//! The networks: the actor (the run's acting network: a trunk, then a Gaussian head whose log
//! standard deviations come from the state) and the twin critics `Q₁, Q₂(s, a)` (one network,
//! no shared layer, two value heads over the observation followed by the action), with Polyak
//! targets. Actions live in the policy's space (−1, 1) in transitions and critics; an env gets
//! them scaled to its bounds. One learner step, in Stable-Baselines3's order:
//!
//! 1. `ã, log π(ã|s)` sampled on the batch's observations;
//! 2. the temperature: `log α −= lr·∇(−log α·(log π + H̄))`, `H̄ = −dim(A)` unless the config
//!    sets it (the step's α is the one before this update);
//! 3. the target `y = r + γ·d·(min Q̄(s', ã') − α log π(ã'|s'))`, `ã'` sampled anew;
//! 4. the critics: `½ Σ_k mean (Q_k(s, a) − y)²`, one Adam step;
//! 5. the actor: `mean (α log π(ã|s) − min_k Q_k(s, ã))` through the updated critics, whose
//!    gradient in `ã` flows back through the squashed sample, one Adam step;
//! 6. the targets: `Q̄ ← (1 − τ) Q̄ + τ Q`.

use envs::Continuous;
use nn::gaussian;
use nn::{Adam, Network, Workspace};
use rand_pcg::Pcg64Mcg;

use crate::continuous::{TwinCritics, box_space, standard_normal};
use crate::off_policy_state::{AdamMoments, OffPolicyState};
use crate::replay::SampledBatch;
use crate::seeds::{self, Stream};
use crate::valid_config::ValidConfig;

/// SAC's critic target `r + γd·(Q̄ − α log π(ã'|s'))` (`discount` is `γd`, `next_q` the
/// pessimistic of the two target critics at the next state's sampled action), the entropy bonus
/// included.
pub fn soft_target(reward: f32, discount: f32, next_q: f32, alpha: f32, next_log_pi: f32) -> f32 {
    reward + discount * (next_q - alpha * next_log_pi)
}

/// What one learner step measured.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SacStepStats {
    /// `½ Σ_k mean (Q_k − y)²`.
    pub critic_loss: f32,
    /// `mean (α log π − min Q)`.
    pub actor_loss: f32,
    /// The temperature after the step.
    pub alpha: f32,
    /// `−mean log π(ã|s)`: the policy's entropy estimate on the batch.
    pub entropy: f32,
    /// Mean of `min_k Q_k(s, ã)`.
    pub mean_q: f32,
}

/// The learner of a SAC run: the actor's params (what it publishes), the twin critics, the
/// temperature, the actor's and α's Adams, a batch's buffers, its own random stream.
#[derive(Debug, Clone)]
pub struct SacLearner {
    actor: Network,
    actor_params: Vec<f32>,
    critics: TwinCritics,
    log_alpha: Vec<f32>,
    actor_adam: Adam,
    alpha_adam: Adam,
    ws_actor: Workspace,
    ws_next: Workspace,
    actor_grads: Vec<f32>,
    noise: Vec<f32>,
    pi_noise: Vec<f32>,
    actions: Vec<f32>,
    pi_actions: Vec<f32>,
    log_probs: Vec<f32>,
    pi_log_probs: Vec<f32>,
    next_q: Vec<f32>,
    q: Vec<f32>,
    targets: Vec<f32>,
    d_actions: Vec<f32>,
    d_log_probs: Vec<f32>,
    rng: Pcg64Mcg,
    gamma: f32,
    tau: f32,
    target_entropy: f32,
    dim: usize,
    learner_steps: u64,
}

impl SacLearner {
    /// A learner starting from the actor's `params`; the critics from the run's `Init` stream
    /// after the actor's, their targets equal to them, α at `sac.init_alpha`.
    pub fn new(config: &ValidConfig, params: Vec<f32>) -> Self {
        let sac = config.sac.unwrap_or_default();
        let actor_adam = config.fresh_adam();
        let actor = config.network().clone();
        let batch = sac.batch_size.max(1);
        let dim = box_space(config).dim();
        let buf = |width: usize| vec![0.0; batch * width];
        Self {
            critics: TwinCritics::new(config, &actor_adam, batch),
            alpha_adam: actor_adam.fresh_like(1),
            actor_adam,
            ws_actor: actor.workspace(batch),
            ws_next: actor.workspace(batch),
            actor_grads: vec![0.0; actor.n_params()],
            noise: buf(dim),
            pi_noise: buf(dim),
            actions: buf(dim),
            pi_actions: buf(dim),
            log_probs: buf(1),
            pi_log_probs: buf(1),
            next_q: buf(1),
            q: buf(1),
            targets: buf(1),
            d_actions: buf(dim),
            d_log_probs: buf(1),
            rng: seeds::rng(config.seed, Stream::Learner, 0),
            gamma: config.gamma,
            tau: sac.tau,
            target_entropy: sac.target_entropy.unwrap_or(-(dim as f32)),
            dim,
            learner_steps: 0,
            log_alpha: vec![sac.init_alpha.ln()],
            actor_params: params,
            actor,
        }
    }

    /// The actor's params.
    pub fn params(&self) -> &[f32] {
        &self.actor_params
    }

    /// Learner steps taken.
    pub fn learner_steps(&self) -> u64 {
        self.learner_steps
    }

    /// The temperature α.
    pub fn alpha(&self) -> f32 {
        self.log_alpha[0].exp()
    }

    /// The actor's Adam.
    pub fn actor_adam(&self) -> &Adam {
        &self.actor_adam
    }

    /// The learner's random stream.
    pub fn rng(&self) -> &Pcg64Mcg {
        &self.rng
    }

    /// The critics and the temperature, with their Adams.
    pub fn state(&self) -> OffPolicyState {
        let temperature = (self.log_alpha[0], AdamMoments::of(&self.alpha_adam));
        self.critics.state(None, Some(temperature))
    }

    /// Goes on from a checkpoint ([`crate::off_policy::OffPolicyLearner::restore`]).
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
        if let Some((log_alpha, moments)) = &state.temperature {
            self.log_alpha[0] = *log_alpha;
            moments.restore_into(&mut self.alpha_adam);
        }
    }

    /// One learner step on `batch` (at most the configured batch size).
    pub fn step(&mut self, batch: &SampledBatch<Continuous>) -> SacStepStats {
        let n = batch.len();
        assert!(n > 0 && n <= self.targets.len(), "batch size");
        let (dim, inv_n) = (self.dim, 1.0 / n as f32);
        let nd = n * dim;

        // 1. ã, log π(ã|s) on the batch's observations.
        self.actor
            .forward(&self.actor_params, &batch.obs, n, &mut self.ws_actor);
        for z in &mut self.pi_noise[..nd] {
            *z = standard_normal(&mut self.rng);
        }
        gaussian::squashed_sample(
            self.ws_actor.output(0),
            dim,
            &self.pi_noise[..nd],
            &mut self.pi_actions[..nd],
            &mut self.pi_log_probs[..n],
        );

        // 2. The temperature, toward the target entropy; this step uses α before it moves.
        let alpha = self.alpha();
        let mean_log_pi = self.pi_log_probs[..n].iter().sum::<f32>() * inv_n;
        let d_log_alpha = -(mean_log_pi + self.target_entropy);
        self.alpha_adam.step(&mut self.log_alpha, &[d_log_alpha]);

        // 3. The target from the target critics at ã' ~ π(·|s').
        self.actor
            .forward(&self.actor_params, &batch.next_obs, n, &mut self.ws_next);
        for z in &mut self.noise[..nd] {
            *z = standard_normal(&mut self.rng);
        }
        gaussian::squashed_sample(
            self.ws_next.output(0),
            dim,
            &self.noise[..nd],
            &mut self.actions[..nd],
            &mut self.log_probs[..n],
        );
        self.critics
            .target_min(&batch.next_obs, &self.actions[..nd], n, &mut self.next_q);
        for i in 0..n {
            self.targets[i] = soft_target(
                batch.rewards[i],
                self.gamma * batch.discounts[i],
                self.next_q[i],
                alpha,
                self.log_probs[i],
            );
        }

        // 4. The critics on the batch's own actions.
        let (critic_loss, _) =
            self.critics
                .regress(&batch.obs, &batch.actions, &self.targets[..n], 0.5);

        // 5. The actor through the updated critics: dL/dã = −d min Q / dã, dL/d log π = α.
        self.critics.action_gradient(
            &batch.obs,
            &self.pi_actions[..nd],
            true,
            &mut self.q[..n],
            &mut self.d_actions[..nd],
        );
        let mean_q = self.q[..n].iter().sum::<f32>() * inv_n;
        let actor_loss = alpha * mean_log_pi - mean_q;
        self.d_log_probs[..n].fill(alpha * inv_n);
        let (out, d_out) = self.ws_actor.output_and_grad_mut(0);
        gaussian::squashed_backward(
            out,
            dim,
            &self.pi_noise[..nd],
            &self.d_actions[..nd],
            &self.d_log_probs[..n],
            d_out,
        );
        self.actor.backward(
            &self.actor_params,
            &mut self.ws_actor,
            &mut self.actor_grads,
        );
        self.actor_adam
            .step(&mut self.actor_params, &self.actor_grads);

        // 6. The targets follow.
        self.critics.update_targets(self.tau);
        self.learner_steps += 1;
        SacStepStats {
            critic_loss,
            actor_loss,
            alpha: self.alpha(),
            entropy: -mean_log_pi,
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

    fn sac_config(hidden: usize, batch: usize) -> ValidConfig {
        let mut config = preset_for(EnvKind::Pendulum, Algo::Sac, Preset::Tuned, hidden);
        if let Some(sac) = &mut config.sac {
            sac.batch_size = batch;
        }
        ValidConfig::new(config).expect("a valid SAC config")
    }

    #[test]
    fn the_target_is_the_pessimistic_critic_with_the_entropy_bonus() {
        // r 1, γd 0.9, the pessimistic target critic 2, α 0.5, log π −1: 1 + 0.9·(2 + 0.5).
        assert_eq!(soft_target(1.0, 0.9, 2.0, 0.5, -1.0), 1.0 + 0.9 * 2.5);
        // After a termination only the reward counts.
        assert_eq!(soft_target(-4.0, 0.0, 2.0, 0.5, -1.0), -4.0);
    }

    /// A one-step problem whose best action is 0.5 whatever the state: the critics learn
    /// `r = −(a − 0.5)²` and the actor, through their gradient in the action, moves its mode
    /// there (a sign error anywhere sends it to a bound).
    #[test]
    fn the_learner_finds_the_best_action_of_a_one_step_problem() {
        let config = sac_config(32, 64);
        let mut learner = SacLearner::new(&config, initial_params_of(&config));
        let mut rng = crate::continuous::learn_one_step_problem(1500, |batch| {
            learner.step(batch).critic_loss
        });
        crate::continuous::assert_acts_near_half(&config, learner.params(), &mut rng);
        assert_eq!(learner.learner_steps(), 1500);
    }

    fn initial_params_of(config: &ValidConfig) -> Vec<f32> {
        crate::init::initial_params(config)
    }
}
