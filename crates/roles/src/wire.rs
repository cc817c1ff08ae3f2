//! rl ↔ wire: the conversions between the learner's and actors' values and the ipc records.
//!
//! An observation fills the first lanes of a record's `obs` (its env's width, which the run's
//! config fixes and every reader checks), the rest are zero.

use envs::{MAX_OBS_DIM, Observation};
use ipc::episodes::EpisodeEntry;
use ipc::replay::{PriorityRecord, SampledRecord};
use ipc::rollouts::{FLAG_EPISODE_END, OBS_LANES, TransitionRecord};
use rl::replay::{SampleKey, SampledBatch};
use rl::{EpisodeStats, Transition};

// Every observation an env can have fills the wire's lanes exactly (an observation's lanes are
// the record's).
const _: () = assert!(MAX_OBS_DIM == OBS_LANES);

/// A transition as a wire record.
pub fn to_record(t: &Transition) -> TransitionRecord {
    TransitionRecord {
        obs: *t.obs.padded(),
        next_obs: *t.next_obs.padded(),
        reward: t.reward,
        log_prob: t.log_prob,
        discount: t.discount,
        action: u32::from(t.action),
        flags: if t.episode_end { FLAG_EPISODE_END } else { 0 },
    }
}

/// A validated wire record of a run whose observations have `obs_dim` values as a transition
/// (the action was checked against the action count, the width against the run's).
pub fn from_record(r: &TransitionRecord, obs_dim: usize) -> Transition {
    Transition {
        obs: Observation::new(&r.obs[..obs_dim]),
        action: r.action as u8,
        log_prob: r.log_prob,
        reward: r.reward,
        discount: r.discount,
        next_obs: Observation::new(&r.next_obs[..obs_dim]),
        episode_end: r.flags & FLAG_EPISODE_END != 0,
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

/// Item `i` of a sampled batch of observations of `obs_dim` values as a wire record.
pub fn to_sampled(batch: &SampledBatch, obs_dim: usize, i: usize) -> SampledRecord {
    let span = i * obs_dim..(i + 1) * obs_dim;
    SampledRecord {
        transition: TransitionRecord {
            obs: *Observation::new(&batch.obs[span.clone()]).padded(),
            next_obs: *Observation::new(&batch.next_obs[span]).padded(),
            reward: batch.rewards[i],
            // The DQN family's learner never reads it, and the replay table does not keep it.
            log_prob: 0.0,
            discount: batch.discounts[i],
            action: batch.actions[i],
            flags: 0,
        },
        insertion: batch.keys[i].insertion,
        slot: batch.keys[i].slot,
        weight: batch.weights[i],
        reserved: 0,
    }
}

/// Rebuilds a sampled batch from validated wire records of observations of `obs_dim` values.
pub fn from_sampled(records: &[SampledRecord], obs_dim: usize, out: &mut SampledBatch) {
    out.clear();
    for r in records {
        out.push(
            SampleKey {
                slot: r.slot,
                insertion: r.insertion,
            },
            &from_record(&r.transition, obs_dim),
            r.weight,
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

    #[test]
    fn transitions_survive_the_wire() {
        let t = Transition {
            obs: [0.1, -0.2, 0.3, -0.4].into(),
            action: 1,
            log_prob: -1.25,
            reward: -100.0,
            discount: 0.0,
            next_obs: [1.0, 2.0, 3.0, 4.0].into(),
            episode_end: true,
        };
        assert_eq!(from_record(&to_record(&t), 4), t);
        // Acrobot's six values and MountainCar's two, each in its own width.
        for values in [&[0.5f32, -0.5, 1.0, 0.0, 3.0, -12.5][..], &[-0.5, 0.07]] {
            let t = Transition {
                obs: Observation::new(values),
                next_obs: Observation::new(values),
                ..t
            };
            let record = to_record(&t);
            assert!(record.obs[values.len()..].iter().all(|&v| v == 0.0));
            assert_eq!(from_record(&record, values.len()), t);
        }
        let mut batch = SampledBatch::default();
        batch.push(
            SampleKey {
                slot: 3,
                insertion: 77,
            },
            &t,
            0.5,
        );
        let wire = to_sampled(&batch, 4, 0);
        let mut back = SampledBatch::default();
        from_sampled(&[wire], 4, &mut back);
        assert_eq!(back, batch);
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
