//! The episode ledger: the episodes the actors reported, held until the learner logs them.
//!
//! An actor sends the episodes that ended in a message before the message itself. The learner
//! logs them once it has used that message (synchronous rounds in actor order, as `rl::local`
//! does), or as they arrive (the DQN family, whose data goes through the replay server). The ledger
//! keeps one queue per actor, each episode tagged with the number of the message it ended in, and
//! notices a new process behind an actor index (a restart: its message numbers start again, and
//! what its predecessor reported is released at once). It is plain data: the shell feeds it what
//! the episodes channel delivers, and logs what it releases.

use std::collections::VecDeque;

use rl::EpisodeStats;

/// A reported episode, before it is logged.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Unlogged {
    /// The actor's message it ended in.
    seq: u64,
    stats: EpisodeStats,
}

/// The actor's message an episodes report is of.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct MessageOf {
    pub actor: usize,
    /// The actor process among the restarts of its index.
    pub incarnation: u64,
    /// The message's number.
    pub seq: u64,
}

/// Episodes reported and not yet logged, per actor, with what each actor's reports say.
#[derive(Debug, Clone, PartialEq)]
pub struct EpisodeLedger {
    pending: Vec<VecDeque<Unlogged>>,
    /// Env steps of each actor process as its episodes reported them.
    actor_env_steps: Vec<u64>,
    /// The process behind each actor index, as its episodes name it.
    incarnations: Vec<Option<u64>>,
    /// The last message number each actor process reported episodes of (an actor at the barrier
    /// sends a message again when the next params do not come: a copy of a report already taken
    /// is dropped).
    last_seq: Vec<Option<u64>>,
    /// Actor processes that replaced another (in the whole run).
    restarts: u64,
}

impl EpisodeLedger {
    /// A ledger for `n_actors`, which have been restarted `restarts` times before (a resumed
    /// run's count).
    pub fn new(n_actors: usize, restarts: u64) -> Self {
        Self {
            pending: vec![VecDeque::new(); n_actors],
            actor_env_steps: vec![0; n_actors],
            incarnations: vec![None; n_actors],
            last_seq: vec![None; n_actors],
            restarts,
        }
    }

    /// Takes a report of actor `actor`'s process `incarnation`: the episodes that ended in its
    /// message `seq`, each with the actor's env steps when it ended. When the process is a new
    /// one for that index, its predecessor's unlogged episodes are appended to `released` (to be
    /// logged now: their messages will never be used). A report of a message this process
    /// reported already (a copy sent again) is dropped.
    pub fn report(
        &mut self,
        message: MessageOf,
        episodes: impl IntoIterator<Item = (EpisodeStats, u64)>,
        released: &mut Vec<EpisodeStats>,
    ) {
        let MessageOf {
            actor,
            incarnation,
            seq,
        } = message;
        if self.incarnations[actor].is_some_and(|i| i != incarnation) {
            self.restarts += 1;
            released.extend(self.pending[actor].drain(..).map(|p| p.stats));
            self.actor_env_steps[actor] = 0;
            self.last_seq[actor] = None;
            tracing::warn!(actor, "actor restarted");
        }
        self.incarnations[actor] = Some(incarnation);
        if self.last_seq[actor].is_some_and(|last| seq <= last) {
            return;
        }
        self.last_seq[actor] = Some(seq);
        for (stats, env_steps) in episodes {
            self.pending[actor].push_back(Unlogged { seq, stats });
            self.actor_env_steps[actor] = self.actor_env_steps[actor].max(env_steps);
        }
    }

    /// Releases every unlogged episode: per actor in order of arrival, actors in turn.
    pub fn release_all(&mut self, released: &mut Vec<EpisodeStats>) {
        for queue in &mut self.pending {
            released.extend(queue.drain(..).map(|p| p.stats));
        }
    }

    /// Releases the episodes of `actor` that ended in its messages up to `seq`.
    pub fn release_upto(&mut self, actor: usize, seq: u64, released: &mut Vec<EpisodeStats>) {
        while let Some(p) = self.pending[actor]
            .front()
            .copied()
            .filter(|p| p.seq <= seq)
        {
            self.pending[actor].pop_front();
            released.push(p.stats);
        }
    }

    /// Env steps of the current actor processes, as their episodes reported them.
    pub fn actor_env_steps(&self) -> u64 {
        self.actor_env_steps.iter().sum()
    }

    /// Actor processes that replaced another in the run.
    pub fn restarts(&self) -> u64 {
        self.restarts
    }

    /// The actor indices that have reported from some process.
    pub fn seen(&self) -> impl Iterator<Item = usize> + '_ {
        self.incarnations
            .iter()
            .enumerate()
            .filter(|(_, i)| i.is_some())
            .map(|(k, _)| k)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn msg(actor: usize, incarnation: u64, seq: u64) -> MessageOf {
        MessageOf {
            actor,
            incarnation,
            seq,
        }
    }

    fn ep(actor_idx: usize, episode_return: f32) -> EpisodeStats {
        EpisodeStats {
            actor_idx,
            env_idx: 0,
            episode_return,
            length: episode_return as u32,
            params_version: 0,
        }
    }

    fn returns(released: &[EpisodeStats]) -> Vec<f32> {
        released.iter().map(|e| e.episode_return).collect()
    }

    #[test]
    fn episodes_are_released_per_actor_in_message_order() {
        let mut ledger = EpisodeLedger::new(2, 0);
        let mut out = Vec::new();
        ledger.report(msg(1, 7, 0), [(ep(1, 10.0), 10)], &mut out);
        ledger.report(
            msg(0, 5, 0),
            [(ep(0, 20.0), 20), (ep(0, 21.0), 41)],
            &mut out,
        );
        ledger.report(msg(0, 5, 1), [(ep(0, 22.0), 63)], &mut out);
        ledger.report(msg(1, 7, 2), [(ep(1, 11.0), 21)], &mut out);
        assert!(out.is_empty());
        assert_eq!(ledger.actor_env_steps(), 63 + 21);
        assert_eq!(ledger.seen().collect::<Vec<_>>(), [0, 1]);

        ledger.release_upto(0, 0, &mut out);
        assert_eq!(returns(&out), [20.0, 21.0]);
        ledger.release_upto(1, 1, &mut out);
        assert_eq!(returns(&out), [20.0, 21.0, 10.0], "message 2 not used yet");
        ledger.release_all(&mut out);
        assert_eq!(
            returns(&out),
            [20.0, 21.0, 10.0, 22.0, 11.0],
            "actors in turn"
        );
        ledger.release_all(&mut out);
        assert_eq!(out.len(), 5, "nothing released twice");
    }

    #[test]
    fn a_new_process_releases_its_predecessors_episodes_and_counts_a_restart() {
        let mut ledger = EpisodeLedger::new(2, 3);
        let mut out = Vec::new();
        ledger.report(msg(0, 5, 4), [(ep(0, 20.0), 100)], &mut out);
        ledger.report(msg(1, 9, 0), [(ep(1, 30.0), 50)], &mut out);
        // Actor 0's process is replaced: its numbers start again at 0.
        ledger.report(msg(0, 6, 0), [(ep(0, 40.0), 8)], &mut out);
        assert_eq!(
            returns(&out),
            [20.0],
            "the predecessor's episode is released"
        );
        assert_eq!(ledger.restarts(), 4);
        assert_eq!(
            ledger.actor_env_steps(),
            8 + 50,
            "the new process counts from zero"
        );
        out.clear();
        ledger.release_upto(0, 0, &mut out);
        assert_eq!(returns(&out), [40.0]);
        // The same process again is no restart.
        ledger.report(msg(1, 9, 1), [], &mut out);
        assert_eq!(ledger.restarts(), 4);
    }

    #[test]
    fn a_copy_of_a_report_already_taken_is_dropped() {
        let mut ledger = EpisodeLedger::new(1, 0);
        let mut out = Vec::new();
        ledger.report(msg(0, 5, 0), [(ep(0, 20.0), 20)], &mut out);
        // Message 0 sent again (its next params were late): its episodes are not taken twice.
        ledger.report(msg(0, 5, 0), [(ep(0, 20.0), 20)], &mut out);
        ledger.report(msg(0, 5, 1), [(ep(0, 21.0), 41)], &mut out);
        ledger.report(msg(0, 5, 1), [(ep(0, 21.0), 41)], &mut out);
        ledger.release_all(&mut out);
        assert_eq!(returns(&out), [20.0, 21.0]);
        // A new process numbers its messages from 0 again: its reports are taken.
        ledger.report(msg(0, 6, 0), [(ep(0, 30.0), 30)], &mut out);
        ledger.release_all(&mut out);
        assert_eq!(returns(&out), [20.0, 21.0, 30.0]);
    }
}
