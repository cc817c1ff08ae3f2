//! The rollouts channel: many actors publish batches of transition records, one reader takes them.
//!
//! Publish-subscribe of `[TransitionRecord]` (48-byte `#[repr(C)]` records, written straight into
//! loaned shared memory) with a [`RolloutHeader`]. No overflow: a full reader buffer is not
//! silently overwritten; with the `DiscardData` back-pressure strategy a send to a full (or dead)
//! reader returns without blocking and reports that it reached nobody, so an actor never hangs on
//! a dead learner. Every received rollout is validated (hashes, sizes, indices, finite values) and
//! a bad one is dropped and counted.
//!
//! The records are plain data: this crate gives them no meaning beyond their field names.

use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::port::update_connections::UpdateConnections;
use iceoryx2::prelude::*;

use crate::names::{self, RunId};
use crate::params::PortError;

/// One env step on the wire.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend)]
#[type_name("fulcrum::TransitionRecord")]
pub struct TransitionRecord {
    /// Observation before the step.
    pub obs: [f32; 4],
    /// Observation after the step.
    pub next_obs: [f32; 4],
    /// Reward.
    pub reward: f32,
    /// 0 after a termination, 1 otherwise.
    pub discount: f32,
    /// Action taken.
    pub action: u32,
    /// Bit 0: the step ended an episode.
    pub flags: u32,
}

/// Flag bit: the step ended an episode.
pub const FLAG_EPISODE_END: u32 = 1;

/// What travels with every rollout.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, ZeroCopySend)]
#[type_name("fulcrum::RolloutHeader")]
pub struct RolloutHeader {
    /// Hash of the run's resolved config.
    pub config_hash: u64,
    /// Params version the actions were chosen with.
    pub params_version: u64,
    /// Per-actor sequence number of this rollout.
    pub seq: u64,
    /// Sending actor.
    pub actor_idx: u32,
    /// Envs per time step (records are time-major).
    pub n_envs: u32,
    /// Records that follow.
    pub n_records: u32,
    /// Zero.
    pub reserved: u32,
}

/// What the reader accepts.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct RolloutLimits {
    /// The run's config hash.
    pub config_hash: u64,
    /// Actors in the run (valid indices are below).
    pub n_actors: u32,
    /// Envs per actor.
    pub n_envs: u32,
    /// Number of actions (valid actions are below).
    pub n_actions: u32,
    /// Largest rollout in records.
    pub max_records: usize,
}

/// Why a received rollout was dropped.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RolloutRejection {
    /// Another run's config.
    ConfigHash,
    /// Actor index out of range.
    ActorIndex,
    /// Sizes disagree (header, payload, envs) or exceed the limit.
    Size,
    /// An action out of range, a discount other than 0 or 1, or unknown flags.
    Field,
    /// A NaN or infinity.
    NonFinite,
}

/// Checks a received rollout.
pub fn validate(
    h: &RolloutHeader,
    records: &[TransitionRecord],
    lim: &RolloutLimits,
) -> Result<(), RolloutRejection> {
    if h.config_hash != lim.config_hash {
        return Err(RolloutRejection::ConfigHash);
    }
    if h.actor_idx >= lim.n_actors {
        return Err(RolloutRejection::ActorIndex);
    }
    let n = records.len();
    if h.n_records as usize != n
        || n == 0
        || n > lim.max_records
        || h.n_envs != lim.n_envs
        || !n.is_multiple_of(lim.n_envs.max(1) as usize)
    {
        return Err(RolloutRejection::Size);
    }
    for r in records {
        if r.action >= lim.n_actions
            || !(r.discount == 0.0 || r.discount == 1.0)
            || r.flags & !FLAG_EPISODE_END != 0
        {
            return Err(RolloutRejection::Field);
        }
        if !(r.obs.iter().chain(&r.next_obs).all(|v| v.is_finite()) && r.reward.is_finite()) {
            return Err(RolloutRejection::NonFinite);
        }
    }
    Ok(())
}

type RolloutService = iceoryx2::service::port_factory::publish_subscribe::PortFactory<
    ipc::Service,
    [TransitionRecord],
    RolloutHeader,
>;

/// Rollouts a reader buffers before senders are told it is full.
pub const READER_BUFFER: usize = 256;

fn open_service(
    node: &Node<ipc::Service>,
    run: &RunId,
    max_actors: usize,
) -> Result<RolloutService, PortError> {
    let name = names::rollouts(run).map_err(|e| PortError {
        what: "naming the rollouts service",
        detail: e.to_string(),
    })?;
    node.service_builder(&name)
        .publish_subscribe::<[TransitionRecord]>()
        .user_header::<RolloutHeader>()
        .max_publishers(max_actors)
        .max_subscribers(2)
        .max_nodes(max_actors + 8)
        .history_size(0)
        .subscriber_max_buffer_size(READER_BUFFER)
        .enable_safe_overflow(false)
        .open_or_create()
        .map_err(|e| PortError {
            what: "opening the rollouts service",
            detail: format!("{e:?}"),
        })
}

/// An actor's end.
#[derive(Debug)]
pub struct RolloutSender {
    publisher: Publisher<ipc::Service, [TransitionRecord], RolloutHeader>,
}

impl RolloutSender {
    /// Opens the run's rollouts service for sending rollouts of up to `max_records` records.
    pub fn new(
        node: &Node<ipc::Service>,
        run: &RunId,
        max_actors: usize,
        max_records: usize,
    ) -> Result<Self, PortError> {
        let publisher = open_service(node, run, max_actors)?
            .publisher_builder()
            .initial_max_slice_len(max_records)
            .backpressure_strategy(BackpressureStrategy::DiscardData)
            .create()
            .map_err(|e| PortError {
                what: "creating the rollouts publisher",
                detail: format!("{e:?}"),
            })?;
        Ok(Self { publisher })
    }

    /// Sends one rollout, filling `records` records in shared memory with `fill(i, &mut record)`.
    /// Returns how many readers received it (0: none attached, or the reader's buffer was full).
    pub fn send(
        &self,
        header: RolloutHeader,
        n_records: usize,
        mut fill: impl FnMut(usize) -> TransitionRecord,
    ) -> Result<usize, PortError> {
        let mut sample = self
            .publisher
            .loan_slice_uninit(n_records)
            .map_err(|e| PortError {
                what: "loaning rollout memory",
                detail: format!("{e:?}"),
            })?;
        *sample.user_header_mut() = RolloutHeader {
            n_records: n_records as u32,
            ..header
        };
        let sample = sample.write_from_fn(&mut fill);
        sample.send().map_err(|e| PortError {
            what: "sending a rollout",
            detail: format!("{e:?}"),
        })
    }

    /// Connects to readers that appeared since the last send.
    pub fn update_connections(&self) -> Result<(), PortError> {
        self.publisher.update_connections().map_err(|e| PortError {
            what: "updating rollout connections",
            detail: format!("{e:?}"),
        })
    }
}

/// The reader's end (learner or replay server).
#[derive(Debug)]
pub struct RolloutReceiver {
    subscriber: Subscriber<ipc::Service, [TransitionRecord], RolloutHeader>,
    limits: RolloutLimits,
    rejected: [u64; 5],
}

impl RolloutReceiver {
    /// Opens the run's rollouts service for reading.
    pub fn new(
        node: &Node<ipc::Service>,
        run: &RunId,
        limits: RolloutLimits,
    ) -> Result<Self, PortError> {
        let subscriber = open_service(node, run, limits.n_actors as usize + 4)?
            .subscriber_builder()
            .create()
            .map_err(|e| PortError {
                what: "creating the rollouts subscriber",
                detail: format!("{e:?}"),
            })?;
        Ok(Self {
            subscriber,
            limits,
            rejected: [0; 5],
        })
    }

    /// Hands every valid rollout waiting (in arrival order) to `take`; drops and counts bad ones.
    /// Returns how many were taken.
    pub fn drain(
        &mut self,
        mut take: impl FnMut(&RolloutHeader, &[TransitionRecord]),
    ) -> Result<usize, PortError> {
        let mut taken = 0;
        while let Some(sample) = self.subscriber.receive().map_err(|e| PortError {
            what: "receiving rollouts",
            detail: format!("{e:?}"),
        })? {
            let header = *sample.user_header();
            match validate(&header, sample.payload(), &self.limits) {
                Ok(()) => {
                    take(&header, sample.payload());
                    taken += 1;
                }
                Err(reason) => self.rejected[reason as usize] += 1,
            }
        }
        Ok(taken)
    }

    /// Rollouts dropped so far for `reason`.
    pub fn rejected(&self, reason: RolloutRejection) -> u64 {
        self.rejected[reason as usize]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn record(i: usize) -> TransitionRecord {
        TransitionRecord {
            obs: [i as f32, 0.0, 0.0, 0.0],
            next_obs: [i as f32 + 1.0, 0.0, 0.0, 0.0],
            reward: 1.0,
            discount: 1.0,
            action: (i % 2) as u32,
            flags: 0,
        }
    }

    #[test]
    fn two_actors_reach_one_reader_and_bad_rollouts_are_counted() {
        let run = RunId::new(&format!("t{}-rollouts", std::process::id())).expect("valid");
        let limits = RolloutLimits {
            config_hash: 5,
            n_actors: 2,
            n_envs: 2,
            n_actions: 2,
            max_records: 64,
        };
        let learner = names::node(&run, "learner").expect("node");
        let mut receiver = RolloutReceiver::new(&learner, &run, limits).expect("receiver");
        let nodes: Vec<_> = (0..2)
            .map(|i| names::node(&run, &format!("actor-{i}")).expect("node"))
            .collect();
        let senders: Vec<RolloutSender> = nodes
            .iter()
            .map(|n| RolloutSender::new(n, &run, 4, 64).expect("sender"))
            .collect();
        // Lazy attach: the reader connects on receive; each sender on update_connections.
        receiver.drain(|_, _| {}).expect("drain");
        for s in &senders {
            s.update_connections().expect("update");
        }
        let header = |actor: u32, seq: u64| RolloutHeader {
            config_hash: 5,
            params_version: 3,
            seq,
            actor_idx: actor,
            n_envs: 2,
            n_records: 0,
            reserved: 0,
        };
        for (a, s) in senders.iter().enumerate() {
            assert_eq!(s.send(header(a as u32, 0), 8, record).expect("send"), 1);
        }
        // Bad ones: another config, an actor index out of range, an odd record count, a NaN.
        senders[0]
            .send(
                RolloutHeader {
                    config_hash: 6,
                    ..header(0, 1)
                },
                8,
                record,
            )
            .expect("send");
        senders[0].send(header(7, 2), 8, record).expect("send");
        senders[1].send(header(1, 3), 7, record).expect("send");
        senders[1]
            .send(header(1, 4), 8, |i| TransitionRecord {
                reward: f32::NAN,
                ..record(i)
            })
            .expect("send");
        let mut got = Vec::new();
        let taken = receiver
            .drain(|h, r| got.push((h.actor_idx, h.seq, r.len(), r[3])))
            .expect("drain");
        assert_eq!(taken, 2);
        got.sort_by_key(|g| g.0);
        assert_eq!(got, vec![(0, 0, 8, record(3)), (1, 0, 8, record(3))]);
        for reason in [
            RolloutRejection::ConfigHash,
            RolloutRejection::ActorIndex,
            RolloutRejection::Size,
            RolloutRejection::NonFinite,
        ] {
            assert_eq!(receiver.rejected(reason), 1, "{reason:?}");
        }
    }

    #[test]
    fn field_checks() {
        let lim = RolloutLimits {
            config_hash: 1,
            n_actors: 1,
            n_envs: 1,
            n_actions: 2,
            max_records: 4,
        };
        let h = RolloutHeader {
            config_hash: 1,
            n_envs: 1,
            n_records: 1,
            ..RolloutHeader::default()
        };
        assert_eq!(validate(&h, &[record(0)], &lim), Ok(()));
        assert_eq!(
            validate(
                &h,
                &[TransitionRecord {
                    action: 2,
                    ..record(0)
                }],
                &lim
            ),
            Err(RolloutRejection::Field)
        );
        assert_eq!(
            validate(
                &h,
                &[TransitionRecord {
                    discount: 0.5,
                    ..record(0)
                }],
                &lim
            ),
            Err(RolloutRejection::Field)
        );
        assert_eq!(
            validate(
                &h,
                &[TransitionRecord {
                    flags: 2,
                    ..record(0)
                }],
                &lim
            ),
            Err(RolloutRejection::Field)
        );
        let big = RolloutHeader { n_records: 5, ..h };
        assert_eq!(
            validate(&big, &[record(0); 5], &lim),
            Err(RolloutRejection::Size)
        );
    }
}
