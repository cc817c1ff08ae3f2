//! The learner's one loop, and the trait each family implements to run inside it.
//!
//! The shell ([`Shell`]) owns everything that is the same for every family: the episodes channel
//! and the ledger, params out with their ack, the learner's log lines, checkpoints, evaluation,
//! the stop, and the wait on the inbox. A family ([`FamilyLearner`]) owns its own channel (replay
//! answers, a barrier's rollouts, gradients, trajectories), decides when a batch is ready, runs
//! the update, and says what it acknowledges; it never sees the shell's ports or logs. One turn:
//!
//! 1. the family takes what its channel holds and learns from every batch that is ready
//!    ([`FamilyLearner::turn`], reporting in a [`Turn`]);
//! 2. the shell publishes params when the family says so (with its ack), writes the family's
//!    learner records, and hands a checkpoint to the writer when one is due;
//! 3. the episodes the actors reported are logged: those of the messages just learned from
//!    ([`EpisodeRelease::WithTheirMessage`]), or — the DQN family, whose data reaches it through
//!    the replay server — all that came, before each turn ([`EpisodeRelease::AsTheyArrive`]);
//!    then the run may be over (budget logged, a stop, a failed write);
//! 4. when the family had nothing to do, the shell waits for a wake-up.
//!
//! The order is what makes the distributed learner log exactly what `rl::local` logs where the
//! algorithm is synchronous: a message's episodes are logged after its update and before the next
//! one's records (the DQN family, whose data reaches it through the replay server, logs them as
//! they arrive, before the records of the batches that follow).

use rl::record::LearnerRecord;

use super::Trained;
use super::checkpointing::LearnerState;
use super::shell::Shell;

/// When the shell logs the episodes the actors reported.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum EpisodeRelease {
    /// As they arrive (the DQN family: its data comes through the replay server, in no rounds).
    AsTheyArrive,
    /// Once the message they ended in was learned from ([`Turn::taken`]).
    WithTheirMessage,
}

/// An actor's message a family learned from (or took into a batch): its episodes may be logged.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) struct Taken {
    pub actor: usize,
    /// The message's number.
    pub seq: u64,
    /// The run's env steps once it was taken (what its episodes are logged at).
    pub env_steps: u64,
}

/// What a family did in one turn, for the shell to act on. Cleared before every turn.
#[derive(Debug, Default)]
pub(super) struct Turn {
    /// A message from an actor came (the wait for the actors starts again).
    pub heard: bool,
    /// The actors' messages the family's receiver has counted lost on their way since this
    /// learner started, when it looked.
    pub lost: Option<u64>,
    /// Publish the params now, with this ack (the actors' messages consumed since this learner
    /// started).
    pub publish: Option<u64>,
    /// Learner records due (the shell fills in the episodes logged and writes them).
    pub records: Vec<LearnerRecord>,
    /// Messages learned from, in order ([`EpisodeRelease::WithTheirMessage`]).
    pub taken: Vec<Taken>,
    /// A replay server that replaced a dead one answered.
    pub replay_server_restarted: bool,
    /// Nothing to do until a wake-up: the shell waits.
    pub wait: bool,
}

impl Turn {
    fn clear(&mut self) {
        self.heard = false;
        self.lost = None;
        self.publish = None;
        self.records.clear();
        self.taken.clear();
        self.replay_server_restarted = false;
        self.wait = false;
    }
}

/// A family's learner (ARCHITECTURE §3), as the shell drives it.
pub(super) trait FamilyLearner {
    /// When the shell logs the actors' episodes.
    const RELEASE: EpisodeRelease;

    /// Takes what the family's channel holds and learns from every batch that is ready. Never
    /// blocks for long: the shell does the waiting when [`Turn::wait`] says so.
    fn turn(&mut self, turn: &mut Turn) -> anyhow::Result<()>;

    /// After the shell's wait (`woken`: a wake-up came before the poll interval passed).
    fn after_wait(&mut self, woken: bool) -> anyhow::Result<()> {
        let _ = woken;
        Ok(())
    }

    /// Messages the family's own channel rejected.
    fn rejected(&self) -> u64;

    /// Where it is: its params, their version (the run's learner steps), the run's env steps as
    /// it counts them, and all a checkpoint holds.
    fn state(&self) -> LearnerState<'_>;

    /// The run is over; `actors_env_steps`: the run's env steps as the actors' episodes report
    /// them.
    fn finish(&mut self, actors_env_steps: u64) {
        let _ = actors_env_steps;
    }
}

/// Runs `family` until the run is over; returns what it ends with.
pub(super) fn drive<F: FamilyLearner>(
    shell: &mut Shell,
    family: &mut F,
) -> anyhow::Result<Trained> {
    let start = family.state();
    shell.offer_checkpoint(&start);
    shell.publish(start.params, start.learner_steps, 0, start.env_steps)?;
    let mut turn = Turn::default();
    loop {
        if F::RELEASE == EpisodeRelease::AsTheyArrive {
            // The data comes through the replay server: what was reported is logged before the
            // batches that follow are learned from.
            shell.receive_episodes()?;
            shell.log_all_pending();
            if shell.done()? {
                break;
            }
        }
        turn.clear();
        family.turn(&mut turn)?;
        if turn.heard {
            shell.heard_from_actors();
        }
        if turn.replay_server_restarted {
            shell.replay_server_restarted();
        }
        if let Some(lost) = turn.lost {
            shell.lost_on_the_way(lost);
        }
        if let Some(acked) = turn.publish {
            let now = family.state();
            shell.publish(now.params, now.learner_steps, acked, now.env_steps)?;
        }
        for record in &mut turn.records {
            record.episodes = shell.episodes_logged();
            shell.learner_record(record, shell.rejected() + family.rejected());
        }
        // After the records: a checkpoint's policy-lag totals hold what its learner steps logged.
        shell.checkpoint_if_due(family.state().learner_steps, || family.state());
        if F::RELEASE == EpisodeRelease::WithTheirMessage {
            // A message's episodes were sent before it: once it is learned from they are here.
            shell.receive_episodes()?;
            for t in &turn.taken {
                shell.log_actor_upto(t.actor, t.seq, t.env_steps);
            }
            if shell.done()? {
                break;
            }
        }
        if turn.wait {
            let woken = shell.wait(family.rejected())?;
            family.after_wait(woken)?;
        }
    }
    family.finish(shell.actor_env_total());
    Ok(Trained::at(shell, &family.state()))
}
