//! The actor role: steps its envs with the learner's latest params and sends what it saw.
//!
//! - DQN family: rollouts of `dqn.rollout_len` steps to the replay server; SAC and TD3: of one
//!   step.
//! - A3C: the gradient of each of its own rollouts, computed at the params it acted with.
//! - A2C: one rollout per params version, then waits for the next version (the barrier).
//! - REINFORCE: `pg.episodes_per_update` whole episodes per params version, then waits.
//! - PPO: as A2C.
//! - IMPALA: trajectories of `pg.rollout_len` steps per env with the behaviour policy's
//!   log-probabilities, each acted on with the latest params it has, to the learner.
//!
//! Before each rollout (or gradient) an actor sends the episodes that ended in it. Replay (DQN,
//! SAC, TD3), A3C and IMPALA actors may run ahead of the learner by a few messages
//! ([`rl::pacing::needed_ack`]); in lock-step they wait for their turn, which reproduces `rl::local` exactly. An actor never
//! blocks on a dead peer: every wait has a timeout, a learner that never appears or disappears
//! ends the actor with an error naming the run. Nor on a lost message: a wait that lasts
//! [`shell::RESEND_AFTER`] sends the last message again ([`rl::pacing::Arrivals`] on the other
//! side drops a copy of one it has).
//!
//! This file is the map and the one loop ([`drive`]): wait until the family may send its next
//! message (sending the last one again when its answer is late), act, send. Each concern has a
//! file of its own:
//!
//! - [`shell`]: the ports, the params, the waits, the episodes sent before each message;
//! - [`message`]: a rollout or a gradient as sent, and sent again;
//! - [`replay`], [`a3c`], [`barrier`], [`impala`]: one [`FamilyActor`] per family of
//!   ARCHITECTURE §3 — what it acts with, what it sends, and what it waits for.

mod a3c;
mod barrier;
mod impala;
mod message;
mod replay;
mod shell;

use anyhow::{Context, bail};
use rl::Family;
use rl::actor::{PolicyActor, ValueActor};
use rl::continuous::ContinuousActor;

use crate::role::{RoleOptions, RunContext};
use message::Message;
use shell::{Latest, Shell};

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

/// A family's actor (ARCHITECTURE §3), as the driver runs it.
trait FamilyActor {
    /// What it sends.
    type Message: Message;

    /// When its next message may go out.
    fn turns(&self) -> Turns;

    /// Acts with the latest params and makes message `seq`, reusing the buffers of the last
    /// message when there is one.
    fn act(&mut self, seq: u64, latest: Latest, reuse: Option<Self::Message>) -> Self::Message;

    /// The sender its messages go out on.
    fn out(&self) -> &<Self::Message as Message>::Out;
}

/// Runs `family` until the run stops: wait for its turn, act, send; the last message is kept to
/// be sent again while the wait for the next turn lasts.
fn drive<F: FamilyActor>(
    shell: &mut Shell,
    family: &mut F,
    report: &mut ActorReport,
) -> anyhow::Result<()> {
    let mut last: Option<F::Message> = None;
    let first = match family.turns() {
        Turns::Paced(pacing) => pacing.first_seq(shell),
        Turns::EachVersion { .. } => 0,
    };
    for seq in first.. {
        let may_send = |s: &Shell| match family.turns() {
            Turns::Paced(pacing) => pacing.may_send(seq, s),
            Turns::EachVersion { next } => s.version() >= next,
        };
        if !shell.wait_after(may_send, last.as_ref(), family.out(), report)? {
            break;
        }
        let message = family.act(seq, shell.params(), last.take());
        message.send(shell, family.out(), report)?;
        last = Some(message);
    }
    Ok(())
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
    let mut shell = Shell::new(ctx, actor_idx, opts).context("opening the actor's ports")?;
    crate::role::restrict_run_files(&ctx.run);
    tracing::info!(
        actor = actor_idx,
        run = ctx.run.as_str(),
        "actor waiting for the learner's params"
    );
    let mut report = ActorReport::default();
    if !shell.wait_until(Shell::has_params)? {
        return Ok(report);
    }
    let life = shell.life();
    tracing::info!(
        actor = actor_idx,
        generation = life.generation,
        restart = life.restart,
        run_env_steps = life.run_env_steps,
        "actor started"
    );
    let shell = &mut shell;
    let report_ = &mut report;
    match config.algo.family() {
        // SAC's and TD3's continuous actor on a box env.
        Family::Replay if matches!(config.env.action_space(), envs::ActionSpace::Box(_)) => {
            let family = &mut replay::ReplayFamily::<ContinuousActor>::open(shell)?;
            drive(shell, family, report_)?;
        }
        Family::Replay => {
            let family = &mut replay::ReplayFamily::<ValueActor>::open(shell)?;
            drive(shell, family, report_)?;
        }
        Family::Gradients => drive(shell, &mut a3c::A3cFamily::open(shell)?, report_)?,
        // A2C's and PPO's Gaussian policy on a box env.
        Family::Barrier if matches!(config.env.action_space(), envs::ActionSpace::Box(_)) => {
            let family = &mut barrier::BarrierFamily::<ContinuousActor>::open(shell)?;
            drive(shell, family, report_)?;
        }
        Family::Barrier => {
            let family = &mut barrier::BarrierFamily::<PolicyActor>::open(shell)?;
            drive(shell, family, report_)?;
        }
        Family::Trajectories => drive(shell, &mut impala::ImpalaFamily::open(shell)?, report_)?,
    }
    report.rejected = shell.rejected();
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

/// When an actor may send its next message.
#[derive(Debug, Clone, Copy)]
enum Turns {
    /// Paced by the learner's acks (the replay family, A3C, IMPALA).
    Paced(Pacing),
    /// One message per params version (the barrier): the next once the params are at `next`.
    EachVersion { next: u64 },
}

/// When a paced actor (the replay family, A3C, IMPALA) may send: message `seq` once the learner has
/// consumed enough of everyone's ([`rl::pacing::needed_ack`] with the family's slack).
#[derive(Debug, Clone, Copy)]
struct Pacing {
    actor_idx: usize,
    n_actors: usize,
    slack: u64,
}

impl Pacing {
    /// The number of an actor's first message: the round the learner's acks have reached (0 in
    /// a new run). An actor that replaces a dead one starts there, so it is paced like the others
    /// instead of sending as fast as it can until its count catches up with the acks.
    fn first_seq(&self, shell: &Shell) -> u64 {
        shell.acked() / self.n_actors as u64
    }

    fn may_send(&self, seq: u64, shell: &Shell) -> bool {
        shell.acked() >= rl::pacing::needed_ack(seq, self.actor_idx, self.n_actors, self.slack)
    }
}
