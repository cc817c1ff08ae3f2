//! What both sides of a bridge share: the queue from Zenoh's threads to the bridge's, the
//! publishers' quality of service, the liveliness tokens, and the counters.
//!
//! Zenoh calls its callbacks on its own threads, which must never block (a blocked receive thread
//! stalls the whole link, MULTIHOST-NOTES.md §2.4): a callback only parses the key and hands the
//! bytes to a bounded queue, without waiting; a full queue drops the message and counts it. The
//! bridge's own thread drains the queue, checks each message and publishes it on this host.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::mpsc::{Receiver, SyncSender, TrySendError};

use zenoh::Wait as _;
use zenoh::pubsub::Publisher;
use zenoh::qos::{CongestionControl, Priority};
use zenoh::sample::{Locality, Sample, SampleKind};

use crate::keys::{Keys, Parsed};
use crate::session::zenoh_message;

/// What a callback hands the bridge's thread.
#[derive(Debug)]
pub enum Inbound {
    /// A message on one of the run's keys.
    Message(Parsed, Vec<u8>),
    /// A liveliness token appeared (`true`) or was withdrawn.
    Alive(Parsed, bool),
}

/// Messages the queue holds before a callback drops one (far above the actors' in-flight window:
/// a drop means the bridge's thread is stuck, not busy).
pub const QUEUE: usize = 8192;

/// The counters of one bridge, for its log and its report.
#[derive(Debug, Default)]
pub struct Counters {
    /// Messages this bridge published on the other host's behalf.
    pub ingested: AtomicU64,
    /// Messages it sent to the other side.
    pub sent: AtomicU64,
    /// Received messages dropped by the checks (another run's key, a bad size, ...).
    pub rejected: AtomicU64,
    /// Received messages dropped because the queue was full.
    pub dropped: AtomicU64,
    /// Ingested messages that reached no reader on this host (its buffer full, or none there).
    pub undelivered: AtomicU64,
    /// Times a peer bridge went away during the run (its token withdrawn: its link broke, or it
    /// ended or was killed).
    pub link_losses: AtomicU64,
    /// Peer bridges that joined (their token appeared).
    pub joins: AtomicU64,
    /// Remote actors that joined (the hub: a proxy made).
    pub actors_joined: AtomicU64,
    /// Remote actors that left before the run's end (the hub: a proxy dropped).
    pub actors_lost: AtomicU64,
}

impl Counters {
    /// Adds one to `counter`.
    pub fn bump(counter: &AtomicU64) {
        counter.fetch_add(1, Ordering::Relaxed);
    }

    /// The counters as the learner reads them, on top of those of the bridges before this one
    /// (`base`: this run's `bridge.json` when this bridge started, its start counted).
    pub fn links(&self, base: &runfiles::HostLinks) -> runfiles::HostLinks {
        let g = |c: &AtomicU64| c.load(Ordering::Relaxed);
        runfiles::HostLinks {
            remote_actors_joined: base.remote_actors_joined + g(&self.actors_joined),
            remote_actors_lost: base.remote_actors_lost + g(&self.actors_lost),
            link_losses: base.link_losses + g(&self.link_losses),
            rejected: base.rejected + g(&self.rejected),
            dropped: base.dropped + g(&self.dropped),
            undelivered: base.undelivered + g(&self.undelivered),
            bridge_starts: base.bridge_starts,
        }
    }

    /// The counters as one line for the log.
    pub fn describe(&self) -> String {
        let g = |c: &AtomicU64| c.load(Ordering::Relaxed);
        format!(
            "sent {}, ingested {}, rejected {}, dropped at the queue {}, undelivered here {}, peer joins {}, link losses {}",
            g(&self.sent),
            g(&self.ingested),
            g(&self.rejected),
            g(&self.dropped),
            g(&self.undelivered),
            g(&self.joins),
            g(&self.link_losses)
        )
    }
}

/// State the bridge's two threads share.
#[derive(Debug, Default)]
pub struct Shared {
    /// Set when the bridge ends (either thread may decide it).
    pub end: AtomicBool,
    /// A peer bridge joined: the hub sends it the latest params and control messages at once.
    pub resend: AtomicBool,
    /// The learner has stopped the run: a peer leaving now is the run's end, not a lost link.
    pub run_over: AtomicBool,
    /// What happened.
    pub counters: Counters,
}

impl Shared {
    /// True once the bridge is ending.
    pub fn ending(&self) -> bool {
        self.end.load(Ordering::Relaxed)
    }

    /// Ends the bridge.
    pub fn finish(&self) {
        self.end.store(true, Ordering::Relaxed);
    }
}

/// The queue's two ends.
pub fn queue() -> (SyncSender<Inbound>, Receiver<Inbound>) {
    std::sync::mpsc::sync_channel(QUEUE)
}

fn hand_over(tx: &SyncSender<Inbound>, shared: &Shared, item: Inbound) {
    match tx.try_send(item) {
        Ok(()) => {}
        Err(TrySendError::Full(_)) => {
            let n = shared.counters.dropped.fetch_add(1, Ordering::Relaxed) + 1;
            if n == 1 || n.is_multiple_of(1000) {
                tracing::warn!(
                    dropped = n,
                    "the bridge's queue is full: a message from the other host was dropped"
                );
            }
        }
        // The bridge's thread has ended.
        Err(TrySendError::Disconnected(_)) => {}
    }
}

/// Subscribes to `key` (messages from the other host only) into the queue.
pub fn subscribe(
    session: &zenoh::Session,
    keys: &Keys,
    key: String,
    tx: SyncSender<Inbound>,
    shared: Arc<Shared>,
) -> anyhow::Result<zenoh::pubsub::Subscriber<()>> {
    let keys = keys.clone();
    session
        .declare_subscriber(key.clone())
        .allowed_origin(Locality::Remote)
        .callback(
            move |sample: Sample| match keys.parse(sample.key_expr().as_str()) {
                Some(parsed) => hand_over(
                    &tx,
                    &shared,
                    Inbound::Message(parsed, sample.payload().to_bytes().into_owned()),
                ),
                None => Counters::bump(&shared.counters.rejected),
            },
        )
        .wait()
        .map_err(|e| anyhow::anyhow!("subscribing to {key}: {}", zenoh_message(&e)))
}

/// Follows the run's liveliness tokens (those already there first) into the queue.
pub fn follow_tokens(
    session: &zenoh::Session,
    keys: &Keys,
    tx: SyncSender<Inbound>,
    shared: Arc<Shared>,
) -> anyhow::Result<zenoh::pubsub::Subscriber<()>> {
    let key = keys.all_alive();
    let keys = keys.clone();
    session
        .liveliness()
        .declare_subscriber(key.clone())
        .history(true)
        .callback(move |sample: Sample| {
            if let Some(parsed) = keys.parse(sample.key_expr().as_str()) {
                hand_over(
                    &tx,
                    &shared,
                    Inbound::Alive(parsed, sample.kind() == SampleKind::Put),
                );
            }
        })
        .wait()
        .map_err(|e| anyhow::anyhow!("following the tokens under {key}: {}", zenoh_message(&e)))
}

/// How a channel crosses.
#[derive(Debug, Clone, Copy)]
pub enum Flow {
    /// Up (rollouts, gradients, episodes, an actor's control): every message, in order. One
    /// priority for all of them, so Zenoh keeps their order across keys (an actor's episodes go
    /// before the message they belong to); batched; a slow receiver holds the sender back
    /// (`Block`) instead of losing messages.
    Up,
    /// Down (params, control): latency first, never batched, one priority above the data.
    Down,
}

/// A publisher of `key` to the other host only.
pub fn publisher(
    session: &zenoh::Session,
    key: String,
    flow: Flow,
) -> anyhow::Result<Publisher<'static>> {
    let (priority, express) = match flow {
        Flow::Up => (Priority::Data, false),
        Flow::Down => (Priority::DataHigh, true),
    };
    session
        .declare_publisher(key.clone())
        .congestion_control(CongestionControl::Block)
        .priority(priority)
        .express(express)
        .allowed_destination(Locality::Remote)
        .wait()
        .map_err(|e| anyhow::anyhow!("declaring the publisher of {key}: {}", zenoh_message(&e)))
}

/// Puts `bytes` on `publisher`, counting it.
pub fn put(publisher: &Publisher<'_>, bytes: Vec<u8>, shared: &Shared) -> anyhow::Result<()> {
    publisher.put(bytes).wait().map_err(|e| {
        anyhow::anyhow!("sending on {}: {}", publisher.key_expr(), zenoh_message(&e))
    })?;
    Counters::bump(&shared.counters.sent);
    Ok(())
}

/// A liveliness token of `key` (withdrawn when dropped).
pub fn token(
    session: &zenoh::Session,
    key: String,
) -> anyhow::Result<zenoh::liveliness::LivelinessToken> {
    session
        .liveliness()
        .declare_token(key.clone())
        .wait()
        .map_err(|e| anyhow::anyhow!("declaring the token {key}: {}", zenoh_message(&e)))
}
