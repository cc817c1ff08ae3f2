//! What a channel is, as data: its service, header and record types, quality of service, and the
//! check every received message passes — independent of the transport that carries it.
//!
//! A channel is a message of one `#[repr(C)]` header and `[Record]`. Each channel module
//! (`params`, `rollouts`, ...) describes its channel once, as an implementation of [`Channel`],
//! and adds only its specifics (its header, record and check, and the typed ends its roles use).
//! [`crate::port`] carries any [`Channel`] over iceoryx2 shared memory; a second transport (a
//! bridge to another host) carries the same descriptions: the service suffix names the channel
//! on the wire, the header and records travel byte for byte, and [`Channel::validate`] checks
//! them again on arrival, exactly as a local receiver does.
//!
//! The check does more than accept or refuse: it decodes the header's wire enums (a `u32` on the
//! wire) into [`Channel::Decoded`], so a receiver matches on an enum it was handed, never on a
//! raw number again.
//!
//! What a receiver accepts is [`Channel::Limits`], built from the run's config: hashes, counts,
//! ranges and shapes. A record's width belongs there too: a channel whose records are `f32` words
//! (as params and gradients are) checks the count against the run's shape, so a record that is
//! not a fixed struct (an observation of another width) is a `Limits` field, not a new type.

use core::fmt::Debug;

use crate::names::{NameError, RunId};

/// Why a received message was dropped.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Rejection {
    /// Another run's config (its header carries a different config hash).
    ConfigHash,
    /// Another network layout.
    LayoutHash,
    /// A sender, actor or slot index out of range.
    Index,
    /// Sizes disagree (header, payload, the run's shapes) or exceed a limit.
    Size,
    /// A field out of its range (an action, a discount, flags, a kind).
    Field,
    /// A NaN or infinity.
    NonFinite,
}

impl Rejection {
    /// What the reason means, for logs and errors.
    pub fn describe(self) -> &'static str {
        match self {
            Rejection::ConfigHash => "its config hash is not this run's",
            Rejection::LayoutHash => "its network layout hash is not this run's",
            Rejection::Index => "an index in it is out of range",
            Rejection::Size => "its sizes are inconsistent or too large",
            Rejection::Field => "a field in it is out of range",
            Rejection::NonFinite => "it holds a NaN or an infinity",
        }
    }
}

/// Rejected messages of one receiver, by reason.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct RejectCounts([u64; 6]);

impl RejectCounts {
    /// Messages dropped for `reason`.
    pub fn get(&self, reason: Rejection) -> u64 {
        self.0[reason as usize]
    }

    /// Messages dropped for any reason.
    pub fn total(&self) -> u64 {
        self.0.iter().sum()
    }

    /// Adds `other`'s counts.
    pub fn add(&mut self, other: &RejectCounts) {
        for (a, b) in self.0.iter_mut().zip(other.0) {
            *a += b;
        }
    }

    /// Counts one message dropped from `channel` for `reason` (and logs the first of a kind).
    pub fn count(&mut self, reason: Rejection, channel: &str) {
        let n = &mut self.0[reason as usize];
        *n += 1;
        // Every rejection is counted; the first of each kind and then every 1000th is logged,
        // so a hostile sender cannot flood the log.
        if *n == 1 || n.is_multiple_of(1000) {
            tracing::warn!(
                channel,
                count = *n,
                "rejected a {channel} message: {}",
                reason.describe()
            );
        }
    }
}

/// Quality of service of a channel, given once per channel so every process opens it alike.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Qos {
    /// Senders at most.
    pub max_publishers: usize,
    /// Receivers at most.
    pub max_subscribers: usize,
    /// Messages a late receiver gets from each sender.
    pub history: usize,
    /// Messages a receiver buffers.
    pub buffer: usize,
    /// A full buffer drops its oldest message (watch semantics) instead of refusing the new one.
    pub overwrite_oldest: bool,
}

impl Qos {
    /// Every role may send (the actors, with room for a restarted one and a tool) to one reader
    /// (and a restarted one); nothing is kept for a late reader and nothing overwritten: a sender
    /// whose reader has `buffer` messages waiting is told it reached nobody.
    pub fn to_one_reader(n_actors: usize, buffer: usize) -> Qos {
        Qos {
            max_publishers: crate::names::max_roles(n_actors),
            max_subscribers: 2,
            history: 0,
            buffer,
            overwrite_oldest: false,
        }
    }
}

/// A header or record type: plain `#[repr(C)]` data that travels as it is. `Pod` (derived, so
/// checked by the compiler: no padding, every bit pattern a value) lets a transport that carries
/// bytes, such as the bridge to another host, turn them back into headers and records without
/// `unsafe`; the channel's check then decides whether they are acceptable.
pub trait Record: Debug + Copy + ZeroCopySend + bytemuck::Pod + 'static {}
impl<T: Debug + Copy + ZeroCopySend + bytemuck::Pod + 'static> Record for T {}

/// The description of one publish-subscribe channel.
pub trait Channel: 'static {
    /// The channel in logs and rejection counts ("rollout").
    const NAME: &'static str;
    /// The service's name within the run: `fulcrum/<run-id>/<SERVICE>`.
    const SERVICE: &'static str;
    /// What travels with every message.
    type Header: Record + Default;
    /// What a message is a slice of.
    type Record: Record;
    /// What a receiver accepts, from the run's config.
    type Limits: Debug + Send + 'static;
    /// What the check decodes from the header's wire enums (`()` for a channel without any).
    type Decoded: Copy;

    /// The channel's quality of service in a run of `n_actors` actors.
    fn qos(n_actors: usize) -> Qos;

    /// Checks one received message, and decodes its wire enums.
    fn validate(
        header: &Self::Header,
        records: &[Self::Record],
        limits: &Self::Limits,
    ) -> Result<Self::Decoded, Rejection>;

    /// The channel's service in `run`.
    fn service(run: &RunId) -> Result<iceoryx2::prelude::ServiceName, NameError> {
        crate::names::service(run, Self::SERVICE)
    }
}

/// True when every value is finite.
pub fn all_finite(values: &[f32]) -> bool {
    values.iter().all(|v| v.is_finite())
}

/// The derive every header and record type needs (a channel defined outside this crate, such
/// as a benchmark's, derives it from here).
pub use iceoryx2::prelude::ZeroCopySend;
