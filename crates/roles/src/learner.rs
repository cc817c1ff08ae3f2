//! The learner role: owns the params, learns from what the actors send, publishes params back,
//! and writes the run's logs (`episodes.jsonl`, `learner.jsonl`, `summary.json`, `snapshot.bin`)
//! in the same format as the local backend.
//!
//! - DQN family: samples batches from the replay server (request–response), one TD step per
//!   batch, priorities back, params after every step. The target copy at episode ends happens
//!   once the steps allowed by the data up to that episode are done, as in `rl::local`.
//! - A3C: applies each actor's gradient as it arrives (asynchronous), params after each.
//! - A2C and REINFORCE: the barrier — one message per actor at the current params version, one
//!   update on their union in actor order, then the next version.
//!
//! Episodes of a synchronous round are logged in actor order after the update, exactly as
//! `rl::local` logs them; elsewhere in order of arrival. The run ends at the episode budget (or on
//! a stop request): the learner tells every role to stop, then evaluates and writes the summary.

use std::collections::VecDeque;
use std::time::{Duration, Instant};

use anyhow::{Context, bail};
use cartpole::MAX_EPISODE_STEPS;
use ipc::cleanup;
use ipc::control::{Control, ControlKind, ControlRole};
use ipc::episodes::{self, EpisodeLimits, EpisodeReceiver};
use ipc::gradients;
use ipc::names::{self, InboxName};
use ipc::params::{ParamsPublisher, ParamsStamp, actor_bit};
use ipc::replay::{MAX_BATCHES_PER_ANSWER, ReplayClient, SampleResponseHeader, SampleStatus};
use ipc::rollouts::{LAYOUT_EPISODES, RolloutReceiver};
use ipc::wake::Inbox;
use rl::dqn::DqnLearner;
use rl::local::{
    EpisodeRecord, LearnerRecord, PG_LOG_EVERY, VALUE_LOG_EVERY, initial_params, make_adam,
};
use rl::pg::{self, Episode, PgWorkspace};
use rl::replay::SampledBatch;
use rl::schedule::{epsilon, per_beta};
use rl::seeds::{self, Stream};
use rl::{Algo, EpisodeStats, Rollout};

use crate::actor::max_synchronous_records;
use crate::checkpoint::{self, Checkpoint};
use crate::replay_server::{rate_limiter, replay_limits};
use crate::role::{POLL, RoleOptions, RunContext, dqn_slack_rollouts};
use crate::run_log::{Ending, Progress, RunLog, Summary};
use crate::wire;

/// A received episode, before it is logged.
#[derive(Debug, Clone, Copy)]
struct Pending {
    /// The actor's message it ended in.
    seq: u64,
    stats: EpisodeStats,
}

/// The learner's connection to the run and its logs.
struct Hub<'a, 'p> {
    ctx: &'a RunContext,
    opts: &'a RoleOptions,
    node: names::RoleNode,
    inbox: Inbox,
    control: Control,
    params_out: ParamsPublisher,
    episodes_in: EpisodeReceiver,
    log: RunLog<'p>,
    /// Episodes received, per actor, not yet logged.
    pending: Vec<VecDeque<Pending>>,
    /// Env steps of each actor as its episodes reported them.
    actor_env_steps: Vec<u64>,
    /// The process behind each actor index, as its episodes name it.
    incarnations: Vec<Option<u64>>,
    /// Actor processes that replaced a dead one (in the whole run).
    actor_restarts: u64,
    /// Replay servers that replaced a dead one (in the whole run).
    replay_server_restarts: u64,
    stop_requested: bool,
    write_error: Option<anyhow::Error>,
    /// Where this learner took the run over.
    base: Base,
    /// The checkpoint this learner resumes from, until its family's loop takes it.
    resumed: Option<Checkpoint>,
    checkpoints: Option<checkpoint::Writer>,
    /// Learner steps at the last checkpoint handed to the writer.
    checkpointed_at: u64,
}

/// The run's counters when this learner started (all zero in a new run).
#[derive(Debug, Clone, Copy, Default)]
struct Base {
    learner_steps: u64,
    env_steps: u64,
    /// Times the run had been resumed before this learner.
    generation: u64,
    rejected: u64,
}

/// A family's state for a checkpoint.
struct LearnerState<'s> {
    learner_steps: u64,
    env_steps: u64,
    params: &'s [f32],
    target: Option<&'s [f32]>,
    adam: &'s nn::Adam,
    rng: Option<&'s rand_pcg::Pcg64Mcg>,
    epsilon: Option<f64>,
    /// Messages the family's own channels rejected.
    rejected: u64,
}

impl<'a, 'p> Hub<'a, 'p> {
    fn new(
        ctx: &'a RunContext,
        opts: &'a RoleOptions,
        progress: &'p mut dyn Progress,
    ) -> anyhow::Result<Self> {
        let config = &ctx.config;
        let n_actors = config.actors;
        let (log, resumed, base) = open_logs(ctx, opts, progress)?;
        let node = names::node(&ctx.run, "learner")?;
        let hub = Self {
            inbox: Inbox::new(&node, &ctx.run, InboxName::Learner, n_actors)?,
            control: Control::new(
                &node,
                &ctx.run,
                ctx.expect.config_hash,
                n_actors,
                ControlRole::Learner,
                0,
            )?,
            params_out: ParamsPublisher::new(&node, &ctx.run, ctx.expect, n_actors)?,
            episodes_in: episodes::receiver(
                &node,
                &ctx.run,
                EpisodeLimits {
                    config_hash: ctx.expect.config_hash,
                    n_actors: n_actors as u32,
                    n_envs: config.envs_per_actor as u32,
                    max_length: MAX_EPISODE_STEPS,
                },
            )?,
            log,
            node,
            ctx,
            opts,
            pending: vec![VecDeque::new(); n_actors],
            actor_env_steps: vec![0; n_actors],
            incarnations: vec![None; n_actors],
            actor_restarts: resumed.as_ref().map_or(0, |c| c.actor_restarts),
            replay_server_restarts: resumed.as_ref().map_or(0, |c| c.replay_server_restarts),
            stop_requested: false,
            write_error: None,
            base,
            resumed,
            checkpoints: Some(checkpoint::Writer::new(&ctx.run_dir.checkpoint_path())?),
            checkpointed_at: base.learner_steps,
        };
        crate::role::restrict_run_files(&ctx.run);
        Ok(hub)
    }

    /// Env steps of the run as the actors' episodes report them.
    fn actor_env_total(&self) -> u64 {
        self.base.env_steps + self.actor_env_steps.iter().sum::<u64>()
    }

    /// The run's checkpoint of `state` now.
    fn checkpoint_of(&self, state: &LearnerState) -> Checkpoint {
        let ctx = self.ctx;
        Checkpoint {
            algo: ctx.config.algo,
            config_hash: ctx.expect.config_hash,
            layout_hash: ctx.expect.layout_hash,
            learner_steps: state.learner_steps,
            env_steps: state.env_steps,
            episodes: self.log.episodes(),
            wall_s: self.log.wall_s(),
            resumes: self.base.generation,
            rejected_messages: self.rejected() + state.rejected,
            actor_restarts: self.actor_restarts,
            replay_server_restarts: self.replay_server_restarts,
            policy_lag: self.log.policy_lag_totals(),
            epsilon: state.epsilon,
            params: state.params.to_vec(),
            target: state.target.map(<[f32]>::to_vec),
            adam_first_moment: state.adam.first_moment.clone(),
            adam_second_moment: state.adam.second_moment.clone(),
            adam_t: state.adam.t,
            rng: state.rng.cloned(),
        }
    }

    /// Hands a checkpoint of `state` to the writer when `--checkpoint-every` learner steps have
    /// passed since the last one.
    fn checkpoint_if_due(&mut self, state: &LearnerState) {
        if state.learner_steps >= self.checkpointed_at + self.opts.checkpoint_every.max(1) {
            self.offer_checkpoint(state);
        }
    }

    /// Hands a checkpoint of `state` to the writer (which writes it while the learner goes on).
    fn offer_checkpoint(&mut self, state: &LearnerState) {
        self.checkpointed_at = state.learner_steps;
        let cp = self.checkpoint_of(state);
        if let Some(writer) = &self.checkpoints
            && let Err(e) = writer.offer(cp)
        {
            tracing::warn!("checkpoint not written: {e:#}");
        }
    }

    /// Takes every episode message waiting into the per-actor queues.
    fn receive_episodes(&mut self) -> anyhow::Result<()> {
        let (pending, steps) = (&mut self.pending, &mut self.actor_env_steps);
        let (incarnations, restarts) = (&mut self.incarnations, &mut self.actor_restarts);
        let mut orphans = Vec::new();
        self.episodes_in.drain(|h, entries| {
            let actor = h.actor_idx as usize;
            if incarnations[actor].is_some_and(|i| i != h.incarnation) {
                // A new process for this index: what its predecessor reported is logged now,
                // its own message numbers start again.
                *restarts += 1;
                orphans.extend(pending[actor].drain(..));
                steps[actor] = 0;
                tracing::warn!(actor, "actor restarted");
            }
            incarnations[actor] = Some(h.incarnation);
            for e in entries {
                pending[actor].push_back(Pending {
                    seq: h.rollout_seq,
                    stats: wire::from_entry(e, actor),
                });
                steps[actor] = steps[actor].max(e.actor_env_steps);
            }
        })?;
        let env_steps = self.actor_env_total();
        for p in orphans {
            self.log_episode(&p.stats, env_steps);
        }
        Ok(())
    }

    /// Logs one episode (until the budget is full).
    fn log_episode(&mut self, stats: &EpisodeStats, env_steps: u64) {
        if self.log.full() || self.write_error.is_some() {
            return;
        }
        let record = EpisodeRecord {
            actor: stats.actor_idx,
            episode: self.log.episodes(),
            episode_return: stats.episode_return,
            length: stats.length,
            env_steps,
            params_version: stats.params_version,
        };
        if let Err(e) = self.log.episode(&record) {
            self.write_error = Some(e);
        }
    }

    /// Logs every queued episode in order of arrival per actor, actors in turn; `env_steps`
    /// `None` uses the actors' own counts.
    fn log_all_pending(&mut self, env_steps: Option<u64>) {
        for actor in 0..self.pending.len() {
            while let Some(p) = self.pending[actor].pop_front() {
                let steps = env_steps.unwrap_or_else(|| self.actor_env_total());
                self.log_episode(&p.stats, steps);
            }
        }
    }

    /// Logs the episodes of `actor` that ended in its messages up to `seq`.
    fn log_actor_upto(&mut self, actor: usize, seq: u64, env_steps: u64) {
        while self.pending[actor].front().is_some_and(|p| p.seq <= seq) {
            if let Some(p) = self.pending[actor].pop_front() {
                self.log_episode(&p.stats, env_steps);
            }
        }
    }

    fn learner_record(&mut self, record: &LearnerRecord, rejected: u64) {
        self.log.policy_lag(record.policy_lag);
        if self.write_error.is_none()
            && let Err(e) = self.log.learner(record, rejected, self.actor_restarts)
        {
            self.write_error = Some(e);
        }
    }

    /// Publishes `params` at `version`, with the ack count since this learner started and the
    /// run's env steps.
    fn publish(
        &self,
        params: &[f32],
        version: u64,
        acked: u64,
        env_steps: u64,
    ) -> anyhow::Result<()> {
        let actors_seen = self
            .incarnations
            .iter()
            .enumerate()
            .filter(|(_, i)| i.is_some())
            .fold(0, |bits, (k, _)| bits | actor_bit(k));
        let stamp = ParamsStamp {
            params_version: version,
            acked,
            run_env_steps: env_steps,
            generation: self.base.generation,
            actors_seen,
        };
        self.params_out.publish(params, stamp)?;
        Ok(())
    }

    /// True when the run should end: budget logged, a stop asked for, or a log write failed.
    fn done(&mut self) -> anyhow::Result<bool> {
        for msg in self.control.receive()? {
            if msg.kind == ControlKind::Stop && msg.role != ControlRole::Learner {
                self.stop_requested = true;
            }
        }
        if self.opts.stop.is_set() || self.log.interrupted() {
            self.stop_requested = true;
        }
        Ok(self.log.full() || self.stop_requested || self.write_error.is_some())
    }

    /// Blocks until woken or the poll interval passes; on a timeout hands params history to
    /// late joiners and connects to new senders.
    fn wait(&self) -> anyhow::Result<bool> {
        let woken = self.inbox.wait(POLL)?;
        if !woken {
            self.params_out.update_connections()?;
            self.control.update_connections()?;
        }
        Ok(woken)
    }

    /// Tells every role to stop and waits (a few seconds at most) until their nodes are gone,
    /// saying it again meanwhile: a role that misses one message still hears the next, and the
    /// learner's ports outlive every reader.
    fn stop_others(&mut self, version: u64) -> anyhow::Result<()> {
        let start = Instant::now();
        loop {
            self.control.send(ControlKind::Stop, version)?;
            let others: Vec<String> = cleanup::nodes(&self.ctx.run)?
                .into_iter()
                .filter(|n| n.alive && n.name.as_deref() != Some("learner"))
                .filter_map(|n| n.name)
                .collect();
            if others.is_empty() {
                return Ok(());
            }
            if start.elapsed() > STOP_WAIT {
                tracing::warn!(
                    roles = others.join(", "),
                    "roles still running after the stop"
                );
                return Ok(());
            }
            std::thread::sleep(Duration::from_millis(20));
        }
    }

    /// Messages rejected in the run (before this learner, and by its episode and control ports).
    fn rejected(&self) -> u64 {
        self.base.rejected + self.episodes_in.rejected().total() + self.control.rejected().total()
    }
}

/// Opens the run's logs: a new run's, or, when the run directory holds a `checkpoint.bin`, those
/// of the run it resumes (after checking that the checkpoint is this run's and the run is not
/// complete).
fn open_logs<'p>(
    ctx: &RunContext,
    opts: &RoleOptions,
    progress: &'p mut dyn Progress,
) -> anyhow::Result<(RunLog<'p>, Option<Checkpoint>, Base)> {
    let config = &ctx.config;
    let run_dir = &ctx.run_dir;
    let path = run_dir.checkpoint_path();
    if !path.exists() {
        let logged = crate::run_log::read_episodes(&run_dir.episodes_path())?.len();
        if logged > 0 {
            bail!(
                "{} already holds {logged} episodes but no checkpoint.bin to resume from; start the run in a new --run-dir",
                run_dir.path().display()
            );
        }
        let log = RunLog::open(run_dir, config.episodes, opts.until_solved, progress)?;
        return Ok((log, None, Base::default()));
    }
    if let Ok(summary) = run_dir.read_summary()
        && !summary.stopped_early
    {
        bail!(
            "the run in {} is complete ({} episodes; see summary.json): nothing to resume",
            run_dir.path().display(),
            summary.episodes
        );
    }
    let cp = checkpoint::read_for(&path, config)?;
    let (log, last) = RunLog::resume(
        run_dir,
        config.episodes,
        opts.until_solved,
        progress,
        cp.wall_s,
        cp.policy_lag,
    )?;
    let base = Base {
        learner_steps: cp.learner_steps,
        env_steps: cp.env_steps.max(last.as_ref().map_or(0, |e| e.env_steps)),
        generation: cp.resumes + 1,
        rejected: cp.rejected_messages,
    };
    tracing::info!(
        learner_steps = base.learner_steps,
        env_steps = base.env_steps,
        episodes = log.episodes(),
        checkpoint_episodes = cp.episodes,
        resumes = base.generation,
        "resuming the run from its checkpoint"
    );
    Ok((log, Some(cp), base))
}

/// Runs the learner of the run to its episode budget (or a stop) and writes its summary. As the
/// run's owner it is the last role to leave; then it removes the run's files from shared memory
/// (unless another process of the run is still alive, e.g. the launcher's other threads, which
/// then clean up themselves).
pub fn run(
    ctx: &RunContext,
    opts: &RoleOptions,
    progress: &mut dyn Progress,
) -> anyhow::Result<Summary> {
    let summary = learn(ctx, opts, progress);
    if let Err(e) = crate::role::clean_run(&ctx.run) {
        tracing::debug!("run files left for the launcher: {e:#}");
    }
    summary
}

fn learn(
    ctx: &RunContext,
    opts: &RoleOptions,
    progress: &mut dyn Progress,
) -> anyhow::Result<Summary> {
    let mut hub = Hub::new(ctx, opts, progress).context("opening the learner's ports")?;
    tracing::info!(
        run = ctx.run.as_str(),
        algo = ctx.config.algo.name(),
        actors = ctx.config.actors,
        "learner started"
    );
    let trained = match ctx.config.algo {
        Algo::Dqn | Algo::Per | Algo::Ddqn | Algo::D3qn => train_value(&mut hub),
        Algo::A3c => train_a3c(&mut hub),
        Algo::A2c | Algo::Reinforce => train_synchronous(&mut hub),
    };
    // Every role stops, whatever happened here.
    let version = trained.as_ref().map_or(0, |t| t.learner_steps);
    if let Err(e) = hub.stop_others(version) {
        tracing::warn!("could not tell the other roles to stop: {e:#}");
    }
    let trained = trained?;
    if let Some(writer) = hub.checkpoints.take() {
        let written = writer
            .finish(trained.checkpoint)
            .context("writing the learner's checkpoint")?;
        tracing::info!(checkpoints = written, "final checkpoint written");
    }
    if let Some(e) = hub.write_error.take() {
        return Err(e.context("writing the run's logs"));
    }
    let stopped_early = !hub.log.full();
    let rejected = hub.rejected() + trained.rejected;
    tracing::info!(
        episodes = hub.log.episodes(),
        learner_steps = trained.learner_steps,
        rejected,
        "learner finished training; evaluating"
    );
    hub.log.finish(
        &ctx.config,
        &ctx.run_dir,
        Ending {
            params: trained.params,
            env_steps: trained.env_steps,
            learner_steps: trained.learner_steps,
            stopped_early,
            backend: "distributed",
            rejected_messages: rejected,
            actor_restarts: hub.actor_restarts,
            replay_server_restarts: hub.replay_server_restarts,
            resumes: hub.base.generation,
        },
    )
}

/// What a family's loop ends with.
struct Trained {
    params: Vec<f32>,
    env_steps: u64,
    learner_steps: u64,
    rejected: u64,
    /// The learner's state at the end.
    checkpoint: Checkpoint,
}

fn train_value(hub: &mut Hub) -> anyhow::Result<Trained> {
    let ctx = hub.ctx;
    let config = &ctx.config;
    let d = &config.dqn;
    let mut client = ReplayClient::new(&hub.node, &ctx.run, replay_limits(ctx), config.actors)
        .context("opening the replay channels")?;
    wait_for_replay_server(hub)?;
    let mut learner = DqnLearner::new(config, initial_params(config));
    if let Some(cp) = hub.resumed.take() {
        learner.restore(
            &cp.params,
            cp.target.as_deref().unwrap_or(&cp.params),
            &restored_adam(config, &cp),
            cp.learner_steps,
        );
    }
    let base_steps = hub.base.learner_steps;
    client.continue_from(base_steps, hub.base.generation);
    let mut epoch = ServerEpoch {
        server_id: None,
        learner_steps: base_steps,
        acked: 0,
        env_steps: hub.base.env_steps,
    };
    let limiter = rate_limiter(config);
    let records_per_rollout = (d.rollout_len * config.envs_per_actor) as u64;
    // Answers with batches and answers "limited", for the log.
    let mut answers = (0u64, 0u64);
    hub.offer_checkpoint(&value_state(&learner, d, epoch.env_steps, 0));
    hub.publish(learner.params(), base_steps, 0, epoch.env_steps)?;

    let mut batches = vec![SampledBatch::default(); MAX_BATCHES_PER_ANSWER as usize];
    let mut priorities = Vec::new();
    // The counters of the last answer (the server's own, from zero).
    let mut seen = SampleResponseHeader::default();
    let mut episode_ends_seen = 0u64;
    // Learner-step counts at which the target is copied (one per round that ended episodes).
    let mut target_copies: VecDeque<u64> = VecDeque::new();
    // Rollouts of the current server consumed.
    let mut server_acked = 0u64;
    let mut published = (0u64, 0u64);
    let mut last = LearnerRecord::default();
    let mut waiting_since = Instant::now();
    let mut server_gone_since: Option<Instant> = None;
    // When the learner last looked whether the server is alive, and the process it found.
    let mut last_look = Instant::now();
    let mut server_pid = cleanup::live_pid(&ctx.run, "replay-server")?;
    loop {
        hub.receive_episodes()?;
        hub.log_all_pending(None);
        if hub.done()? {
            break;
        }
        // In lock-step one batch at a time and only once the last is learned from, so
        // prioritized replay sees every update and the order is rl::local's. Otherwise up to
        // MAX_BATCHES_PER_ANSWER at a time, and the next request goes out before the learner
        // learns from the last answer, so the server samples while the learner computes.
        let max_batches = if hub.opts.lockstep {
            1
        } else {
            MAX_BATCHES_PER_ANSWER
        };
        // `ahead`: batches the learner will have learned from before this request's.
        let request =
            |client: &mut ReplayClient, learner: &DqnLearner, epoch: &ServerEpoch, ahead| {
                let steps = learner.learner_steps() + ahead;
                let beta = per_beta(d.per_beta_start, d.per_beta_steps, steps);
                client.request(
                    steps - epoch.learner_steps,
                    d.batch_size as u32,
                    max_batches,
                    beta,
                )
            };
        if !client.has_pending() {
            request(&mut client, &learner, &epoch, 0)?;
            waiting_since = Instant::now();
        }
        let mut answer: Option<SampleResponseHeader> = None;
        client.poll(|h, records| {
            if h.status == SampleStatus::Batch as u32 {
                let per = records.len() / h.n_batches as usize;
                for (b, chunk) in batches.iter_mut().zip(records.chunks(per)) {
                    wire::from_sampled(chunk, b);
                }
            }
            answer = Some(*h);
        })?;
        let Some(h) = answer else {
            hub.wait()?;
            if waiting_since.elapsed() > REQUEST_SILENCE && last_look.elapsed() > REQUEST_SILENCE {
                last_look = Instant::now();
                // A live server answers within milliseconds. After a silence: a request sent
                // to a dead server, or before its replacement connected, is lost — ask again;
                // give up when no server has been alive for the connect timeout.
                let pid = cleanup::live_pid(&ctx.run, "replay-server")?;
                let lost = match pid {
                    None => {
                        let since = *server_gone_since.get_or_insert_with(Instant::now);
                        if since.elapsed() > hub.opts.connect_timeout {
                            bail!(
                                "learner: the replay server of {} is gone (none alive for {:.0} s)",
                                ctx.describe(),
                                hub.opts.connect_timeout.as_secs_f64()
                            );
                        }
                        true
                    }
                    // Another process than before: the pending request predates it.
                    Some(p) if server_pid != Some(p) => true,
                    Some(_) => waiting_since.elapsed() > REQUEST_PATIENCE,
                };
                if pid.is_some() {
                    server_gone_since = None;
                }
                server_pid = pid;
                if lost {
                    client.abandon();
                }
            }
            continue;
        };
        if epoch.server_id.is_some_and(|id| id != h.server_id) {
            // A new replay server, with a new table and counters from zero: its limiter counts
            // from here, and the rollouts lost with the old one count as consumed (at most the
            // actors' slack each), so no actor waits for an ack that cannot come.
            hub.replay_server_restarts += 1;
            let lost = (config.actors as u64) * (dqn_slack_rollouts(config, hub.opts.lockstep) + 1);
            epoch = ServerEpoch {
                server_id: Some(h.server_id),
                learner_steps: learner.learner_steps(),
                acked: epoch.acked + server_acked + lost,
                env_steps: epoch.env_steps + seen.inserted,
            };
            (seen, episode_ends_seen, server_acked) = (SampleResponseHeader::default(), 0, 0);
            tracing::warn!(
                learner_steps = learner.learner_steps(),
                "a new replay server: its table refills before learning goes on"
            );
            client.abandon();
            continue;
        }
        epoch.server_id = Some(h.server_id);
        let is_batch = h.status == SampleStatus::Batch as u32;
        if is_batch {
            answers.0 += 1;
            if !hub.opts.lockstep {
                request(&mut client, &learner, &epoch, u64::from(h.n_batches))?;
                waiting_since = Instant::now();
            }
        } else {
            answers.1 += 1;
        }
        seen = h;
        let env_steps = epoch.env_steps + seen.inserted;
        if seen.episode_end_rollouts > episode_ends_seen {
            episode_ends_seen = seen.episode_end_rollouts;
            target_copies
                .push_back(epoch.learner_steps + limiter.allowed_learner_steps(seen.inserted));
        }
        if is_batch {
            for batch in &batches[..h.n_batches as usize] {
                let stats = learner.step(batch);
                if d.prioritized {
                    wire::priorities(&batch.keys, learner.td_errors(), &mut priorities);
                    client.send_priorities(&priorities)?;
                }
                copy_targets(&mut learner, &mut target_copies);
                let lag = learner
                    .learner_steps()
                    .saturating_sub(seen.params_version + 1) as f64;
                last.loss = stats.loss;
                last.mean_q = Some(stats.mean_q);
                last.grad_norm = Some(stats.grad_norm);
                last.policy_lag = lag;
                if learner.learner_steps().is_multiple_of(VALUE_LOG_EVERY) {
                    last.learner_steps = learner.learner_steps();
                    last.env_steps = env_steps;
                    last.episodes = hub.log.episodes();
                    last.epsilon = value_state(&learner, d, env_steps, 0).epsilon;
                    let rejected = hub.rejected() + client.rejected().total();
                    hub.learner_record(&last, rejected);
                }
                let rejected = client.rejected().total();
                hub.checkpoint_if_due(&value_state(&learner, d, env_steps, rejected));
            }
        } else {
            copy_targets(&mut learner, &mut target_copies);
        }
        // A rollout is consumed once every learner step its inserts allow is done; that is
        // the actors' ack (what paces them, and what a lock-step actor waits for). Caught up with
        // every insert, every rollout is consumed (exact also for n-step rollouts, whose sizes
        // vary); otherwise rollouts are counted at their nominal size.
        let steps_done = learner.learner_steps() - epoch.learner_steps;
        if limiter.allowed_learner_steps(seen.inserted) <= steps_done {
            server_acked = server_acked.max(seen.rollouts);
        }
        while server_acked < seen.rollouts
            && limiter.allowed_learner_steps((server_acked + 1) * records_per_rollout) <= steps_done
        {
            server_acked += 1;
        }
        let acked = epoch.acked + server_acked;
        // Params go out every few learner steps, and whenever the learner has caught up with the
        // data; in lock-step whenever the ack moves (an actor waits for exactly that). Fewer
        // publications mean fewer wake-ups of actors that would each step once and wait again.
        let (version, (published_version, published_acked)) = (learner.learner_steps(), published);
        let ack_moved = acked != published_acked;
        if (ack_moved && (hub.opts.lockstep || !is_batch))
            || (version >= published_version + PUBLISH_EVERY && (ack_moved || !is_batch))
            || (!is_batch && version != published_version)
        {
            hub.publish(learner.params(), version, acked, env_steps)?;
            published = (version, acked);
        }
        if !is_batch {
            hub.wait()?;
        }
    }
    tracing::info!(
        batch_answers = answers.0,
        limited_answers = answers.1,
        learner_steps = learner.learner_steps(),
        "replay sampling"
    );
    let env_steps = (epoch.env_steps + seen.inserted).max(hub.actor_env_total());
    let rejected = client.rejected().total();
    Ok(Trained {
        params: learner.params().to_vec(),
        env_steps,
        learner_steps: learner.learner_steps(),
        rejected,
        checkpoint: hub.checkpoint_of(&value_state(&learner, d, env_steps, rejected)),
    })
}

/// The replay server the learner samples from, and where the learner was when it first answered:
/// each server counts inserts, rollouts and the learner steps it allows from zero.
#[derive(Debug, Clone, Copy)]
struct ServerEpoch {
    /// The server's id (from its answers); `None` before the first.
    server_id: Option<u64>,
    /// Learner steps taken before this server.
    learner_steps: u64,
    /// Acks given before this server.
    acked: u64,
    /// Env steps of the run before this server.
    env_steps: u64,
}

/// Silence after a request before the learner looks whether the replay server is alive.
const REQUEST_SILENCE: Duration = Duration::from_millis(200);

/// How long the learner waits for an answer from a live server before it takes the request for
/// lost.
const REQUEST_PATIENCE: Duration = Duration::from_secs(1);

/// A DQN-family learner's state when the run has taken `env_steps`.
fn value_state<'s>(
    learner: &'s DqnLearner,
    d: &rl::config::DqnConfig,
    env_steps: u64,
    rejected: u64,
) -> LearnerState<'s> {
    LearnerState {
        learner_steps: learner.learner_steps(),
        env_steps,
        params: learner.params(),
        target: Some(learner.target()),
        adam: learner.adam(),
        rng: None,
        epsilon: Some(epsilon(
            &d.epsilon,
            match d.epsilon.clock {
                rl::config::ScheduleClock::EnvSteps => env_steps,
                rl::config::ScheduleClock::LearnerSteps => learner.learner_steps(),
            },
        )),
        rejected,
    }
}

/// A policy-gradient learner's state at (learner steps, env steps, messages rejected).
fn pg_state<'s>(
    params: &'s [f32],
    adam: &'s nn::Adam,
    rng: Option<&'s rand_pcg::Pcg64Mcg>,
    (learner_steps, env_steps, rejected): (u64, u64, u64),
) -> LearnerState<'s> {
    LearnerState {
        learner_steps,
        env_steps,
        params,
        target: None,
        adam,
        rng,
        epsilon: None,
        rejected,
    }
}

/// Adam for the network of `config`, with the moments and step of `cp`.
fn restored_adam(config: &rl::Config, cp: &Checkpoint) -> nn::Adam {
    let mut adam = make_adam(config);
    adam.first_moment.copy_from_slice(&cp.adam_first_moment);
    adam.second_moment.copy_from_slice(&cp.adam_second_moment);
    adam.t = cp.adam_t;
    adam
}

/// How long the learner waits for the other roles to leave after telling them to stop.
const STOP_WAIT: Duration = Duration::from_secs(5);

/// Learner steps between two params publications while the learner catches up.
const PUBLISH_EVERY: u64 = 8;

/// Copies the target for every round that ended episodes whose learner steps are all done.
fn copy_targets(learner: &mut DqnLearner, at: &mut VecDeque<u64>) {
    while at.front().is_some_and(|&s| learner.learner_steps() >= s) {
        learner.on_episode_end();
        at.pop_front();
    }
}

fn wait_for_replay_server(hub: &mut Hub) -> anyhow::Result<()> {
    let start = Instant::now();
    loop {
        for msg in hub.control.receive()? {
            if msg.role == ControlRole::ReplayServer && msg.kind == ControlKind::Ready {
                return Ok(());
            }
        }
        if hub.opts.stop.is_set() {
            bail!("stopped while waiting for the replay server");
        }
        if start.elapsed() > hub.opts.connect_timeout {
            bail!(
                "learner: no replay server of {} became ready within {:.0} s; start `replay-server --run-dir {}`",
                hub.ctx.describe(),
                hub.opts.connect_timeout.as_secs_f64(),
                hub.ctx.run_dir.path().display()
            );
        }
        if !hub.inbox.wait(POLL)? {
            hub.control.update_connections()?;
        }
    }
}

fn train_a3c(hub: &mut Hub) -> anyhow::Result<Trained> {
    let ctx = hub.ctx;
    let config = &ctx.config;
    let mut gradients_in = gradients::receiver(&hub.node, &ctx.run, ctx.expect, config.actors)?;
    let mut params = initial_params(config);
    let mut adam = make_adam(config);
    if let Some(cp) = hub.resumed.take() {
        params.copy_from_slice(&cp.params);
        adam = restored_adam(config, &cp);
    }
    // Acks count the gradients this learner applied (the actors' message numbers start at 0
    // with it).
    let base_steps = hub.base.learner_steps;
    let mut version = base_steps;
    let mut env_steps = hub.base.env_steps;
    hub.offer_checkpoint(&pg_state(&params, &adam, None, (version, env_steps, 0)));
    hub.publish(&params, version, 0, env_steps)?;
    loop {
        let mut records = Vec::new();
        let mut applied_seqs = Vec::new();
        let applied = gradients_in.drain(|h, grads| {
            let lag = version.saturating_sub(h.params_version) as f64;
            adam.step(&mut params, grads);
            version += 1;
            env_steps += u64::from(h.n_transitions);
            applied_seqs.push((h.actor_idx as usize, h.seq, env_steps));
            if version.is_multiple_of(PG_LOG_EVERY) {
                records.push(LearnerRecord {
                    learner_steps: version,
                    env_steps,
                    loss: h.policy_loss,
                    value_loss: h.value_loss,
                    entropy: h.entropy,
                    policy_lag: lag,
                    ..LearnerRecord::default()
                });
            }
        })?;
        if applied > 0 {
            // Every gradient taken is consumed: that is the actors' ack.
            hub.publish(&params, version, version - base_steps, env_steps)?;
            let rejected = gradients_in.rejected().total();
            hub.checkpoint_if_due(&pg_state(
                &params,
                &adam,
                None,
                (version, env_steps, rejected),
            ));
        }
        for mut r in records {
            r.episodes = hub.log.episodes();
            let rejected = hub.rejected() + gradients_in.rejected().total();
            hub.learner_record(&r, rejected);
        }
        // A gradient's episodes were sent before it: log them once it is applied, as rl::local.
        hub.receive_episodes()?;
        for (actor, seq, steps) in applied_seqs {
            hub.log_actor_upto(actor, seq, steps);
        }
        if hub.done()? {
            break;
        }
        if applied == 0 {
            hub.wait()?;
        }
    }
    let rejected = gradients_in.rejected().total();
    let checkpoint = hub.checkpoint_of(&pg_state(
        &params,
        &adam,
        None,
        (version, env_steps, rejected),
    ));
    Ok(Trained {
        params,
        env_steps,
        learner_steps: version,
        rejected,
        checkpoint,
    })
}

/// A2C and REINFORCE: the barrier.
fn train_synchronous(hub: &mut Hub) -> anyhow::Result<Trained> {
    let ctx = hub.ctx;
    let config = &ctx.config;
    let n_actors = config.actors;
    let mut rollouts_in = RolloutReceiver::new(
        &hub.node,
        &ctx.run,
        ctx.rollout_limits(max_synchronous_records(config)),
    )?;
    let mut params = initial_params(config);
    let mut adam = make_adam(config);
    let mut pw = PgWorkspace::new(config);
    let mut grads = vec![0.0f32; params.len()];
    let mut rng = seeds::rng(config.seed, Stream::Learner, 0);
    if let Some(cp) = hub.resumed.take() {
        params.copy_from_slice(&cp.params);
        adam = restored_adam(config, &cp);
        if let Some(saved) = cp.rng {
            rng = saved;
        }
    }
    let base_steps = hub.base.learner_steps;
    let mut version = base_steps;
    let mut env_steps = hub.base.env_steps;
    let mut round: Vec<Option<Rollout>> = vec![None; n_actors];
    let mut seqs = vec![0u64; n_actors];
    let mut stale = 0u64;
    let mut barrier = Barrier::new(n_actors);
    hub.offer_checkpoint(&pg_state(
        &params,
        &adam,
        Some(&rng),
        (version, env_steps, 0),
    ));
    hub.publish(&params, version, 0, env_steps)?;
    loop {
        // Rollouts first: an actor sends a rollout's episodes before the rollout, so once a
        // rollout is here its episodes are too.
        rollouts_in.drain(|h, records| {
            let actor = h.actor_idx as usize;
            // A message proves its actor alive: the barrier waits for it again.
            barrier.absent_since[actor] = None;
            if h.params_version != version || round[actor].is_some() {
                stale += 1;
                return;
            }
            seqs[actor] = h.seq;
            round[actor] = Some(Rollout {
                actor_idx: actor,
                params_version: h.params_version,
                n_envs: if h.layout == LAYOUT_EPISODES {
                    1
                } else {
                    h.n_envs as usize
                },
                transitions: records.iter().map(wire::from_record).collect(),
            });
        })?;
        hub.receive_episodes()?;
        if barrier.complete(&round) {
            let rollouts: Vec<Rollout> = round.iter_mut().filter_map(Option::take).collect();
            env_steps += rollouts
                .iter()
                .map(|r| r.transitions.len() as u64)
                .sum::<u64>();
            let stats = if config.algo == Algo::Reinforce {
                let episodes: Vec<Episode> = rollouts.iter().flat_map(split_episodes).collect();
                pg::reinforce_update(
                    config,
                    &mut pw,
                    &mut params,
                    &mut adam,
                    &episodes,
                    &mut rng,
                    &mut grads,
                )
            } else {
                let refs: Vec<&Rollout> = rollouts.iter().collect();
                let stats = pg::actor_critic_gradient(config, &mut pw, &params, &refs, &mut grads);
                adam.step(&mut params, &grads);
                stats
            };
            version += 1;
            hub.publish(&params, version, version - base_steps, env_steps)?;
            let rejected = rollouts_in.rejected().total();
            hub.checkpoint_if_due(&pg_state(
                &params,
                &adam,
                Some(&rng),
                (version, env_steps, rejected),
            ));
            if version.is_multiple_of(PG_LOG_EVERY) {
                let rejected = hub.rejected() + rollouts_in.rejected().total();
                hub.learner_record(
                    &LearnerRecord {
                        learner_steps: version,
                        env_steps,
                        episodes: hub.log.episodes(),
                        loss: stats.policy_loss,
                        value_loss: stats.value_loss,
                        entropy: stats.entropy,
                        ..LearnerRecord::default()
                    },
                    rejected,
                );
            }
            for r in &rollouts {
                hub.log_actor_upto(r.actor_idx, seqs[r.actor_idx], env_steps);
            }
            barrier.next_round();
            if stale > 0 {
                tracing::warn!(stale, "dropped rollouts of another params version");
                stale = 0;
            }
            if hub.done()? {
                break;
            }
            continue;
        }
        if hub.done()? {
            break;
        }
        if !hub.wait()? {
            barrier.look_for_dead(hub, &round)?;
        }
    }
    let rejected = rollouts_in.rejected().total();
    let checkpoint = hub.checkpoint_of(&pg_state(
        &params,
        &adam,
        Some(&rng),
        (version, env_steps, rejected),
    ));
    Ok(Trained {
        params,
        env_steps,
        learner_steps: version,
        rejected,
        checkpoint,
    })
}

/// How long the barrier waits for a dead actor (to be restarted) before it goes on without it.
const ABSENT_GRACE: Duration = Duration::from_secs(2);

/// The A2C / REINFORCE barrier: a round is complete when every actor's message is in, except
/// actors whose process has been gone for [`ABSENT_GRACE`] — the run goes on with the live ones
/// and takes a returning actor back at the next round.
struct Barrier {
    round_start: Instant,
    absent_since: Vec<Option<Instant>>,
}

impl Barrier {
    fn new(n_actors: usize) -> Self {
        Self {
            round_start: Instant::now(),
            absent_since: vec![None; n_actors],
        }
    }

    fn excluded(&self, actor: usize) -> bool {
        self.absent_since[actor].is_some_and(|t| t.elapsed() > ABSENT_GRACE)
    }

    fn complete(&self, round: &[Option<Rollout>]) -> bool {
        round.iter().any(Option::is_some)
            && round
                .iter()
                .enumerate()
                .all(|(a, r)| r.is_some() || self.excluded(a))
    }

    fn next_round(&mut self) {
        self.round_start = Instant::now();
    }

    /// After a quiet wait: which missing actors have no live process.
    fn look_for_dead(&mut self, hub: &Hub, round: &[Option<Rollout>]) -> anyhow::Result<()> {
        if self.round_start.elapsed() < POLL * 5 {
            return Ok(());
        }
        let alive = crate::role::live_roles(&hub.ctx.run)?;
        for (a, r) in round.iter().enumerate() {
            let live = alive.iter().any(|n| *n == format!("actor-{a}"));
            if live {
                self.absent_since[a] = None;
            } else if r.is_none() && self.absent_since[a].is_none() {
                tracing::warn!(
                    actor = a,
                    "actor is not alive; the barrier goes on without it after {:.0} s",
                    ABSENT_GRACE.as_secs_f64()
                );
                self.absent_since[a] = Some(Instant::now());
            }
        }
        Ok(())
    }
}

/// Cuts a rollout of whole episodes (REINFORCE) into its episodes.
fn split_episodes(rollout: &Rollout) -> Vec<Episode> {
    let mut out = Vec::new();
    let mut current = Vec::new();
    for t in &rollout.transitions {
        current.push(*t);
        if t.episode_end {
            out.push(std::mem::take(&mut current));
        }
    }
    out
}
