//! The actor's shell: its connection to the run (params in, episodes out, control, its inbox),
//! the waits — for the learner's first params, for an ack, for the next version — that give up
//! on a learner that never appears or is gone, and that send the last message again when its
//! answer is late. The driver ([`super::drive`]) goes through it; a family only opens its own
//! channel on its node and reads the latest params from it.

use anyhow::bail;
use ipc::cleanup;
use ipc::control::{Control, ControlKind, ControlRole};
use ipc::episodes::{self, EpisodeSender, EpisodesHeader};
use ipc::names::{self, InboxName, Role};
use ipc::params::{ParamsSubscriber, actor_bit};
use ipc::rollouts::RolloutSender;
use ipc::wake::Inbox;
use rl::EpisodeStats;
use rl::actor::Life;

use super::ActorReport;
use super::message::Message;
use crate::patience::Patience;
use crate::role::{POLL, RoleOptions, RunContext};
use crate::wire;

/// The learner's latest params an actor has, and their version.
#[derive(Debug, Clone, Copy)]
pub(super) struct Latest<'p> {
    pub params: &'p [f32],
    pub version: u64,
}

/// The actor's connection to the run: params in, episodes out, control.
pub(super) struct Shell<'a> {
    ctx: &'a RunContext,
    opts: &'a RoleOptions,
    node: names::RoleNode,
    inbox: Inbox,
    control: Control,
    params_in: ParamsSubscriber,
    episodes_out: EpisodeSender,
    actor_idx: usize,
    params: Vec<f32>,
    version: u64,
    acked: u64,
    have_params: bool,
    /// Which life of its index this actor lives, known from the first params.
    life: Life,
    stopped: bool,
    /// This actor process among the restarts of its index.
    incarnation: u64,
    /// The wait for the learner's first params, and then for a live learner (each restarts with
    /// every wait).
    first_params: Patience,
    live_learner: Patience,
}

impl<'a> Shell<'a> {
    pub fn new(
        ctx: &'a RunContext,
        actor_idx: usize,
        opts: &'a RoleOptions,
    ) -> anyhow::Result<Self> {
        let config = &ctx.config;
        let n_actors = config.actors;
        let node = names::node(&ctx.run, Role::Actor(actor_idx))?;
        Ok(Self {
            inbox: Inbox::new(&node, &ctx.run, InboxName::Actors, n_actors)?,
            control: Control::new(
                &node,
                &ctx.run,
                ctx.expect.config_hash,
                n_actors,
                ControlRole::Actor,
                actor_idx as u32,
            )?,
            params_in: ParamsSubscriber::new(&node, &ctx.run, ctx.expect, n_actors)?,
            episodes_out: episodes::sender(&node, &ctx.run, n_actors, config.envs_per_actor)?,
            node,
            ctx,
            opts,
            actor_idx,
            params: vec![0.0; ctx.expect.n_params],
            version: 0,
            acked: 0,
            have_params: false,
            life: Life::default(),
            stopped: false,
            incarnation: std::time::SystemTime::now()
                .duration_since(std::time::UNIX_EPOCH)
                .map_or(1, |d| d.as_nanos() as u64 | 1),
            first_params: Patience::new(
                format!("actor {actor_idx}"),
                "the learner's first params",
                opts.connect_timeout,
            ),
            live_learner: Patience::new(
                format!("actor {actor_idx}"),
                "a live learner",
                opts.connect_timeout,
            ),
        })
    }

    /// Takes the newest params and any stop, without blocking.
    fn poll(&mut self) -> anyhow::Result<()> {
        if let Some(r) = self.params_in.latest(&mut self.params)? {
            if self.have_params && r.generation != self.life.generation {
                // A resumed learner counts acks and versions from its checkpoint: this actor's
                // pacing belongs to the run before it.
                bail!(
                    "actor {}: the learner of {} was resumed (generation {} after {}); start this actor again",
                    self.actor_idx,
                    self.ctx.describe(),
                    r.generation,
                    self.life.generation
                );
            }
            if !self.have_params {
                // A replacement: its supervisor says so (--restart), or the learner has had
                // episodes from this index already (a supervisor that does not count, such as
                // systemd): then a number of its own, from its incarnation.
                let restart = if self.opts.restart > 0 {
                    self.opts.restart
                } else if r.actors_seen & actor_bit(self.actor_idx) != 0 {
                    ((self.incarnation >> 1) & 0xfffe) | 1
                } else {
                    0
                };
                self.life = Life {
                    generation: r.generation,
                    restart,
                    run_env_steps: if r.generation > 0 || restart > 0 {
                        r.run_env_steps
                    } else {
                        0
                    },
                };
            }
            self.version = r.params_version;
            self.acked = r.acked;
            self.have_params = true;
        }
        for msg in self.control.receive()? {
            if msg.kind == ControlKind::Stop {
                self.stopped = true;
            }
        }
        if self.opts.stop.is_set() {
            self.stopped = true;
        }
        Ok(())
    }

    /// Blocks until `ready(self)` (true) or the run stops (false). Gives up with an error when the
    /// learner does not appear, or disappears, for the connect timeout.
    pub fn wait_until(&mut self, ready: impl Fn(&Self) -> bool) -> anyhow::Result<bool> {
        self.wait_until_resending(ready, &mut |_| Ok(()))
    }

    /// [`Shell::wait_until`] after sending `last` (none before the first message): whenever
    /// [`RESEND_AFTER`] passes with the wait not over, `last` is sent again (counted in
    /// `report.resent`). A message lost on its way — a bridge to another host that died with it,
    /// a reader whose buffer was full — would otherwise leave the ack (or the barrier's next
    /// params) waiting for ever; the receiver drops a copy of one it has.
    pub fn wait_after<M: Message>(
        &mut self,
        ready: impl Fn(&Self) -> bool,
        last: Option<&M>,
        out: &M::Out,
        report: &mut ActorReport,
    ) -> anyhow::Result<bool> {
        let mut copies = 0u64;
        let done = self.wait_until_resending(ready, &mut |shell| {
            let Some(message) = last else {
                return Ok(());
            };
            copies += 1;
            if copies == 1 {
                tracing::warn!(
                    actor = shell.actor_idx,
                    seq = message.seq(),
                    "no answer {:.0} s after message {}: sending it again",
                    RESEND_AFTER.as_secs_f64(),
                    message.seq()
                );
            }
            message.send(shell, out, &mut ActorReport::default())
        })?;
        report.resent += copies;
        Ok(done)
    }

    /// [`Shell::wait_until`], calling `resend(self)` whenever [`RESEND_AFTER`] passes with the
    /// wait not over.
    fn wait_until_resending(
        &mut self,
        ready: impl Fn(&Self) -> bool,
        resend: &mut dyn FnMut(&Self) -> anyhow::Result<()>,
    ) -> anyhow::Result<bool> {
        let timeout = self.opts.connect_timeout;
        self.first_params.heard();
        self.live_learner.heard();
        let mut quiet_since = std::time::Instant::now();
        loop {
            self.poll()?;
            if self.stopped {
                return Ok(false);
            }
            if ready(self) {
                return Ok(true);
            }
            // Only right after a look at the params: a resumed learner's first params end this
            // actor (another generation) before it could send its old message to the new one.
            if quiet_since.elapsed() > RESEND_AFTER {
                resend(self)?;
                quiet_since = std::time::Instant::now();
            }
            let woken = self.inbox.wait(POLL)?;
            if woken {
                continue;
            }
            // Nothing for a while: connect to late peers, then look for the learner.
            self.control.update_connections()?;
            if !self.have_params {
                self.first_params.notice();
                if self.first_params.waited() > timeout {
                    bail!(
                        "actor {}: no learner of {} published params within {:.0} s; start the learner (or `fulcrum train`) for this run directory",
                        self.actor_idx,
                        self.ctx.describe(),
                        timeout.as_secs_f64()
                    );
                }
            } else if cleanup::is_alive(&self.ctx.run, Role::Learner)? {
                self.live_learner.heard();
            } else if self.live_learner.waited() > timeout {
                bail!(
                    "actor {}: the learner of {} is gone (no live learner for {:.0} s)",
                    self.actor_idx,
                    self.ctx.describe(),
                    timeout.as_secs_f64()
                );
            } else {
                self.live_learner.notice();
            }
        }
    }

    /// Sends the episodes that ended in message `seq` (if any).
    pub fn send_episodes(
        &self,
        finished: &[EpisodeStats],
        seq: u64,
        actor_env_steps: u64,
    ) -> anyhow::Result<()> {
        if finished.is_empty() {
            return Ok(());
        }
        let header = EpisodesHeader {
            config_hash: self.ctx.expect.config_hash,
            rollout_seq: seq,
            incarnation: self.incarnation,
            actor_idx: self.actor_idx as u32,
            n_entries: finished.len() as u32,
        };
        self.episodes_out.send(header, finished.len(), |i| {
            wire::to_entry(&finished[i], actor_env_steps)
        })?;
        Ok(())
    }
}

/// How long an actor waits for its ack (at the barrier: the next params) before it sends its last
/// message again. Acks come within milliseconds; a second without one means the message was
/// lost or the learner is gone (which the wait finds out on its own).
pub(super) const RESEND_AFTER: std::time::Duration = std::time::Duration::from_secs(1);

impl<'a> Shell<'a> {
    /// The run.
    pub fn ctx(&self) -> &'a RunContext {
        self.ctx
    }

    /// The actor's index.
    pub fn actor_idx(&self) -> usize {
        self.actor_idx
    }

    /// The actor's node, on which a family opens its channel.
    pub fn node(&self) -> &names::RoleNode {
        &self.node
    }

    /// A sender of rollouts of at most `max_records` records, waking `inbox` (the replay
    /// server's, or the learner's).
    pub fn rollout_sender(
        &self,
        max_records: usize,
        inbox: InboxName,
    ) -> anyhow::Result<RolloutSender> {
        let ctx = self.ctx;
        Ok(RolloutSender::new(
            &self.node,
            &ctx.run,
            ctx.config.actors,
            max_records,
            &ctx.record_shape(),
            inbox,
        )?)
    }

    /// The run's actors wait for their turn (`--lockstep`).
    pub fn lockstep(&self) -> bool {
        self.opts.lockstep
    }

    /// True once the learner's first params came.
    pub fn has_params(&self) -> bool {
        self.have_params
    }

    /// The latest params and their version.
    pub fn params(&self) -> Latest<'_> {
        Latest {
            params: &self.params,
            version: self.version,
        }
    }

    /// The version of the latest params.
    pub fn version(&self) -> u64 {
        self.version
    }

    /// The actors' messages the learner has consumed (the latest params' ack).
    pub fn acked(&self) -> u64 {
        self.acked
    }

    /// Which life of its index this actor lives (known from the first params).
    pub fn life(&self) -> Life {
        self.life
    }

    /// This actor process among the restarts of its index.
    pub fn incarnation(&self) -> u64 {
        self.incarnation
    }

    /// Params messages rejected.
    pub fn rejected(&self) -> u64 {
        self.params_in.rejected().total()
    }
}
