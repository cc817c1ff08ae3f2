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

use roles::role::{Role, RoleOptions, RunContext, StopFlag};

use crate::{Member, Site};
use rundir::run_log::Progress;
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

/// Restarts of a dead bridge a host allows within a window.
pub const BRIDGE_RESTARTS: Limit = Limit {
    burst: 5,
    window: Duration::from_secs(60),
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

/// A member that ended, as its worker reports it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub(crate) struct Exit {
    pub member: Member,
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

/// The supervision policy of each member.
pub(crate) fn on_death(member: Member) -> OnDeath {
    match member {
        Member::Role(Role::Learner) => OnDeath::Resume,
        Member::Role(Role::ReplayServer | Role::Actor(_)) | Member::Bridge => OnDeath::Restart,
    }
}

/// What runs the members: child processes or threads.
pub(crate) trait Workers {
    /// Starts `member`; `restart` counts the processes of the same member before it in this
    /// generation. Its [`Exit`] arrives on the supervisor's channel.
    fn start(&mut self, member: Member, restart: u64) -> anyhow::Result<()>;
    /// Asks `member` to finish (the learner then stops every role of the run).
    fn ask_to_stop(&mut self, member: Member);
    /// Ends every role still running; false when they cannot be ended (threads).
    fn end_all(&mut self) -> bool;
    /// Dead roles can be started again (processes; a failed thread shares the launcher's
    /// process, so it is not restarted).
    fn restartable(&self) -> bool;
    /// How a failure of `member` is told to the user (with its log, where there is one).
    fn describe_failure(&self, member: Member, what: &str) -> String;
}

/// The restart intensities of a run, over all its generations.
#[derive(Debug)]
pub(crate) struct Budgets {
    pub actors: Intensity,
    pub replay_servers: Intensity,
    pub bridges: Intensity,
    pub resumes: Intensity,
}

impl Budgets {
    pub fn new() -> Self {
        Self {
            actors: Intensity::new(ACTOR_RESTARTS),
            replay_servers: Intensity::new(REPLAY_SERVER_RESTARTS),
            bridges: Intensity::new(BRIDGE_RESTARTS),
            resumes: Intensity::new(RESUMES),
        }
    }

    /// The intensity a death of `member` draws on: an actor's, the replay server's or the
    /// bridge's is a restart of its kind; the learner's is a resume of the whole run.
    fn of(&mut self, member: Member) -> &mut Intensity {
        match member {
            Member::Role(Role::Actor(_)) => &mut self.actors,
            Member::Role(Role::ReplayServer) => &mut self.replay_servers,
            Member::Bridge => &mut self.bridges,
            Member::Role(Role::Learner) => &mut self.resumes,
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
    /// A stop came before the learner started (a hub waiting for its remote actors): what had
    /// happened.
    StoppedBeforeLearning(String),
    /// The learner was killed; the run can resume from its checkpoint.
    LearnerKilled(String),
}

/// The members this host runs, in the order they start: the bridge first (the hub's must listen
/// before anyone joins), then the replay server, the learner and the actors of this host.
pub(crate) fn members_of(ctx: &RunContext, site: &Site) -> Vec<Member> {
    let mut members = Vec::new();
    if !matches!(site, Site::Alone) {
        members.push(Member::Bridge);
    }
    let actors: Vec<usize> = match site {
        Site::Alone => (0..ctx.config.actors).collect(),
        Site::Hub { remote_actors, .. } => (0..ctx.config.actors)
            .filter(|k| !remote_actors.contains(k))
            .collect(),
        Site::ActorHost { actors, .. } => actors.clone(),
    };
    if !matches!(site, Site::ActorHost { .. }) {
        if ctx.config.algo.family() == rl::Family::Replay {
            members.push(Member::Role(Role::ReplayServer));
        }
        members.push(Member::Role(Role::Learner));
    }
    members.extend(actors.into_iter().map(|k| Member::Role(Role::Actor(k))));
    members
}

/// The member whose end is the run's end on this host: the learner, or on an actor host the
/// bridge (it ends when the learner's host has stopped the run).
fn owner_of(site: &Site) -> Member {
    match site {
        Site::ActorHost { .. } => Member::Bridge,
        _ => Member::Role(Role::Learner),
    }
}

/// How often the hub's launcher says it is still waiting for remote actors.
const WAITING_NOTE: Duration = Duration::from_secs(10);

/// How the wait for the remote actors ended.
enum Waited {
    /// Every one joined.
    Joined,
    /// The user stopped the run meanwhile: what had come.
    Stopped(String),
    /// `--connect-timeout` passed first: what never came.
    GaveUp(String),
}

/// On the learner's host, before the learner starts: waits until every remote actor has joined
/// (its proxy node is alive), so a synchronous run's first round has all its actors, as a local
/// run's has — for at most `connect_timeout`, as every wait for another host.
async fn wait_for_remote_actors(
    ctx: &RunContext,
    remote: &[usize],
    connect_timeout: Duration,
    stop: &StopFlag,
    exits: &mut UnboundedReceiver<Exit>,
    budgets: &mut Budgets,
    workers: &mut impl Workers,
) -> anyhow::Result<Waited> {
    let start = Instant::now();
    let mut noted = Instant::now();
    let mut tick = tokio::time::interval(TICK);
    let mut restarts = 0;
    loop {
        tokio::select! {
            Some(exit) = exits.recv() => {
                // Only the bridge runs yet: a dead one is started again, as during the run.
                if exit.member == Member::Bridge
                    && workers.restartable()
                    && budgets.bridges.allow(Instant::now())
                {
                    restarts += 1;
                    tracing::warn!(status = ?exit.outcome, "the bridge died; starting it again");
                    workers.start(Member::Bridge, restarts)?;
                    continue;
                }
                anyhow::bail!(
                    "{}",
                    workers.describe_failure(exit.member, "ended before the remote actors joined")
                );
            }
            _ = tick.tick() => {}
        }
        let alive = roles::role::alive_roles(&ctx.run)?;
        let missing: Vec<usize> = remote
            .iter()
            .copied()
            .filter(|&k| !alive.contains(&Role::Actor(k)))
            .collect();
        let joined = remote.len() - missing.len();
        if stop.is_set() {
            return Ok(Waited::Stopped(format!(
                "interrupted while waiting for the remote actors of {}: {joined} of {} joined in {:.0} s; the learner never started and nothing was trained (start the run again in a new --run-dir)",
                ctx.describe(),
                remote.len(),
                start.elapsed().as_secs_f64()
            )));
        }
        if missing.is_empty() {
            tracing::info!(
                remote_actors = joined,
                waited_s = start.elapsed().as_secs_f64(),
                "every remote actor joined; starting the learner"
            );
            return Ok(Waited::Joined);
        }
        if start.elapsed() > connect_timeout {
            let never: Vec<String> = missing.iter().map(|k| format!("actor {k}")).collect();
            return Ok(Waited::GaveUp(format!(
                "{joined} of {} remote actors of {} joined in {:.0} s (--connect-timeout); never came: {} (start each with `fulcrum join` on its host, or give a longer --connect-timeout)",
                remote.len(),
                ctx.describe(),
                connect_timeout.as_secs_f64(),
                never.join(", ")
            )));
        }
        if noted.elapsed() > WAITING_NOTE {
            noted = Instant::now();
            roles::say!(
                "waiting for the remote actors: {joined} of {} joined ({:.0} s; gives up after {:.0} s: --connect-timeout)",
                remote.len(),
                start.elapsed().as_secs_f64(),
                connect_timeout.as_secs_f64()
            );
        }
    }
}

/// Runs one generation: starts every member of this host, handles events until every one has
/// ended (or the learner was killed), and says how it ended. `stop` is the user's request to end
/// the run (Ctrl-C, SIGTERM); `first` is the run's first generation.
pub(crate) async fn supervise(
    ctx: &RunContext,
    site: &Site,
    options: &RoleOptions,
    workers: &mut impl Workers,
    progress: &mut dyn Progress,
    state: &mut RunState,
    first: bool,
) -> anyhow::Result<Generation> {
    let (stop, connect_timeout) = (&options.stop, options.connect_timeout);
    let RunState {
        exits,
        follower,
        budgets,
    } = state;
    let owner = owner_of(site);
    let mut running = BTreeSet::new();
    for member in members_of(ctx, site) {
        if let (Member::Role(Role::ReplayServer | Role::Learner), Site::Hub { remote_actors, .. }) =
            (member, site)
            && first
            && running.len() == 1
        {
            let waited = wait_for_remote_actors(
                ctx,
                remote_actors,
                connect_timeout,
                stop,
                exits,
                budgets,
                workers,
            )
            .await?;
            if !matches!(waited, Waited::Joined) {
                // Stopped or given up while waiting: only the bridge was started.
                workers.ask_to_stop(Member::Bridge);
                end_all(workers, exits, &mut running).await;
                match waited {
                    Waited::GaveUp(why) => anyhow::bail!("{why}"),
                    Waited::Stopped(what) => return Ok(Generation::StoppedBeforeLearning(what)),
                    Waited::Joined => unreachable!("matched above"),
                }
            }
        }
        workers.start(member, 0)?;
        running.insert(member);
    }
    tracing::info!(
        run = ctx.run.as_str(),
        roles = running.len(),
        "roles started"
    );
    let mut restarts_of = std::collections::BTreeMap::<Member, u64>::new();
    let mut failure: Option<String> = None;
    let mut learner_failed: Option<String> = None;
    let mut asked_to_stop = false;
    let mut owner_done: Option<Instant> = None;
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
                    match site {
                        // The learner stops every role of the run (and the bridge then ends).
                        Site::Alone | Site::Hub { .. } => workers.ask_to_stop(owner),
                        // An actor host's members each finish: the run goes on without them.
                        Site::ActorHost { .. } => {
                            for &member in &running {
                                workers.ask_to_stop(member);
                            }
                        }
                    }
                    asked_to_stop = true;
                }
                if owner_done.is_some_and(|at| at.elapsed() > GRACE) {
                    let stuck: Vec<String> = running.iter().map(|r| r.to_string()).collect();
                    tracing::warn!(roles = stuck.join(", "), "did not stop after the {owner}");
                    if !end_all(workers, exits, &mut running).await {
                        failure.get_or_insert(format!(
                            "roles did not stop after the {owner}: {}",
                            stuck.join(", ")
                        ));
                        break;
                    }
                }
            }
            Event::Exited(Exit { member, outcome }) => {
                running.remove(&member);
                let during_run = owner_done.is_none() && !asked_to_stop;
                let (what, killed) = match outcome {
                    Outcome::Success => {
                        if member == owner {
                            owner_done = Some(Instant::now());
                        }
                        continue;
                    }
                    Outcome::Failed(what) => (what, false),
                    Outcome::Killed(what) => (what, true),
                };
                // An owner that died is done unless it is started again below (a bridge).
                let restarted_owner = member == owner
                    && on_death(member) == OnDeath::Restart
                    && during_run
                    && workers.restartable();
                if member == owner && !restarted_owner {
                    owner_done = Some(Instant::now());
                }
                match on_death(member) {
                    OnDeath::Resume if killed && during_run && workers.restartable() => {
                        end_all(workers, exits, &mut running).await;
                        return Ok(Generation::LearnerKilled(format!(
                            "the learner was killed ({what})"
                        )));
                    }
                    OnDeath::Resume => {
                        learner_failed = Some(workers.describe_failure(member, &what));
                    }
                    OnDeath::Restart if during_run && workers.restartable() => {
                        let budget = budgets.of(member);
                        if budget.allow(Instant::now()) {
                            let count = restarts_of.entry(member).or_default();
                            *count += 1;
                            tracing::warn!(
                                role = %member,
                                status = what,
                                restarts = budget.total(),
                                "role died; starting it again"
                            );
                            workers.start(member, *count)?;
                            running.insert(member);
                        } else if failure.is_none() {
                            let limit = budget.limit();
                            failure = Some(workers.describe_failure(
                                member,
                                &format!("{what}, and restarts reached their limit ({limit})"),
                            ));
                        }
                    }
                    OnDeath::Restart if during_run => {
                        failure.get_or_insert_with(|| workers.describe_failure(member, &what));
                    }
                    OnDeath::Restart if member == owner => {
                        failure.get_or_insert_with(|| workers.describe_failure(member, &what));
                    }
                    OnDeath::Restart => {
                        tracing::warn!(
                            role = %member,
                            status = what,
                            "ended after the {owner}"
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
    running: &mut BTreeSet<Member>,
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
                running.remove(&exit.member);
            }
            None => break,
        }
    }
    true
}
