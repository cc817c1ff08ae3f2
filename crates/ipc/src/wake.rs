//! Wake-ups: every role blocks on one inbox instead of polling.
//!
//! Each receiving role has an event service of its own (`fulcrum/<run-id>/wake/<inbox>`): whoever
//! sends it a message on any channel then notifies that inbox ([`Waker::wake`]). The role waits on
//! its [`Inbox`] with a timeout — so a dead peer is noticed — and then drains all its channels. A
//! notification sent between a drain and the next wait is not lost: it stays queued in the
//! listener and ends that wait at once.
//!
//! An inbox looks for a wake-up for [`WAKE_SPIN`] before it blocks ([`Inbox::with_spin`] sets
//! another bound), yielding its core meanwhile: a blocked role whose core goes idle pays the
//! kernel's (and, on a VM, the hypervisor's) wake-up of that core when the message comes — tens
//! of microseconds on the 2-core VM we measure on, against a few for a barrier round's actual
//! work.

use core::time::Duration;
use std::time::Instant;

use iceoryx2::port::listener::{Listener, ListenerWaitError};
use iceoryx2::port::notifier::Notifier;
use iceoryx2::prelude::*;

use crate::error::PortError;
use crate::names::{self, InboxName, RunId};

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

/// How long an inbox looks for a wake-up before its wait blocks (yielding its core to any
/// runnable peer meanwhile). A barrier round's answer mostly comes sooner than this. Measured with
/// `fulcrum bench scaling` on the 2-core VM (docs/results.md, *Scaling*): 0, 50 and 200 µs; 50 was best or
/// level everywhere.
pub const WAKE_SPIN: Duration = Duration::from_micros(50);

/// What a role waits on.
pub struct Inbox {
    listener: Listener<ipc::Service>,
    spin: Duration,
}

impl core::fmt::Debug for Inbox {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("Inbox").finish_non_exhaustive()
    }
}

impl Inbox {
    /// Listens on `inbox` of `run` (a run of `n_actors` actors), looking for [`WAKE_SPIN`] before
    /// each wait blocks.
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
        Ok(Self {
            listener,
            spin: WAKE_SPIN,
        })
    }

    /// This inbox, looking for a wake-up for up to `spin` before each wait blocks, yielding the
    /// core between looks (zero: block at once).
    pub fn with_spin(self, spin: Duration) -> Self {
        Self { spin, ..self }
    }

    /// Blocks until woken or `timeout` passes; true if woken. Consumes every queued wake-up. A
    /// signal that interrupts the wait counts as a wake-up: the caller looks at its stop flag.
    pub fn wait(&self, timeout: Duration) -> Result<bool, PortError> {
        let spin = self.spin.min(timeout);
        let mut left = timeout;
        if !spin.is_zero() {
            let start = Instant::now();
            loop {
                if woken(self.listener.try_wait(|_| {}))? {
                    return Ok(true);
                }
                let spent = start.elapsed();
                if spent >= spin {
                    left = timeout.saturating_sub(spent);
                    break;
                }
                // Yield, not spin: on a machine with more roles than cores the peer this role
                // waits for may need this core (a pure spin made 2-actor A2C 30 % slower).
                std::thread::yield_now();
            }
        }
        if left < Duration::from_micros(1) {
            // The socket timeout has microsecond resolution and zero means "never": a wait of
            // less than that would block until woken.
            return woken(self.listener.try_wait(|_| {}));
        }
        woken(self.listener.timed_wait(|_| {}, left))
    }
}

fn woken(waited: Result<u64, ListenerWaitError>) -> Result<bool, PortError> {
    match waited {
        Ok(n) => Ok(n > 0),
        Err(ListenerWaitError::InterruptSignal) => Ok(true),
        Err(e) => Err(PortError::new("waiting on an inbox", e)),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn unique_run(tag: &str) -> RunId {
        RunId::new(&format!("t{}-{tag}", std::process::id())).expect("valid")
    }

    #[test]
    fn a_wake_up_ends_a_wait_once_and_a_quiet_inbox_times_out() {
        let run = unique_run("wake");
        let _clean = crate::cleanup::CleanOnDrop(run.clone());
        let node = names::node(&run, names::Role::Learner).expect("node");
        let waker = Waker::new(&node, &run, InboxName::Learner, 1).expect("waker");
        for spin in [
            Duration::ZERO,
            Duration::from_micros(50),
            Duration::from_millis(5),
        ] {
            let inbox = Inbox::new(&node, &run, InboxName::Learner, 1)
                .expect("inbox")
                .with_spin(spin);
            // Two wake-ups before the wait: both are consumed by it.
            waker.wake().expect("wake");
            waker.wake().expect("wake");
            assert!(
                inbox.wait(Duration::from_secs(5)).expect("wait"),
                "{spin:?}"
            );
            // Nothing queued: the wait lasts its timeout (spinning included), not less, and
            // not much more.
            let timeout = Duration::from_millis(20);
            let start = Instant::now();
            assert!(!inbox.wait(timeout).expect("wait"), "{spin:?}");
            let waited = start.elapsed();
            assert!(waited >= timeout, "{spin:?}: {waited:?}");
            assert!(waited < Duration::from_secs(2), "{spin:?}: {waited:?}");
            // Waits shorter than the socket timeout's resolution, and than the spin, end too. A
            // watchdog wakes the inbox after a second, so a wait that would block forever fails
            // the test instead of hanging it.
            let (done, watching) = std::sync::mpsc::channel::<()>();
            std::thread::scope(|s| {
                let run = &run;
                s.spawn(move || {
                    let node = names::tool_node(run).expect("node");
                    let waker = Waker::new(&node, run, InboxName::Learner, 1).expect("waker");
                    if watching.recv_timeout(Duration::from_secs(1)).is_err() {
                        waker.wake().expect("wake");
                    }
                });
                for short in [
                    Duration::ZERO,
                    Duration::from_nanos(500),
                    Duration::from_micros(10),
                ] {
                    let start = Instant::now();
                    let woken = inbox.wait(short).expect("wait");
                    let waited = start.elapsed();
                    assert!(
                        !woken && waited < Duration::from_secs(1),
                        "{spin:?} {short:?}"
                    );
                }
                done.send(()).expect("the watchdog listens");
            });
            // A wake-up from another thread (its own node, as a peer role has) during the wait
            // ends it.
            std::thread::scope(|s| {
                s.spawn(|| {
                    let node = names::node(&run, names::Role::Actor(0)).expect("node");
                    let waker = Waker::new(&node, &run, InboxName::Learner, 1).expect("waker");
                    std::thread::sleep(Duration::from_millis(10));
                    waker.wake().expect("wake");
                });
                assert!(
                    inbox.wait(Duration::from_secs(5)).expect("wait"),
                    "{spin:?}"
                );
            });
        }
    }
}
