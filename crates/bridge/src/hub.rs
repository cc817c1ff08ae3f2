//! The learner's host: params and control go down to the actor hosts, what their actors send
//! comes up and is published here as if they were local.
//!
//! Two threads. The down thread blocks on the actors' inbox (every params publication and
//! control message wakes it, as it wakes the local actors), sends what is new, mirrors the
//! learner's and the replay server's liveness as tokens, and decides when the bridge ends. The up
//! thread blocks on the queue Zenoh's callbacks fill, publishes each actor's messages through
//! senders of its own, and holds a proxy node `actor-<k>` for each remote actor whose token is
//! there, so the learner's barrier, its stop and `fulcrum clean` see remote actors as local ones.

use std::collections::HashMap;
use std::sync::Arc;
use std::sync::atomic::Ordering;
use std::sync::mpsc::{Receiver, RecvTimeoutError};
use std::time::{Duration, Instant};

use anyhow::{Context, bail};
use ipc::channel::Channel;
use ipc::cleanup;
use ipc::control::{ControlChannel, ControlKind, ControlRole};
use ipc::episodes::EpisodesChannel;
use ipc::gradients::{GradientLimits, GradientsChannel};
use ipc::names::{self, InboxName, Role};
use ipc::params::ParamsChannel;
use ipc::port::Receiver as LocalReceiver;
use ipc::rollouts::RolloutsChannel;
use ipc::wake::Inbox;
use roles::role::{POLL, RunContext};

use crate::ingest::{Ingest, Local};
use crate::keys::{ControlOrigin, Keys, Parsed, Up};
use crate::link::{self, Counters, Flow, Inbound, Shared};

/// With nothing new, the latest params and control messages are sent again this often (a message
/// lost when a link broke is then replaced, and a bridge that missed a join still gets them).
const RESEND: Duration = Duration::from_secs(1);
/// After the learner's stop, how long the hub waits for the remote actors to leave.
const STOP_LINGER: Duration = Duration::from_secs(10);

/// The down thread: runs until the run is over (or the bridge is told to stop).
pub fn down(
    ctx: &RunContext,
    session: &zenoh::Session,
    keys: &Keys,
    shared: &Shared,
    connect_timeout: Duration,
) -> anyhow::Result<()> {
    let run = &ctx.run;
    let n_actors = ctx.config.actors;
    let node = names::bridge_node(run)?;
    let inbox = Inbox::new(&node, run, InboxName::Actors, n_actors)?;
    let mut params_in = LocalReceiver::<ParamsChannel>::open(&node, run, n_actors, ctx.expect)?;
    let mut control_in =
        LocalReceiver::<ControlChannel>::open(&node, run, n_actors, ctx.expect.config_hash)?;
    roles::role::restrict_run_files(run);
    let params_out = link::publisher(session, keys.params(), Flow::Down)?;
    let control_out: HashMap<ControlOrigin, _> = ControlOrigin::ALL
        .into_iter()
        .map(|o| Ok((o, link::publisher(session, keys.control(o), Flow::Down)?)))
        .collect::<anyhow::Result<_>>()?;

    let mut latest_params: Option<Vec<u8>> = None;
    let mut latest_control: HashMap<ControlOrigin, Vec<u8>> = HashMap::new();
    let mut tokens: HashMap<Role, zenoh::liveliness::LivelinessToken> = HashMap::new();
    let mut learner_seen = false;
    let mut learner_gone_since: Option<Instant> = None;
    let mut stopped_at: Option<Instant> = None;
    let mut last_sent = Instant::now();
    let mut last_look = Instant::now() - POLL;
    let me = std::process::id() as i32;
    loop {
        inbox.wait(POLL)?;
        let mut params = None;
        params_in.drain(|h, p, ()| params = Some(crate::wire::encode::<ParamsChannel>(h, p)))?;
        if let Some(bytes) = params {
            link::put(&params_out, bytes.clone(), shared)?;
            latest_params = Some(bytes);
            last_sent = Instant::now();
        }
        let mut controls = Vec::new();
        control_in.drain(|h, v, (kind, role)| {
            // Actors' messages come from this bridge's own up thread (remote actors) or from
            // local actors: neither goes down.
            if let Some(origin) = ControlOrigin::of(role) {
                controls.push((origin, kind, crate::wire::encode::<ControlChannel>(h, v)));
            }
        })?;
        for (origin, kind, bytes) in controls {
            link::put(&control_out[&origin], bytes.clone(), shared)?;
            latest_control.insert(origin, bytes);
            last_sent = Instant::now();
            if kind == ControlKind::Stop && origin == ControlOrigin::Learner {
                stopped_at.get_or_insert_with(Instant::now);
                shared.run_over.store(true, Ordering::Relaxed);
            }
        }
        if shared.resend.swap(false, Ordering::Relaxed) || last_sent.elapsed() > RESEND {
            if let Some(bytes) = &latest_params {
                link::put(&params_out, bytes.clone(), shared)?;
            }
            for (origin, bytes) in &latest_control {
                link::put(&control_out[origin], bytes.clone(), shared)?;
            }
            last_sent = Instant::now();
        }
        if last_look.elapsed() < POLL {
            continue;
        }
        last_look = Instant::now();
        // Mirror the learner's and the replay server's liveness; count the remote actors (this
        // process's proxies).
        control_in.update_connections()?;
        let nodes = cleanup::nodes(run)?;
        let mut remote_actors = 0;
        for role in [Role::Learner, Role::ReplayServer] {
            let alive = nodes.iter().any(|n| n.alive && n.role() == Some(role));
            if alive && !tokens.contains_key(&role) {
                tokens.insert(role, link::token(session, keys.alive(role))?);
                tracing::info!("{role} is alive here: announced to the actor hosts");
            } else if !alive && tokens.remove(&role).is_some() {
                tracing::info!("{role} is gone here: withdrawn from the actor hosts");
            }
        }
        for n in &nodes {
            if n.alive && n.pid == Some(me) && matches!(n.role(), Some(Role::Actor(_))) {
                remote_actors += 1;
            }
        }
        if shared.ending() {
            return Ok(());
        }
        if tokens.contains_key(&Role::Learner) {
            learner_seen = true;
            learner_gone_since = None;
        } else if learner_seen && stopped_at.is_none() {
            // Gone without stopping the run (killed): under the launcher the whole host starts
            // again; by hand, this bridge gives up like an actor would.
            let since = *learner_gone_since.get_or_insert_with(Instant::now);
            if since.elapsed() > connect_timeout {
                bail!(
                    "the learner of {} is gone (no live learner for {:.0} s)",
                    ctx.describe(),
                    connect_timeout.as_secs_f64()
                );
            }
        }
        // No learner yet is no reason to give up: the launcher starts it only once every remote
        // actor has joined, which takes as long as the people starting them.
        //
        // After the stop, the bridge stays (sending the stop again while the down link is quiet)
        // until the remote actors have left, or for STOP_LINGER.
        if let Some(at) = stopped_at
            && (remote_actors == 0 || at.elapsed() > STOP_LINGER)
        {
            if remote_actors > 0 {
                tracing::warn!(
                    remote_actors,
                    "remote actors still there {:.0} s after the stop",
                    STOP_LINGER.as_secs_f64()
                );
            }
            return Ok(());
        }
    }
}

/// The ways in of the up thread, one per channel.
struct Ways {
    rollouts: Ingest<RolloutsChannel>,
    episodes: Ingest<EpisodesChannel>,
    gradients: Ingest<GradientsChannel>,
    control: Ingest<ControlChannel>,
}

/// A remote actor's stand-in: its node (for liveness), while its host announces it.
struct Proxy {
    /// Announcements minus withdrawals (two hosts claiming one index make two).
    count: usize,
    node: Option<names::RoleNode>,
}

/// Fault injection, for the tests of what makes up for lost messages: with
/// `FULCRUM_BRIDGE_LOSE_EVERY=N` in its environment the hub drops every N-th rollout or gradient
/// that comes up (counted as dropped), as a link torn down with messages in flight loses them.
pub const LOSE_EVERY_VAR: &str = "FULCRUM_BRIDGE_LOSE_EVERY";

/// The hub's injected losses ([`LOSE_EVERY_VAR`]): none unless asked for.
#[derive(Debug, Clone, Copy, Default)]
pub struct Losses {
    every: u64,
    seen: u64,
}

impl Losses {
    /// The losses [`LOSE_EVERY_VAR`] asks for (a value that is not a whole number ≥ 2 is an
    /// error naming it: with 1 every copy sent again would be lost too).
    pub fn from_env() -> anyhow::Result<Self> {
        let Some(value) = std::env::var_os(LOSE_EVERY_VAR) else {
            return Ok(Self::default());
        };
        let every = value
            .to_str()
            .and_then(|v| v.parse::<u64>().ok())
            .filter(|&n| n >= 2)
            .with_context(|| {
                format!("{LOSE_EVERY_VAR}={value:?} is not a whole number of 2 or more")
            })?;
        tracing::warn!(
            every,
            "{LOSE_EVERY_VAR}: this bridge drops every {every}th rollout or gradient on purpose"
        );
        Ok(Self { every, seen: 0 })
    }

    /// True when the message that just came up is to be dropped.
    fn lose_this(&mut self) -> bool {
        if self.every == 0 {
            return false;
        }
        self.seen += 1;
        self.seen.is_multiple_of(self.every)
    }
}

/// The up thread: runs until the down thread ends the bridge.
/// `remote` lists the actors expected from other hosts (empty: any); `losses` are injected.
pub fn up(
    ctx: &RunContext,
    queue: Receiver<Inbound>,
    shared: Arc<Shared>,
    remote: &[usize],
    mut losses: Losses,
) -> anyhow::Result<()> {
    let run = &ctx.run;
    let config = &ctx.config;
    let n_actors = config.actors;
    let node = names::bridge_node(run)?;
    let local = Local {
        node: &node,
        run,
        n_actors,
    };
    // Rollouts wake the reader the actors' rollouts wake: the replay server for the DQN family.
    let rollout_reader = ctx.rollout_inbox();
    let max_records = ctx.rollout_records();
    let mut ways = Ways {
        rollouts: Ingest::new(
            local,
            ctx.rollout_limits(max_records),
            max_records,
            &[rollout_reader],
        )?,
        episodes: Ingest::new(
            local,
            ctx.episode_limits(),
            config.envs_per_actor,
            &[InboxName::Learner],
        )?,
        gradients: Ingest::new(
            local,
            GradientLimits {
                expect: ctx.expect,
                n_actors,
            },
            ctx.expect.n_params,
            &[InboxName::Learner],
        )?,
        control: Ingest::new(
            local,
            ctx.expect.config_hash,
            1,
            &[InboxName::Learner, InboxName::ReplayServer],
        )?,
    };
    let mut proxies: HashMap<usize, Proxy> = HashMap::new();
    let me = std::process::id() as i32;
    loop {
        let item = match queue.recv_timeout(POLL) {
            Ok(item) => item,
            Err(RecvTimeoutError::Timeout) => {
                if shared.ending() {
                    return Ok(());
                }
                continue;
            }
            Err(RecvTimeoutError::Disconnected) => return Ok(()),
        };
        match item {
            // Only the run's remote actors send up (a local actor's index, or one out of range,
            // would duplicate or forge another's stream).
            Inbound::Message(Parsed::Up(_, k), _)
                if k >= n_actors || (!remote.is_empty() && !remote.contains(&k)) =>
            {
                Counters::bump(&shared.counters.rejected);
            }
            Inbound::Message(Parsed::Up(up @ (Up::Rollouts | Up::Gradients), _), _)
                if losses.lose_this() =>
            {
                tracing::debug!(?up, "dropped on purpose ({LOSE_EVERY_VAR})");
                Counters::bump(&shared.counters.dropped);
            }
            Inbound::Message(Parsed::Up(up, k), bytes) => {
                let s = &shared;
                match up {
                    Up::Rollouts => {
                        ways.rollouts
                            .take(local, s, k, &bytes, |h, _| h.actor_idx as usize)?;
                    }
                    Up::Episodes => {
                        ways.episodes
                            .take(local, s, k, &bytes, |h, _| h.actor_idx as usize)?;
                    }
                    Up::Gradients => {
                        ways.gradients
                            .take(local, s, k, &bytes, |h, _| h.actor_idx as usize)?;
                    }
                    Up::Control => {
                        // An actor's only message is that it is ready; anything else (a stop,
                        // another role's) from another host is refused.
                        ways.control.take(local, s, k, &bytes, |h, (kind, role)| {
                            if role == ControlRole::Actor && kind == ControlKind::Ready {
                                h.index as usize
                            } else {
                                usize::MAX
                            }
                        })?;
                    }
                }
            }
            Inbound::Alive(Parsed::Alive(Role::Actor(k)), _)
                if !remote.is_empty() && !remote.contains(&k) =>
            {
                tracing::error!(
                    actor = k,
                    "an actor host runs actor {k}, which is not one of this run's remote actors {remote:?}: not mirrored"
                );
            }
            Inbound::Alive(Parsed::Alive(Role::Actor(k)), present) if k < n_actors => {
                let proxy = proxies.entry(k).or_insert(Proxy {
                    count: 0,
                    node: None,
                });
                if present {
                    proxy.count += 1;
                    if proxy.count > 1 {
                        tracing::warn!(
                            actor = k,
                            "actor {k} is announced twice: two actor hosts run it (give each its own indices), or an actor host's bridge restarted before its old link timed out"
                        );
                    }
                    let local_twin = cleanup::nodes(run)?
                        .iter()
                        .any(|n| n.alive && n.pid != Some(me) && n.role() == Some(Role::Actor(k)));
                    if local_twin {
                        tracing::error!(
                            actor = k,
                            "actor {k} runs on this host and on an actor host: the remote one is not mirrored"
                        );
                    } else if proxy.node.is_none() {
                        proxy.node = Some(
                            names::node(run, Role::Actor(k))
                                .context("creating a remote actor's proxy node")?,
                        );
                        Counters::bump(&shared.counters.actors_joined);
                        tracing::info!(actor = k, "remote actor {k} joined");
                    }
                } else {
                    proxy.count = proxy.count.saturating_sub(1);
                    if proxy.count == 0 && proxy.node.take().is_some() {
                        if !shared.run_over.load(Ordering::Relaxed) {
                            Counters::bump(&shared.counters.actors_lost);
                        }
                        tracing::info!(actor = k, "remote actor {k} left");
                    }
                }
            }
            Inbound::Alive(Parsed::Bridge, present) => {
                if present {
                    Counters::bump(&shared.counters.joins);
                    shared.resend.store(true, Ordering::Relaxed);
                    tracing::info!("an actor host's bridge joined");
                } else if shared.run_over.load(Ordering::Relaxed) {
                    tracing::info!("an actor host's bridge left after the run's end");
                } else {
                    Counters::bump(&shared.counters.link_losses);
                    tracing::warn!(
                        "an actor host's bridge is gone during the run (its link broke, or it ended)"
                    );
                }
            }
            // Our own tokens (the learner's, the replay server's), an index out of range.
            Inbound::Alive(..) => {}
            // A message that only goes down.
            Inbound::Message(..) => Counters::bump(&shared.counters.rejected),
        }
        if shared.ending() {
            return Ok(());
        }
    }
}

/// The largest message of the run in bytes (the session refuses anything much larger).
pub fn largest_message(ctx: &RunContext) -> usize {
    let records = |n: usize, width: usize| n * width;
    [
        size_of::<<ParamsChannel as Channel>::Header>() + records(ctx.expect.n_params, 4),
        size_of::<<GradientsChannel as Channel>::Header>() + records(ctx.expect.n_params, 4),
        size_of::<<RolloutsChannel as Channel>::Header>()
            + records(
                ctx.rollout_records(),
                size_of::<<RolloutsChannel as Channel>::Record>(),
            ),
        size_of::<<EpisodesChannel as Channel>::Header>()
            + records(
                ctx.config.envs_per_actor,
                size_of::<<EpisodesChannel as Channel>::Record>(),
            ),
    ]
    .into_iter()
    .max()
    .unwrap_or(0)
}
