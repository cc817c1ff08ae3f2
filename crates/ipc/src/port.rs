//! The one publish-subscribe port pair every channel is built on.
//!
//! A channel is `[T]` records with a `#[repr(C)]` header `H` as iceoryx2 user header. The sender
//! writes records straight into loaned shared memory and then wakes the reader's inbox
//! ([`crate::wake`]); the receiver validates every message with the channel's own check before
//! handing it on, and drops and counts a bad one (with a warning that names the problem), never a
//! panic. The channel modules (`params`, `rollouts`, ...) only add their header, their record, their
//! quality of service and their check.

use core::fmt::Debug;

use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::port::update_connections::UpdateConnections;
use iceoryx2::prelude::*;

use crate::wake::Waker;

/// A failure of the iceoryx2 layer, with what was being done.
#[derive(Debug, thiserror::Error)]
#[error("{what}: {detail}")]
pub struct PortError {
    /// The operation.
    pub what: String,
    /// iceoryx2's error.
    pub detail: String,
}

impl PortError {
    /// An error while doing `what`.
    pub fn new(what: impl Into<String>, detail: impl Debug) -> Self {
        Self {
            what: what.into(),
            detail: format!("{detail:?}"),
        }
    }
}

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

type Factory<T, H> =
    iceoryx2::service::port_factory::publish_subscribe::PortFactory<ipc::Service, [T], H>;

/// Records of a channel.
pub trait Record: Debug + Copy + ZeroCopySend + 'static {}
impl<T: Debug + Copy + ZeroCopySend + 'static> Record for T {}

fn open<T: Record, H: Record>(
    node: &Node<ipc::Service>,
    name: &ServiceName,
    qos: &Qos,
) -> Result<Factory<T, H>, PortError> {
    node.service_builder(name)
        .publish_subscribe::<[T]>()
        .user_header::<H>()
        .max_publishers(qos.max_publishers)
        .max_subscribers(qos.max_subscribers)
        .max_nodes(qos.max_publishers + qos.max_subscribers + 8)
        .history_size(qos.history)
        .subscriber_max_buffer_size(qos.buffer.max(qos.history).max(1))
        .enable_safe_overflow(qos.overwrite_oldest)
        .open_or_create()
        .map_err(|e| PortError::new(format!("opening service {}", name.as_str()), e))
}

/// The sending end of a channel.
#[derive(Debug)]
pub struct Sender<T: Record, H: Record> {
    publisher: Publisher<ipc::Service, [T], H>,
    waker: Option<Waker>,
    channel: &'static str,
}

impl<T: Record, H: Record + Default> Sender<T, H> {
    /// Opens `name` for sending messages of up to `max_records` records (larger ones grow the
    /// shared-memory segment); `waker` is told after every send.
    pub fn new(
        node: &Node<ipc::Service>,
        name: &ServiceName,
        qos: &Qos,
        max_records: usize,
        waker: Option<Waker>,
        channel: &'static str,
    ) -> Result<Self, PortError> {
        let publisher = open::<T, H>(node, name, qos)?
            .publisher_builder()
            .initial_max_slice_len(max_records.max(1))
            .allocation_strategy(AllocationStrategy::PowerOfTwo)
            // Never block on a full or dead reader: the send reports that it reached nobody.
            .backpressure_strategy(BackpressureStrategy::DiscardData)
            .create()
            .map_err(|e| PortError::new(format!("creating the {channel} sender"), e))?;
        Ok(Self {
            publisher,
            waker,
            channel,
        })
    }

    /// Sends `header` and `n_records` records written in place by `fill(i)`; returns how many
    /// receivers it reached.
    pub fn send(
        &self,
        header: H,
        n_records: usize,
        fill: impl FnMut(usize) -> T,
    ) -> Result<usize, PortError> {
        let mut sample = self
            .publisher
            .loan_slice_uninit(n_records)
            .map_err(|e| PortError::new(format!("loaning {} memory", self.channel), e))?;
        *sample.user_header_mut() = header;
        let reached = sample
            .write_from_fn(fill)
            .send()
            .map_err(|e| PortError::new(format!("sending a {} message", self.channel), e))?;
        if let Some(waker) = &self.waker {
            waker.wake()?;
        }
        Ok(reached)
    }

    /// Sends `header` and a copy of `records`.
    pub fn send_slice(&self, header: H, records: &[T]) -> Result<usize, PortError> {
        self.send(header, records.len(), |i| records[i])
    }

    /// Connects to receivers that appeared since the last send and hands them history.
    pub fn update_connections(&self) -> Result<(), PortError> {
        self.publisher
            .update_connections()
            .map_err(|e| PortError::new(format!("updating {} connections", self.channel), e))
    }
}

/// Checks one received message.
pub type Check<T, H> = Box<dyn Fn(&H, &[T]) -> Result<(), Rejection>>;

/// The receiving end of a channel.
pub struct Receiver<T: Record, H: Record> {
    subscriber: Subscriber<ipc::Service, [T], H>,
    check: Check<T, H>,
    rejected: RejectCounts,
    channel: &'static str,
}

impl<T: Record, H: Record> Debug for Receiver<T, H> {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("Receiver")
            .field("channel", &self.channel)
            .field("rejected", &self.rejected)
            .finish_non_exhaustive()
    }
}

impl<T: Record, H: Record> Receiver<T, H> {
    /// Opens `name` for receiving; every message goes through `check` first.
    pub fn new(
        node: &Node<ipc::Service>,
        name: &ServiceName,
        qos: &Qos,
        check: Check<T, H>,
        channel: &'static str,
    ) -> Result<Self, PortError> {
        let subscriber = open::<T, H>(node, name, qos)?
            .subscriber_builder()
            .create()
            .map_err(|e| PortError::new(format!("creating the {channel} receiver"), e))?;
        Ok(Self {
            subscriber,
            check,
            rejected: RejectCounts::default(),
            channel,
        })
    }

    /// Hands every valid message waiting, in arrival order, to `take`; drops and counts bad
    /// ones. Returns how many were taken.
    pub fn drain(&mut self, mut take: impl FnMut(&H, &[T])) -> Result<usize, PortError> {
        let mut taken = 0;
        while let Some(sample) = self
            .subscriber
            .receive()
            .map_err(|e| PortError::new(format!("receiving {} messages", self.channel), e))?
        {
            match (self.check)(sample.user_header(), sample.payload()) {
                Ok(()) => {
                    take(sample.user_header(), sample.payload());
                    taken += 1;
                }
                Err(reason) => self.rejected.count(reason, self.channel),
            }
        }
        Ok(taken)
    }

    /// Connects to senders that appeared since the last receive.
    pub fn update_connections(&self) -> Result<(), PortError> {
        self.subscriber
            .update_connections()
            .map_err(|e| PortError::new(format!("updating {} connections", self.channel), e))
    }

    /// Messages dropped so far.
    pub fn rejected(&self) -> &RejectCounts {
        &self.rejected
    }
}

/// True when every value is finite.
pub fn all_finite(values: &[f32]) -> bool {
    values.iter().all(|v| v.is_finite())
}
