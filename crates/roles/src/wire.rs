//! rl ↔ wire: the conversions between the learner's and actors' values and the ipc records.

use envs::cartpole::OBS_DIM;
use ipc::episodes::EpisodeEntry;
use ipc::replay::{PriorityRecord, SampledRecord};
use ipc::rollouts::{FLAG_EPISODE_END, TransitionRecord};
use rl::replay::{SampleKey, SampledBatch};
use rl::{EpisodeStats, Transition};

/// A transition as a wire record.
pub fn to_record(t: &Transition) -> TransitionRecord {
    TransitionRecord {
        obs: t.obs,
        next_obs: t.next_obs,
        reward: t.reward,
        discount: t.discount,
        action: u32::from(t.action),
        flags: if t.episode_end { FLAG_EPISODE_END } else { 0 },
    }
}

/// A validated wire record as a transition (the action was checked against the action count).
pub fn from_record(r: &TransitionRecord) -> Transition {
    Transition {
        obs: r.obs,
        action: r.action as u8,
        reward: r.reward,
        discount: r.discount,
        next_obs: r.next_obs,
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

/// Item `i` of a sampled batch as a wire record.
pub fn to_sampled(batch: &SampledBatch, i: usize) -> SampledRecord {
    let mut obs = [0.0; OBS_DIM];
    let mut next_obs = [0.0; OBS_DIM];
    obs.copy_from_slice(&batch.obs[i * OBS_DIM..(i + 1) * OBS_DIM]);
    next_obs.copy_from_slice(&batch.next_obs[i * OBS_DIM..(i + 1) * OBS_DIM]);
    SampledRecord {
        transition: TransitionRecord {
            obs,
            next_obs,
            reward: batch.rewards[i],
            discount: batch.discounts[i],
            action: batch.actions[i],
            flags: 0,
        },
        insertion: batch.keys[i].insertion,
        slot: batch.keys[i].slot,
        weight: batch.weights[i],
    }
}

/// Rebuilds a sampled batch from validated wire records.
pub fn from_sampled(records: &[SampledRecord], out: &mut SampledBatch) {
    out.clear();
    for r in records {
        out.push(
            SampleKey {
                slot: r.slot,
                insertion: r.insertion,
            },
            &from_record(&r.transition),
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
            obs: [0.1, -0.2, 0.3, -0.4],
            action: 1,
            reward: -100.0,
            discount: 0.0,
            next_obs: [1.0, 2.0, 3.0, 4.0],
            episode_end: true,
        };
        assert_eq!(from_record(&to_record(&t)), t);
        let mut batch = SampledBatch::default();
        batch.push(
            SampleKey {
                slot: 3,
                insertion: 77,
            },
            &t,
            0.5,
        );
        let wire = to_sampled(&batch, 0);
        let mut back = SampledBatch::default();
        from_sampled(&[wire], &mut back);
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
