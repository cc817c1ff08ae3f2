//! The rollouts channel: many actors publish batches of transition records, one reader takes them.
//!
//! Publish-subscribe of `[TransitionRecord]` (84-byte `#[repr(C)]` records, written straight into
//! loaned shared memory) with a [`RolloutHeader`]. No overflow: a full reader buffer is not
//! silently overwritten; a send to a full (or dead) reader returns without blocking and reports
//! that it reached nobody, so an actor never hangs on a dead learner. The sender wakes the
//! reader's inbox (the learner's, or the replay server's for the DQN family). Every received
//! rollout is validated (hash, sizes, indices, finite values) and a bad one is dropped and counted.
//!
//! The records are plain data: this crate gives them no meaning beyond their field names.

use bytemuck::{Pod, Zeroable};
use iceoryx2::prelude::*;

use crate::channel::{Channel, Qos, RejectCounts, Rejection};
use crate::names::{InboxName, RunId};
use crate::port::{PortError, Receiver, Sender};

/// Lanes of an observation on the wire: a run's observation (its `obs_dim` values, fixed by its
/// config) fills the first lanes, and the rest are zero. Fixed-size records keep the rollout a
/// typed slice written in place and checked lane by lane; 8 lanes hold every env fulcrum ships.
pub const OBS_LANES: usize = 8;

/// One env step on the wire.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend, Pod, Zeroable)]
#[type_name("fulcrum::TransitionRecord")]
pub struct TransitionRecord {
    // The lengths are written out: rustc 1.95 fails (an internal compiler error) on struct update
    // syntax over these fields in another crate when they are written `[f32; OBS_LANES]`.
    /// Observation before the step (`obs_dim` values, then zeros; [`OBS_LANES`] in all).
    pub obs: [f32; 8],
    /// Observation after the step (`obs_dim` values, then zeros; [`OBS_LANES`] in all).
    pub next_obs: [f32; 8],
    /// Reward.
    pub reward: f32,
    /// Log-probability of the action under the policy that chose it (finite, at most 0).
    pub log_prob: f32,
    /// Multiplies γ in the target: 0 after a termination, 1 otherwise (n-step transitions of
    /// the DQN family: γ^(m-1) over m steps, or 0); always in [0, 1].
    pub discount: f32,
    /// Action taken.
    pub action: u32,
    /// Bit 0: the step ended an episode.
    pub flags: u32,
}

const _: () = assert!(size_of::<TransitionRecord>() == (2 * OBS_LANES + 5) * 4);

/// Flag bit: the step ended an episode.
pub const FLAG_EPISODE_END: u32 = 1;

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
    /// Values of an observation (at most [`OBS_LANES`]; the lanes past them must be zero).
    pub obs_dim: u32,
    /// Largest rollout in records.
    pub max_records: usize,
}

/// What every record is checked against (of a rollout, or of a replay answer).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) struct RecordLimits {
    pub(crate) n_actions: u32,
    pub(crate) obs_dim: u32,
}

/// The exact check of one record: action, discount, log-probability, flags and empty lanes
/// first, then finite values.
pub(crate) fn check_transition(r: &TransitionRecord, lim: RecordLimits) -> Result<(), Rejection> {
    let dim = (lim.obs_dim as usize).min(OBS_LANES);
    let padding_empty = r.obs[dim..]
        .iter()
        .chain(&r.next_obs[dim..])
        .all(|v| v.to_bits() == 0);
    if r.action >= lim.n_actions
        || !(0.0..=1.0).contains(&r.discount)
        || r.log_prob > 0.0
        || r.flags & !FLAG_EPISODE_END != 0
        || !padding_empty
    {
        return Err(Rejection::Field);
    }
    if !(r.obs.iter().chain(&r.next_obs).all(|v| v.is_finite())
        && r.reward.is_finite()
        && r.log_prob.is_finite())
    {
        return Err(Rejection::NonFinite);
    }
    Ok(())
}

/// True only when [`check_transition`] would pass every record; false when it might not (and for a
/// discount of -0.0, which it passes). No branches and no early exit, lane by lane over each
/// record's twenty-one 32-bit words, so the compiler vectorizes it:
/// - a float word (obs, next_obs, reward, log_prob) with all exponent bits set is infinite or
///   NaN;
/// - a log_prob word is at most 0 when it is +0 or has its sign bit set (1 less than it, as an
///   unsigned word, is then at least 2^31 - 1);
/// - the bits of non-negative floats order as the floats do, so the largest discount word is at
///   most 1.0's bits exactly when every discount is in [+0, 1] (a sign bit makes a word larger);
/// - the largest action word is below `n_actions`;
/// - the flags words, OR-ed, hold no bit but the episode end's;
/// - the observation lanes past `obs_dim`, OR-ed, hold no bit at all.
fn records_surely_valid(records: &[TransitionRecord], lim: RecordLimits) -> bool {
    const EXPONENT: u32 = 0x7f80_0000;
    const WORDS: usize = 2 * OBS_LANES + 5;
    const NEXT_OBS: usize = OBS_LANES;
    const LOG_PROB: usize = 2 * OBS_LANES + 1;
    const DISCOUNT: usize = LOG_PROB + 1;
    const ACTION: usize = DISCOUNT + 1;
    const FLAGS: usize = ACTION + 1;
    let mut non_finite = [0u32; WORDS];
    let mut largest = [0u32; WORDS];
    let mut any_bits = [0u32; WORDS];
    let mut positive_log_prob = 0u32;
    for r in records {
        let mut words = [0u32; WORDS];
        for lane in 0..OBS_LANES {
            words[lane] = r.obs[lane].to_bits();
            words[NEXT_OBS + lane] = r.next_obs[lane].to_bits();
        }
        words[LOG_PROB - 1] = r.reward.to_bits();
        words[LOG_PROB] = r.log_prob.to_bits();
        words[DISCOUNT] = r.discount.to_bits();
        words[ACTION] = r.action;
        words[FLAGS] = r.flags;
        for lane in 0..WORDS {
            non_finite[lane] |= u32::from(words[lane] & EXPONENT == EXPONENT);
            largest[lane] = largest[lane].max(words[lane]);
            any_bits[lane] |= words[lane];
        }
        positive_log_prob |= u32::from(words[LOG_PROB].wrapping_sub(1) < 0x7fff_ffff);
    }
    let dim = (lim.obs_dim as usize).min(OBS_LANES);
    let padding = any_bits[dim..OBS_LANES]
        .iter()
        .chain(&any_bits[NEXT_OBS + dim..NEXT_OBS + OBS_LANES])
        .fold(0, |acc, &bits| acc | bits);
    non_finite[..DISCOUNT].iter().all(|&bad| bad == 0)
        && positive_log_prob == 0
        && largest[DISCOUNT] <= 1.0f32.to_bits()
        && largest[ACTION] < lim.n_actions
        && any_bits[FLAGS] & !FLAG_EPISODE_END == 0
        && padding == 0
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
    type Record = TransitionRecord;
    type Limits = RolloutLimits;
    type Decoded = Layout;

    fn qos(n_actors: usize) -> Qos {
        Qos::to_one_reader(n_actors, READER_BUFFER)
    }

    /// Checks the run's hash, the sender, the sizes and arrangement, and every record
    /// ([`check_transitions`]); decodes the layout.
    fn validate(
        h: &RolloutHeader,
        records: &[TransitionRecord],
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
        let n = records.len();
        let arranged = match layout {
            Layout::TimeMajor => n > 0 && n.is_multiple_of(lim.n_envs.max(1) as usize),
            Layout::Episodes => records
                .last()
                .is_some_and(|r| r.flags & FLAG_EPISODE_END != 0),
            Layout::Transitions => true,
        };
        if h.n_records as usize != n || n > lim.max_records || h.n_envs != lim.n_envs || !arranged {
            return Err(Rejection::Size);
        }
        check_transitions(
            records,
            RecordLimits {
                n_actions: lim.n_actions,
                obs_dim: lim.obs_dim,
            },
        )?;
        Ok(layout)
    }
}

/// Checks every record of a rollout or a replay answer: an action below `n_actions`, a discount
/// in [0, 1], a log-probability at most 0, no flag but the episode end's, zeros past the observation's width, finite values.
pub(crate) fn check_transitions(
    records: &[TransitionRecord],
    lim: RecordLimits,
) -> Result<(), Rejection> {
    // The branch-free pass vouches for a good rollout in about half the exact check's time (a
    // quarter of a reader's time per rollout of 256 went to the exact check); a rollout it cannot
    // vouch for is walked by the exact check, which names what is wrong with the first bad record.
    if records_surely_valid(records, lim) {
        return Ok(());
    }
    records.iter().try_for_each(|r| check_transition(r, lim))
}

/// An actor's end.
#[derive(Debug)]
pub struct RolloutSender {
    sender: Sender<RolloutsChannel>,
}

impl RolloutSender {
    /// Opens the rollouts service of `run` (with `n_actors` actors) for sending rollouts of up
    /// to `max_records` records to the reader behind `inbox`.
    pub fn new(
        node: &Node<ipc::Service>,
        run: &RunId,
        n_actors: usize,
        max_records: usize,
        inbox: InboxName,
    ) -> Result<Self, PortError> {
        let sender = Sender::open(node, run, n_actors, max_records, Some(inbox))?;
        Ok(Self { sender })
    }

    /// Sends one rollout of `n_records` records, each written in shared memory by `fill(i)`.
    /// Returns how many readers received it (0: none attached, or the reader's buffer was full).
    pub fn send(
        &self,
        header: RolloutHeader,
        n_records: usize,
        fill: impl FnMut(usize) -> TransitionRecord,
    ) -> Result<usize, PortError> {
        let header = RolloutHeader {
            n_records: n_records as u32,
            ..header
        };
        self.sender.send(header, n_records, fill)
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
}

impl RolloutReceiver {
    /// Opens the run's rollouts service for reading.
    pub fn new(
        node: &Node<ipc::Service>,
        run: &RunId,
        limits: RolloutLimits,
    ) -> Result<Self, PortError> {
        let receiver = Receiver::open(node, run, limits.n_actors as usize, limits)?;
        Ok(Self { receiver })
    }

    /// Hands every valid rollout waiting (in arrival order) to `take` with its layout; drops and
    /// counts bad ones. Returns how many were taken.
    pub fn drain(
        &mut self,
        take: impl FnMut(&RolloutHeader, &[TransitionRecord], Layout),
    ) -> Result<usize, PortError> {
        self.receiver.drain(take)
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

    /// The observation width of the tests' runs.
    const OBS_DIM: u32 = 4;

    fn record(i: usize) -> TransitionRecord {
        let mut obs = [0.0; OBS_LANES];
        obs[0] = i as f32;
        let mut next_obs = [0.0; OBS_LANES];
        next_obs[0] = i as f32 + 1.0;
        TransitionRecord {
            obs,
            next_obs,
            reward: 1.0,
            log_prob: -0.5,
            discount: 1.0,
            action: (i % 2) as u32,
            flags: 0,
        }
    }

    #[test]
    fn two_actors_reach_one_reader_and_bad_rollouts_are_counted() {
        let run = RunId::new(&format!("t{}-rollouts", std::process::id())).expect("valid");
        let _clean = crate::cleanup::CleanOnDrop(run.clone());
        let limits = RolloutLimits {
            config_hash: 5,
            n_actors: 2,
            n_envs: 2,
            n_actions: 2,
            obs_dim: OBS_DIM,
            max_records: 64,
        };
        let learner = names::node(&run, names::Role::Learner).expect("node");
        let mut receiver = RolloutReceiver::new(&learner, &run, limits).expect("receiver");
        let nodes: Vec<_> = (0..2)
            .map(|i| names::node(&run, names::Role::Actor(i)).expect("node"))
            .collect();
        let senders: Vec<RolloutSender> = nodes
            .iter()
            .map(|n| RolloutSender::new(n, &run, 2, 64, InboxName::Learner).expect("sender"))
            .collect();
        // Lazy attach: the reader connects on receive; each sender on update_connections.
        receiver.drain(|_, _, _| {}).expect("drain");
        for s in &senders {
            s.update_connections().expect("update");
        }
        let header = |actor: u32, seq: u64| RolloutHeader {
            config_hash: 5,
            params_version: 3,
            seq,
            incarnation: 1,
            actor_idx: actor,
            n_envs: 2,
            n_records: 0,
            layout: Layout::TimeMajor as u32,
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
            .drain(|h, r, _| got.push((h.actor_idx, h.seq, r.len(), r[3])))
            .expect("drain");
        assert_eq!(taken, 2);
        got.sort_by_key(|g| g.0);
        assert_eq!(got, vec![(0, 0, 8, record(3)), (1, 0, 8, record(3))]);
        for reason in [
            Rejection::ConfigHash,
            Rejection::Index,
            Rejection::Size,
            Rejection::NonFinite,
        ] {
            assert_eq!(receiver.rejected().get(reason), 1, "{reason:?}");
        }
    }

    /// Values at and around every boundary the checks draw, for every field.
    fn edge_records() -> Vec<TransitionRecord> {
        let floats = [
            0.0,
            -0.0,
            0.5,
            1.0,
            -3.0,
            f32::MAX,
            f32::MIN,
            f32::MIN_POSITIVE,
            1e-45,
            f32::INFINITY,
            f32::NEG_INFINITY,
            f32::NAN,
            -f32::NAN,
        ];
        let discounts = [0.0, -0.0, 0.5, 1.0, 1.000_000_1, -1e-45, -0.1, 2.0];
        let mut out = Vec::new();
        // Every lane of both observations (those past the width must stay zero), the reward,
        // the log-probability and the discount.
        for &v in floats.iter().chain(&discounts) {
            for slot in 0..2 * OBS_LANES + 3 {
                let mut r = record(1);
                match slot {
                    s if s < OBS_LANES => r.obs[s] = v,
                    s if s < 2 * OBS_LANES => r.next_obs[s - OBS_LANES] = v,
                    s if s == 2 * OBS_LANES => r.reward = v,
                    s if s == 2 * OBS_LANES + 1 => r.log_prob = v,
                    _ => r.discount = v,
                }
                out.push(r);
            }
        }
        for action in [0, 1, 2, 3, 0x7f80_0000, u32::MAX] {
            out.push(TransitionRecord {
                action,
                ..record(1)
            });
        }
        for flags in [0, 1, 2, 3, 0x8000_0000, u32::MAX] {
            out.push(TransitionRecord { flags, ..record(1) });
        }
        out
    }

    #[test]
    fn the_fast_check_vouches_only_for_what_the_exact_check_passes() {
        let n_actions = 2;
        let record_limits = RecordLimits {
            n_actions,
            obs_dim: OBS_DIM,
        };
        for r in edge_records() {
            let exact = check_transition(&r, record_limits);
            let fast = records_surely_valid(&[r], record_limits);
            assert!(!fast || exact.is_ok(), "{r:?}");
            // It vouches for every good record but one with a discount of -0.0.
            let negative_zero = r.discount.to_bits() == (-0.0f32).to_bits();
            assert_eq!(fast, exact.is_ok() && !negative_zero, "{r:?}");
            // In a rollout, one bad record anywhere is seen, and validate agrees with the exact
            // check either way.
            let lim = RolloutLimits {
                config_hash: 1,
                n_actors: 1,
                n_envs: 1,
                n_actions,
                obs_dim: OBS_DIM,
                max_records: 256,
            };
            for at in [0, 100, 255] {
                let mut rollout = vec![record(1); 256];
                rollout[at] = r;
                let h = RolloutHeader {
                    config_hash: 1,
                    n_envs: 1,
                    n_records: 256,
                    ..RolloutHeader::default()
                };
                assert_eq!(records_surely_valid(&rollout, record_limits), fast, "{r:?}");
                assert_eq!(
                    RolloutsChannel::validate(&h, &rollout, &lim).map(|_| ()),
                    exact,
                    "{r:?} at {at}"
                );
            }
        }
    }

    #[test]
    fn field_checks() {
        let lim = RolloutLimits {
            config_hash: 1,
            n_actors: 1,
            n_envs: 1,
            n_actions: 2,
            obs_dim: OBS_DIM,
            max_records: 4,
        };
        let h = RolloutHeader {
            config_hash: 1,
            n_envs: 1,
            n_records: 1,
            ..RolloutHeader::default()
        };
        assert_eq!(
            RolloutsChannel::validate(&h, &[record(0)], &lim),
            Ok(Layout::TimeMajor)
        );
        assert_eq!(
            RolloutsChannel::validate(
                &h,
                &[TransitionRecord {
                    action: 2,
                    ..record(0)
                }],
                &lim
            ),
            Err(Rejection::Field)
        );
        assert_eq!(
            RolloutsChannel::validate(
                &h,
                &[TransitionRecord {
                    discount: 1.5,
                    ..record(0)
                }],
                &lim
            ),
            Err(Rejection::Field)
        );
        for discount in [-0.1, f32::NAN] {
            let bad = TransitionRecord {
                discount,
                ..record(0)
            };
            assert_eq!(
                RolloutsChannel::validate(&h, &[bad], &lim),
                Err(Rejection::Field)
            );
        }
        // A log-probability above 0 is no probability.
        for log_prob in [0.5, f32::MIN_POSITIVE] {
            let bad = TransitionRecord {
                log_prob,
                ..record(0)
            };
            assert_eq!(
                RolloutsChannel::validate(&h, &[bad], &lim),
                Err(Rejection::Field)
            );
        }
        // An n-step transition's discount is γ^(m-1): anything in [0, 1].
        let n_step = TransitionRecord {
            discount: 0.5,
            ..record(0)
        };
        assert_eq!(
            RolloutsChannel::validate(&h, &[n_step], &lim),
            Ok(Layout::TimeMajor)
        );
        assert_eq!(
            RolloutsChannel::validate(
                &h,
                &[TransitionRecord {
                    flags: 2,
                    ..record(0)
                }],
                &lim
            ),
            Err(Rejection::Field)
        );
        let big = RolloutHeader { n_records: 5, ..h };
        assert_eq!(
            RolloutsChannel::validate(&big, &[record(0); 5], &lim),
            Err(Rejection::Size)
        );
        // Time-major and episode rollouts are never empty; n-step transitions may be.
        let empty = RolloutHeader { n_records: 0, ..h };
        assert_eq!(
            RolloutsChannel::validate(&empty, &[], &lim),
            Err(Rejection::Size)
        );
        let episodes = RolloutHeader {
            layout: Layout::Episodes as u32,
            ..empty
        };
        assert_eq!(
            RolloutsChannel::validate(&episodes, &[], &lim),
            Err(Rejection::Size)
        );
        let transitions = RolloutHeader {
            layout: Layout::Transitions as u32,
            ..empty
        };
        assert_eq!(
            RolloutsChannel::validate(&transitions, &[], &lim),
            Ok(Layout::Transitions)
        );
        let unknown = RolloutHeader { layout: 3, ..h };
        assert_eq!(
            RolloutsChannel::validate(&unknown, &[record(0)], &lim),
            Err(Rejection::Field)
        );
    }
}
