//! The DQN family's learner: batches from the replay server, one TD step each, priorities back,
//! the target copied on schedule, params out when an actor can use them.
//!
//! The episodes the actors report are logged as they arrive (the data reaches the learner through
//! the replay server, not in rounds). The target copy at episode ends happens once the learner
//! steps allowed by the data up to that episode are done, as in `rl::local`.

use ipc::replay::MAX_BATCHES_PER_ANSWER;
use rl::dqn::DqnLearner;
use rl::pacing::Publication;
use rl::record::{LearnerRecord, VALUE_LOG_EVERY};
use rl::replay::SampledBatch;
use rl::schedule::epsilon;

use super::checkpointing::{LearnerState, restored_adam};
use super::driver::{EpisodeRelease, FamilyLearner, Turn};
use super::replay_feed::{Poll, ReplayFeed};
use super::shell::Shell;

/// The DQN family's learner and its feed of batches.
pub(super) struct ValueLearner<'a> {
    config: &'a rl::Config,
    feed: ReplayFeed<'a>,
    learner: DqnLearner,
    batches: Vec<SampledBatch>,
    publication: Publication,
    /// The last learner record (its losses carry over to the next).
    last: LearnerRecord,
    /// The last look found no answer: after the wait, the feed looks after the server.
    silent: bool,
    /// The run's env steps as the actors' episodes report them, once the run is over.
    reported_env_steps: u64,
}

impl<'a> ValueLearner<'a> {
    /// Opens the replay channels (waiting for the replay server) and the learner, resumed from
    /// the shell's checkpoint if it has one.
    pub fn open(shell: &mut Shell<'a, '_>) -> anyhow::Result<Self> {
        let config = &shell.ctx().config;
        let feed = ReplayFeed::open(shell)?;
        let mut learner = DqnLearner::new(config, rl::init::initial_params(config));
        if let Some(cp) = shell.take_resumed() {
            let target = cp.target.as_deref().unwrap_or(&cp.params);
            learner.restore(
                &cp.params,
                target,
                &restored_adam(config, &cp),
                cp.learner_steps,
            );
        }
        Ok(Self {
            config,
            feed,
            learner,
            batches: vec![SampledBatch::default(); MAX_BATCHES_PER_ANSWER as usize],
            publication: Publication::new(),
            last: LearnerRecord::default(),
            silent: false,
            reported_env_steps: 0,
        })
    }
}

/// ε when the run has taken `env_steps` (or at the learner's steps, by the schedule's clock).
fn epsilon_at(config: &rl::Config, learner: &DqnLearner, env_steps: u64) -> f64 {
    let d = &config.dqn;
    epsilon(
        &d.epsilon,
        match d.epsilon.clock {
            rl::config::ScheduleClock::EnvSteps => env_steps,
            rl::config::ScheduleClock::LearnerSteps => learner.learner_steps(),
        },
    )
}

impl FamilyLearner for ValueLearner<'_> {
    const RELEASE: EpisodeRelease = EpisodeRelease::AsTheyArrive;

    fn turn(&mut self, turn: &mut Turn) -> anyhow::Result<()> {
        self.silent = false;
        let answer = match self
            .feed
            .next_answer(self.learner.learner_steps(), &mut self.batches)?
        {
            Poll::Nothing => {
                self.silent = true;
                turn.wait = true;
                return Ok(());
            }
            Poll::NewServer => {
                turn.replay_server_restarted = true;
                return Ok(());
            }
            Poll::Answer(answer) => answer,
        };
        turn.heard = answer.actors_sent;
        turn.lost = Some(self.feed.messages_lost());
        let env_steps = self.feed.env_steps();
        for batch in &self.batches[..answer.n_batches] {
            let stats = self.learner.step(batch);
            if self.config.dqn.prioritized {
                self.feed
                    .send_priorities(&batch.keys, self.learner.td_errors())?;
            }
            for _ in 0..self.feed.target_copies_due(self.learner.learner_steps()) {
                self.learner.on_episode_end();
            }
            let last = &mut self.last;
            last.loss = stats.loss;
            last.mean_q = Some(stats.mean_q);
            last.grad_norm = Some(stats.grad_norm);
            last.policy_lag = self
                .learner
                .learner_steps()
                .saturating_sub(answer.params_version + 1) as f64;
            if self.learner.learner_steps().is_multiple_of(VALUE_LOG_EVERY) {
                last.learner_steps = self.learner.learner_steps();
                last.env_steps = env_steps;
                last.epsilon = Some(epsilon_at(self.config, &self.learner, env_steps));
                turn.records.push(*last);
            }
        }
        if answer.caught_up() {
            for _ in 0..self.feed.target_copies_due(self.learner.learner_steps()) {
                self.learner.on_episode_end();
            }
        }
        let version = self.learner.learner_steps();
        let acked = self.feed.acked(version);
        if self
            .publication
            .due(version, acked, answer.caught_up(), self.feed.lockstep())
        {
            turn.publish = Some(acked);
            self.publication.published(version, acked);
        }
        turn.wait = answer.caught_up();
        Ok(())
    }

    fn after_wait(&mut self, _woken: bool) -> anyhow::Result<()> {
        if self.silent {
            self.feed.look_after_silence()?;
        }
        Ok(())
    }

    fn rejected(&self) -> u64 {
        self.feed.rejected()
    }

    fn state(&self) -> LearnerState<'_> {
        let env_steps = self.feed.env_steps().max(self.reported_env_steps);
        LearnerState {
            learner_steps: self.learner.learner_steps(),
            env_steps,
            params: self.learner.params(),
            target: Some(self.learner.target()),
            adam: self.learner.adam(),
            rng: None,
            epsilon: Some(epsilon_at(self.config, &self.learner, env_steps)),
            rejected: self.feed.rejected(),
        }
    }

    /// The run's env steps are the larger of the servers' inserts and the actors' own counts
    /// (rollouts still on their way when the run stopped are in the latter).
    fn finish(&mut self, actors_env_steps: u64) {
        self.feed.log_summary(self.learner.learner_steps());
        self.reported_env_steps = actors_env_steps;
    }
}
