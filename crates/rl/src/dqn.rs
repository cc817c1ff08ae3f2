//! The DQN-family learner: DQN, Double DQN, dueling, prioritized — one learner, configured.
//!
//! One learner step on a sampled batch `(s, a, r, d, s')` with weights `w`:
//!
//! ```text
//! a*  = argmax_a Q_online(s', a)    (double)      or    argmax_a Q_target(s', a)
//! y   = r + γ · d · Q_target(s', a*)                     (d = 0 after termination)
//! L   = 1/B Σ w ℓ(Q_online(s, a) - y)                    (squared or Huber)
//! ```
//!
//! then an Adam step on the online params, new priorities `|y - Q(s, a)|` for the sampled keys,
//! and the target update (hard copy every K steps or at episode ends, or soft with τ). The dueling
//! variant only changes the network's head (`V + A - mean_a A`, per state). Truncated transitions
//! have `d = 1` and bootstrap from the true final observation.

use nn::loss::{self, QLoss, QTargets};
use nn::{Adam, Network, Workspace};

use crate::config::{QLossConfig, TargetUpdate};
use crate::replay::SampledBatch;
use crate::valid_config::ValidConfig;

/// What one learner step measured.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DqnStepStats {
    /// The loss before the update.
    pub loss: f32,
    /// Mean Q(s, a) of the batch.
    pub mean_q: f32,
    /// Gradient norm before clipping.
    pub grad_norm: f32,
}

/// The learner's state: online and target params, Adam, buffers.
#[derive(Debug, Clone)]
pub struct DqnLearner {
    net: Network,
    online: Vec<f32>,
    target: Vec<f32>,
    adam: Adam,
    ws_online: Workspace,
    ws_target: Workspace,
    ws_next_online: Workspace,
    grads: Vec<f32>,
    targets: Vec<f32>,
    td_errors: Vec<f32>,
    gamma: f32,
    double: bool,
    loss: QLoss,
    target_update: TargetUpdate,
    learner_steps: u64,
}

impl DqnLearner {
    /// A learner starting from `params` (target = online).
    pub fn new(config: &ValidConfig, params: Vec<f32>) -> Self {
        let net = config.network().clone();
        let batch = config.dqn.batch_size;
        let adam = config.fresh_adam();
        Self {
            ws_online: net.workspace(batch),
            ws_target: net.workspace(batch),
            ws_next_online: net.workspace(batch),
            grads: vec![0.0; net.n_params()],
            targets: vec![0.0; batch],
            td_errors: vec![0.0; batch],
            target: params.clone(),
            online: params,
            adam,
            gamma: config.gamma,
            double: config.dqn.double,
            loss: match config.dqn.loss {
                QLossConfig::Squared => QLoss::Squared,
                QLossConfig::Huber { delta } => QLoss::Huber { delta },
            },
            target_update: config.dqn.target_update,
            learner_steps: 0,
            net,
        }
    }

    /// The online params.
    pub fn params(&self) -> &[f32] {
        &self.online
    }

    /// Learner steps taken (the params version).
    pub fn learner_steps(&self) -> u64 {
        self.learner_steps
    }

    /// The target params.
    pub fn target(&self) -> &[f32] {
        &self.target
    }

    /// The optimiser's state.
    pub fn adam(&self) -> &Adam {
        &self.adam
    }

    /// Puts the learner back where a checkpoint left it: online and target params, Adam's
    /// moments and step, learner steps. The lengths must be this network's (the checkpoint
    /// loader checks them); a mismatch is a bug and panics.
    pub fn restore(&mut self, online: &[f32], target: &[f32], adam: &Adam, learner_steps: u64) {
        self.online.copy_from_slice(online);
        self.target.copy_from_slice(target);
        self.adam.first_moment.copy_from_slice(&adam.first_moment);
        self.adam.second_moment.copy_from_slice(&adam.second_moment);
        self.adam.t = adam.t;
        self.learner_steps = learner_steps;
    }

    /// TD errors `y - Q(s, a)` of the last step's batch, for priority updates.
    pub fn td_errors(&self) -> &[f32] {
        &self.td_errors
    }

    /// One learner step on `batch`.
    pub fn step(&mut self, batch: &SampledBatch) -> DqnStepStats {
        let n = batch.len();
        assert!(n > 0 && n <= self.targets.len(), "batch size");
        let n_actions = self.net.spec().heads[0].kind.output_len();

        self.net
            .forward(&self.target, &batch.next_obs, n, &mut self.ws_target);
        if self.double {
            self.net
                .forward(&self.online, &batch.next_obs, n, &mut self.ws_next_online);
        }
        let q_next_target = self.ws_target.output(0);
        for i in 0..n {
            let row = &q_next_target[i * n_actions..(i + 1) * n_actions];
            let next_value = if self.double {
                let online_row = &self.ws_next_online.output(0)[i * n_actions..(i + 1) * n_actions];
                row[usize::from(crate::actor::greedy(online_row))]
            } else {
                row.iter().copied().fold(f32::NEG_INFINITY, f32::max)
            };
            self.targets[i] = batch.rewards[i] + self.gamma * batch.discounts[i] * next_value;
        }

        self.net
            .forward(&self.online, &batch.obs, n, &mut self.ws_online);
        let (q, d_q) = self.ws_online.output_and_grad_mut(0);
        let mean_q = (0..n)
            .map(|i| q[i * n_actions + batch.actions[i] as usize])
            .sum::<f32>()
            / n as f32;
        let loss = loss::q_regression(
            q,
            n_actions,
            QTargets {
                actions: &batch.actions,
                targets: &self.targets[..n],
                weights: Some(&batch.weights),
            },
            self.loss,
            d_q,
            &mut self.td_errors[..n],
        );
        self.net
            .backward(&self.online, &mut self.ws_online, &mut self.grads);
        let stats = self.adam.step(&mut self.online, &self.grads);
        self.learner_steps += 1;

        match self.target_update {
            TargetUpdate::Period { learner_steps } => {
                if self.learner_steps.is_multiple_of(learner_steps) {
                    self.target.copy_from_slice(&self.online);
                }
            }
            TargetUpdate::Soft { tau } => {
                for (t, o) in self.target.iter_mut().zip(&self.online) {
                    *t = tau * o + (1.0 - tau) * *t;
                }
            }
            TargetUpdate::EpisodeEnd => {}
        }
        DqnStepStats {
            loss,
            mean_q,
            grad_norm: stats.grad_norm,
        }
    }

    /// An episode ended on some actor: the chapter's target update copies the online params.
    pub fn on_episode_end(&mut self) {
        if self.target_update == TargetUpdate::EpisodeEnd {
            self.target.copy_from_slice(&self.online);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::{Algo, Preset};
    use crate::presets::preset;
    use crate::replay::SampleKey;
    use crate::seeds::{self, Stream};
    use crate::transition::Transition;
    use crate::valid_config::valid;

    fn batch_of(transitions: &[Transition]) -> SampledBatch {
        let mut batch = SampledBatch::default();
        for (i, t) in transitions.iter().enumerate() {
            batch.push(
                SampleKey {
                    slot: i as u32,
                    insertion: i as u64,
                },
                t,
                1.0,
            );
        }
        batch
    }

    #[test]
    fn targets_bootstrap_through_truncation_but_not_termination() {
        let mut config = preset(Algo::Ddqn, Preset::Tuned, 24);
        config.dqn.batch_size = 2;
        let net = Network::new(config.net_spec()).expect("valid");
        let params = net.init_params(&mut seeds::rng(3, Stream::Init, 0));
        let mut learner = DqnLearner::new(&valid(&config), params.clone());
        let obs = [0.01, 0.02, 0.03, 0.04];
        let next_obs = [0.05, 0.1, -0.02, 0.3];
        let truncated = Transition {
            obs: obs.into(),
            action: 0,
            log_prob: 0.0,
            reward: 1.0,
            discount: 1.0,
            next_obs: next_obs.into(),
            episode_end: true,
        };
        let terminated = Transition {
            discount: 0.0,
            ..truncated
        };
        learner.step(&batch_of(&[truncated, terminated]));

        // Expected targets from the initial params (online = target before the step).
        let mut ws = net.workspace(1);
        net.forward(&params, &next_obs, 1, &mut ws);
        let q_next = ws.output(0).to_vec();
        let a_star = crate::actor::greedy(&q_next) as usize;
        let expected = 1.0 + config.gamma * q_next[a_star];
        assert!((learner.targets[0] - expected).abs() < 1e-6);
        assert_eq!(learner.targets[1], 1.0);
    }

    #[test]
    fn learning_reduces_the_td_error_on_a_fixed_batch() {
        let mut config = preset(Algo::Dqn, Preset::Tuned, 32);
        config.dqn.batch_size = 8;
        config.dqn.target_update = TargetUpdate::Period {
            learner_steps: 1_000_000,
        };
        let net = Network::new(config.net_spec()).expect("valid");
        let params = net.init_params(&mut seeds::rng(1, Stream::Init, 0));
        let mut learner = DqnLearner::new(&valid(&config), params);
        let transitions: Vec<Transition> = (0..8)
            .map(|i| Transition {
                obs: [i as f32 * 0.01, 0.0, 0.0, 0.0].into(),
                action: (i % 2) as u8,
                log_prob: 0.0,
                reward: 1.0,
                discount: 0.0,
                next_obs: [0.0; 4].into(),
                episode_end: true,
            })
            .collect();
        let batch = batch_of(&transitions);
        let first = learner.step(&batch).loss;
        let mut last = first;
        for _ in 0..300 {
            last = learner.step(&batch).loss;
        }
        assert!(last < 0.01 * first, "loss {first} -> {last}");
    }
}
