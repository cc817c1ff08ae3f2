//! An actor host: what its actors send goes up to the learner's host; params and control come
//! down and are published here as if the learner were local.
//!
//! Two threads. The up thread stands in for the learner and the replay server: it blocks on the
//! inbox the actors' messages wake, sends each actor's messages on keys of their own (a
//! message's episodes before it, as the actor sent them), announces the live local actors as
//! tokens, and decides when the bridge ends. The down thread blocks on the queue Zenoh's
//! callbacks fill, publishes params and control through senders of its own, and holds proxy
//! nodes `learner` (and `replay-server`) while the hub announces them, so the actors' "learner
//! gone" check works unchanged; a proxy whose token went away is kept for the connect timeout,
//! so a short partition is ridden out.

use std::collections::HashMap;
use std::sync::Arc;
use std::sync::mpsc::{Receiver, RecvTimeoutError};
use std::time::{Duration, Instant};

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
use zenoh::Wait as _;
use zenoh::pubsub::Publisher;

use crate::ingest::{Ingest, Local};
use crate::keys::{ControlOrigin, Keys, Parsed, Up};
use crate::link::{self, Flow, Inbound, Shared};

/// The up thread: runs until the run is over and this host's actors are gone (or the bridge is
/// told to stop).
pub fn up(
    ctx: &RunContext,
    session: &zenoh::Session,
    keys: &Keys,
    shared: &Shared,
    hub: &crate::session::Endpoint,
    connect_timeout: Duration,
) -> anyhow::Result<()> {
    let run = &ctx.run;
    let config = &ctx.config;
    let n_actors = config.actors;
    let family = config.algo.family();
    let node = names::bridge_node(run)?;
    // Every message of an actor ends with one that wakes this inbox (its episodes go first).
    let inbox = Inbox::new(&node, run, ctx.rollout_inbox(), n_actors)?;
    let max_records = ctx.rollout_records();
    let mut rollouts_in = (family != rl::Family::Gradients)
        .then(|| {
            LocalReceiver::<RolloutsChannel>::open(
                &node,
                run,
                n_actors,
                ctx.rollout_limits(max_records),
            )
        })
        .transpose()?;
    let mut gradients_in = (family == rl::Family::Gradients)
        .then(|| {
            LocalReceiver::<GradientsChannel>::open(
                &node,
                run,
                n_actors,
                GradientLimits {
                    expect: ctx.expect,
                    n_actors,
                },
            )
        })
        .transpose()?;
    let mut episodes_in =
        LocalReceiver::<EpisodesChannel>::open(&node, run, n_actors, ctx.episode_limits())?;
    let mut control_in =
        LocalReceiver::<ControlChannel>::open(&node, run, n_actors, ctx.expect.config_hash)?;
    roles::role::restrict_run_files(run);

    let mut publishers: HashMap<(Up, usize), Publisher<'static>> = HashMap::new();
    let mut send = |up: Up, actor: usize, bytes: Vec<u8>| -> anyhow::Result<()> {
        let publisher = match publishers.entry((up, actor)) {
            std::collections::hash_map::Entry::Occupied(e) => e.into_mut(),
            std::collections::hash_map::Entry::Vacant(e) => {
                e.insert(link::publisher(session, keys.up(up, actor), Flow::Up)?)
            }
        };
        link::put(publisher, bytes, shared)
    };
    let _bridge_token = link::token(session, keys.bridge_alive(&session.zid().to_string()))?;
    let mut tokens: HashMap<usize, zenoh::liveliness::LivelinessToken> = HashMap::new();
    let mut stopped = false;
    let mut learner_seen = false;
    let mut hub_gone_since: Option<Instant> = None;
    let mut last_look = Instant::now() - POLL;
    let me = std::process::id() as i32;
    let mut main = Vec::new();
    loop {
        inbox.wait(POLL)?;
        // The main messages first, then the episodes: every episode of a message taken here was
        // sent before it, so it is taken now too, and goes first.
        main.clear();
        if let Some(rx) = &mut rollouts_in {
            rx.drain(|h, r, _| {
                main.push((
                    Up::Rollouts,
                    h.actor_idx as usize,
                    crate::wire::encode::<RolloutsChannel>(h, r),
                ));
            })?;
        }
        if let Some(rx) = &mut gradients_in {
            rx.drain(|h, g, ()| {
                main.push((
                    Up::Gradients,
                    h.actor_idx as usize,
                    crate::wire::encode::<GradientsChannel>(h, g),
                ));
            })?;
        }
        let mut episodes = Vec::new();
        episodes_in.drain(|h, e, ()| {
            episodes.push((
                h.actor_idx as usize,
                crate::wire::encode::<EpisodesChannel>(h, e),
            ));
        })?;
        for (actor, bytes) in episodes {
            send(Up::Episodes, actor, bytes)?;
        }
        for (up, actor, bytes) in main.drain(..) {
            send(up, actor, bytes)?;
        }
        let mut controls = Vec::new();
        control_in.drain(|h, v, (kind, role)| match role {
            ControlRole::Actor => {
                controls.push((
                    h.index as usize,
                    crate::wire::encode::<ControlChannel>(h, v),
                ));
            }
            // What the down thread published for the learner.
            ControlRole::Learner if kind == ControlKind::Stop => stopped = true,
            _ => {}
        })?;
        for (actor, bytes) in controls {
            send(Up::Control, actor, bytes)?;
        }
        if last_look.elapsed() < POLL {
            continue;
        }
        last_look = Instant::now();
        control_in.update_connections()?;
        // Announce this host's live actors (not the proxies this process holds).
        let nodes = cleanup::nodes(run)?;
        let mut local_actors = Vec::new();
        let mut learner_here = false;
        for n in nodes.iter().filter(|n| n.alive) {
            match n.role() {
                Some(Role::Actor(k)) if n.pid != Some(me) => local_actors.push(k),
                Some(Role::Learner) if n.pid == Some(me) => learner_here = true,
                Some(Role::Learner) => {
                    anyhow::bail!(
                        "a learner of {} runs on this actor host: start the learner on the hub's host only",
                        ctx.describe()
                    );
                }
                _ => {}
            }
        }
        for &k in &local_actors {
            if let std::collections::hash_map::Entry::Vacant(e) = tokens.entry(k) {
                e.insert(link::token(session, keys.alive(Role::Actor(k)))?);
                tracing::info!(actor = k, "actor {k} is alive here: announced to the hub");
            }
        }
        tokens.retain(|k, _| {
            let alive = local_actors.contains(k);
            if !alive {
                tracing::info!(actor = *k, "actor {k} is gone here: withdrawn from the hub");
            }
            alive
        });
        learner_seen |= learner_here;
        if shared.ending() {
            return Ok(());
        }
        // No link to the hub and no learner mirrored (the hub died, or never answers again):
        // given up after the connect timeout, as an actor gives up on a learner.
        let hub_linked = session.info().peers_zid().wait().next().is_some();
        if hub_linked || learner_here {
            hub_gone_since = None;
        } else if hub_gone_since.get_or_insert_with(Instant::now).elapsed() > connect_timeout {
            anyhow::bail!(
                "the hub at {hub} of {} is gone (no link for {:.0} s)",
                ctx.describe(),
                connect_timeout.as_secs_f64()
            );
        }
        // The run is over for this host: the learner stopped it, or it is gone for good (its
        // proxy was dropped after the grace); the actors here have left.
        if (stopped || (learner_seen && !learner_here)) && local_actors.is_empty() {
            return Ok(());
        }
    }
}

/// The ways in of the down thread.
struct Ways {
    params: Ingest<ParamsChannel>,
    control: Ingest<ControlChannel>,
}

/// A mirrored role of the hub's host: its proxy node while announced, and since when it is not.
#[derive(Default)]
struct Mirror {
    node: Option<names::RoleNode>,
    gone_since: Option<Instant>,
}

/// The down thread: runs until the up thread ends the bridge.
pub fn down(
    ctx: &RunContext,
    queue: Receiver<Inbound>,
    shared: Arc<Shared>,
    grace: Duration,
) -> anyhow::Result<()> {
    let run = &ctx.run;
    let n_actors = ctx.config.actors;
    let node = names::bridge_node(run)?;
    let local = Local {
        node: &node,
        run,
        n_actors,
    };
    let mut ways = Ways {
        params: Ingest::new(local, ctx.expect, ctx.expect.n_params, &[InboxName::Actors])?,
        control: Ingest::new(
            local,
            ctx.expect.config_hash,
            1,
            &[
                InboxName::Actors,
                InboxName::Learner,
                InboxName::ReplayServer,
            ],
        )?,
    };
    let mut mirrors: HashMap<Role, Mirror> = HashMap::new();
    loop {
        match queue.recv_timeout(POLL) {
            Ok(Inbound::Message(Parsed::Params, bytes)) => {
                ways.params.take(local, &shared, 0, &bytes, |_, ()| 0)?;
            }
            Ok(Inbound::Message(Parsed::Control(origin), bytes)) => {
                // `usize::MAX` for an actor's message: no origin of the hub's host, refused.
                ways.control
                    .take(local, &shared, origin.index(), &bytes, |_, (_, role)| {
                        ControlOrigin::of(role).map_or(usize::MAX, ControlOrigin::index)
                    })?;
            }
            Ok(Inbound::Alive(
                Parsed::Alive(role @ (Role::Learner | Role::ReplayServer)),
                present,
            )) => {
                let mirror = mirrors.entry(role).or_default();
                if present {
                    mirror.gone_since = None;
                    if mirror.node.is_none() {
                        mirror.node = Some(names::node(run, role)?);
                        tracing::info!("{role} of the hub's host is alive: mirrored here");
                    }
                } else if mirror.node.is_some() {
                    mirror.gone_since.get_or_insert_with(Instant::now);
                    tracing::warn!(
                        "{role} of the hub's host is gone (or the link is down); kept for {:.0} s",
                        grace.as_secs_f64()
                    );
                }
            }
            Ok(Inbound::Message(..)) => link::Counters::bump(&shared.counters.rejected),
            Ok(Inbound::Alive(..)) => {}
            // Quiet: hand the latest params and control to actors that started since.
            Err(RecvTimeoutError::Timeout) => {
                ways.params.update_connections()?;
                ways.control.update_connections()?;
            }
            Err(RecvTimeoutError::Disconnected) => return Ok(()),
        }
        for (role, mirror) in &mut mirrors {
            if mirror.gone_since.is_some_and(|t| t.elapsed() > grace)
                && mirror.node.take().is_some()
            {
                mirror.gone_since = None;
                tracing::warn!(
                    "{role} of the hub's host has been gone for {:.0} s: no longer mirrored",
                    grace.as_secs_f64()
                );
            }
        }
        if shared.ending() {
            return Ok(());
        }
    }
}
