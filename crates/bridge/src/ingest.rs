//! Messages from the other host, published on this one: decoded, checked by their channel's own
//! check exactly as a local receiver checks them, and sent through a sender of their own per
//! remote sender (so each keeps its own history and its own share of the reader's buffer, as
//! the role it stands in for would have).

use std::collections::HashMap;

use ipc::channel::{Channel, RejectCounts, Rejection};
use ipc::names::{InboxName, RoleNode, RunId};
use ipc::port::{PortError, Sender};
use ipc::wake::Waker;

use crate::link::{Counters, Shared};

/// One channel's way in.
pub struct Ingest<C: Channel> {
    limits: C::Limits,
    max_records: usize,
    wakers: Vec<Waker>,
    senders: HashMap<usize, Sender<C>>,
    records: Vec<C::Record>,
    rejected: RejectCounts,
}

impl<C: Channel> std::fmt::Debug for Ingest<C> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Ingest")
            .field("channel", &C::NAME)
            .field("senders", &self.senders.len())
            .field("rejected", &self.rejected)
            .finish_non_exhaustive()
    }
}

/// Where an ingested message goes.
#[derive(Debug, Clone, Copy)]
pub struct Local<'a> {
    /// The bridge's node.
    pub node: &'a RoleNode,
    /// The run.
    pub run: &'a RunId,
    /// Its actor count (services are sized by it).
    pub n_actors: usize,
}

impl<C: Channel> Ingest<C> {
    /// The way in for messages that `limits` accepts, of up to `max_records` records, waking
    /// `inboxes` after each.
    pub fn new(
        local: Local<'_>,
        limits: C::Limits,
        max_records: usize,
        inboxes: &[InboxName],
    ) -> Result<Self, PortError> {
        Ok(Self {
            limits,
            max_records,
            wakers: inboxes
                .iter()
                .map(|&inbox| Waker::new(local.node, local.run, inbox, local.n_actors))
                .collect::<Result<_, _>>()?,
            senders: HashMap::new(),
            records: Vec::new(),
            rejected: RejectCounts::default(),
        })
    }

    /// Publishes the message in `bytes`, which the key says sender `from` sent, if it passes the
    /// channel's check and `sender_of` (what the message says about its sender) agrees with the
    /// key. Returns whether it was published (a dropped message is counted and logged).
    pub fn take(
        &mut self,
        local: Local<'_>,
        shared: &Shared,
        from: usize,
        bytes: &[u8],
        sender_of: impl Fn(&C::Header, C::Decoded) -> usize,
    ) -> Result<bool, PortError> {
        let checked = crate::wire::decode::<C>(bytes, &mut self.records).and_then(|header| {
            let decoded = C::validate(&header, &self.records, &self.limits)?;
            if sender_of(&header, decoded) == from {
                Ok((header, decoded))
            } else {
                // The key names another sender than the message: a forged or confused key.
                Err(Rejection::Index)
            }
        });
        let header = match checked {
            Ok((header, _)) => header,
            Err(reason) => {
                self.rejected.count(reason, C::NAME);
                Counters::bump(&shared.counters.rejected);
                return Ok(false);
            }
        };
        let sender = match self.senders.entry(from) {
            std::collections::hash_map::Entry::Occupied(e) => e.into_mut(),
            std::collections::hash_map::Entry::Vacant(e) => {
                match Sender::open(
                    local.node,
                    local.run,
                    local.n_actors,
                    self.max_records,
                    None,
                ) {
                    Ok(sender) => e.insert(sender),
                    // The service has no room for another sender (more senders than the run
                    // has roles): the message is refused, the bridge goes on.
                    Err(err) => {
                        tracing::warn!("a {} message from sender {from} refused: {err}", C::NAME);
                        Counters::bump(&shared.counters.rejected);
                        return Ok(false);
                    }
                }
            }
        };
        let reached = sender.send_slice(header, &self.records)?;
        for waker in &self.wakers {
            waker.wake()?;
        }
        Counters::bump(&shared.counters.ingested);
        if reached == 0 {
            Counters::bump(&shared.counters.undelivered);
        }
        Ok(true)
    }

    /// Hands each sender's last message to readers that joined since.
    pub fn update_connections(&self) -> Result<(), PortError> {
        self.senders
            .values()
            .try_for_each(Sender::update_connections)
    }
}
