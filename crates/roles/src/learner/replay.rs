//! The replay family's learner: batches from the replay server, one step each, params out when an
//! actor can use them. What differs between its algorithms is a [`ReplayLearning`]: the DQN
//! family's TD step ([`Dqn`]: priorities back, the target copied on schedule, ε in its records)
//! or SAC's and TD3's actor-critic step ([`OffPolicyLearner`]: its targets follow by Polyak
//! averaging inside the step).
//!
//! The episodes the actors report are logged as they arrive (the data reaches the learner through
//! the replay server, not in rounds). The DQN family's target copy at episode ends happens once
//! the learner steps allowed by the data up to that episode are done, as in `rl::local`.

use ipc::replay::MAX_BATCHES_PER_ANSWER;
use rl::dqn::DqnLearner;
use rl::off_policy::OffPolicyLearner;
use rl::off_policy_state::AdamMoments;
use rl::pacing::Publication;
use rl::record::{LearnerRecord, VALUE_LOG_EVERY};
use rl::replay::SampledBatch;
use rl::schedule::epsilon;

use super::checkpointing::{LearnerState, restored_adam};
use super::driver::{EpisodeRelease, FamilyLearner, Turn};
use super::replay_feed::{Poll, ReplayFeed};
use super::shell::Shell;
use crate::wire::WireAction;

/// What a replay learner does with a batch, and what it holds.
pub(super) trait ReplayLearning: Sized {
    /// The actions of its batches.
    type Action: WireAction;

    /// A fresh learner of the shell's run, or the one its checkpoint holds.
    fn open(shell: &mut Shell) -> anyhow::Result<Self>;

    /// Learner steps taken (the params version).
    fn learner_steps(&self) -> u64;

    /// One step on `batch`, its figures into `record`; the DQN family sends its priorities back
    /// and copies its target when one is due.
    fn learn(
        &mut self,
        batch: &SampledBatch<Self::Action>,
        feed: &mut ReplayFeed,
        record: &mut LearnerRecord,
    ) -> anyhow::Result<()>;

    /// The learner has learned from all the data there is (the DQN family's due target copies).
    fn caught_up(&mut self, feed: &mut ReplayFeed) {
        let _ = feed;
    }

    /// ε when the run has taken `env_steps` (the DQN family's records and checkpoints).
    fn epsilon(&self, env_steps: u64) -> Option<f64> {
        let _ = env_steps;
        None
    }

    /// Its part of a checkpoint (the run's counters and ε are the caller's).
    fn state(&self, env_steps: u64, rejected: u64) -> LearnerState<'_>;
}

/// The DQN family's learner.
pub(super) struct Dqn {
    learner: DqnLearner,
    prioritized: bool,
    epsilon: rl::config::EpsilonConfig,
}

impl ReplayLearning for Dqn {
    type Action = u8;

    fn open(shell: &mut Shell) -> anyhow::Result<Self> {
        let config = &shell.ctx().config;
        let mut learner = DqnLearner::new(config, rl::init::initial_params(config));
        let (prioritized, epsilon) = (config.dqn.prioritized, config.dqn.epsilon);
        if let Some(cp) = shell.take_resumed() {
            let config = &shell.ctx().config;
            let target = cp.target.as_deref().unwrap_or(&cp.params);
            learner.restore(
                &cp.params,
                target,
                &restored_adam(config, &cp),
                cp.learner_steps,
            );
        }
        Ok(Self {
            learner,
            prioritized,
            epsilon,
        })
    }

    fn learner_steps(&self) -> u64 {
        self.learner.learner_steps()
    }

    fn learn(
        &mut self,
        batch: &SampledBatch,
        feed: &mut ReplayFeed,
        record: &mut LearnerRecord,
    ) -> anyhow::Result<()> {
        let stats = self.learner.step(batch);
        if self.prioritized {
            feed.send_priorities(&batch.keys, self.learner.td_errors())?;
        }
        for _ in 0..feed.target_copies_due(self.learner.learner_steps()) {
            self.learner.on_episode_end();
        }
        record.loss = stats.loss;
        record.mean_q = Some(stats.mean_q);
        record.grad_norm = Some(stats.grad_norm);
        Ok(())
    }

    fn caught_up(&mut self, feed: &mut ReplayFeed) {
        for _ in 0..feed.target_copies_due(self.learner.learner_steps()) {
            self.learner.on_episode_end();
        }
    }

    fn epsilon(&self, env_steps: u64) -> Option<f64> {
        Some(epsilon(
            &self.epsilon,
            match self.epsilon.clock {
                rl::config::ScheduleClock::EnvSteps => env_steps,
                rl::config::ScheduleClock::LearnerSteps => self.learner.learner_steps(),
            },
        ))
    }

    fn state(&self, env_steps: u64, rejected: u64) -> LearnerState<'_> {
        LearnerState {
            learner_steps: self.learner.learner_steps(),
            env_steps,
            params: self.learner.params(),
            target: Some(self.learner.target()),
            adam: self.learner.adam(),
            rng: None,
            epsilon: self.epsilon(env_steps),
            off_policy: None,
            rejected,
        }
    }
}

impl ReplayLearning for OffPolicyLearner {
    type Action = envs::Continuous;

    fn open(shell: &mut Shell) -> anyhow::Result<Self> {
        let config = &shell.ctx().config;
        let mut learner = OffPolicyLearner::new(config, rl::init::initial_params(config));
        if let Some(cp) = shell.take_resumed() {
            // The checkpoint was checked against the run's config when it was read: it has
            // every part, of the right sizes.
            let (Some(rng), Some(state)) = (cp.rng, cp.off_policy.as_ref()) else {
                anyhow::bail!(
                    "the checkpoint of this {} run lacks its critics",
                    config.algo.name()
                );
            };
            let adam = AdamMoments {
                first_moment: cp.adam_first_moment.clone(),
                second_moment: cp.adam_second_moment.clone(),
                t: cp.adam_t,
            };
            learner.restore(&cp.params, &adam, rng, cp.learner_steps, state);
        }
        Ok(learner)
    }

    fn learner_steps(&self) -> u64 {
        OffPolicyLearner::learner_steps(self)
    }

    fn learn(
        &mut self,
        batch: &SampledBatch<envs::Continuous>,
        _: &mut ReplayFeed,
        record: &mut LearnerRecord,
    ) -> anyhow::Result<()> {
        self.step(batch, record);
        Ok(())
    }

    fn state(&self, env_steps: u64, rejected: u64) -> LearnerState<'_> {
        LearnerState {
            learner_steps: OffPolicyLearner::learner_steps(self),
            env_steps,
            params: self.params(),
            target: None,
            adam: self.actor_adam(),
            rng: Some(self.rng()),
            epsilon: None,
            off_policy: Some(self),
            rejected,
        }
    }
}

/// A replay learner and its feed of batches.
pub(super) struct ReplayLearner<'a, L: ReplayLearning> {
    feed: ReplayFeed<'a>,
    learner: L,
    batches: Vec<SampledBatch<L::Action>>,
    publication: Publication,
    /// The last learner record (its losses carry over to the next).
    last: LearnerRecord,
    /// The last look found no answer: after the wait, the feed looks after the server.
    silent: bool,
    /// The run's env steps as the actors' episodes report them, once the run is over.
    reported_env_steps: u64,
}

impl<'a, L: ReplayLearning> ReplayLearner<'a, L> {
    /// Opens the replay channels (waiting for the replay server) and the learner, resumed from
    /// the shell's checkpoint if it has one.
    pub fn open(shell: &mut Shell<'a, '_>) -> anyhow::Result<Self> {
        let feed = ReplayFeed::open(shell)?;
        let learner = L::open(shell)?;
        Ok(Self {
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

impl<L: ReplayLearning> FamilyLearner for ReplayLearner<'_, L> {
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
            self.learner.learn(batch, &mut self.feed, &mut self.last)?;
            let steps = self.learner.learner_steps();
            self.last.policy_lag = steps.saturating_sub(answer.params_version + 1) as f64;
            if steps.is_multiple_of(VALUE_LOG_EVERY) {
                self.last.learner_steps = steps;
                self.last.env_steps = env_steps;
                self.last.epsilon = self.learner.epsilon(env_steps);
                turn.records.push(self.last);
            }
        }
        if answer.caught_up() {
            self.learner.caught_up(&mut self.feed);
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
        self.learner.state(env_steps, self.feed.rejected())
    }

    /// The run's env steps are the larger of the servers' inserts and the actors' own counts
    /// (rollouts still on their way when the run stopped are in the latter).
    fn finish(&mut self, actors_env_steps: u64) {
        self.feed.log_summary(self.learner.learner_steps());
        self.reported_env_steps = actors_env_steps;
    }
}
