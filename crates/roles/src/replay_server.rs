//! The replay-server role (the DQN family, SAC, TD3): inserts the actors' rollouts into the
//! replay table and answers the learner's sample requests under the rate limiter. Its table
//! holds the run's actions: a discrete env's indices, or a box env's components.
//!
//! Order is what makes a lock-step run equal to `rl::local`: rollouts are inserted as they come;
//! a request is answered only after the priority updates it names have been applied; a batch is
//! drawn only while the rate limiter allows another learner step, otherwise the answer is
//! "limited" with the server's counters, and every insert wakes the learner to ask again.
//!
//! A rollout that arrives twice (its actor sent it again when its ack stalled) is inserted once;
//! the numbers an actor skipped (rollouts lost on their way) are counted in every answer, and the
//! learner counts them as consumed.
//!
//! The server's counters (inserts, rollouts, the learner steps a request names) start at zero
//! with each server: a resumed run starts a new table, and its learner asks with the steps it
//! took since it started.

use std::collections::VecDeque;

use anyhow::{Context, bail};
use ipc::cleanup;
use ipc::control::{Control, ControlKind, ControlRole};
use ipc::names::{self, InboxName, Role};
use ipc::record::RecordShape;
use ipc::replay::{ReplayLimits, ReplayServerPort, Request, SampleResponseHeader, SampleStatus};
use ipc::rollouts::RolloutReceiver;
use ipc::wake::Inbox;
use rl::Transition;
use rl::pacing::{Arrival, Arrivals};
use rl::replay::{RateLimiter, ReplayTable, SampleKey, SampledBatch};
use rl::seeds::{self, Stream};

use crate::patience::Patience;
use crate::role::{POLL, RoleOptions, RunContext};
use crate::wire::{self, WireAction};

/// What the replay server did, for its log.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct ReplayReport {
    /// Transitions inserted.
    pub inserted: u64,
    /// Rollouts inserted.
    pub rollouts: u64,
    /// Rollouts that never came (numbers their actors skipped).
    pub skipped: u64,
    /// Copies of rollouts it had, dropped.
    pub copies: u64,
    /// Batches served.
    pub batches: u64,
    /// Messages rejected.
    pub rejected: u64,
}

/// What the learner and the replay server agree to accept.
pub fn replay_limits(ctx: &RunContext) -> ReplayLimits {
    let replay = ctx.config.replay();
    ReplayLimits {
        config_hash: ctx.expect.config_hash,
        capacity: replay.capacity as u32,
        max_batch: replay.batch_size as u32,
        shape: ctx.record_shape(),
    }
}

/// Runs the replay server of the run until the learner stops it.
pub fn run(ctx: &RunContext, opts: &RoleOptions) -> anyhow::Result<ReplayReport> {
    if ctx.config.algo.family() != rl::Family::Replay {
        bail!(
            "{} trains {}, which uses no replay server",
            ctx.describe(),
            ctx.config.algo.name()
        );
    }
    let report = match ctx.config.env.action_space() {
        envs::ActionSpace::Discrete(_) => serve::<u8>(ctx, opts)?,
        envs::ActionSpace::Box(_) => serve::<envs::Continuous>(ctx, opts)?,
    };
    tracing::info!(
        inserted = report.inserted,
        rollouts = report.rollouts,
        skipped = report.skipped,
        copies = report.copies,
        batches = report.batches,
        rejected = report.rejected,
        "replay server finished"
    );
    Ok(report)
}

/// Serves the run's table of `A` actions until the learner stops it.
fn serve<A: WireAction>(ctx: &RunContext, opts: &RoleOptions) -> anyhow::Result<ReplayReport> {
    let mut server = ReplayServer::<A>::open(ctx, opts)?;
    server.control.send(ControlKind::Ready, 0)?;
    tracing::info!(run = ctx.run.as_str(), "replay server ready");
    loop {
        server.receive()?;
        server.insert_ready()?;
        server.answer_requests()?;
        if server.stop_requested()? {
            break;
        }
        server.wait()?;
    }
    Ok(server.finish())
}

/// The replay server: its ports, its table of `A` actions and what it has counted.
struct ReplayServer<'a, A: WireAction> {
    ctx: &'a RunContext,
    opts: &'a RoleOptions,
    inbox: Inbox,
    rollouts_in: RolloutReceiver,
    port: ReplayServerPort,
    control: Control,
    table: ReplayTable<A>,
    limiter: RateLimiter,
    prioritized: bool,
    rng: rand_pcg::Pcg64Mcg,
    report: ReplayReport,
    /// Rollouts inserted that ended an episode.
    episode_end_rollouts: u64,
    /// The newest params version the inserted data was acted on.
    newest_version: u64,
    /// The priority updates applied, counted as the learner counts them; a resumed learner
    /// counts on from its checkpoint, so the count is taken from its first request.
    priorities_applied: Option<u64>,
    /// The learner generation this server serves (its table belongs to it).
    generation: Option<u64>,
    /// A request waiting for the priority updates it follows.
    waiting: Option<Request>,
    /// Which of each actor's rollouts have come.
    seen: Arrivals,
    /// Rollouts received (params version, transitions), waiting to be inserted.
    arrivals: VecDeque<(u64, Vec<Transition<A>>)>,
    /// Transition buffers of inserted rollouts, for reuse.
    spare: Vec<Vec<Transition<A>>>,
    /// The wait for a live learner (a request, or its node alive, ends it).
    learner: Patience,
    /// This server among the run's servers (a replacement has another id, and the learner then
    /// knows that the counters start again).
    server_id: u64,
    /// The run's records.
    shape: RecordShape,
    // Buffers kept between calls.
    batches: Vec<SampledBatch<A>>,
    keys: Vec<SampleKey>,
    td: Vec<f32>,
}

impl<'a, A: WireAction> ReplayServer<'a, A> {
    fn open(ctx: &'a RunContext, opts: &'a RoleOptions) -> anyhow::Result<Self> {
        let config = &ctx.config;
        let replay = config.replay();
        let n_actors = config.actors;
        let node = names::node(&ctx.run, Role::ReplayServer)?;
        let server = Self {
            inbox: Inbox::new(&node, &ctx.run, InboxName::ReplayServer, n_actors)?,
            rollouts_in: RolloutReceiver::new(
                &node,
                &ctx.run,
                ctx.rollout_limits(ctx.rollout_records()),
            )
            .context("opening the rollouts channel")?,
            port: ReplayServerPort::new(&node, &ctx.run, replay_limits(ctx), n_actors)
                .context("opening the replay channels")?,
            control: Control::new(
                &node,
                &ctx.run,
                ctx.expect.config_hash,
                n_actors,
                ControlRole::ReplayServer,
                0,
            )?,
            table: ReplayTable::new(replay.capacity, replay.prioritization),
            limiter: replay.limiter,
            prioritized: replay.prioritization.is_some(),
            rng: seeds::rng(config.seed, Stream::Replay, 0),
            report: ReplayReport::default(),
            episode_end_rollouts: 0,
            newest_version: 0,
            priorities_applied: None,
            generation: None,
            waiting: None,
            seen: Arrivals::new(n_actors),
            arrivals: VecDeque::new(),
            spare: Vec::new(),
            learner: Patience::new("replay server", "a live learner", opts.connect_timeout),
            server_id: std::time::SystemTime::now()
                .duration_since(std::time::UNIX_EPOCH)
                .map_or(1, |d| d.as_nanos() as u64)
                ^ (u64::from(std::process::id()) << 40),
            shape: ctx.record_shape(),
            batches: Vec::new(),
            keys: Vec::new(),
            td: Vec::new(),
            ctx,
            opts,
        };
        crate::role::restrict_run_files(&ctx.run);
        Ok(server)
    }

    /// Takes the rollouts that arrived (into the queue) and applies the priority updates.
    fn receive(&mut self) -> anyhow::Result<()> {
        let (arrivals, spare, seen) = (&mut self.arrivals, &mut self.spare, &mut self.seen);
        self.rollouts_in.drain(|h, records, _| {
            if seen.take(h.actor_idx as usize, h.incarnation, h.seq) == Arrival::Copy {
                return;
            }
            let mut buffer = spare.pop().unwrap_or_default();
            buffer.clear();
            buffer.extend(records.iter().map(wire::from_record));
            arrivals.push_back((h.params_version, buffer));
        })?;
        let (keys, td, table) = (&mut self.keys, &mut self.td, &mut self.table);
        let applied = &mut self.priorities_applied;
        self.port.drain_priorities(|h, records| {
            keys.clear();
            td.clear();
            for r in records {
                keys.push(SampleKey {
                    slot: r.slot,
                    insertion: r.insertion,
                });
                td.push(r.td_error);
            }
            table.update_priorities(keys, td);
            *applied = Some(applied.unwrap_or(0).max(h.seq));
        })?;
        Ok(())
    }

    /// Inserts the queued rollouts whose turn has come, and wakes the learner if any was.
    ///
    /// Rollouts wait in arrival order until the priority updates that came before them are
    /// applied: with prioritized replay the learner sends one update per learner step before it
    /// publishes that step's params, so a rollout acted on params version V is inserted after
    /// update V, as in rl::local.
    fn insert_ready(&mut self) -> anyhow::Result<()> {
        let mut inserted_any = false;
        while self.arrivals.front().is_some_and(|(version, _)| {
            !self.prioritized
                || self
                    .priorities_applied
                    .is_some_and(|applied| *version <= applied)
        }) {
            let Some((version, transitions)) = self.arrivals.pop_front() else {
                break;
            };
            let mut ended = false;
            for t in &transitions {
                ended |= t.episode_end;
                self.table.insert(*t);
            }
            self.report.inserted += transitions.len() as u64;
            self.report.rollouts += 1;
            self.episode_end_rollouts += u64::from(ended);
            self.newest_version = self.newest_version.max(version);
            inserted_any = true;
            self.spare.push(transitions);
        }
        if inserted_any {
            self.port.wake_learner()?;
        }
        Ok(())
    }

    /// Answers every request whose priority updates are applied: with batches while the rate
    /// limiter allows more learner steps, "limited" otherwise.
    fn answer_requests(&mut self) -> anyhow::Result<()> {
        loop {
            let request = match self.waiting.take() {
                Some(r) => r,
                None => match self.port.next_request()? {
                    Some(r) => r,
                    None => return Ok(()),
                },
            };
            let req = *request.get();
            let served = *self.generation.get_or_insert(req.generation);
            if req.generation != served {
                bail!(
                    "replay server: the learner of {} was resumed (generation {} after {served}); this server's table belongs to the run before it: start the replay server again",
                    self.ctx.describe(),
                    req.generation
                );
            }
            let applied = *self.priorities_applied.get_or_insert(req.priorities_sent);
            if req.priorities_sent > applied {
                // The priorities this request follows are still on their way.
                self.waiting = Some(request);
                return Ok(());
            }
            self.learner.heard();
            let counters = SampleResponseHeader {
                config_hash: self.ctx.expect.config_hash,
                inserted: self.table.inserted(),
                rollouts: self.report.rollouts,
                episode_end_rollouts: self.episode_end_rollouts,
                rollouts_skipped: self.seen.skipped(),
                params_version: self.newest_version,
                server_id: self.server_id,
                status: SampleStatus::Limited as u32,
                n_records: 0,
                n_batches: 0,
                reserved: 0,
            };
            let allowed = self
                .limiter
                .allowed_learner_steps(self.table.inserted())
                .saturating_sub(req.learner_steps)
                .min(u64::from(req.max_batches));
            if allowed > 0 && !self.table.is_empty() {
                // Several batches are drawn one after another from the same table; with
                // prioritized replay the later ones do not see the earlier ones' new priorities
                // (the learner asks for one at a time in lock-step, where that matters).
                let k = allowed as usize;
                if self.batches.len() < k {
                    self.batches.resize_with(k, SampledBatch::default);
                }
                for b in &mut self.batches[..k] {
                    self.table
                        .sample(req.batch_size as usize, req.beta, &mut self.rng, b);
                }
                let per = self.batches[0].len();
                let header = SampleResponseHeader {
                    status: SampleStatus::Batch as u32,
                    n_batches: allowed as u32,
                    ..counters
                };
                let (batches, shape) = (&self.batches, &self.shape);
                self.port.answer(request, header, per * k, |i, words| {
                    wire::write_sampled(shape, &batches[i / per], i % per, words)
                })?;
                self.report.batches += allowed;
            } else {
                self.port
                    .answer(request, counters, 0, |_, _| unreachable!("no records"))?;
            }
        }
    }

    /// True once the learner (or a signal) asked the server to stop.
    fn stop_requested(&mut self) -> anyhow::Result<bool> {
        let mut stop = self.opts.stop.is_set();
        for msg in self.control.receive()? {
            stop |= msg.kind == ControlKind::Stop;
        }
        Ok(stop)
    }

    /// Blocks until woken or the poll interval passes; after a quiet wait connects to late
    /// peers, and gives up when no learner has been alive for the connect timeout.
    fn wait(&mut self) -> anyhow::Result<()> {
        if self.inbox.wait(POLL)? {
            return Ok(());
        }
        self.control.update_connections()?;
        self.rollouts_in.update_connections()?;
        if cleanup::is_alive(&self.ctx.run, Role::Learner)? {
            self.learner.heard();
        } else if self.learner.waited() > self.opts.connect_timeout {
            bail!(
                "replay server: no live learner in {} for {:.0} s",
                self.ctx.describe(),
                self.opts.connect_timeout.as_secs_f64()
            );
        } else {
            self.learner.notice();
        }
        Ok(())
    }

    /// What the server did, with the messages its ports rejected.
    fn finish(mut self) -> ReplayReport {
        self.report.rejected = self.rollouts_in.rejected().total() + self.port.rejected().total();
        self.report.skipped = self.seen.skipped();
        self.report.copies = self.seen.copies();
        self.report
    }
}
