//! SAC's or TD3's learner behind one type: what the local trainer and the learner role step, and
//! what a checkpoint takes from it and gives back ([`OffPolicyState`]).

use nn::Adam;
use rand_pcg::Pcg64Mcg;

use crate::Algo;
use crate::off_policy_state::{AdamMoments, OffPolicyState};
use crate::record::LearnerRecord;
use crate::replay::SampledBatch;
use crate::sac::SacLearner;
use crate::td3::Td3Learner;
use crate::valid_config::ValidConfig;
use envs::Continuous;

/// SAC's or TD3's learner.
#[derive(Debug, Clone)]
pub enum OffPolicyLearner {
    /// Soft actor-critic.
    Sac(Box<SacLearner>),
    /// Twin delayed DDPG.
    Td3(Box<Td3Learner>),
}

impl OffPolicyLearner {
    /// The learner of `config`'s run (SAC's or TD3's), starting from the actor's `params`.
    pub fn new(config: &ValidConfig, params: Vec<f32>) -> Self {
        match config.algo {
            Algo::Td3 => OffPolicyLearner::Td3(Box::new(Td3Learner::new(config, params))),
            _ => OffPolicyLearner::Sac(Box::new(SacLearner::new(config, params))),
        }
    }

    /// The actor's params (what it publishes).
    pub fn params(&self) -> &[f32] {
        match self {
            OffPolicyLearner::Sac(l) => l.params(),
            OffPolicyLearner::Td3(l) => l.params(),
        }
    }

    /// Learner steps taken.
    pub fn learner_steps(&self) -> u64 {
        match self {
            OffPolicyLearner::Sac(l) => l.learner_steps(),
            OffPolicyLearner::Td3(l) => l.learner_steps(),
        }
    }

    /// The actor's Adam.
    pub fn actor_adam(&self) -> &Adam {
        match self {
            OffPolicyLearner::Sac(l) => l.actor_adam(),
            OffPolicyLearner::Td3(l) => l.actor_adam(),
        }
    }

    /// The learner's random stream (SAC's samples, TD3's target noise).
    pub fn rng(&self) -> &Pcg64Mcg {
        match self {
            OffPolicyLearner::Sac(l) => l.rng(),
            OffPolicyLearner::Td3(l) => l.rng(),
        }
    }

    /// Its state beyond the actor's params and Adam and its random stream.
    pub fn state(&self) -> OffPolicyState {
        match self {
            OffPolicyLearner::Sac(l) => l.state(),
            OffPolicyLearner::Td3(l) => l.state(),
        }
    }

    /// Goes on from a checkpoint: the actor's `params` and `adam`, the random stream, the steps
    /// taken and the rest (`state`, checked with [`OffPolicyState::check`]).
    pub fn restore(
        &mut self,
        params: &[f32],
        adam: &AdamMoments,
        rng: Pcg64Mcg,
        learner_steps: u64,
        state: &OffPolicyState,
    ) {
        match self {
            OffPolicyLearner::Sac(l) => l.restore(params, adam, rng, learner_steps, state),
            OffPolicyLearner::Td3(l) => l.restore(params, adam, rng, learner_steps, state),
        }
    }

    /// One step on `batch`, its figures into `record`.
    pub fn step(&mut self, batch: &SampledBatch<Continuous>, record: &mut LearnerRecord) {
        match self {
            OffPolicyLearner::Sac(l) => {
                let stats = l.step(batch);
                record.loss = stats.actor_loss;
                record.value_loss = stats.critic_loss;
                record.entropy = stats.entropy;
                record.mean_q = Some(stats.mean_q);
                record.alpha = Some(stats.alpha);
            }
            OffPolicyLearner::Td3(l) => {
                let stats = l.step(batch);
                record.loss = stats.actor_loss;
                record.value_loss = stats.critic_loss;
                record.mean_q = Some(stats.mean_q);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::Preset;
    use crate::presets::preset_for;
    use crate::transition::Transition;

    fn learner_of(algo: Algo) -> (ValidConfig, OffPolicyLearner) {
        let mut config = preset_for(envs::EnvKind::Pendulum, algo, Preset::Tuned, 16);
        if let Some(s) = &mut config.sac {
            s.batch_size = 8;
        }
        if let Some(t) = &mut config.td3 {
            t.batch_size = 8;
        }
        let config = ValidConfig::new(config).expect("a valid config");
        let learner = OffPolicyLearner::new(&config, crate::init::initial_params(&config));
        (config, learner)
    }

    fn batch(k: u32) -> SampledBatch<Continuous> {
        let mut b = SampledBatch::default();
        for i in 0..8 {
            let x = (k * 8 + i) as f32 * 0.01;
            let t = Transition {
                obs: [x.cos(), x.sin(), x].into(),
                action: Continuous::new(&[(x * 7.0).sin()]),
                log_prob: 0.0,
                reward: -x,
                discount: 1.0,
                next_obs: [x.sin(), x.cos(), -x].into(),
                episode_end: false,
            };
            b.push(
                crate::replay::SampleKey {
                    slot: i,
                    insertion: 0,
                },
                &t,
                1.0,
            );
        }
        b
    }

    /// A learner restored from another's state after 5 steps takes the same next 5 steps: the
    /// state misses nothing that decides a step (critics, targets, every Adam, α, the stream).
    #[test]
    fn a_restored_learner_goes_on_exactly_as_the_one_it_was_taken_from() {
        for algo in [Algo::Sac, Algo::Td3] {
            let (config, mut first) = learner_of(algo);
            let mut record = LearnerRecord::default();
            for k in 0..5 {
                first.step(&batch(k), &mut record);
            }
            let state = first.state();
            assert_eq!(state.check(&config), Ok(()));
            let (_, mut second) = learner_of(algo);
            second.restore(
                first.params(),
                &AdamMoments::of(first.actor_adam()),
                first.rng().clone(),
                first.learner_steps(),
                &state,
            );
            for k in 5..10 {
                first.step(&batch(k), &mut record);
                second.step(&batch(k), &mut LearnerRecord::default());
            }
            assert_eq!(first.params(), second.params(), "{}", algo.name());
            assert_eq!(first.state(), second.state(), "{}", algo.name());
            assert_eq!(first.learner_steps(), 10);
        }
    }

    #[test]
    fn a_state_that_does_not_fit_is_refused_naming_what() {
        let (sac, learner) = learner_of(Algo::Sac);
        let (td3, _) = learner_of(Algo::Td3);
        let state = learner.state();
        let mut short = state.clone();
        short.critics.pop();
        assert!(short.check(&sac).expect_err("refused").contains("critics"));
        let mut nan = state.clone();
        nan.critics_target[3] = f32::NAN;
        assert!(
            nan.check(&sac)
                .expect_err("refused")
                .contains("target critics number 3 is not finite")
        );
        let mut hot = state.clone();
        let fresh = AdamMoments {
            first_moment: vec![0.0],
            second_moment: vec![0.0],
            t: 0,
        };
        hot.temperature = Some((f32::INFINITY, fresh));
        assert!(
            hot.check(&sac)
                .expect_err("refused")
                .contains("temperature")
        );
        assert!(state.check(&td3).expect_err("refused").contains("td3"));
    }
}
