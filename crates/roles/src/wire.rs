//! rl ↔ wire: the conversions between the learner's and actors' values and the ipc records.
//!
//! A record is as wide as the run's shape ([`record_shape`]): its env's observation, and its
//! action — a discrete one's index, or a box one's components as the continuous actors choose
//! them: SAC's and TD3's in the policy's [−1, 1] before they are scaled to the env's bounds (so
//! every reader checks them against [−1, 1], the env's bounds as the policy sees them); A2C's and
//! PPO's the Gaussian's sample, unclipped (its log-probability is the loss's), so finite is all a
//! reader can ask of it.

use envs::{ActionSpace, Continuous, Observation};
use ipc::episodes::EpisodeEntry;
use ipc::record::{ActionValue, ActionWords, Fields, Record, RecordShape};
use ipc::replay::{PriorityRecord, SampledKey, Samples};
use rl::replay::{SampleKey, SampledBatch};
use rl::{BatchedAction, Config, EpisodeStats, Transition};

/// The records of a run of `config`.
pub fn record_shape(config: &Config) -> RecordShape {
    let action = match config.env.action_space() {
        ActionSpace::Discrete(n) => ActionWords::Index { n: n as u32 },
        ActionSpace::Box(b) if rl::Algo::CONTINUOUS.contains(&config.algo) => ActionWords::Values {
            low: vec![-1.0; b.dim()],
            high: vec![1.0; b.dim()],
        },
        ActionSpace::Box(b) => ActionWords::Values {
            low: vec![f32::NEG_INFINITY; b.dim()],
            high: vec![f32::INFINITY; b.dim()],
        },
    };
    RecordShape {
        obs_dim: config.env.obs_dim() as u32,
        action,
    }
}

/// An action as transitions and batches hold it, and as a record holds it.
pub trait WireAction: BatchedAction {
    /// The action as written.
    fn value(&self) -> ActionValue<'_>;
    /// The action of a checked record.
    fn read(r: &Record<'_>) -> Self;
    /// Item `i`'s action in a batch's `column`, whose actions have `width` components.
    fn batched(column: &[Self::Elem], i: usize, width: usize) -> ActionValue<'_>;
}

impl WireAction for u8 {
    fn value(&self) -> ActionValue<'_> {
        ActionValue::Index(u32::from(*self))
    }

    // A checked index is below the action count, which fits a u8.
    fn read(r: &Record<'_>) -> Self {
        r.action_index() as u8
    }

    fn batched(column: &[u32], i: usize, _: usize) -> ActionValue<'_> {
        ActionValue::Index(column[i])
    }
}

impl WireAction for Continuous {
    fn value(&self) -> ActionValue<'_> {
        ActionValue::Values(self)
    }

    fn read(r: &Record<'_>) -> Self {
        Continuous::new(r.action_values())
    }

    fn batched(column: &[f32], i: usize, width: usize) -> ActionValue<'_> {
        ActionValue::Values(&column[i * width..(i + 1) * width])
    }
}

/// Writes a transition as a record of `shape`.
pub fn write_record<A: WireAction>(shape: &RecordShape, t: &Transition<A>, out: &mut [u32]) {
    shape.write(
        &Fields {
            obs: &t.obs,
            next_obs: &t.next_obs,
            reward: t.reward,
            log_prob: t.log_prob,
            discount: t.discount,
            episode_end: t.episode_end,
            action: t.action.value(),
        },
        out,
    );
}

/// A checked record as a transition.
pub fn from_record<A: WireAction>(r: Record<'_>) -> Transition<A> {
    Transition {
        obs: Observation::new(r.obs()),
        action: A::read(&r),
        log_prob: r.log_prob(),
        reward: r.reward(),
        discount: r.discount(),
        next_obs: Observation::new(r.next_obs()),
        episode_end: r.episode_end(),
    }
}

/// An actor's finished episode as a wire entry; `actor_env_steps` is the actor's step count when
/// it reports it.
pub fn to_entry(s: &EpisodeStats, actor_env_steps: u64) -> EpisodeEntry {
    EpisodeEntry {
        episode_return: s.episode_return,
        length: s.length,
        env_idx: s.env_idx as u32,
        reserved: 0,
        params_version: s.params_version,
        actor_env_steps,
    }
}

/// A validated wire entry of actor `actor_idx` as episode statistics.
pub fn from_entry(e: &EpisodeEntry, actor_idx: usize) -> EpisodeStats {
    EpisodeStats {
        actor_idx,
        env_idx: e.env_idx as usize,
        episode_return: e.episode_return,
        length: e.length,
        params_version: e.params_version,
    }
}

/// Writes item `i` of a sampled batch as a record of `shape`; returns its key.
pub fn write_sampled<A: WireAction>(
    shape: &RecordShape,
    batch: &SampledBatch<A>,
    i: usize,
    out: &mut [u32],
) -> SampledKey {
    let d = shape.obs_dim as usize;
    let span = i * d..(i + 1) * d;
    shape.write(
        &Fields {
            obs: &batch.obs[span.clone()],
            next_obs: &batch.next_obs[span],
            reward: batch.rewards[i],
            // The off-policy learners never read it, and the replay table does not keep it.
            log_prob: 0.0,
            discount: batch.discounts[i],
            episode_end: false,
            action: A::batched(&batch.actions, i, shape.action.words()),
        },
        out,
    );
    SampledKey {
        slot: batch.keys[i].slot,
        insertion: batch.keys[i].insertion,
        weight: batch.weights[i],
    }
}

/// Rebuilds a sampled batch from the checked samples `range` of an answer.
pub fn from_sampled<A: WireAction>(
    samples: &Samples<'_>,
    range: core::ops::Range<usize>,
    out: &mut SampledBatch<A>,
) {
    out.clear();
    for (record, key) in samples.iter(range) {
        out.push(
            SampleKey {
                slot: key.slot,
                insertion: key.insertion,
            },
            &from_record(record),
            key.weight,
        );
    }
}

/// The priority updates of a batch: its keys with the learner's TD errors.
pub fn priorities(keys: &[SampleKey], td_errors: &[f32], out: &mut Vec<PriorityRecord>) {
    out.clear();
    out.extend(keys.iter().zip(td_errors).map(|(k, &td)| PriorityRecord {
        insertion: k.insertion,
        slot: k.slot,
        td_error: td,
    }));
}

#[cfg(test)]
mod tests {
    use super::*;

    fn pendulum() -> Config {
        rl::presets::preset_for(envs::EnvKind::Pendulum, rl::Algo::Sac, rl::Preset::Fast, 32)
    }

    fn through_the_wire<A: WireAction>(shape: &RecordShape, t: &Transition<A>) -> Transition<A> {
        let mut words = vec![0; shape.words()];
        write_record(shape, t, &mut words);
        from_record(shape.records(&words).get(0))
    }

    #[test]
    fn transitions_survive_the_wire() {
        let t = Transition {
            obs: [0.1, -0.2, 0.3, -0.4].into(),
            action: 1u8,
            log_prob: -1.25,
            reward: -100.0,
            discount: 0.0,
            next_obs: [1.0, 2.0, 3.0, 4.0].into(),
            episode_end: true,
        };
        let config = |env| rl::presets::preset_for(env, rl::Algo::Dqn, rl::Preset::Fast, 32);
        assert_eq!(
            through_the_wire(&record_shape(&config(envs::EnvKind::CartPole)), &t),
            t
        );
        // Acrobot's six values and MountainCar's two, each in its own width.
        for (env, values) in [
            (
                envs::EnvKind::Acrobot,
                &[0.5f32, -0.5, 1.0, 0.0, 3.0, -12.5][..],
            ),
            (envs::EnvKind::MountainCar, &[-0.5, 0.07]),
        ] {
            let shape = record_shape(&config(env));
            assert_eq!(shape.words(), 2 * values.len() + 5);
            let t = Transition {
                obs: Observation::new(values),
                next_obs: Observation::new(values),
                ..t
            };
            assert_eq!(through_the_wire(&shape, &t), t);
        }
        // Pendulum's torque, as the policy chose it.
        let shape = record_shape(&pendulum());
        let torque = Transition {
            obs: [1.0, 0.0, -0.5].into(),
            action: Continuous::new(&[-0.75]),
            log_prob: t.log_prob,
            reward: t.reward,
            discount: t.discount,
            next_obs: [0.9, 0.1, -0.4].into(),
            episode_end: t.episode_end,
        };
        assert_eq!(through_the_wire(&shape, &torque), torque);
    }

    #[test]
    fn sampled_batches_survive_the_wire() {
        let shape = record_shape(&pendulum());
        let mut batch = SampledBatch::<Continuous>::default();
        for k in 0..3 {
            let t = Transition {
                obs: [1.0, 0.0, k as f32].into(),
                action: Continuous::new(&[0.25 * k as f32]),
                log_prob: 0.0,
                reward: -(k as f32),
                discount: 1.0,
                next_obs: [0.5, 0.5, k as f32].into(),
                episode_end: false,
            };
            let key = SampleKey {
                slot: k,
                insertion: (1 << 33) + u64::from(k),
            };
            batch.push(key, &t, 0.5);
        }
        let stride = shape.words() + ipc::replay::KEY_WORDS;
        let mut words = vec![0; 3 * stride];
        for (i, w) in words.chunks_exact_mut(stride).enumerate() {
            let (record, key) = w.split_at_mut(shape.words());
            write_sampled(&shape, &batch, i, record).write(key);
        }
        let samples = Samples::new(&words, &shape);
        let mut back = SampledBatch::default();
        from_sampled(&samples, 1..3, &mut back);
        let mut expected = SampledBatch::default();
        for i in 1..3 {
            let t = Transition {
                obs: Observation::new(&batch.obs[3 * i..3 * i + 3]),
                action: Continuous::new(&batch.actions[i..i + 1]),
                log_prob: 0.0,
                reward: batch.rewards[i],
                discount: 1.0,
                next_obs: Observation::new(&batch.next_obs[3 * i..3 * i + 3]),
                episode_end: false,
            };
            expected.push(batch.keys[i], &t, 0.5);
        }
        assert_eq!(back, expected);
    }

    #[test]
    fn episodes_survive_the_wire() {
        let stats = EpisodeStats {
            actor_idx: 1,
            env_idx: 2,
            episode_return: 31.0,
            length: 31,
            params_version: 9,
        };
        assert_eq!(from_entry(&to_entry(&stats, 100), 1), stats);
    }
}
