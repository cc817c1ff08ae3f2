//! The episodes channel: every actor reports the episodes it finished to the learner.
//!
//! Publish-subscribe of `[EpisodeEntry]` (the episodes an actor finished since its last message)
//! with an [`EpisodesHeader`] naming the actor and the sequence number of the rollout they belong
//! to — an actor sends a rollout's episodes before the rollout itself, so a learner that has a
//! rollout also has its episodes and can log them in a fixed order. Many senders, one reader, no
//! overflow; the sender wakes the learner.

use bytemuck::{Pod, Zeroable};
use iceoryx2::prelude::*;

use crate::channel::{Channel, Qos, Rejection};
use crate::names::{InboxName, RunId};
use crate::port::{PortError, Receiver, Sender};

/// One finished episode on the wire.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend, Pod, Zeroable)]
#[type_name("fulcrum::EpisodeEntry")]
pub struct EpisodeEntry {
    /// The env's return.
    pub episode_return: f32,
    /// Steps.
    pub length: u32,
    /// Which env of the actor's batch.
    pub env_idx: u32,
    /// Zero.
    pub reserved: u32,
    /// Params version the actor held.
    pub params_version: u64,
    /// Env steps the actor had taken when the episode ended.
    pub actor_env_steps: u64,
}

/// What travels with every episodes message.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, ZeroCopySend, Pod, Zeroable)]
#[type_name("fulcrum::EpisodesHeader")]
pub struct EpisodesHeader {
    /// Hash of the run's resolved config.
    pub config_hash: u64,
    /// Sequence number of the rollout (or gradient) the episodes ended in.
    pub rollout_seq: u64,
    /// Identifies the sending actor process: a new value for the same actor index means the actor
    /// was restarted.
    pub incarnation: u64,
    /// Sending actor.
    pub actor_idx: u32,
    /// Entries that follow.
    pub n_entries: u32,
}

/// What the reader accepts.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct EpisodeLimits {
    /// The run's config hash.
    pub config_hash: u64,
    /// Actors in the run.
    pub n_actors: u32,
    /// Envs per actor.
    pub n_envs: u32,
    /// Longest possible episode.
    pub max_length: u32,
}

/// The episodes channel.
#[derive(Debug)]
pub struct EpisodesChannel;

impl Channel for EpisodesChannel {
    const NAME: &'static str = "episodes";
    const SERVICE: &'static str = "episodes";
    type Header = EpisodesHeader;
    type Record = EpisodeEntry;
    type Limits = EpisodeLimits;
    type Decoded = ();

    fn qos(n_actors: usize) -> Qos {
        Qos::to_one_reader(n_actors, 256)
    }

    /// Checks the run's hash, the sender, the count, and each entry's env, length and return.
    fn validate(
        h: &EpisodesHeader,
        entries: &[EpisodeEntry],
        lim: &EpisodeLimits,
    ) -> Result<(), Rejection> {
        if h.config_hash != lim.config_hash {
            return Err(Rejection::ConfigHash);
        }
        if h.actor_idx >= lim.n_actors {
            return Err(Rejection::Index);
        }
        if h.n_entries as usize != entries.len() || entries.is_empty() {
            return Err(Rejection::Size);
        }
        for e in entries {
            if e.env_idx >= lim.n_envs {
                return Err(Rejection::Index);
            }
            if e.length == 0 || e.length > lim.max_length {
                return Err(Rejection::Field);
            }
            if !e.episode_return.is_finite() {
                return Err(Rejection::NonFinite);
            }
        }
        Ok(())
    }
}

/// An actor's end.
pub type EpisodeSender = Sender<EpisodesChannel>;
/// The learner's end.
pub type EpisodeReceiver = Receiver<EpisodesChannel>;

/// Opens the episodes service of `run` for sending to the learner (up to `n_envs` entries a
/// message without growing).
pub fn sender(
    node: &Node<ipc::Service>,
    run: &RunId,
    n_actors: usize,
    n_envs: usize,
) -> Result<EpisodeSender, PortError> {
    Sender::open(node, run, n_actors, n_envs, Some(InboxName::Learner))
}

/// Opens the episodes service of `run` for reading.
pub fn receiver(
    node: &Node<ipc::Service>,
    run: &RunId,
    limits: EpisodeLimits,
) -> Result<EpisodeReceiver, PortError> {
    Receiver::open(node, run, limits.n_actors as usize, limits)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn checks_name_each_problem() {
        let lim = EpisodeLimits {
            config_hash: 1,
            n_actors: 2,
            n_envs: 1,
            max_length: 500,
        };
        let h = EpisodesHeader {
            config_hash: 1,
            rollout_seq: 0,
            incarnation: 1,
            actor_idx: 1,
            n_entries: 1,
        };
        let e = EpisodeEntry {
            episode_return: 20.0,
            length: 20,
            ..EpisodeEntry::default()
        };
        assert_eq!(EpisodesChannel::validate(&h, &[e], &lim), Ok(()));
        let other = EpisodesHeader {
            config_hash: 2,
            ..h
        };
        assert_eq!(
            EpisodesChannel::validate(&other, &[e], &lim),
            Err(Rejection::ConfigHash)
        );
        let stranger = EpisodesHeader { actor_idx: 2, ..h };
        assert_eq!(
            EpisodesChannel::validate(&stranger, &[e], &lim),
            Err(Rejection::Index)
        );
        assert_eq!(
            EpisodesChannel::validate(&h, &[e, e], &lim),
            Err(Rejection::Size)
        );
        let long = EpisodeEntry { length: 501, ..e };
        assert_eq!(
            EpisodesChannel::validate(&h, &[long], &lim),
            Err(Rejection::Field)
        );
        let env = EpisodeEntry { env_idx: 1, ..e };
        assert_eq!(
            EpisodesChannel::validate(&h, &[env], &lim),
            Err(Rejection::Index)
        );
        let nan = EpisodeEntry {
            episode_return: f32::NAN,
            ..e
        };
        assert_eq!(
            EpisodesChannel::validate(&h, &[nan], &lim),
            Err(Rejection::NonFinite)
        );
    }
}
