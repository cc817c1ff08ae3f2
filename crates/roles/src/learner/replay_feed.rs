//! The replay learner's feed of batches from the replay server (the DQN family, SAC, TD3).
//!
//! One call, [`ReplayFeed::next_answer`], hides everything between the learner and the server:
//!
//! - **pipelining**: up to `MAX_BATCHES_PER_ANSWER` batches per answer, and the next request goes
//!   out before the learner learns from the last answer, so the server samples while the learner
//!   computes. In lock-step one batch at a time, and only once the last is learned from, so
//!   prioritized replay sees every update and the order is `rl::local`'s;
//! - **liveness**: a live server answers within milliseconds. After a silence the feed looks
//!   whether a server is alive; a request sent to a dead server, or before its replacement
//!   connected, is lost and asked again; with no server alive for the connect timeout the run
//!   fails;
//! - **server bases**: a replacement server (another id in its answers) has a new table and
//!   counters from zero. Its limiter counts from where the learner is, and the rollouts lost
//!   with the old one count as consumed, so no actor waits for an ack that cannot come;
//! - **lost rollouts**: those the server never got (numbers an actor skipped, counted in its
//!   answers) count as consumed too;
//! - **counters**: the acks ([`ReplayAcks`]) and the target-copy schedule ([`TargetCopies`])
//!   follow the server's counters in each answer.

use std::time::{Duration, Instant};

use anyhow::{Context, bail};
use ipc::cleanup;
use ipc::names::Role;
use ipc::replay::{
    MAX_BATCHES_PER_ANSWER, PriorityRecord, ReplayClient, SampleResponseHeader, SampleStatus,
};
use rl::pacing::{self, ReplayAcks, TargetCopies};
use rl::replay::{RateLimiter, SampleKey, SampledBatch};
use rl::schedule::per_beta;

use super::shell::Shell;
use crate::replay_server::replay_limits;
use crate::role::RunContext;
use crate::wire::{self, WireAction};

/// Silence after a request before the learner looks whether the replay server is alive.
const REQUEST_SILENCE: Duration = Duration::from_millis(200);

/// How long the learner waits for an answer from a live server before it takes the request for
/// lost.
const REQUEST_PATIENCE: Duration = Duration::from_secs(1);

/// The replay server the learner samples from, and where the learner was when it first answered:
/// each server counts inserts, rollouts and the learner steps it allows from zero.
#[derive(Debug, Clone, Copy)]
struct ServerBase {
    /// The server's id (from its answers); `None` before the first.
    server_id: Option<u64>,
    /// Learner steps taken before this server.
    learner_steps: u64,
    /// Acks given before this server.
    acked: u64,
    /// Rollouts lost on their way before this server.
    skipped: u64,
    /// Env steps of the run before this server.
    env_steps: u64,
}

/// What the learner knows of the server's life after a silence.
#[derive(Debug)]
struct Liveness {
    /// When the pending request went out.
    waiting_since: Instant,
    /// Since when no server has been alive.
    server_gone_since: Option<Instant>,
    /// When the learner last looked whether the server is alive.
    last_look: Instant,
    /// The server process it found then.
    server_pid: Option<i32>,
}

/// What the learner found when it looked for the replay server's answer.
#[derive(Debug, Clone, Copy)]
pub(super) enum Poll {
    /// No answer yet: the learner waits for a wake-up, then looks after the server
    /// ([`ReplayFeed::look_after_silence`]).
    Nothing,
    /// A replay server that replaced a dead one answered: the learner asks it again.
    NewServer,
    /// An answer.
    Answer(Answer),
}

/// An answer of the replay server.
#[derive(Debug, Clone, Copy)]
pub(super) struct Answer {
    /// Batches it carries (in the caller's batch buffer); 0 when the rate limiter allows no more
    /// learner steps yet (the learner has caught up with the data).
    pub n_batches: usize,
    /// The newest params version the server's data was acted on.
    pub params_version: u64,
    /// The server took rollouts since its last answer: the actors are sending.
    pub actors_sent: bool,
}

impl Answer {
    /// The learner has learned from all the data there is.
    pub fn caught_up(&self) -> bool {
        self.n_batches == 0
    }
}

/// The learner's side of the replay channels.
pub(super) struct ReplayFeed<'a> {
    ctx: &'a RunContext,
    /// How long the run may have no live replay server.
    connect_timeout: Duration,
    client: ReplayClient,
    server_base: ServerBase,
    /// The counters of the last answer (the server's own, from zero).
    seen: SampleResponseHeader,
    acks: ReplayAcks,
    target_copies: TargetCopies,
    limiter: RateLimiter,
    /// Batches asked for at a time.
    max_batches: u32,
    lockstep: bool,
    /// What a dead server may have taken with it, in rollouts.
    lost_with_a_server: u64,
    batch_size: u32,
    /// PER's β schedule: its start, and the learner steps it takes to reach 1.
    per_beta_start: f64,
    per_beta_steps: u64,
    liveness: Liveness,
    /// Answers with batches, for the log.
    batch_answers: u64,
    /// Answers "limited" (the rate limiter allowed no learner step yet), for the log.
    limited_answers: u64,
    /// The priority records of the last batch, ready to send.
    priorities: Vec<PriorityRecord>,
}

impl<'a> ReplayFeed<'a> {
    /// Opens the replay channels and waits until the run's replay server is ready.
    pub fn open(shell: &mut Shell<'a, '_>) -> anyhow::Result<Self> {
        let ctx = shell.ctx();
        let config = &ctx.config;
        let replay = config.replay();
        let lockstep = shell.opts().lockstep;
        let base = shell.base();
        let mut client =
            ReplayClient::new(shell.node(), &ctx.run, replay_limits(ctx), config.actors)
                .context("opening the replay channels")?;
        shell.wait_for_replay_server()?;
        client.continue_from(base.learner_steps, base.generation);
        let limiter = replay.limiter;
        let records_per_rollout = (replay.rollout_len * config.envs_per_actor) as u64;
        Ok(Self {
            ctx,
            connect_timeout: shell.opts().connect_timeout,
            client,
            server_base: ServerBase {
                server_id: None,
                learner_steps: base.learner_steps,
                acked: 0,
                skipped: 0,
                env_steps: base.env_steps,
            },
            seen: SampleResponseHeader::default(),
            acks: ReplayAcks::new(limiter, records_per_rollout),
            target_copies: TargetCopies::new(),
            limiter,
            max_batches: if lockstep { 1 } else { MAX_BATCHES_PER_ANSWER },
            lockstep,
            lost_with_a_server: pacing::rollouts_lost_with_a_server(
                config.actors,
                pacing::replay_slack_rollouts(config, lockstep),
            ),
            batch_size: replay.batch_size as u32,
            per_beta_start: replay.per_beta.0,
            per_beta_steps: replay.per_beta.1,
            liveness: Liveness {
                waiting_since: Instant::now(),
                server_gone_since: None,
                last_look: Instant::now(),
                server_pid: cleanup::live_pid(&ctx.run, Role::ReplayServer)?,
            },
            batch_answers: 0,
            limited_answers: 0,
            priorities: Vec::new(),
        })
    }

    /// Asks for the batches of the learner steps after `learner_steps + ahead` (`ahead`: batches
    /// the learner will have learned from before this request's).
    fn request(&mut self, learner_steps: u64, ahead: u64) -> anyhow::Result<()> {
        let steps = learner_steps + ahead;
        let beta = per_beta(self.per_beta_start, self.per_beta_steps, steps);
        self.client.request(
            steps - self.server_base.learner_steps,
            self.batch_size,
            self.max_batches,
            beta,
        )?;
        self.liveness.waiting_since = Instant::now();
        Ok(())
    }

    /// The server's next answer for a learner that has taken `learner_steps` steps, its batches
    /// in `batches` (`MAX_BATCHES_PER_ANSWER` of them), if one came; a request goes out first
    /// when none is pending.
    pub fn next_answer<A: WireAction>(
        &mut self,
        learner_steps: u64,
        batches: &mut [SampledBatch<A>],
    ) -> anyhow::Result<Poll> {
        if !self.client.has_pending() {
            self.request(learner_steps, 0)?;
        }
        let mut answer: Option<(SampleResponseHeader, SampleStatus)> = None;
        self.client.poll(|h, samples, status| {
            if status == SampleStatus::Batch {
                let per = samples.len() / h.n_batches as usize;
                for (k, b) in batches.iter_mut().take(h.n_batches as usize).enumerate() {
                    wire::from_sampled(&samples, k * per..(k + 1) * per, b);
                }
            }
            answer = Some((*h, status));
        })?;
        let Some((h, status)) = answer else {
            return Ok(Poll::Nothing);
        };
        if self
            .server_base
            .server_id
            .is_some_and(|id| id != h.server_id)
        {
            self.new_server(h.server_id, learner_steps);
            return Ok(Poll::NewServer);
        }
        self.server_base.server_id = Some(h.server_id);
        let actors_sent = h.rollouts > 0
            && (h.server_id, h.rollouts) != (self.seen.server_id, self.seen.rollouts);
        let n_batches = if status == SampleStatus::Batch {
            self.batch_answers += 1;
            if !self.lockstep {
                self.request(learner_steps, u64::from(h.n_batches))?;
            }
            h.n_batches as usize
        } else {
            self.limited_answers += 1;
            0
        };
        self.seen = h;
        self.target_copies.on_counters(
            h.episode_end_rollouts,
            self.server_base.learner_steps + self.limiter.allowed_learner_steps(h.inserted),
        );
        Ok(Poll::Answer(Answer {
            n_batches,
            params_version: h.params_version,
            actors_sent,
        }))
    }

    /// After a silence: is the server alive, and is the pending request lost?
    pub fn look_after_silence(&mut self) -> anyhow::Result<()> {
        let live = &mut self.liveness;
        if live.waiting_since.elapsed() <= REQUEST_SILENCE
            || live.last_look.elapsed() <= REQUEST_SILENCE
        {
            return Ok(());
        }
        live.last_look = Instant::now();
        let pid = cleanup::live_pid(&self.ctx.run, Role::ReplayServer)?;
        let lost = match pid {
            None => {
                let since = *live.server_gone_since.get_or_insert_with(Instant::now);
                if since.elapsed() > self.connect_timeout {
                    bail!(
                        "learner: the replay server of {} is gone (none alive for {:.0} s)",
                        self.ctx.describe(),
                        self.connect_timeout.as_secs_f64()
                    );
                }
                true
            }
            // Another process than before: the pending request predates it.
            Some(p) if live.server_pid != Some(p) => true,
            Some(_) => live.waiting_since.elapsed() > REQUEST_PATIENCE,
        };
        if pid.is_some() {
            live.server_gone_since = None;
        }
        live.server_pid = pid;
        if lost {
            self.client.abandon();
        }
        Ok(())
    }

    /// A new replay server, with a new table and counters from zero, answered.
    fn new_server(&mut self, server_id: u64, learner_steps: u64) {
        self.server_base = ServerBase {
            server_id: Some(server_id),
            learner_steps,
            acked: self.server_base.acked
                + self.acks.consumed()
                + self.seen.rollouts_skipped
                + self.lost_with_a_server,
            skipped: self.messages_lost(),
            env_steps: self.env_steps(),
        };
        self.seen = SampleResponseHeader::default();
        self.acks.new_server();
        self.target_copies.new_server();
        tracing::warn!(
            learner_steps,
            "a new replay server: its table refills before learning goes on"
        );
        self.client.abandon();
    }

    /// Sends the priorities of the batch sampled at `keys` (from the learner's TD errors).
    pub fn send_priorities(&mut self, keys: &[SampleKey], td_errors: &[f32]) -> anyhow::Result<()> {
        wire::priorities(keys, td_errors, &mut self.priorities);
        self.client.send_priorities(&self.priorities)?;
        Ok(())
    }

    /// The run's actors take turns with the learner (`--lockstep`).
    pub fn lockstep(&self) -> bool {
        self.lockstep
    }

    /// Target copies due now that the learner has taken `learner_steps` steps.
    pub fn target_copies_due(&mut self, learner_steps: u64) -> usize {
        self.target_copies.due(learner_steps)
    }

    /// The actors' ack once the learner has taken `learner_steps` steps: every rollout consumed
    /// since the run started (or since this learner resumed it), the lost ones among them.
    pub fn acked(&mut self, learner_steps: u64) -> u64 {
        let steps_done = learner_steps - self.server_base.learner_steps;
        let consumed = self
            .acks
            .update(self.seen.inserted, self.seen.rollouts, steps_done);
        self.server_base.acked + consumed + self.seen.rollouts_skipped
    }

    /// Rollouts lost on their way to the servers (their numbers skipped), since this learner
    /// started.
    pub fn messages_lost(&self) -> u64 {
        self.server_base.skipped + self.seen.rollouts_skipped
    }

    /// Env steps of the run as the servers' inserts count them.
    pub fn env_steps(&self) -> u64 {
        self.server_base.env_steps + self.seen.inserted
    }

    /// Messages the replay channels rejected.
    pub fn rejected(&self) -> u64 {
        self.client.rejected().total()
    }

    /// Logs how the sampling went.
    pub fn log_summary(&self, learner_steps: u64) {
        tracing::info!(
            batch_answers = self.batch_answers,
            limited_answers = self.limited_answers,
            learner_steps,
            "replay sampling"
        );
    }
}
