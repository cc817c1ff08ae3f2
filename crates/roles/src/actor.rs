//! The actor role: steps its envs with the learner's latest params and sends what it saw.
//!
//! - DQN family: rollouts of `dqn.rollout_len` steps to the replay server.
//! - A3C: the gradient of each of its own rollouts, computed at the params it acted with.
//! - A2C: one rollout per params version, then waits for the next version (the barrier).
//! - REINFORCE: `pg.episodes_per_update` whole episodes per params version, then waits.
//! - PPO: as A2C.
//! - IMPALA: trajectories of `pg.rollout_len` steps per env with the behaviour policy's
//!   log-probabilities, each acted on with the latest params it has, to the learner.
//!
//! Before each rollout (or gradient) an actor sends the episodes that ended in it. DQN, A3C and
//! IMPALA actors may run ahead of the learner by a few messages ([`rl::pacing::needed_ack`]); in
//! lock-step they wait for their turn, which reproduces `rl::local` exactly. An actor never
//! blocks on a dead peer: every wait has a timeout, a learner that never appears or disappears
//! ends the actor with an error naming the run. Nor on a lost message: a wait that lasts
//! [`RESEND_AFTER`] sends the last message again ([`rl::pacing::Arrivals`] on the other side drops
//! a copy of one it has).

use anyhow::{Context, bail};
use ipc::cleanup;
use ipc::control::{Control, ControlKind, ControlRole};
use ipc::episodes::{self, EpisodeSender, EpisodesHeader};
use ipc::gradients::{self, GradientHeader};
use ipc::names::{self, InboxName, Role};
use ipc::params::{ParamsSubscriber, actor_bit};
use ipc::rollouts::{Layout, RolloutHeader, RolloutSender};
use ipc::wake::Inbox;
use rl::actor::{Life, PolicyActor, ValueActor};
use rl::collect::{EpisodeCollector, collect_episodes, collect_rollout};
use rl::pacing::{async_slack_rounds, dqn_slack_rollouts, needed_ack, value_rollout_records};
use rl::pg::{self, PgWorkspace};
use rl::{Algo, EpisodeStats, Family, Transition};

use crate::patience::Patience;
use crate::role::{POLL, RoleOptions, RunContext};
use crate::wire;

/// What an actor did, for its log.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct ActorReport {
    /// Env steps taken.
    pub env_steps: u64,
    /// Rollouts (or gradients) sent.
    pub sent: u64,
    /// Of those, how many reached no reader (its buffer was full, or it was gone).
    pub undelivered: u64,
    /// Params messages rejected.
    pub rejected: u64,
    /// Messages sent again because the ack (or, at the barrier, the next params) did not come.
    pub resent: u64,
}

/// The actor's connection to the run: params in, episodes out, control.
struct Link<'a> {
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

impl<'a> Link<'a> {
    fn new(ctx: &'a RunContext, actor_idx: usize, opts: &'a RoleOptions) -> anyhow::Result<Self> {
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
    fn wait_until(&mut self, ready: impl Fn(&Self) -> bool) -> anyhow::Result<bool> {
        self.wait_until_resending(ready, &mut |_| Ok(()))
    }

    /// [`Link::wait_until`] after sending `last` (none before the first message): whenever
    /// [`RESEND_AFTER`] passes with the wait not over, `last` is sent again (counted in
    /// `report.resent`). A message lost on its way — a bridge to another host that died with it,
    /// a reader whose buffer was full — would otherwise leave the ack (or the barrier's next
    /// params) waiting for ever; the receiver drops a copy of one it has.
    fn wait_after<M: Sent>(
        &mut self,
        ready: impl Fn(&Self) -> bool,
        (last, out): (Option<&M>, &M::Out),
        report: &mut ActorReport,
    ) -> anyhow::Result<bool> {
        let mut copies = 0u64;
        let done = self.wait_until_resending(ready, &mut |link| {
            let Some(message) = last else {
                return Ok(());
            };
            copies += 1;
            if copies == 1 {
                tracing::warn!(
                    actor = link.actor_idx,
                    seq = message.seq(),
                    "no answer {:.0} s after message {}: sending it again",
                    RESEND_AFTER.as_secs_f64(),
                    message.seq()
                );
            }
            message.send(link, out, &mut ActorReport::default())
        })?;
        report.resent += copies;
        Ok(done)
    }

    /// [`Link::wait_until`], calling `resend(self)` whenever [`RESEND_AFTER`] passes with the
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
    fn send_episodes(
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
const RESEND_AFTER: std::time::Duration = std::time::Duration::from_secs(1);

/// Counts sends that reached nobody (warning on the first).
fn count_delivery(report: &mut ActorReport, reached: usize, actor_idx: usize, what: &str) {
    report.sent += 1;
    if reached == 0 {
        report.undelivered += 1;
        if report.undelivered == 1 {
            tracing::warn!(
                actor = actor_idx,
                "a {what} reached no reader (its buffer was full or it is gone)"
            );
        }
    }
}

/// Runs actor `actor_idx` of the run until the learner stops it.
pub fn run(ctx: &RunContext, actor_idx: usize, opts: &RoleOptions) -> anyhow::Result<ActorReport> {
    let config = &ctx.config;
    if actor_idx >= config.actors {
        bail!(
            "actor index {actor_idx} is out of range: {} has {} actors (0 to {})",
            ctx.describe(),
            config.actors,
            config.actors - 1
        );
    }
    let mut link = Link::new(ctx, actor_idx, opts).context("opening the actor's ports")?;
    crate::role::restrict_run_files(&ctx.run);
    tracing::info!(
        actor = actor_idx,
        run = ctx.run.as_str(),
        "actor waiting for the learner's params"
    );
    let mut report = ActorReport::default();
    if !link.wait_until(|l| l.have_params)? {
        return Ok(report);
    }
    tracing::info!(
        actor = actor_idx,
        generation = link.life.generation,
        restart = link.life.restart,
        run_env_steps = link.life.run_env_steps,
        "actor started"
    );
    match config.algo.family() {
        Family::Replay => run_value(&mut link, &mut report)?,
        Family::Gradients => run_a3c(&mut link, &mut report)?,
        Family::Barrier => run_synchronous(&mut link, &mut report)?,
        Family::Trajectories => run_trajectories(&mut link, &mut report)?,
    }
    report.rejected = link.params_in.rejected().total();
    tracing::info!(
        actor = actor_idx,
        env_steps = report.env_steps,
        sent = report.sent,
        undelivered = report.undelivered,
        resent = report.resent,
        "actor finished"
    );
    Ok(report)
}

/// A message an actor sent, kept until the next so that it can be sent again.
trait Sent {
    /// The sender it goes out on.
    type Out;
    /// Its number.
    fn seq(&self) -> u64;
    /// Sends the episodes that ended in it, then the message.
    fn send(&self, link: &Link, out: &Self::Out, report: &mut ActorReport) -> anyhow::Result<()>;
}

/// A rollout: its episodes, records and numbers.
struct SentRollout {
    /// The episodes that ended in it.
    finished: Vec<EpisodeStats>,
    /// Its records.
    transitions: Vec<Transition>,
    /// (seq, params version acted on, the actor's env steps then).
    numbers: (u64, u64, u64),
    layout: Layout,
}

impl Sent for SentRollout {
    type Out = RolloutSender;

    fn seq(&self) -> u64 {
        self.numbers.0
    }

    fn send(
        &self,
        link: &Link,
        out: &RolloutSender,
        report: &mut ActorReport,
    ) -> anyhow::Result<()> {
        let (seq, params_version, env_steps) = self.numbers;
        link.send_episodes(&self.finished, seq, env_steps)?;
        let header = RolloutHeader {
            config_hash: link.ctx.expect.config_hash,
            params_version,
            seq,
            incarnation: link.incarnation,
            actor_idx: link.actor_idx as u32,
            n_envs: link.ctx.config.envs_per_actor as u32,
            n_records: 0,
            layout: self.layout as u32,
        };
        let transitions = &self.transitions;
        let reached = out.send(header, transitions.len(), |i| {
            wire::to_record(&transitions[i])
        })?;
        count_delivery(report, reached, link.actor_idx, "rollout");
        report.env_steps = env_steps;
        Ok(())
    }
}

/// An A3C gradient: its episodes, header and values.
struct SentGradient {
    finished: Vec<EpisodeStats>,
    header: GradientHeader,
    grads: Vec<f32>,
    /// The actor's env steps when it was sent.
    env_steps: u64,
}

impl Sent for SentGradient {
    type Out = gradients::GradientSender;

    fn seq(&self) -> u64 {
        self.header.seq
    }

    fn send(
        &self,
        link: &Link,
        out: &gradients::GradientSender,
        report: &mut ActorReport,
    ) -> anyhow::Result<()> {
        link.send_episodes(&self.finished, self.header.seq, self.env_steps)?;
        let reached = out.send_slice(self.header, &self.grads)?;
        count_delivery(report, reached, link.actor_idx, "gradient");
        report.env_steps = self.env_steps;
        Ok(())
    }
}

/// The number of an actor's first message, for its pacing: the round the learner's acks have
/// reached (0 in a new run). An actor that replaces a dead one starts there, so it is paced like
/// the others instead of sending as fast as it can until its count catches up with the acks.
fn first_turn(link: &Link, n_actors: usize) -> u64 {
    link.acked / n_actors as u64
}

fn run_value(link: &mut Link, report: &mut ActorReport) -> anyhow::Result<()> {
    let ctx = link.ctx;
    let config = &ctx.config;
    let n_actors = config.actors;
    let rollouts_out = RolloutSender::new(
        &link.node,
        &ctx.run,
        n_actors,
        value_rollout_records(config),
        InboxName::ReplayServer,
    )?;
    // n-step transitions leave late and in bursts: a rollout of them has no fixed shape.
    let layout = if config.dqn.n_step > 1 {
        Layout::Transitions
    } else {
        Layout::TimeMajor
    };
    let mut actor = ValueActor::in_life(config, link.actor_idx, &link.params, link.life);
    actor.set_params(&link.params, link.version);
    let mut last: Option<SentRollout> = None;
    let slack = dqn_slack_rollouts(config, link.opts.lockstep);
    for seq in first_turn(link, n_actors).. {
        let need = needed_ack(seq, link.actor_idx, n_actors, slack);
        if !link.wait_after(|l| l.acked >= need, (last.as_ref(), &rollouts_out), report)? {
            break;
        }
        if link.version != actor.params_version() {
            actor.set_params(&link.params, link.version);
        }
        // The last rollout is no longer needed: a later one shows the receiver any loss.
        let mut rollout = last.take().unwrap_or(SentRollout {
            finished: Vec::new(),
            transitions: Vec::new(),
            numbers: (0, 0, 0),
            layout,
        });
        rollout.transitions.clear();
        rollout.finished.clear();
        for _ in 0..config.dqn.rollout_len {
            actor.step(&mut rollout.transitions, &mut rollout.finished);
        }
        rollout.numbers = (seq, actor.params_version(), actor.env_steps());
        rollout.send(link, &rollouts_out, report)?;
        last = Some(rollout);
    }
    Ok(())
}

fn run_a3c(link: &mut Link, report: &mut ActorReport) -> anyhow::Result<()> {
    let ctx = link.ctx;
    let config = &ctx.config;
    let n_actors = config.actors;
    let gradients_out = gradients::sender(&link.node, &ctx.run, &ctx.expect, n_actors)?;
    let mut actor = PolicyActor::in_life(config, link.actor_idx, &link.params, link.life);
    let mut pw = PgWorkspace::new(config);
    let mut last: Option<SentGradient> = None;
    let slack = async_slack_rounds(link.opts.lockstep);
    for seq in first_turn(link, n_actors).. {
        let need = needed_ack(seq, link.actor_idx, n_actors, slack);
        if !link.wait_after(|l| l.acked >= need, (last.as_ref(), &gradients_out), report)? {
            break;
        }
        // As in rl::local: the latest params before every rollout.
        actor.set_params(&link.params, link.version);
        let mut sent = last.take().unwrap_or_else(|| SentGradient {
            finished: Vec::new(),
            header: GradientHeader::default(),
            grads: vec![0.0f32; ctx.expect.n_params],
            env_steps: 0,
        });
        sent.finished.clear();
        let rollout = collect_rollout(
            &mut actor,
            link.actor_idx,
            config.pg.rollout_len,
            &mut sent.finished,
        );
        let stats = pg::actor_critic_gradient(
            config,
            &mut pw,
            actor.params(),
            &[&rollout],
            &mut sent.grads,
        );
        sent.header = GradientHeader {
            config_hash: ctx.expect.config_hash,
            layout_hash: ctx.expect.layout_hash,
            params_version: rollout.params_version,
            seq,
            incarnation: link.incarnation,
            n_params: sent.grads.len() as u64,
            actor_idx: link.actor_idx as u32,
            n_transitions: rollout.transitions.len() as u32,
            policy_loss: stats.policy_loss,
            value_loss: stats.value_loss,
            entropy: stats.entropy,
            reserved: 0,
        };
        sent.env_steps = actor.env_steps();
        sent.send(link, &gradients_out, report)?;
        last = Some(sent);
    }
    Ok(())
}

/// IMPALA: a trajectory at the latest params, sent to the learner; paced as A3C's gradients.
fn run_trajectories(link: &mut Link, report: &mut ActorReport) -> anyhow::Result<()> {
    let ctx = link.ctx;
    let config = &ctx.config;
    let n_actors = config.actors;
    let trajectories_out = RolloutSender::new(
        &link.node,
        &ctx.run,
        n_actors,
        ctx.rollout_records(),
        InboxName::Learner,
    )?;
    let mut actor = PolicyActor::in_life(config, link.actor_idx, &link.params, link.life);
    let mut last: Option<SentRollout> = None;
    let slack = async_slack_rounds(link.opts.lockstep);
    for seq in first_turn(link, n_actors).. {
        let need = needed_ack(seq, link.actor_idx, n_actors, slack);
        if !link.wait_after(
            |l| l.acked >= need,
            (last.as_ref(), &trajectories_out),
            report,
        )? {
            break;
        }
        // As in rl::local: the latest params before every trajectory.
        if link.version != actor.params_version() {
            actor.set_params(&link.params, link.version);
        }
        let mut finished = last.take().map(|l| l.finished).unwrap_or_default();
        finished.clear();
        let trajectory = collect_rollout(
            &mut actor,
            link.actor_idx,
            config.pg.rollout_len,
            &mut finished,
        );
        let message = SentRollout {
            finished,
            transitions: trajectory.transitions,
            numbers: (seq, trajectory.params_version, actor.env_steps()),
            layout: Layout::TimeMajor,
        };
        message.send(link, &trajectories_out, report)?;
        last = Some(message);
    }
    Ok(())
}

/// Longest message a synchronous actor sends, in records.
pub fn max_synchronous_records(config: &rl::Config) -> usize {
    let longest = config.env.max_episode_steps() as usize;
    match config.algo {
        Algo::Reinforce => (config.pg.episodes_per_update + config.envs_per_actor) * longest,
        _ if config.pg.rollout_len == 0 => longest * config.envs_per_actor,
        _ => config.pg.rollout_len * config.envs_per_actor,
    }
}

/// A2C, REINFORCE and PPO: one message per params version, then wait for the next version.
fn run_synchronous(link: &mut Link, report: &mut ActorReport) -> anyhow::Result<()> {
    let ctx = link.ctx;
    let config = &ctx.config;
    let rollouts_out = RolloutSender::new(
        &link.node,
        &ctx.run,
        config.actors,
        max_synchronous_records(config),
        InboxName::Learner,
    )?;
    let mut actor = PolicyActor::in_life(config, link.actor_idx, &link.params, link.life);
    let mut collector = EpisodeCollector::new(actor.n_envs());
    let mut finished = Vec::new();
    let mut next_version = 0;
    let mut last: Option<SentRollout> = None;
    for seq in 0.. {
        let ready = |l: &Link| l.version >= next_version;
        if !link.wait_after(ready, (last.as_ref(), &rollouts_out), report)? {
            break;
        }
        actor.set_params(&link.params, link.version);
        let (transitions, layout) = if config.algo == Algo::Reinforce {
            let episodes = collect_episodes(
                &mut actor,
                &mut collector,
                config.pg.episodes_per_update,
                &mut finished,
            );
            (episodes.concat(), Layout::Episodes)
        } else {
            let rollout = collect_rollout(
                &mut actor,
                link.actor_idx,
                config.pg.rollout_len,
                &mut finished,
            );
            (rollout.transitions, Layout::TimeMajor)
        };
        let message = SentRollout {
            finished: std::mem::take(&mut finished),
            transitions,
            numbers: (seq, actor.params_version(), actor.env_steps()),
            layout,
        };
        message.send(link, &rollouts_out, report)?;
        last = Some(message);
        next_version = actor.params_version() + 1;
    }
    Ok(())
}
