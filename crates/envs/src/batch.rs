//! M envs of one dynamics stepped together, with auto-reset, for actors that batch their
//! inference.
//!
//! After `step`, an env whose episode ended has already been reset: `obs()` holds its new initial
//! observation, while `final_obs()` keeps the true last observation of the episode that just ended.
//! A learner needs that final observation to bootstrap through a truncation; losing it (handing
//! out the reset observation as the "next" observation) is the auto-reset bug EnvPool and early
//! Gym vector-env users ran into. Env `i` of a batch seeded with `seed` is seeded with `seed + i`,
//! as Gymnasium's vector envs do; later resets continue each env's own RNG stream.
//!
//! Buffers are laid out env-major: env `i`'s observation is `obs()[d * i..d * (i + 1)]` with
//! `d = D::OBS_DIM`.

use crate::Dynamics;
use crate::env::Env;

/// An episode that ended during the last `step`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FinishedEpisode {
    /// Which env of the batch.
    pub env_idx: usize,
    /// Sum of the episode's rewards.
    pub episode_return: f32,
    /// Number of steps in the episode.
    pub length: u32,
    /// True when the dynamics ended it; false when the time limit truncated it.
    pub terminated: bool,
}

/// A batch of envs with auto-reset.
#[derive(Debug, Clone)]
pub struct Batch<D: Dynamics> {
    envs: Vec<Env<D>>,
    obs: Vec<f32>,
    final_obs: Vec<f32>,
    rewards: Vec<f32>,
    terminated: Vec<bool>,
    truncated: Vec<bool>,
    running_return: Vec<f32>,
    finished: Vec<FinishedEpisode>,
}

impl<D: Dynamics> Batch<D> {
    /// `n_envs` envs, env `i` reset with seed `seed + i` (wrapping).
    pub fn new(n_envs: usize, seed: u64) -> Self {
        let envs: Vec<Env<D>> = (0..n_envs)
            .map(|i| Env::new(seed.wrapping_add(i as u64)))
            .collect();
        let mut obs = vec![0.0; n_envs * D::OBS_DIM];
        for (chunk, env) in obs.chunks_exact_mut(D::OBS_DIM).zip(&envs) {
            chunk.copy_from_slice(env.obs().as_ref());
        }
        Self {
            final_obs: obs.clone(),
            obs,
            rewards: vec![0.0; n_envs],
            terminated: vec![false; n_envs],
            truncated: vec![false; n_envs],
            running_return: vec![0.0; n_envs],
            finished: Vec::with_capacity(n_envs),
            envs,
        }
    }

    /// Number of envs.
    pub fn len(&self) -> usize {
        self.envs.len()
    }

    /// True for a batch of zero envs.
    pub fn is_empty(&self) -> bool {
        self.envs.is_empty()
    }

    /// Steps every env with its action (`actions.len() == self.len()`), resetting the envs whose
    /// episode ended.
    pub fn step(&mut self, actions: &[D::Action]) {
        assert_eq!(
            actions.len(),
            self.envs.len(),
            "one action per env of the batch"
        );
        self.step_each(|i| actions[i]);
    }

    /// [`Batch::step`] with env `i`'s action `action_of(i)`.
    #[inline]
    pub fn step_each(&mut self, action_of: impl Fn(usize) -> D::Action) {
        self.finished.clear();
        for (env_idx, env) in self.envs.iter_mut().enumerate() {
            let step = env.step(action_of(env_idx));
            let span = env_idx * D::OBS_DIM..(env_idx + 1) * D::OBS_DIM;
            self.final_obs[span.clone()].copy_from_slice(step.obs.as_ref());
            self.rewards[env_idx] = step.reward;
            self.terminated[env_idx] = step.terminated;
            self.truncated[env_idx] = step.truncated;
            self.running_return[env_idx] += step.reward;
            if step.done() {
                self.finished.push(FinishedEpisode {
                    env_idx,
                    episode_return: self.running_return[env_idx],
                    length: env.elapsed_steps(),
                    terminated: step.terminated,
                });
                self.running_return[env_idx] = 0.0;
                let reset_obs = env.reset_unseeded();
                self.obs[span].copy_from_slice(reset_obs.as_ref());
            } else {
                self.obs[span].copy_from_slice(step.obs.as_ref());
            }
        }
    }

    /// Current observations (after auto-reset), `D::OBS_DIM * len()` values.
    pub fn obs(&self) -> &[f32] {
        &self.obs
    }

    /// The observation each env reached in the last step, before any auto-reset: for an env
    /// whose episode ended this is the true final observation.
    pub fn final_obs(&self) -> &[f32] {
        &self.final_obs
    }

    /// Rewards of the last step.
    pub fn rewards(&self) -> &[f32] {
        &self.rewards
    }

    /// `terminated` flags of the last step.
    pub fn terminated(&self) -> &[bool] {
        &self.terminated
    }

    /// `truncated` flags of the last step.
    pub fn truncated(&self) -> &[bool] {
        &self.truncated
    }

    /// Episodes that ended in the last step, in env order.
    pub fn finished(&self) -> &[FinishedEpisode] {
        &self.finished
    }

    /// Env `env_idx` itself (read-only), e.g. for its float64 state.
    pub fn env(&self, env_idx: usize) -> &Env<D> {
        &self.envs[env_idx]
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::acrobot::AcrobotV1;
    use crate::cartpole::CartPoleV1;

    #[test]
    fn batch_matches_independent_envs_including_final_obs() {
        matches_independent_envs::<CartPoleV1>(400);
        matches_independent_envs::<AcrobotV1>(1500);
    }

    fn matches_independent_envs<D: Dynamics<Action = u8>>(steps: u32) {
        let (n, d) = (3, D::OBS_DIM);
        let mut batch = Batch::<D>::new(n, 10);
        let mut singles: Vec<Env<D>> = (0..n).map(|i| Env::new(10 + i as u64)).collect();
        let mut finished_seen = 0;
        for t in 0..steps {
            let actions: Vec<u8> = (0..n)
                .map(|i| ((t as usize + i) % D::ACTIONS.n_discrete()) as u8)
                .collect();
            batch.step(&actions);
            for (i, env) in singles.iter_mut().enumerate() {
                let step = env.step(actions[i]);
                let span = d * i..d * (i + 1);
                assert_eq!(&batch.final_obs()[span.clone()], step.obs.as_ref());
                assert_eq!(batch.terminated()[i], step.terminated);
                assert_eq!(batch.truncated()[i], step.truncated);
                if step.done() {
                    let finished = batch
                        .finished()
                        .iter()
                        .find(|f| f.env_idx == i)
                        .expect("a done env is reported as finished");
                    assert_eq!(finished.length, env.elapsed_steps());
                    let reset = env.reset_unseeded();
                    assert_eq!(&batch.obs()[span.clone()], reset.as_ref());
                    assert_ne!(&batch.final_obs()[span], reset.as_ref());
                    finished_seen += 1;
                } else {
                    assert_eq!(&batch.obs()[span], step.obs.as_ref());
                }
            }
        }
        assert!(
            finished_seen > 3,
            "the test should cross several episode ends"
        );
    }
}
