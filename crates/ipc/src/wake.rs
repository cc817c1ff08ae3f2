//! Wake-ups: every role blocks on one inbox instead of polling.
//!
//! Each receiving role has an event service of its own (`fulcrum/<run-id>/wake/<inbox>`): whoever
//! sends it a message on any channel then notifies that inbox ([`Waker::wake`]). The role waits on
//! its [`Inbox`] with a timeout — so a dead peer is noticed — and then drains all its channels. A
//! notification sent between a drain and the next wait is not lost: it stays queued in the
//! listener and ends that wait at once.

use core::time::Duration;

use iceoryx2::port::listener::{Listener, ListenerWaitError};
use iceoryx2::port::notifier::Notifier;
use iceoryx2::prelude::*;

use crate::names::{self, InboxName, RunId};
use crate::port::PortError;

type EventFactory = iceoryx2::service::port_factory::event::PortFactory<ipc::Service>;

fn open(
    node: &Node<ipc::Service>,
    run: &RunId,
    inbox: InboxName,
    n_actors: usize,
) -> Result<EventFactory, PortError> {
    let name = names::wake(run, inbox)?;
    let roles = names::max_roles(n_actors);
    node.service_builder(&name)
        .event()
        // A role wakes an inbox from each channel it sends on (a rollout sender, an episode
        // sender, its control port...): up to four notifiers per role.
        .max_notifiers(4 * roles)
        .max_listeners(roles)
        .max_nodes(roles + 8)
        .open_or_create()
        .map_err(|e| PortError::new(format!("opening service {}", name.as_str()), e))
}

/// Wakes one inbox.
pub struct Waker {
    notifier: Notifier<ipc::Service>,
}

impl core::fmt::Debug for Waker {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("Waker").finish_non_exhaustive()
    }
}

impl Waker {
    /// A waker of `inbox` in `run` (a run of `n_actors` actors).
    pub fn new(
        node: &Node<ipc::Service>,
        run: &RunId,
        inbox: InboxName,
        n_actors: usize,
    ) -> Result<Self, PortError> {
        let notifier = open(node, run, inbox, n_actors)?
            .notifier_builder()
            .create()
            .map_err(|e| PortError::new("creating a notifier", e))?;
        Ok(Self { notifier })
    }

    /// Wakes every listener of the inbox (none listening is not an error).
    pub fn wake(&self) -> Result<(), PortError> {
        self.notifier
            .notify()
            .map(|_| ())
            .map_err(|e| PortError::new("notifying an inbox", e))
    }
}

/// What a role waits on.
pub struct Inbox {
    listener: Listener<ipc::Service>,
}

impl core::fmt::Debug for Inbox {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("Inbox").finish_non_exhaustive()
    }
}

impl Inbox {
    /// Listens on `inbox` of `run` (a run of `n_actors` actors).
    pub fn new(
        node: &Node<ipc::Service>,
        run: &RunId,
        inbox: InboxName,
        n_actors: usize,
    ) -> Result<Self, PortError> {
        let listener = open(node, run, inbox, n_actors)?
            .listener_builder()
            .create()
            .map_err(|e| PortError::new("creating a listener", e))?;
        Ok(Self { listener })
    }

    /// Blocks until woken or `timeout` passes; true if woken. Consumes every queued wake-up. A
    /// signal that interrupts the wait counts as a wake-up: the caller looks at its stop flag.
    pub fn wait(&self, timeout: Duration) -> Result<bool, PortError> {
        match self.listener.timed_wait(|_| {}, timeout) {
            Ok(n) => Ok(n > 0),
            Err(ListenerWaitError::InterruptSignal) => Ok(true),
            Err(e) => Err(PortError::new("waiting on an inbox", e)),
        }
    }
}
