//! The rollouts channel: many actors publish batches of transition records, one reader takes them.
//!
//! Publish-subscribe of `[u32]` words — the records of [`crate::record`], each as wide as the
//! run's shape, written straight into loaned shared memory — with a [`RolloutHeader`]. No
//! overflow: a full reader buffer is not silently overwritten; a send to a full (or dead) reader
//! returns without blocking and reports that it reached nobody, so an actor never hangs on a dead
//! learner. The sender wakes the reader's inbox (the learner's, or the replay server's for the
//! DQN family). Every received rollout is validated (hash, sizes, indices, every record's fields)
//! and a bad one is dropped and counted.
//!
//! The records are plain data: this crate gives them no meaning beyond their field names.

use bytemuck::{Pod, Zeroable};
use iceoryx2::prelude::*;

use crate::channel::{Channel, Qos, RejectCounts, Rejection};
use crate::names::{InboxName, RunId};
use crate::port::{PortError, Receiver, Sender};
pub use crate::record::FLAG_EPISODE_END;
use crate::record::{RecordShape, Records};

/// What travels with every rollout.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, ZeroCopySend, Pod, Zeroable)]
#[type_name("fulcrum::RolloutHeader")]
pub struct RolloutHeader {
    /// Hash of the run's resolved config.
    pub config_hash: u64,
    /// Params version the actions were chosen with.
    pub params_version: u64,
    /// Per-actor sequence number of this rollout.
    pub seq: u64,
    /// The sending actor process (a restarted actor is another one, and numbers its messages
    /// from where the acks are): with `seq`, what tells a copy sent again from a new message.
    pub incarnation: u64,
    /// Sending actor.
    pub actor_idx: u32,
    /// Envs per time step (records are time-major).
    pub n_envs: u32,
    /// Records that follow.
    pub n_records: u32,
    /// How the records are arranged: a [`Layout`].
    pub layout: u32,
}

/// How a rollout's records are arranged: its header's `layout` field on the wire (a `u32`, so
/// that no bit pattern in shared memory is an invalid value), decoded by the check.
#[repr(u32)]
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Layout {
    /// Records are time-major: step `t` of env `e` is record `t * n_envs + e`.
    TimeMajor = 0,
    /// Records are whole episodes one after another, each ending with [`FLAG_EPISODE_END`].
    Episodes = 1,
    /// Records are transitions that stand alone, any number of them, none included: the n-step
    /// transitions of the DQN family, which leave an actor late and all at once at an episode's
    /// end.
    Transitions = 2,
}

impl Layout {
    /// The layout a header's `layout` field names, if any.
    pub fn from_wire(v: u32) -> Option<Self> {
        match v {
            0 => Some(Layout::TimeMajor),
            1 => Some(Layout::Episodes),
            2 => Some(Layout::Transitions),
            _ => None,
        }
    }
}

/// What the reader accepts.
#[derive(Debug, Clone, PartialEq)]
pub struct RolloutLimits {
    /// The run's config hash.
    pub config_hash: u64,
    /// Actors in the run (valid indices are below).
    pub n_actors: u32,
    /// Envs per actor.
    pub n_envs: u32,
    /// The run's records.
    pub shape: RecordShape,
    /// Largest rollout in records.
    pub max_records: usize,
}

/// Rollouts a reader buffers before senders are told it is full.
pub const READER_BUFFER: usize = 256;

/// The rollouts channel.
#[derive(Debug)]
pub struct RolloutsChannel;

impl Channel for RolloutsChannel {
    const NAME: &'static str = "rollout";
    const SERVICE: &'static str = "rollouts";
    type Header = RolloutHeader;
    type Record = u32;
    type Limits = RolloutLimits;
    type Decoded = Layout;

    fn qos(n_actors: usize) -> Qos {
        Qos::to_one_reader(n_actors, READER_BUFFER)
    }

    /// Checks the run's hash, the sender, the sizes and arrangement, and every record
    /// ([`RecordShape`]'s check); decodes the layout.
    fn validate(
        h: &RolloutHeader,
        words: &[u32],
        lim: &RolloutLimits,
    ) -> Result<Layout, Rejection> {
        if h.config_hash != lim.config_hash {
            return Err(Rejection::ConfigHash);
        }
        if h.actor_idx >= lim.n_actors {
            return Err(Rejection::Index);
        }
        let Some(layout) = Layout::from_wire(h.layout) else {
            return Err(Rejection::Field);
        };
        let stride = lim.shape.words();
        if !words.len().is_multiple_of(stride) {
            return Err(Rejection::Size);
        }
        let records = lim.shape.records(words);
        let n = records.len();
        let arranged = match layout {
            Layout::TimeMajor => n > 0 && n.is_multiple_of(lim.n_envs.max(1) as usize),
            Layout::Episodes => records.last().is_some_and(|r| r.episode_end()),
            Layout::Transitions => true,
        };
        if h.n_records as usize != n || n > lim.max_records || h.n_envs != lim.n_envs || !arranged {
            return Err(Rejection::Size);
        }
        lim.shape.check_all(words, stride)?;
        Ok(layout)
    }
}

/// An actor's end.
#[derive(Debug)]
pub struct RolloutSender {
    sender: Sender<RolloutsChannel>,
    shape: RecordShape,
}

impl RolloutSender {
    /// Opens the rollouts service of `run` (with `n_actors` actors) for sending rollouts of up
    /// to `max_records` records of `shape` to the reader behind `inbox`.
    pub fn new(
        node: &Node<ipc::Service>,
        run: &RunId,
        n_actors: usize,
        max_records: usize,
        shape: &RecordShape,
        inbox: InboxName,
    ) -> Result<Self, PortError> {
        let max_words = max_records * shape.words();
        let sender = Sender::open(node, run, n_actors, max_words, Some(inbox))?;
        Ok(Self {
            sender,
            shape: shape.clone(),
        })
    }

    /// The records it sends.
    pub fn shape(&self) -> &RecordShape {
        &self.shape
    }

    /// Sends one rollout of `n_records` records, record `i` written in shared memory by
    /// `fill(i, words)`. Returns how many readers received it (0: none attached, or the reader's
    /// buffer was full).
    pub fn send(
        &self,
        header: RolloutHeader,
        n_records: usize,
        mut fill: impl FnMut(usize, &mut [u32]),
    ) -> Result<usize, PortError> {
        let header = RolloutHeader {
            n_records: n_records as u32,
            ..header
        };
        let stride = self.shape.words();
        self.sender
            .send_in_place(header, n_records * stride, |words| {
                for (i, record) in words.chunks_exact_mut(stride).enumerate() {
                    fill(i, record);
                }
            })
    }

    /// Connects to readers that appeared since the last send.
    pub fn update_connections(&self) -> Result<(), PortError> {
        self.sender.update_connections()
    }
}

/// The reader's end (learner or replay server).
#[derive(Debug)]
pub struct RolloutReceiver {
    receiver: Receiver<RolloutsChannel>,
    shape: RecordShape,
}

impl RolloutReceiver {
    /// Opens the run's rollouts service for reading.
    pub fn new(
        node: &Node<ipc::Service>,
        run: &RunId,
        limits: RolloutLimits,
    ) -> Result<Self, PortError> {
        let shape = limits.shape.clone();
        let receiver = Receiver::open(node, run, limits.n_actors as usize, limits)?;
        Ok(Self { receiver, shape })
    }

    /// Hands every valid rollout waiting (in arrival order) to `take` with its layout; drops and
    /// counts bad ones. Returns how many were taken.
    pub fn drain(
        &mut self,
        mut take: impl FnMut(&RolloutHeader, Records<'_>, Layout),
    ) -> Result<usize, PortError> {
        let shape = &self.shape;
        self.receiver
            .drain(|h, words, layout| take(h, shape.records(words), layout))
    }

    /// Connects to senders that appeared since the last receive.
    pub fn update_connections(&self) -> Result<(), PortError> {
        self.receiver.update_connections()
    }

    /// Rollouts dropped so far.
    pub fn rejected(&self) -> &RejectCounts {
        self.receiver.rejected()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::names;
    use crate::record::tests::{discrete_shape, record};

    fn limits(max_records: usize) -> RolloutLimits {
        RolloutLimits {
            config_hash: 5,
            n_actors: 2,
            n_envs: 2,
            shape: discrete_shape(),
            max_records,
        }
    }

    fn rollout(n: usize) -> Vec<u32> {
        (0..n).flat_map(|i| record(&discrete_shape(), i)).collect()
    }

    fn header(actor: u32, seq: u64, n: usize) -> RolloutHeader {
        RolloutHeader {
            config_hash: 5,
            params_version: 3,
            seq,
            incarnation: 1,
            actor_idx: actor,
            n_envs: 2,
            n_records: n as u32,
            layout: Layout::TimeMajor as u32,
        }
    }

    #[test]
    fn two_actors_reach_one_reader_and_bad_rollouts_are_counted() {
        let run = RunId::new(&format!("t{}-rollouts", std::process::id())).expect("valid");
        let _clean = crate::cleanup::CleanOnDrop(run.clone());
        let shape = discrete_shape();
        let learner = names::node(&run, names::Role::Learner).expect("node");
        let mut receiver = RolloutReceiver::new(&learner, &run, limits(64)).expect("receiver");
        let nodes: Vec<_> = (0..2)
            .map(|i| names::node(&run, names::Role::Actor(i)).expect("node"))
            .collect();
        let senders: Vec<RolloutSender> = nodes
            .iter()
            .map(|n| {
                RolloutSender::new(n, &run, 2, 64, &shape, InboxName::Learner).expect("sender")
            })
            .collect();
        // Lazy attach: the reader connects on receive; each sender on update_connections.
        receiver.drain(|_, _, _| {}).expect("drain");
        for s in &senders {
            s.update_connections().expect("update");
        }
        let fill = |i: usize, out: &mut [u32]| out.copy_from_slice(&record(&shape, i));
        for (a, s) in senders.iter().enumerate() {
            assert_eq!(s.send(header(a as u32, 0, 0), 8, fill).expect("send"), 1);
        }
        // Bad ones: another config, an actor index out of range, an odd record count, a NaN.
        let other = RolloutHeader {
            config_hash: 6,
            ..header(0, 1, 0)
        };
        senders[0].send(other, 8, fill).expect("send");
        senders[0].send(header(7, 2, 0), 8, fill).expect("send");
        senders[1].send(header(1, 3, 0), 7, fill).expect("send");
        let nan = |i: usize, out: &mut [u32]| {
            fill(i, out);
            out[8] = f32::NAN.to_bits();
        };
        senders[1].send(header(1, 4, 0), 8, nan).expect("send");
        let mut got = Vec::new();
        let taken = receiver
            .drain(|h, r, _| got.push((h.actor_idx, h.seq, r.len(), r.get(3).words().to_vec())))
            .expect("drain");
        assert_eq!(taken, 2);
        got.sort_by_key(|g| g.0);
        let third = record(&shape, 3);
        assert_eq!(
            got,
            vec![(0, 0, 8, third.clone()), (1, 0, 8, third.clone())]
        );
        for reason in [
            Rejection::ConfigHash,
            Rejection::Index,
            Rejection::Size,
            Rejection::NonFinite,
        ] {
            assert_eq!(receiver.rejected().get(reason), 1, "{reason:?}");
        }
    }

    #[test]
    fn sizes_and_arrangements_are_checked() {
        let lim = limits(4);
        let v = |h: &RolloutHeader, words: &[u32]| RolloutsChannel::validate(h, words, &lim);
        assert_eq!(v(&header(0, 0, 2), &rollout(2)), Ok(Layout::TimeMajor));
        // A record cut short, a count that is not the header's, too many, the wrong env count.
        let mut cut = rollout(2);
        cut.pop();
        assert_eq!(v(&header(0, 0, 2), &cut), Err(Rejection::Size));
        assert_eq!(v(&header(0, 0, 4), &rollout(2)), Err(Rejection::Size));
        assert_eq!(v(&header(0, 0, 6), &rollout(6)), Err(Rejection::Size));
        let one_env = RolloutHeader {
            n_envs: 1,
            ..header(0, 0, 2)
        };
        assert_eq!(v(&one_env, &rollout(2)), Err(Rejection::Size));
        // Time-major rollouts fill every env's step; episode rollouts end an episode; n-step
        // transitions may be any number, none included.
        assert_eq!(v(&header(0, 0, 3), &rollout(3)), Err(Rejection::Size));
        assert_eq!(v(&header(0, 0, 0), &[]), Err(Rejection::Size));
        let episodes = RolloutHeader {
            layout: Layout::Episodes as u32,
            ..header(0, 0, 2)
        };
        assert_eq!(v(&episodes, &rollout(2)), Err(Rejection::Size));
        let mut ended = rollout(2);
        let flags = 2 * 4 + 3;
        let stride = discrete_shape().words();
        ended[stride + flags] = FLAG_EPISODE_END;
        assert_eq!(v(&episodes, &ended), Ok(Layout::Episodes));
        let transitions = RolloutHeader {
            layout: Layout::Transitions as u32,
            n_records: 0,
            ..header(0, 0, 0)
        };
        assert_eq!(v(&transitions, &[]), Ok(Layout::Transitions));
        let unknown = RolloutHeader {
            layout: 3,
            ..header(0, 0, 2)
        };
        assert_eq!(v(&unknown, &rollout(2)), Err(Rejection::Field));
        // A bad field anywhere refuses the whole rollout.
        let mut bad = rollout(4);
        bad[3 * stride + flags + 1] = 2;
        assert_eq!(v(&header(1, 0, 4), &bad), Err(Rejection::Field));
    }
}
