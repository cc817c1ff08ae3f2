//! The supervisor: one state machine for a generation of the run's roles, whether they run as
//! processes or as threads.
//!
//! It waits on one [`Event`] at a time — a role exited, or the tick — and handles it in one
//! `match`, as rust-analyzer's main loop does. On the tick it follows the episode log for the
//! progress display, asks the learner to stop when the user interrupted or a role failed, and
//! ends roles that outlive the learner by [`GRACE`]. When a role exits, what happens depends on
//! the role ([`on_death`]) and on the restart intensity of its kind: a dead actor or replay server
//! is started again, a killed learner ends the generation so the run resumes from its checkpoint,
//! anything else fails the run naming the role.

use std::collections::BTreeSet;
use std::time::{Duration, Instant};

use roles::role::{Role, RunContext, StopFlag};
use roles::run_log::Progress;
use tokio::sync::mpsc::UnboundedReceiver;

use crate::follower::Follower;
use crate::intensity::{Intensity, Limit};

/// How long the other roles get to finish after the learner has.
pub(crate) const GRACE: Duration = Duration::from_secs(10);
/// How often the supervisor looks at the progress and the clock.
const TICK: Duration = Duration::from_millis(100);

/// Restarts of dead actors (any index) a run allows within a window. An A3C run in `bench
/// faults` loses an actor every 0.5 s and solves; a crash loop restarts faster than this.
pub const ACTOR_RESTARTS: Limit = Limit {
    burst: 30,
    window: Duration::from_secs(10),
};

/// Restarts of a dead replay server a run allows within a window.
pub const REPLAY_SERVER_RESTARTS: Limit = Limit {
    burst: 5,
    window: Duration::from_secs(60),
};

/// Times a run may be resumed from its checkpoint after its learner was killed, within a window.
pub const RESUMES: Limit = Limit {
    burst: 3,
    window: Duration::from_secs(300),
};

/// How a role ended.
#[derive(Debug, Clone, PartialEq, Eq)]
pub(crate) enum Outcome {
    /// It finished its work (for the learner: the run).
    Success,
    /// It ended with an error (an exit status, or the error of a thread).
    Failed(String),
    /// A signal killed it (SIGKILL, the OOM killer, a crash): it could not say why.
    Killed(String),
}

/// A role that ended, as its worker reports it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub(crate) struct Exit {
    pub role: Role,
    pub outcome: Outcome,
}

/// What the supervisor waits for.
#[derive(Debug)]
enum Event {
    /// A role ended.
    Exited(Exit),
    /// Time to look around.
    Tick,
}

/// What becomes of a role that died while the run went on.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum OnDeath {
    /// Start it again, within the intensity of its kind.
    Restart,
    /// End the generation and resume the run from its checkpoint (the learner).
    Resume,
}

/// The supervision policy of each role.
pub(crate) fn on_death(role: Role) -> OnDeath {
    match role {
        Role::Learner => OnDeath::Resume,
        Role::ReplayServer | Role::Actor(_) => OnDeath::Restart,
    }
}

/// What runs the roles: child processes or threads.
pub(crate) trait Workers {
    /// Starts `role`; `restart` counts the processes of the same role before it in this
    /// generation. Its [`Exit`] arrives on the supervisor's channel.
    fn start(&mut self, role: Role, restart: u64) -> anyhow::Result<()>;
    /// Asks the learner to end the run (it then stops every role).
    fn ask_learner_to_stop(&mut self);
    /// Ends every role still running; false when they cannot be ended (threads).
    fn end_all(&mut self) -> bool;
    /// Dead roles can be started again (processes; a failed thread shares the launcher's
    /// process, so it is not restarted).
    fn restartable(&self) -> bool;
    /// How a failure of `role` is told to the user (with its log, where there is one).
    fn describe_failure(&self, role: Role, what: &str) -> String;
}

/// The restart intensities of a run, over all its generations.
#[derive(Debug)]
pub(crate) struct Budgets {
    pub actors: Intensity,
    pub replay_servers: Intensity,
    pub resumes: Intensity,
}

impl Budgets {
    pub fn new() -> Self {
        Self {
            actors: Intensity::new(ACTOR_RESTARTS),
            replay_servers: Intensity::new(REPLAY_SERVER_RESTARTS),
            resumes: Intensity::new(RESUMES),
        }
    }

    /// The intensity a death of `role` draws on: an actor's or the replay server's is a restart
    /// of its kind; the learner's is a resume of the whole run.
    fn of(&mut self, role: Role) -> &mut Intensity {
        match role {
            Role::Actor(_) => &mut self.actors,
            Role::ReplayServer => &mut self.replay_servers,
            Role::Learner => &mut self.resumes,
        }
    }
}

/// What the supervisor keeps from one generation of the run to the next.
pub(crate) struct RunState {
    /// Where the workers report exits.
    pub exits: UnboundedReceiver<Exit>,
    /// The progress display's reader of `episodes.jsonl`.
    pub follower: Follower,
    /// Restarts so far.
    pub budgets: Budgets,
}

/// How a generation of the run (its roles from one start or resume) ended.
#[derive(Debug)]
pub(crate) enum Generation {
    /// The learner finished (the budget or a stop).
    Ended,
    /// The learner was killed; the run can resume from its checkpoint.
    LearnerKilled(String),
}

/// The roles of a run, in the order they start.
pub(crate) fn roles_of(ctx: &RunContext) -> Vec<Role> {
    let mut roles = Vec::new();
    if ctx.config.algo.is_value_based() {
        roles.push(Role::ReplayServer);
    }
    roles.push(Role::Learner);
    roles.extend((0..ctx.config.actors).map(Role::Actor));
    roles
}

/// Runs one generation: starts every role, handles events until every role has ended (or the
/// learner was killed), and says how it ended. `stop` is the user's request to end the run
/// (Ctrl-C, SIGTERM).
pub(crate) async fn supervise(
    ctx: &RunContext,
    stop: &StopFlag,
    workers: &mut impl Workers,
    progress: &mut dyn Progress,
    state: &mut RunState,
) -> anyhow::Result<Generation> {
    let RunState {
        exits,
        follower,
        budgets,
    } = state;
    let mut running = BTreeSet::new();
    for role in roles_of(ctx) {
        workers.start(role, 0)?;
        running.insert(role);
    }
    tracing::info!(
        run = ctx.run.as_str(),
        roles = running.len(),
        "roles started"
    );
    let mut restarts_of = std::collections::BTreeMap::<Role, u64>::new();
    let mut failure: Option<String> = None;
    let mut learner_failed: Option<String> = None;
    let mut asked_to_stop = false;
    let mut learner_done: Option<Instant> = None;
    let mut tick = tokio::time::interval(TICK);
    tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
    while !running.is_empty() {
        let event = tokio::select! {
            Some(exit) = exits.recv() => Event::Exited(exit),
            _ = tick.tick() => Event::Tick,
        };
        match event {
            Event::Tick => {
                follower.poll(progress);
                if !asked_to_stop && (stop.is_set() || failure.is_some()) {
                    workers.ask_learner_to_stop();
                    asked_to_stop = true;
                }
                if learner_done.is_some_and(|at| at.elapsed() > GRACE) {
                    let stuck: Vec<String> = running.iter().map(|r| r.name()).collect();
                    tracing::warn!(roles = stuck.join(", "), "did not stop after the learner");
                    if !end_all(workers, exits, &mut running).await {
                        failure.get_or_insert(format!(
                            "roles did not stop after the learner: {}",
                            stuck.join(", ")
                        ));
                        break;
                    }
                }
            }
            Event::Exited(Exit { role, outcome }) => {
                running.remove(&role);
                let during_run = learner_done.is_none() && !asked_to_stop;
                if role == Role::Learner {
                    learner_done = Some(Instant::now());
                }
                let (what, killed) = match outcome {
                    Outcome::Success => continue,
                    Outcome::Failed(what) => (what, false),
                    Outcome::Killed(what) => (what, true),
                };
                match on_death(role) {
                    OnDeath::Resume if killed && during_run && workers.restartable() => {
                        end_all(workers, exits, &mut running).await;
                        return Ok(Generation::LearnerKilled(format!(
                            "the learner was killed ({what})"
                        )));
                    }
                    OnDeath::Resume => {
                        learner_failed = Some(workers.describe_failure(role, &what));
                    }
                    OnDeath::Restart if during_run && workers.restartable() => {
                        let budget = budgets.of(role);
                        if budget.allow(Instant::now()) {
                            let count = restarts_of.entry(role).or_default();
                            *count += 1;
                            tracing::warn!(
                                role = role.name(),
                                status = what,
                                restarts = budget.total(),
                                "role died; starting it again"
                            );
                            workers.start(role, *count)?;
                            running.insert(role);
                        } else if failure.is_none() {
                            let limit = budget.limit();
                            failure = Some(workers.describe_failure(
                                role,
                                &format!("{what}, and restarts reached their limit ({limit})"),
                            ));
                        }
                    }
                    OnDeath::Restart if during_run => {
                        failure.get_or_insert_with(|| workers.describe_failure(role, &what));
                    }
                    OnDeath::Restart => {
                        tracing::warn!(
                            role = role.name(),
                            status = what,
                            "ended after the learner"
                        );
                    }
                }
            }
        }
    }
    if let Some(f) = learner_failed {
        anyhow::bail!("{f}");
    }
    if let Some(f) = failure {
        anyhow::bail!("{f}");
    }
    Ok(Generation::Ended)
}

/// Ends every running role and waits for each to be gone; false when they cannot be ended.
async fn end_all(
    workers: &mut impl Workers,
    exits: &mut UnboundedReceiver<Exit>,
    running: &mut BTreeSet<Role>,
) -> bool {
    if running.is_empty() {
        return true;
    }
    if !workers.end_all() {
        return false;
    }
    while !running.is_empty() {
        match exits.recv().await {
            Some(exit) => {
                running.remove(&exit.role);
            }
            None => break,
        }
    }
    true
}
