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
use nn::{Adam, Network, Workspace, loss};
use rand_pcg::Pcg64Mcg;

use crate::continuous::{box_space, standard_normal};
use crate::replay::SampledBatch;
use crate::seeds::{self, Stream};
use crate::valid_config::ValidConfig;

/// SAC's critic target `r + γd·(min(Q̄₁, Q̄₂) − α log π(ã'|s'))` (`discount` is `γd`): the
/// pessimistic of the two target critics at the next state's sampled action, plus its entropy
/// bonus.
pub fn soft_target(
    reward: f32,
    discount: f32,
    next_q: [f32; 2],
    alpha: f32,
    next_log_pi: f32,
) -> f32 {
    reward + discount * (next_q[0].min(next_q[1]) - alpha * next_log_pi)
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

/// The learner of a SAC run: the actor's params (what it publishes), the twin critics and their
/// targets, the temperature, three Adams, the buffers of a batch, its own random stream.
#[derive(Debug, Clone)]
pub struct SacLearner {
    actor: Network,
    critic: Network,
    actor_params: Vec<f32>,
    critic_params: Vec<f32>,
    target_params: Vec<f32>,
    log_alpha: Vec<f32>,
    actor_adam: Adam,
    critic_adam: Adam,
    alpha_adam: Adam,
    ws_actor: Workspace,
    ws_next: Workspace,
    ws_critic: Workspace,
    ws_target: Workspace,
    actor_grads: Vec<f32>,
    critic_grads: Vec<f32>,
    input: Vec<f32>,
    noise: Vec<f32>,
    actions: Vec<f32>,
    log_probs: Vec<f32>,
    targets: Vec<f32>,
    d_actions: Vec<f32>,
    d_log_probs: Vec<f32>,
    rng: Pcg64Mcg,
    gamma: f32,
    tau: f32,
    target_entropy: f32,
    obs_dim: usize,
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
        let critic = config
            .critic()
            .cloned()
            .unwrap_or_else(|| config.network().clone());
        let critic_params = critic.init_params(&mut seeds::rng(config.seed, Stream::Init, 1));
        let batch = sac.batch_size.max(1);
        let dim = box_space(config).dim();
        Self {
            critic_adam: actor_adam.fresh_like(critic.n_params()),
            alpha_adam: actor_adam.fresh_like(1),
            actor_adam,
            ws_actor: actor.workspace(batch),
            ws_next: actor.workspace(batch),
            ws_critic: critic.workspace(batch),
            ws_target: critic.workspace(batch),
            actor_grads: vec![0.0; actor.n_params()],
            critic_grads: vec![0.0; critic.n_params()],
            input: Vec::with_capacity(batch * (config.env.obs_dim() + dim)),
            noise: vec![0.0; batch * dim],
            actions: vec![0.0; batch * dim],
            log_probs: vec![0.0; batch],
            targets: vec![0.0; batch],
            d_actions: vec![0.0; batch * dim],
            d_log_probs: vec![0.0; batch],
            rng: seeds::rng(config.seed, Stream::Learner, 0),
            gamma: config.gamma,
            tau: sac.tau,
            target_entropy: sac.target_entropy.unwrap_or(-(dim as f32)),
            obs_dim: config.env.obs_dim(),
            dim,
            learner_steps: 0,
            log_alpha: vec![sac.init_alpha.ln()],
            target_params: critic_params.clone(),
            critic_params,
            actor_params: params,
            actor,
            critic,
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

    fn draw_noise(&mut self, n: usize) {
        for z in &mut self.noise[..n * self.dim] {
            *z = standard_normal(&mut self.rng);
        }
    }

    /// One learner step on `batch` (at most the configured batch size).
    pub fn step(&mut self, batch: &SampledBatch<Continuous>) -> SacStepStats {
        let n = batch.len();
        assert!(n > 0 && n <= self.log_probs.len(), "batch size");
        let (dim, inv_n) = (self.dim, 1.0 / n as f32);

        // 1. ã, log π(ã|s) on the batch's observations.
        self.actor
            .forward(&self.actor_params, &batch.obs, n, &mut self.ws_actor);
        self.draw_noise(n);
        let pi_noise = self.noise[..n * dim].to_vec();
        let mut pi_actions = vec![0.0; n * dim];
        let mut pi_log_probs = vec![0.0; n];
        gaussian::squashed_sample(
            self.ws_actor.output(0),
            dim,
            &pi_noise,
            &mut pi_actions,
            &mut pi_log_probs,
        );

        // 2. The temperature, toward the target entropy; this step uses α before it moves.
        let alpha = self.alpha();
        let mean_log_pi = pi_log_probs.iter().sum::<f32>() * inv_n;
        let d_log_alpha = -(mean_log_pi + self.target_entropy);
        self.alpha_adam.step(&mut self.log_alpha, &[d_log_alpha]);

        // 3. The target from the target critics at ã' ~ π(·|s').
        self.actor
            .forward(&self.actor_params, &batch.next_obs, n, &mut self.ws_next);
        self.draw_noise(n);
        gaussian::squashed_sample(
            self.ws_next.output(0),
            dim,
            &self.noise[..n * dim],
            &mut self.actions[..n * dim],
            &mut self.log_probs[..n],
        );
        let (next_actions, next_log_probs) = (self.actions.clone(), self.log_probs.clone());
        self.critic_input(&batch.next_obs, &next_actions, n);
        self.critic
            .forward(&self.target_params, &self.input, n, &mut self.ws_target);
        for i in 0..n {
            self.targets[i] = soft_target(
                batch.rewards[i],
                self.gamma * batch.discounts[i],
                [self.ws_target.output(0)[i], self.ws_target.output(1)[i]],
                alpha,
                next_log_probs[i],
            );
        }

        // 4. The critics on the batch's own actions.
        self.critic_input(&batch.obs, &batch.actions, n);
        self.critic
            .forward(&self.critic_params, &self.input, n, &mut self.ws_critic);
        let mut critic_loss = 0.0;
        for head in 0..2 {
            let (out, d_out) = self.ws_critic.output_and_grad_mut(head);
            critic_loss += loss::value_regression(out, &self.targets[..n], 0.5, d_out);
        }
        self.critic.backward(
            &self.critic_params,
            &mut self.ws_critic,
            &mut self.critic_grads,
        );
        self.critic_adam
            .step(&mut self.critic_params, &self.critic_grads);

        // 5. The actor through the updated critics: dL/dã = −d min Q / dã, dL/d log π = α.
        self.critic_input(&batch.obs, &pi_actions, n);
        self.critic
            .forward(&self.critic_params, &self.input, n, &mut self.ws_critic);
        let (q1, q2) = (
            self.ws_critic.output(0).to_vec(),
            self.ws_critic.output(1).to_vec(),
        );
        let mut actor_loss = 0.0;
        let mut mean_q = 0.0;
        for i in 0..n {
            let head = usize::from(q2[i] < q1[i]);
            let q = q1[i].min(q2[i]);
            mean_q += q * inv_n;
            actor_loss += (alpha * pi_log_probs[i] - q) * inv_n;
            self.ws_critic.output_grad_mut(head)[i] = -inv_n;
        }
        self.critic.backward_to_input(
            &self.critic_params,
            &mut self.ws_critic,
            &mut self.critic_grads,
        );
        let width = self.obs_dim + dim;
        let input_grad = self.ws_critic.input_grad();
        for i in 0..n {
            let from = i * width + self.obs_dim;
            self.d_actions[i * dim..(i + 1) * dim].copy_from_slice(&input_grad[from..from + dim]);
            self.d_log_probs[i] = alpha * inv_n;
        }
        let (out, d_out) = self.ws_actor.output_and_grad_mut(0);
        gaussian::squashed_backward(
            out,
            dim,
            &pi_noise,
            &self.d_actions[..n * dim],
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
        for (t, &p) in self.target_params.iter_mut().zip(&self.critic_params) {
            *t += self.tau * (p - *t);
        }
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
    use crate::continuous::deterministic_action;
    use crate::presets::preset_for;
    use crate::transition::Transition;
    use envs::{EnvKind, Observation};
    use rand::RngExt;

    fn sac_config(hidden: usize, batch: usize) -> ValidConfig {
        let mut config = preset_for(EnvKind::Pendulum, Algo::Sac, Preset::Tuned, hidden);
        if let Some(sac) = &mut config.sac {
            sac.batch_size = batch;
        }
        ValidConfig::new(config).expect("a valid SAC config")
    }

    #[test]
    fn the_target_is_the_pessimistic_critic_with_the_entropy_bonus() {
        // r 1, γd 0.9, critics 2 and 3, α 0.5, log π −1: 1 + 0.9·(2 + 0.5).
        assert_eq!(
            soft_target(1.0, 0.9, [3.0, 2.0], 0.5, -1.0),
            1.0 + 0.9 * 2.5
        );
        // After a termination only the reward counts.
        assert_eq!(soft_target(-4.0, 0.0, [3.0, 2.0], 0.5, -1.0), -4.0);
    }

    /// A one-step problem whose best action is 0.5 whatever the state: the critics learn
    /// `r = −(a − 0.5)²` and the actor, through their gradient in the action, moves its mode
    /// there (a sign error anywhere sends it to a bound).
    #[test]
    fn the_learner_finds_the_best_action_of_a_one_step_problem() {
        let config = sac_config(32, 64);
        let learner_params = initial_params_of(&config);
        let mut learner = SacLearner::new(&config, learner_params);
        let mut rng = seeds::rng(3, Stream::Replay, 0);
        let mut batch = SampledBatch::<Continuous>::default();
        let mut first_loss = None;
        let mut last = None;
        for _ in 0..1500 {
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
            first_loss.get_or_insert(stats.critic_loss);
            last = Some(stats);
        }
        let last = last.expect("steps");
        assert!(
            last.critic_loss < first_loss.expect("a first step") / 10.0,
            "the critics fit the rewards: {first_loss:?} then {last:?}"
        );
        // The mode on fresh states.
        let net = config.network();
        let mut ws = net.workspace(8);
        let obs: Vec<f32> = (0..24).map(|_| rng.random::<f32>() * 2.0 - 1.0).collect();
        net.forward(learner.params(), &obs, 8, &mut ws);
        for i in 0..8 {
            let mut mode = [0.0];
            deterministic_action(&ws.output(0)[i * 2..i * 2 + 2], &mut mode);
            assert!((mode[0] - 0.5).abs() < 0.15, "state {i}: mode {}", mode[0]);
        }
        assert_eq!(learner.learner_steps(), 1500);
    }

    fn initial_params_of(config: &ValidConfig) -> Vec<f32> {
        crate::init::initial_params(config)
    }
}
