//! The replay-server role (DQN family): inserts the actors' rollouts into the replay table and
//! answers the learner's sample requests under the rate limiter.
//!
//! Order is what makes a lock-step run equal to `rl::local`: rollouts are inserted as they come;
//! a request is answered only after the priority updates it names have been applied; a batch is
//! drawn only while the rate limiter allows another learner step, otherwise the answer is
//! "limited" with the server's counters, and every insert wakes the learner to ask again.
//!
//! The server's counters (inserts, rollouts, the learner steps a request names) start at zero
//! with each server: a resumed run starts a new table, and its learner asks with the steps it
//! took since it started.

use std::collections::VecDeque;
use std::time::Instant;

use anyhow::{Context, bail};
use ipc::cleanup;
use ipc::control::{Control, ControlKind, ControlRole};
use ipc::names::{self, InboxName};
use ipc::replay::{ReplayLimits, ReplayServerPort, SampleResponseHeader, SampleStatus};
use ipc::rollouts::RolloutReceiver;
use ipc::wake::Inbox;
use rl::Transition;
use rl::replay::{Prioritization, RateLimiter, ReplayTable, SampleKey, SampledBatch};
use rl::seeds::{self, Stream};

use crate::role::{POLL, RoleOptions, RunContext, value_rollout_records};
use crate::wire;

/// What the replay server did, for its log.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct ReplayReport {
    /// Transitions inserted.
    pub inserted: u64,
    /// Rollouts inserted.
    pub rollouts: u64,
    /// Batches served.
    pub batches: u64,
    /// Messages rejected.
    pub rejected: u64,
}

/// The rate limiter of a run's config.
pub fn rate_limiter(config: &rl::Config) -> RateLimiter {
    RateLimiter {
        min_size: config.dqn.min_size as u64,
        samples_per_insert: config.dqn.samples_per_insert,
        batch_size: config.dqn.batch_size as u64,
    }
}

/// What the learner and the replay server agree to accept.
pub fn replay_limits(ctx: &RunContext) -> ReplayLimits {
    ReplayLimits {
        config_hash: ctx.expect.config_hash,
        capacity: ctx.config.dqn.replay_capacity as u32,
        max_batch: ctx.config.dqn.batch_size as u32,
        n_actions: cartpole::N_ACTIONS as u32,
    }
}

/// Runs the replay server of the run until the learner stops it.
pub fn run(ctx: &RunContext, opts: &RoleOptions) -> anyhow::Result<ReplayReport> {
    let config = &ctx.config;
    if !config.algo.is_value_based() {
        bail!(
            "{} trains {}, which uses no replay server",
            ctx.describe(),
            config.algo.name()
        );
    }
    let d = &config.dqn;
    let n_actors = config.actors;
    let node = names::node(&ctx.run, "replay-server")?;
    let inbox = Inbox::new(&node, &ctx.run, InboxName::ReplayServer, n_actors)?;
    let mut rollouts_in = RolloutReceiver::new(
        &node,
        &ctx.run,
        ctx.rollout_limits(value_rollout_records(config)),
    )
    .context("opening the rollouts channel")?;
    let mut port = ReplayServerPort::new(&node, &ctx.run, replay_limits(ctx), n_actors)
        .context("opening the replay channels")?;
    let mut control = Control::new(
        &node,
        &ctx.run,
        ctx.expect.config_hash,
        n_actors,
        ControlRole::ReplayServer,
        0,
    )?;

    let prioritization = d.prioritized.then_some(Prioritization {
        alpha: d.per_alpha,
        eps: d.per_eps,
    });
    let mut table = ReplayTable::new(d.replay_capacity, prioritization);
    let limiter = rate_limiter(config);
    let mut rng = seeds::rng(config.seed, Stream::Replay, 0);
    let mut batches: Vec<SampledBatch> = Vec::new();
    let mut keys: Vec<SampleKey> = Vec::new();
    let mut td: Vec<f32> = Vec::new();
    let mut report = ReplayReport::default();
    let mut episode_end_rollouts = 0u64;
    let mut newest_version = 0u64;
    // The priority updates applied, counted as the learner counts them; a resumed learner counts
    // on from its checkpoint, so the count is taken from its first request.
    let mut priorities_applied: Option<u64> = None;
    // The learner generation this server serves (its table belongs to it).
    let mut generation: Option<u64> = None;
    let mut waiting = None;
    let mut arrivals: VecDeque<(u64, Vec<Transition>)> = VecDeque::new();
    let mut spare: Vec<Vec<Transition>> = Vec::new();
    let mut learner_seen = Instant::now();
    // This server among the run's servers (a replacement has another id, and the learner then
    // knows that the counters start again).
    let server_id = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(1, |d| d.as_nanos() as u64)
        ^ (u64::from(std::process::id()) << 40);

    crate::role::restrict_run_files(&ctx.run);
    control.send(ControlKind::Ready, 0)?;
    tracing::info!(run = ctx.run.as_str(), "replay server ready");
    loop {
        // Rollouts wait in arrival order until the priority updates that came before them
        // are applied: with prioritized replay the learner sends one update per learner step
        // before it publishes that step's params, so a rollout acted on params version V is
        // inserted after update V, as in rl::local.
        rollouts_in.drain(|h, records| {
            let mut buffer = spare.pop().unwrap_or_default();
            buffer.clear();
            buffer.extend(records.iter().map(wire::from_record));
            arrivals.push_back((h.params_version, buffer));
        })?;
        port.drain_priorities(|h, records| {
            keys.clear();
            td.clear();
            for r in records {
                keys.push(SampleKey {
                    slot: r.slot,
                    insertion: r.insertion,
                });
                td.push(r.td_error);
            }
            table.update_priorities(&keys, &td);
            priorities_applied = Some(priorities_applied.unwrap_or(0).max(h.seq));
        })?;
        let mut inserted_any = false;
        while arrivals.front().is_some_and(|(version, _)| {
            !d.prioritized || priorities_applied.is_some_and(|applied| *version <= applied)
        }) {
            let Some((version, transitions)) = arrivals.pop_front() else {
                break;
            };
            let mut ended = false;
            for t in &transitions {
                ended |= t.episode_end;
                table.insert(*t);
            }
            report.inserted += transitions.len() as u64;
            report.rollouts += 1;
            episode_end_rollouts += u64::from(ended);
            newest_version = newest_version.max(version);
            inserted_any = true;
            spare.push(transitions);
        }
        if inserted_any {
            port.wake_learner()?;
        }
        loop {
            let request = match waiting.take() {
                Some(r) => r,
                None => match port.next_request()? {
                    Some(r) => r,
                    None => break,
                },
            };
            let req = *request.get();
            let served = *generation.get_or_insert(req.generation);
            if req.generation != served {
                bail!(
                    "replay server: the learner of {} was resumed (generation {} after {served}); this server's table belongs to the run before it: start the replay server again",
                    ctx.describe(),
                    req.generation
                );
            }
            let applied = *priorities_applied.get_or_insert(req.priorities_sent);
            if req.priorities_sent > applied {
                // The priorities this request follows are still on their way.
                waiting = Some(request);
                break;
            }
            learner_seen = Instant::now();
            let counters = SampleResponseHeader {
                config_hash: ctx.expect.config_hash,
                inserted: table.inserted(),
                rollouts: report.rollouts,
                episode_end_rollouts,
                params_version: newest_version,
                server_id,
                status: SampleStatus::Limited as u32,
                n_records: 0,
                n_batches: 0,
                reserved: 0,
            };
            let allowed = limiter
                .allowed_learner_steps(table.inserted())
                .saturating_sub(req.learner_steps)
                .min(u64::from(req.max_batches));
            if allowed > 0 && !table.is_empty() {
                // Several batches are drawn one after another from the same table; with
                // prioritized replay the later ones do not see the earlier ones' new priorities
                // (the learner asks for one at a time in lock-step, where that matters).
                let k = allowed as usize;
                if batches.len() < k {
                    batches.resize_with(k, SampledBatch::default);
                }
                for b in &mut batches[..k] {
                    table.sample(req.batch_size as usize, req.beta, &mut rng, b);
                }
                let per = batches[0].len();
                let header = SampleResponseHeader {
                    status: SampleStatus::Batch as u32,
                    n_batches: allowed as u32,
                    ..counters
                };
                port.answer(request, header, per * k, |i| {
                    wire::to_sampled(&batches[i / per], i % per)
                })?;
                report.batches += allowed;
            } else {
                port.answer(request, counters, 0, |_| unreachable_record())?;
            }
        }
        let mut stop = opts.stop.is_set();
        for msg in control.receive()? {
            stop |= msg.kind == ControlKind::Stop;
        }
        if stop {
            break;
        }
        if !inbox.wait(POLL)? {
            control.update_connections()?;
            rollouts_in.update_connections()?;
            if cleanup::is_alive(&ctx.run, "learner")? {
                learner_seen = Instant::now();
            } else if learner_seen.elapsed() > opts.connect_timeout {
                bail!(
                    "replay server: no live learner in {} for {:.0} s",
                    ctx.describe(),
                    opts.connect_timeout.as_secs_f64()
                );
            }
        }
    }
    report.rejected = rollouts_in.rejected().total() + port.rejected().total();
    tracing::info!(
        inserted = report.inserted,
        rollouts = report.rollouts,
        batches = report.batches,
        rejected = report.rejected,
        "replay server finished"
    );
    Ok(report)
}

/// A "limited" answer has no records; its fill function is never called.
fn unreachable_record() -> ipc::replay::SampledRecord {
    ipc::replay::SampledRecord::default()
}
