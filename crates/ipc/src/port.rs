//! The one publish-subscribe port pair every channel is carried on, over iceoryx2.
//!
//! A [`Sender`] of a [`Channel`] writes records straight into loaned shared memory and then
//! wakes the reader's inbox ([`crate::wake`]); a [`Receiver`] checks every message with the
//! channel's own [`Channel::validate`] before handing it on, and drops and counts a bad one (with
//! a warning that names the problem), never a panic.

use core::fmt::Debug;

use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::port::update_connections::UpdateConnections;
use iceoryx2::prelude::*;

use crate::channel::{Channel, Qos, RejectCounts};
use crate::names::{InboxName, RunId};
use crate::wake::Waker;

pub use crate::error::PortError;

type Factory<C> = iceoryx2::service::port_factory::publish_subscribe::PortFactory<
    ipc::Service,
    [<C as Channel>::Record],
    <C as Channel>::Header,
>;

fn open<C: Channel>(
    node: &Node<ipc::Service>,
    run: &RunId,
    n_actors: usize,
) -> Result<Factory<C>, PortError> {
    let name = C::service(run)?;
    let qos: Qos = C::qos(n_actors);
    node.service_builder(&name)
        .publish_subscribe::<[C::Record]>()
        .user_header::<C::Header>()
        .max_publishers(qos.max_publishers)
        .max_subscribers(qos.max_subscribers)
        .max_nodes(qos.max_publishers + qos.max_subscribers + 8)
        .history_size(qos.history)
        .subscriber_max_buffer_size(qos.buffer.max(qos.history).max(1))
        .enable_safe_overflow(qos.overwrite_oldest)
        .open_or_create()
        .map_err(|e| PortError::new(format!("opening service {}", name.as_str()), e))
}

/// The sending end of channel `C`.
#[derive(Debug)]
pub struct Sender<C: Channel> {
    publisher: Publisher<ipc::Service, [C::Record], C::Header>,
    waker: Option<Waker>,
}

impl<C: Channel> Sender<C> {
    /// Opens `C` in `run` (of `n_actors` actors) for sending messages of up to `max_records`
    /// records (larger ones grow the shared-memory segment); the inbox `wake` is told after every
    /// send.
    pub fn open(
        node: &Node<ipc::Service>,
        run: &RunId,
        n_actors: usize,
        max_records: usize,
        wake: Option<InboxName>,
    ) -> Result<Self, PortError> {
        let publisher = open::<C>(node, run, n_actors)?
            .publisher_builder()
            .initial_max_slice_len(max_records.max(1))
            .allocation_strategy(AllocationStrategy::PowerOfTwo)
            // Never block on a full or dead reader: the send reports that it reached nobody.
            .backpressure_strategy(BackpressureStrategy::DiscardData)
            .create()
            .map_err(|e| PortError::new(format!("creating the {} sender", C::NAME), e))?;
        let waker = wake
            .map(|inbox| Waker::new(node, run, inbox, n_actors))
            .transpose()?;
        Ok(Self { publisher, waker })
    }

    /// Sends `header` and `n_records` records written in place by `fill(i)`; returns how many
    /// receivers it reached.
    pub fn send(
        &self,
        header: C::Header,
        n_records: usize,
        fill: impl FnMut(usize) -> C::Record,
    ) -> Result<usize, PortError> {
        let mut sample = self
            .publisher
            .loan_slice_uninit(n_records)
            .map_err(|e| PortError::new(format!("loaning {} memory", C::NAME), e))?;
        *sample.user_header_mut() = header;
        let reached = sample
            .write_from_fn(fill)
            .send()
            .map_err(|e| PortError::new(format!("sending a {} message", C::NAME), e))?;
        if let Some(waker) = &self.waker {
            waker.wake()?;
        }
        Ok(reached)
    }

    /// Sends `header` and `n_records` records that `fill` writes in place (over zeros: the loan is
    /// cleared first, which costs a fraction of the writing and needs no `unsafe`); returns how
    /// many receivers it reached.
    pub fn send_in_place(
        &self,
        header: C::Header,
        n_records: usize,
        fill: impl FnOnce(&mut [C::Record]),
    ) -> Result<usize, PortError>
    where
        C::Record: Default,
    {
        let mut sample = self
            .publisher
            .loan_slice_uninit(n_records)
            .map_err(|e| PortError::new(format!("loaning {} memory", C::NAME), e))?
            .write_from_fn(|_| C::Record::default());
        *sample.user_header_mut() = header;
        fill(sample.payload_mut());
        let reached = sample
            .send()
            .map_err(|e| PortError::new(format!("sending a {} message", C::NAME), e))?;
        if let Some(waker) = &self.waker {
            waker.wake()?;
        }
        Ok(reached)
    }

    /// Sends `header` and a copy of `records`.
    pub fn send_slice(&self, header: C::Header, records: &[C::Record]) -> Result<usize, PortError> {
        self.send(header, records.len(), |i| records[i])
    }

    /// Connects to receivers that appeared since the last send and hands them history.
    pub fn update_connections(&self) -> Result<(), PortError> {
        self.publisher
            .update_connections()
            .map_err(|e| PortError::new(format!("updating {} connections", C::NAME), e))
    }
}

/// The receiving end of channel `C`.
pub struct Receiver<C: Channel> {
    subscriber: Subscriber<ipc::Service, [C::Record], C::Header>,
    limits: C::Limits,
    rejected: RejectCounts,
}

impl<C: Channel> Debug for Receiver<C> {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("Receiver")
            .field("channel", &C::NAME)
            .field("limits", &self.limits)
            .field("rejected", &self.rejected)
            .finish_non_exhaustive()
    }
}

impl<C: Channel> Receiver<C> {
    /// Opens `C` in `run` (of `n_actors` actors) for receiving what `limits` accepts.
    pub fn open(
        node: &Node<ipc::Service>,
        run: &RunId,
        n_actors: usize,
        limits: C::Limits,
    ) -> Result<Self, PortError> {
        let subscriber = open::<C>(node, run, n_actors)?
            .subscriber_builder()
            .create()
            .map_err(|e| PortError::new(format!("creating the {} receiver", C::NAME), e))?;
        Ok(Self {
            subscriber,
            limits,
            rejected: RejectCounts::default(),
        })
    }

    /// Hands every valid message waiting, in arrival order, to `take` with what the check
    /// decoded; drops and counts bad ones. Returns how many were taken.
    pub fn drain(
        &mut self,
        mut take: impl FnMut(&C::Header, &[C::Record], C::Decoded),
    ) -> Result<usize, PortError> {
        let mut taken = 0;
        while let Some(sample) = self
            .subscriber
            .receive()
            .map_err(|e| PortError::new(format!("receiving {} messages", C::NAME), e))?
        {
            match C::validate(sample.user_header(), sample.payload(), &self.limits) {
                Ok(decoded) => {
                    take(sample.user_header(), sample.payload(), decoded);
                    taken += 1;
                }
                Err(reason) => self.rejected.count(reason, C::NAME),
            }
        }
        Ok(taken)
    }

    /// Connects to senders that appeared since the last receive.
    pub fn update_connections(&self) -> Result<(), PortError> {
        self.subscriber
            .update_connections()
            .map_err(|e| PortError::new(format!("updating {} connections", C::NAME), e))
    }

    /// Messages dropped so far.
    pub fn rejected(&self) -> &RejectCounts {
        &self.rejected
    }
}
