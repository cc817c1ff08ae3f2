//! The learner's shell: its connection to the run (inbox, control, params out, episodes in) and
//! to the run's logs, checkpoints and evaluation. The driver ([`super::driver`]) goes through it
//! to publish params, log episodes and learner records, hand over checkpoints, wait for a
//! wake-up, and know when the run is over; a family only opens its own channel from it.

use std::time::{Duration, Instant};

use ipc::cleanup;
use ipc::control::{Control, ControlKind, ControlRole};
use ipc::episodes::{self, EpisodeReceiver};
use ipc::names::{self, InboxName, Role};
use ipc::params::{ParamsPublisher, ParamsStamp, actor_bit};
use ipc::rollouts::RolloutReceiver;
use ipc::wake::Inbox;
use rl::EpisodeStats;
use rl::record::{EpisodeRecord, LearnerRecord};

use anyhow::{Context, bail};
use runfiles::Summary;

use super::Trained;
use super::checkpointing::{Base, Checkpointing, LearnerState};
use super::ledger::{EpisodeLedger, MessageOf};
use crate::patience::Patience;
use crate::role::{POLL, RoleOptions, RunContext};
use crate::wire;
use rundir::checkpoint::Checkpoint;
use rundir::run_log::{Ending, Progress, RunLog};

/// How long the learner waits for the other roles to leave after telling them to stop.
const STOP_WAIT: Duration = Duration::from_secs(5);

/// The learner's connection to the run and its logs.
pub(super) struct Shell<'a, 'p> {
    ctx: &'a RunContext,
    opts: &'a RoleOptions,
    node: names::RoleNode,
    inbox: Inbox,
    control: Control,
    params_out: ParamsPublisher,
    episodes_in: EpisodeReceiver,
    log: RunLog<'p>,
    ledger: EpisodeLedger,
    /// Replay servers that replaced a dead one (in the whole run).
    replay_server_restarts: u64,
    /// Actors' messages lost on their way since this learner started (counted as consumed).
    lost_here: u64,
    stop_requested: bool,
    write_error: Option<anyhow::Error>,
    /// Where this learner took the run over.
    base: Base,
    /// The checkpoint this learner resumes from, until its family takes it.
    resumed: Option<Checkpoint>,
    checkpoints: Checkpointing,
    /// Episodes released by the ledger, to be logged (a buffer kept between calls).
    released: Vec<EpisodeStats>,
    /// The wait for the actors' messages (said in the log, given up after the connect timeout).
    actors: Patience,
}

impl<'a, 'p> Shell<'a, 'p> {
    /// Opens the learner's ports and the run's logs (resuming them when the run directory holds
    /// a checkpoint).
    pub fn new(
        ctx: &'a RunContext,
        opts: &'a RoleOptions,
        progress: &'p mut dyn Progress,
    ) -> anyhow::Result<Self> {
        let config = &ctx.config;
        let n_actors = config.actors;
        let (log, resumed, base) = super::checkpointing::open_logs(ctx, opts, progress)?;
        let node = names::node(&ctx.run, Role::Learner)?;
        let shell = Self {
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
            episodes_in: episodes::receiver(&node, &ctx.run, ctx.episode_limits())?,
            log,
            node,
            ctx,
            opts,
            ledger: EpisodeLedger::new(n_actors, resumed.as_ref().map_or(0, |c| c.actor_restarts)),
            replay_server_restarts: resumed.as_ref().map_or(0, |c| c.replay_server_restarts),
            lost_here: 0,
            stop_requested: false,
            write_error: None,
            base,
            resumed,
            checkpoints: Checkpointing::new(
                &ctx.run_dir.checkpoint_path(),
                opts.checkpoint_every,
                base.learner_steps,
            )?,
            released: Vec::new(),
            actors: Patience::new("learner", "a message from any actor", opts.connect_timeout),
        };
        crate::role::restrict_run_files(&ctx.run);
        Ok(shell)
    }

    /// The run.
    pub fn ctx(&self) -> &'a RunContext {
        self.ctx
    }

    /// The role's options.
    pub fn opts(&self) -> &'a RoleOptions {
        self.opts
    }

    /// The learner's node, on which a family opens its channel.
    pub fn node(&self) -> &names::RoleNode {
        &self.node
    }

    /// Where this learner took the run over.
    pub fn base(&self) -> Base {
        self.base
    }

    /// A receiver of the run's rollouts (the barrier's rounds, IMPALA's trajectories), checked
    /// against the run's limits.
    pub fn rollout_receiver(&self) -> anyhow::Result<RolloutReceiver> {
        let ctx = self.ctx;
        Ok(RolloutReceiver::new(
            &self.node,
            &ctx.run,
            ctx.rollout_limits(ctx.rollout_records()),
        )?)
    }

    /// The checkpoint this learner resumes from (once: the family that takes it restores it).
    pub fn take_resumed(&mut self) -> Option<Checkpoint> {
        self.resumed.take()
    }

    /// Episodes logged in the run.
    pub fn episodes_logged(&self) -> u64 {
        self.log.episodes()
    }

    /// A replay server that replaced a dead one answered.
    pub fn replay_server_restarted(&mut self) {
        self.replay_server_restarts += 1;
    }

    /// Waits until the run's replay server says it is ready (the DQN family's learner, before
    /// its first request).
    pub fn wait_for_replay_server(&mut self) -> anyhow::Result<()> {
        let start = Instant::now();
        loop {
            for msg in self.control.receive()? {
                if msg.role == ControlRole::ReplayServer && msg.kind == ControlKind::Ready {
                    return Ok(());
                }
            }
            if self.opts.stop.is_set() {
                bail!("stopped while waiting for the replay server");
            }
            if start.elapsed() > self.opts.connect_timeout {
                bail!(
                    "learner: no replay server of {} became ready within {:.0} s; start `replay-server --run-dir {}`",
                    self.ctx.describe(),
                    self.opts.connect_timeout.as_secs_f64(),
                    self.ctx.run_dir.path().display()
                );
            }
            if !self.inbox.wait(POLL)? {
                self.control.update_connections()?;
            }
        }
    }

    /// Env steps of the run as the actors' episodes report them.
    pub fn actor_env_total(&self) -> u64 {
        self.base.env_steps + self.ledger.actor_env_steps()
    }

    /// Actor processes that replaced a dead one (in the whole run).
    pub fn actor_restarts(&self) -> u64 {
        self.ledger.restarts()
    }

    /// Takes every episode message waiting into the ledger; logs at once the episodes of an
    /// actor process that was replaced.
    pub fn receive_episodes(&mut self) -> anyhow::Result<()> {
        let (ledger, released) = (&mut self.ledger, &mut self.released);
        let taken = self.episodes_in.drain(|h, entries, ()| {
            let actor = h.actor_idx as usize;
            let reports = entries
                .iter()
                .map(|e| (wire::from_entry(e, actor), e.actor_env_steps));
            let message = MessageOf {
                actor,
                incarnation: h.incarnation,
                seq: h.rollout_seq,
            };
            ledger.report(message, reports, released);
        })?;
        if taken > 0 {
            self.actors.heard();
        }
        let env_steps = self.actor_env_total();
        self.log_released(env_steps);
        Ok(())
    }

    /// Logs every episode in the ledger, per actor in order of arrival, actors in turn, at the
    /// run's env steps as the actors report them.
    pub fn log_all_pending(&mut self) {
        self.ledger.release_all(&mut self.released);
        self.log_released(self.actor_env_total());
    }

    /// Logs the episodes of `actor` that ended in its messages up to `seq`.
    pub fn log_actor_upto(&mut self, actor: usize, seq: u64, env_steps: u64) {
        self.ledger.release_upto(actor, seq, &mut self.released);
        self.log_released(env_steps);
    }

    /// Logs what the ledger released (until the budget is full), at `env_steps`.
    fn log_released(&mut self, env_steps: u64) {
        for stats in std::mem::take(&mut self.released) {
            self.log_episode(&stats, env_steps);
        }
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

    /// Writes a line of `learner.jsonl`.
    pub fn learner_record(&mut self, record: &LearnerRecord, rejected: u64) {
        self.log.policy_lag(record.policy_lag);
        if self.write_error.is_none()
            && let Err(e) = self.log.learner(
                record,
                rejected,
                self.ledger.restarts(),
                self.messages_lost(),
            )
        {
            self.write_error = Some(e);
        }
    }

    /// Publishes `params` at `version`, with the ack count since this learner started and the
    /// run's env steps; they are evaluated too when an evaluation is due.
    pub fn publish(
        &mut self,
        params: &[f32],
        version: u64,
        acked: u64,
        env_steps: u64,
    ) -> anyhow::Result<()> {
        if self.write_error.is_none()
            && let Err(e) = self.log.params(params, version, env_steps)
        {
            self.write_error = Some(e);
        }
        let actors_seen = self.ledger.seen().fold(0, |bits, k| bits | actor_bit(k));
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
    pub fn done(&mut self) -> anyhow::Result<bool> {
        for msg in self.control.receive()? {
            if msg.kind == ControlKind::Stop && msg.role != ControlRole::Learner {
                self.stop_requested = true;
            }
        }
        if self.opts.stop.is_set() {
            self.stop_requested = true;
        }
        if self.write_error.is_none()
            && let Err(e) = self.log.poll_evaluations()
        {
            self.write_error = Some(e);
        }
        Ok(self.log.full() || self.stop_requested || self.write_error.is_some())
    }

    /// Blocks until woken or the poll interval passes; on a timeout hands params history to
    /// late joiners and connects to new senders, and looks at how long no actor has sent
    /// anything: said in the log after a few seconds, an error after the connect timeout — which
    /// says how many messages did come and were rejected (`family_rejected`: the family's own
    /// channels' count), so a run whose actors send only what it refuses is not told that
    /// nothing came.
    pub fn wait(&mut self, family_rejected: u64) -> anyhow::Result<bool> {
        let woken = self.inbox.wait(POLL)?;
        if !woken {
            self.params_out.update_connections()?;
            self.control.update_connections()?;
            let ctx = self.ctx;
            let rejected = family_rejected
                + self.episodes_in.rejected().total()
                + self.control.rejected().total();
            self.actors
                .still_waiting(|| ctx.describe())
                .map_err(|e| match rejected {
                    0 => e,
                    1 => anyhow::anyhow!(
                        "{e:#}; 1 message came and was rejected (the learner's log says why)"
                    ),
                    n => anyhow::anyhow!(
                        "{e:#}; {n} messages came and were rejected (the learner's log says why)"
                    ),
                })?;
        }
        Ok(woken)
    }

    /// A message from an actor (a rollout, a gradient, or rollouts the replay server counted)
    /// came: the wait for the actors starts again.
    pub fn heard_from_actors(&mut self) {
        self.actors.heard();
    }

    /// Tells every role to stop and waits (a few seconds at most) until their nodes are gone,
    /// saying it again meanwhile: a role that misses one message still hears the next, and the
    /// learner's ports outlive every reader.
    pub fn stop_others(&mut self, version: u64) -> anyhow::Result<()> {
        let start = Instant::now();
        loop {
            self.control.send(ControlKind::Stop, version)?;
            let others: Vec<String> = cleanup::nodes(&self.ctx.run)?
                .into_iter()
                .filter(|n| n.alive && n.role() != Some(Role::Learner))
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

    /// The family's receiver has counted `lost` of the actors' messages lost on their way since
    /// this learner started.
    pub fn lost_on_the_way(&mut self, lost: u64) {
        // The first, then every hundredth (a link torn down loses them in bursts).
        if lost > self.lost_here && (self.lost_here == 0 || lost / 100 > self.lost_here / 100) {
            tracing::warn!(
                lost,
                "an actor's message never came (lost on its way): counted as consumed"
            );
        }
        self.lost_here = lost;
    }

    /// Actors' messages lost on their way in the run.
    pub fn messages_lost(&self) -> u64 {
        self.base.messages_lost + self.lost_here
    }

    /// Messages rejected in the run (before this learner, and by its episode and control ports).
    pub fn rejected(&self) -> u64 {
        self.base.rejected + self.episodes_in.rejected().total() + self.control.rejected().total()
    }

    /// The run's checkpoint of `state` now.
    pub fn checkpoint_of(&self, state: &LearnerState) -> Checkpoint {
        let ctx = self.ctx;
        Checkpoint {
            algo: ctx.config.algo,
            config_hash: ctx.config.budget_free_hash(),
            layout_hash: ctx.expect.layout_hash,
            learner_steps: state.learner_steps,
            env_steps: state.env_steps,
            episodes: self.log.episodes(),
            wall_s: self.log.wall_s(),
            resumes: self.base.generation,
            rejected_messages: self.rejected() + state.rejected,
            actor_restarts: self.actor_restarts(),
            replay_server_restarts: self.replay_server_restarts,
            messages_lost: self.messages_lost(),
            policy_lag: self.log.policy_lag_totals(),
            epsilon: state.epsilon,
            params: state.params.to_vec(),
            target: state.target.map(<[f32]>::to_vec),
            adam_first_moment: state.adam.first_moment.clone(),
            adam_second_moment: state.adam.second_moment.clone(),
            adam_t: state.adam.t,
            rng: state.rng.cloned(),
            off_policy: state.off_policy.map(|l| l.state()),
            ends_early: self.opts.ends_early,
        }
    }

    /// Hands a checkpoint of `state()` to the writer when `--checkpoint-every` learner steps
    /// have passed since the last one (at `learner_steps` now: the end of the turn that reached
    /// it; the checkpoint's copies of the params and the optimiser are only made then).
    pub fn checkpoint_if_due<'s>(
        &mut self,
        learner_steps: u64,
        state: impl FnOnce() -> LearnerState<'s>,
    ) {
        if self.checkpoints.due(learner_steps) {
            self.offer_checkpoint(&state());
        }
    }

    /// Hands a checkpoint of `state` to the writer (which writes it while the learner goes on).
    pub fn offer_checkpoint(&mut self, state: &LearnerState) {
        let cp = self.checkpoint_of(state);
        self.checkpoints.offer(cp);
    }

    /// The end of the run, after every role was told to stop: the final checkpoint, then the
    /// summary (with the final evaluation).
    pub fn finish(mut self, trained: Trained) -> anyhow::Result<Summary> {
        if let Some(written) = self
            .checkpoints
            .finish(trained.checkpoint)
            .context("writing the learner's checkpoint")?
        {
            tracing::info!(checkpoints = written, "final checkpoint written");
        }
        if let Some(e) = self.write_error.take() {
            return Err(e.context("writing the run's logs"));
        }
        let rejected = self.rejected() + trained.rejected;
        tracing::info!(
            episodes = self.log.episodes(),
            learner_steps = trained.learner_steps,
            rejected,
            "learner finished training; evaluating"
        );
        let ending = Ending {
            params: trained.params,
            env_steps: trained.env_steps,
            learner_steps: trained.learner_steps,
            stopped_early: !self.log.full(),
            backend: "distributed",
            rejected_messages: rejected,
            actor_restarts: self.actor_restarts(),
            replay_server_restarts: self.replay_server_restarts,
            messages_lost: self.messages_lost(),
            resumes: self.base.generation,
            reproducible: self
                .ctx
                .config
                .algo
                .reproducible_from_seed(self.opts.lockstep),
        };
        self.log.finish(&self.ctx.config, &self.ctx.run_dir, ending)
    }
}
