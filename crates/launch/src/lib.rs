//! The launcher: starts a distributed run's roles, watches them, and shuts them down cleanly.
//!
//! `--mode process` starts the replay server (DQN family), the learner and N actors as child
//! processes of this binary (`<exe> role <name> --run-dir DIR ...`, the same code as the
//! standalone `learner`, `actor` and `replay-server` binaries), each with its log in
//! `DIR/logs/<role>.log`. `--mode thread` runs the same role functions on threads of this process.
//! Either way the launcher shows progress by following `episodes.jsonl`, asks the learner to stop
//! on Ctrl-C/SIGTERM (the learner then stops every role and writes the summary), stops stragglers,
//! and removes every shared-memory file of the run when all are gone.
//!
//! Invariants: the only async (tokio) code of the workspace; it never touches a role's data, only
//! processes, threads, files and signals.

use std::fs::File;
use std::io::{BufRead, BufReader, Seek, SeekFrom};
use std::path::{Path, PathBuf};
use std::process::Stdio;
use std::time::{Duration, Instant};

use anyhow::{Context, bail};
use roles::role::{RoleOptions, RunContext, StopFlag};
use roles::run_log::{EpisodeLine, NoProgress, Progress, ProgressUpdate, Summary};

/// How roles are run.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Mode {
    /// Separate OS processes.
    Process,
    /// Threads of this process.
    Thread,
}

/// What to launch.
#[derive(Debug, Clone)]
pub struct Launch {
    /// The run (its directory holds the resolved config).
    pub ctx: RunContext,
    /// Processes or threads.
    pub mode: Mode,
    /// Actors wait for their turn (exact equality with `rl::local`).
    pub lockstep: bool,
    /// How long roles wait for each other.
    pub connect_timeout: Duration,
    /// The learner ends the run as soon as it is solved.
    pub until_solved: bool,
    /// The binary that runs a role as `<exe> role <name> ...` (process mode).
    pub exe: PathBuf,
    /// Learner steps between two checkpoints.
    pub checkpoint_every: u64,
    /// The run is resumed: its roles' logs are appended to, not started afresh (the learner
    /// resumes from `checkpoint.bin` by itself).
    pub resume: bool,
}

/// A role of the run.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Role {
    Learner,
    ReplayServer,
    Actor(usize),
}

impl Role {
    fn name(self) -> String {
        match self {
            Role::Learner => "learner".into(),
            Role::ReplayServer => "replay-server".into(),
            Role::Actor(k) => format!("actor-{k}"),
        }
    }
}

fn roles_of(ctx: &RunContext) -> Vec<Role> {
    let mut roles = Vec::new();
    if ctx.config.algo.is_value_based() {
        roles.push(Role::ReplayServer);
    }
    roles.push(Role::Learner);
    roles.extend((0..ctx.config.actors).map(Role::Actor));
    roles
}

/// Follows `episodes.jsonl` as the learner appends to it.
struct Follower {
    path: PathBuf,
    offset: u64,
    partial: String,
    recent: std::collections::VecDeque<f32>,
    start: Instant,
    budget: u64,
}

impl Follower {
    fn new(path: PathBuf, budget: u64) -> Self {
        Self {
            path,
            offset: 0,
            partial: String::new(),
            recent: std::collections::VecDeque::new(),
            start: Instant::now(),
            budget,
        }
    }

    fn poll(&mut self, progress: &mut dyn Progress) {
        let Ok(mut file) = File::open(&self.path) else {
            return;
        };
        if file.seek(SeekFrom::Start(self.offset)).is_err() {
            return;
        }
        let mut reader = BufReader::new(file);
        loop {
            let mut line = String::new();
            match reader.read_line(&mut line) {
                Ok(0) | Err(_) => break,
                Ok(n) => {
                    self.offset += n as u64;
                    if !line.ends_with('\n') {
                        // A line being written: keep it until it is complete.
                        self.partial.push_str(&line);
                        break;
                    }
                    let full = std::mem::take(&mut self.partial) + &line;
                    if let Ok(e) = serde_json::from_str::<EpisodeLine>(&full) {
                        self.recent.push_back(e.episode_return);
                        if self.recent.len() > 10 {
                            self.recent.pop_front();
                        }
                        let mean = self.recent.iter().map(|&r| f64::from(r)).sum::<f64>()
                            / self.recent.len() as f64;
                        progress.update(&ProgressUpdate {
                            episodes: e.episode + 1,
                            budget: self.budget,
                            env_steps: e.env_steps,
                            trailing_mean: mean,
                            wall_s: self.start.elapsed().as_secs_f64(),
                        });
                    }
                }
            }
        }
    }
}

/// How long the other roles get to finish after the learner has.
const GRACE: Duration = Duration::from_secs(10);
/// How often the launcher looks at its roles.
const TICK: Duration = Duration::from_millis(100);

/// Runs the launch to its end and returns the learner's summary.
pub fn run(launch: &Launch, progress: &mut dyn Progress) -> anyhow::Result<Summary> {
    let runtime = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .context("starting the launcher's runtime")?;
    let outcome = match launch.mode {
        Mode::Process => runtime.block_on(run_processes(launch, progress)),
        Mode::Thread => runtime.block_on(run_threads(launch, progress)),
    };
    // Whatever happened: nothing of the run stays in shared memory once its roles are gone.
    let cleaned = roles::role::clean_run(&launch.ctx.run);
    outcome?;
    match cleaned {
        Ok(n) => tracing::debug!(files = n, "removed the run's shared-memory files"),
        Err(e) => tracing::warn!("could not remove the run's shared-memory files: {e:#}"),
    }
    launch
        .ctx
        .run_dir
        .read_summary()
        .context("the learner ended without writing its summary")
}

fn log_path(ctx: &RunContext, role: Role) -> PathBuf {
    ctx.run_dir.logs_dir().join(format!("{}.log", role.name()))
}

/// The last lines of a role's log, for an error message.
fn tail(path: &Path, lines: usize) -> String {
    let text = std::fs::read_to_string(path).unwrap_or_default();
    let all: Vec<&str> = text.lines().collect();
    all[all.len().saturating_sub(lines)..].join("\n")
}

fn send_sigterm(child: &tokio::process::Child) {
    if let Some(pid) = child.id() {
        // SAFETY: kill(2) with a pid this process spawned and has not reaped yet.
        unsafe {
            libc::kill(pid as libc::pid_t, libc::SIGTERM);
        }
    }
}

/// Starts `role` as a child process, its output appended to its log; `restart` counts the
/// processes of the same role before it in this generation.
fn spawn_role(launch: &Launch, role: Role, restart: u64) -> anyhow::Result<tokio::process::Child> {
    let ctx = &launch.ctx;
    let log = std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(log_path(ctx, role))
        .with_context(|| format!("cannot open the log of {}", role.name()))?;
    let mut cmd = tokio::process::Command::new(&launch.exe);
    cmd.arg("role");
    match role {
        Role::Learner => cmd.arg("learner"),
        Role::ReplayServer => cmd.arg("replay-server"),
        Role::Actor(k) => cmd.args(["actor", "--actor-idx", &k.to_string()]),
    };
    cmd.arg("--run-dir")
        .arg(ctx.run_dir.path())
        .args(["--run-id", ctx.run.as_str()])
        .args([
            "--connect-timeout",
            &launch.connect_timeout.as_secs_f64().to_string(),
        ]);
    if launch.lockstep {
        cmd.arg("--lockstep");
    }
    if launch.until_solved {
        cmd.arg("--until-solved");
    }
    match role {
        Role::Learner => cmd.args(["--checkpoint-every", &launch.checkpoint_every.to_string()]),
        Role::Actor(_) if restart > 0 => cmd.args(["--restart", &restart.to_string()]),
        _ => &mut cmd,
    };
    // Role logs are files: info level unless FULCRUM_ROLE_LOG says otherwise.
    let level = std::env::var("FULCRUM_ROLE_LOG").unwrap_or_else(|_| "info".into());
    cmd.env("RUST_LOG", level)
        .stdin(Stdio::null())
        .stdout(log.try_clone().context("duplicating a log file")?)
        .stderr(log)
        .kill_on_drop(true);
    cmd.spawn()
        .with_context(|| format!("cannot start {} ({})", role.name(), launch.exe.display()))
}

/// Restarts of dead actors a run allows before it fails.
pub const MAX_ACTOR_RESTARTS: u32 = 20;

/// Restarts of a dead replay server a run allows before it fails.
pub const MAX_REPLAY_SERVER_RESTARTS: u32 = 5;

/// Times a run is resumed from its checkpoint after its learner was killed, before the launcher
/// gives up.
pub const MAX_RESUMES: u32 = 3;

/// How a generation of the run (its roles from one start or resume) ended.
enum Generation {
    /// The learner finished (the budget, a stop, or an error already reported).
    Ended,
    /// The learner was killed; the run can resume from its checkpoint.
    LearnerKilled(String),
}

/// Restarts so far, over the generations of a run.
#[derive(Debug, Default)]
struct Restarts {
    actors: u32,
    replay_servers: u32,
}

async fn run_processes(launch: &Launch, progress: &mut dyn Progress) -> anyhow::Result<()> {
    let ctx = &launch.ctx;
    let logs = ctx.run_dir.logs_dir();
    std::fs::create_dir_all(&logs).with_context(|| format!("cannot create {}", logs.display()))?;
    if !launch.resume {
        for role in roles_of(ctx) {
            // A fresh log per run (a restarted or resumed role appends to its own).
            File::create(log_path(ctx, role))
                .with_context(|| format!("cannot create the log of {}", role.name()))?;
        }
    }
    let mut follower = Follower::new(ctx.run_dir.episodes_path(), ctx.config.episodes);
    let mut restarts = Restarts::default();
    let mut resumes = 0u32;
    loop {
        match run_generation(launch, progress, &mut follower, &mut restarts).await? {
            Generation::Ended => break,
            Generation::LearnerKilled(what) => {
                if resumes >= MAX_RESUMES {
                    bail!("{what}; the run was resumed {resumes} times already, giving up");
                }
                if !ctx.run_dir.checkpoint_path().exists() {
                    bail!("{what}; there is no checkpoint to resume from");
                }
                // Every role of the dead generation is gone: its files go before the next.
                roles::role::clean_run(&ctx.run).context("cleaning up after the dead roles")?;
                resumes += 1;
                tracing::warn!(resumes, "{what}; resuming the run from its checkpoint");
            }
        }
    }
    follower.poll(progress);
    if restarts.actors > 0 || restarts.replay_servers > 0 {
        tracing::warn!(
            actors = restarts.actors,
            replay_servers = restarts.replay_servers,
            "roles were restarted during the run"
        );
    }
    if resumes > 0 {
        tracing::warn!(resumes, "the run was resumed from its checkpoint");
    }
    Ok(())
}

/// Kills every child still running and waits for each.
async fn kill_all(children: &mut [(Role, Option<tokio::process::Child>)]) {
    for (_, slot) in children.iter_mut() {
        if let Some(mut child) = slot.take() {
            let _ = child.kill().await;
        }
    }
}

/// Runs one generation: starts every role (the learner resumes from the checkpoint if there is
/// one), restarts a dead actor or replay server in place, and returns when the learner is done —
/// or as soon as the learner is killed (by a signal), after killing the rest.
async fn run_generation(
    launch: &Launch,
    progress: &mut dyn Progress,
    follower: &mut Follower,
    restarts: &mut Restarts,
) -> anyhow::Result<Generation> {
    use std::os::unix::process::ExitStatusExt as _;
    let ctx = &launch.ctx;
    let mut children = Vec::new();
    for role in roles_of(ctx) {
        children.push((role, Some(spawn_role(launch, role, 0)?)));
    }
    let mut restarts_of = vec![0u64; ctx.config.actors];
    let mut server_restarts = 0u64;
    tracing::info!(
        run = ctx.run.as_str(),
        roles = children.len(),
        "roles started as processes"
    );
    let mut failure: Option<String> = None;
    let mut asked_to_stop = false;
    let mut interrupted = false;
    let mut learner_done: Option<Instant> = None;
    let mut learner_failed = None;
    loop {
        tokio::time::sleep(TICK).await;
        follower.poll(progress);
        interrupted |= progress.interrupted();
        let stop_now = (interrupted || failure.is_some()) && !asked_to_stop;
        let mut learner_killed = None;
        for (role, slot) in children.iter_mut() {
            let role = *role;
            let Some(child) = slot else { continue };
            if stop_now && role == Role::Learner {
                send_sigterm(child);
            }
            let Some(status) = child.try_wait().context("watching a role")? else {
                continue;
            };
            *slot = None;
            let died = !status.success() && learner_done.is_none() && !asked_to_stop;
            match role {
                Role::Learner => {
                    learner_done = Some(Instant::now());
                    if status.signal().is_some() && !asked_to_stop {
                        // Killed (SIGKILL, OOM, a crash): the run goes on from its checkpoint.
                        learner_killed = Some(format!("the learner was killed ({status})"));
                    } else if !status.success() {
                        learner_failed = Some(status);
                    }
                }
                Role::Actor(k) if died && restarts.actors < MAX_ACTOR_RESTARTS => {
                    // A dead actor comes back with the same index and picks up the latest
                    // params; the learner goes on meanwhile.
                    restarts.actors += 1;
                    restarts_of[k] += 1;
                    tracing::warn!(
                        role = role.name(),
                        %status,
                        restarts = restarts.actors,
                        "actor died; restarting it"
                    );
                    *slot = Some(spawn_role(launch, role, restarts_of[k])?);
                }
                Role::ReplayServer
                    if died && restarts.replay_servers < MAX_REPLAY_SERVER_RESTARTS =>
                {
                    // A new server starts a new table; the learner notices the new server and
                    // goes on once it has refilled.
                    restarts.replay_servers += 1;
                    server_restarts += 1;
                    tracing::warn!(%status, "the replay server died; restarting it");
                    *slot = Some(spawn_role(launch, role, server_restarts)?);
                }
                _ if died && failure.is_none() => {
                    failure = Some(format!(
                        "{} exited with {status}; the last lines of {}:\n{}",
                        role.name(),
                        log_path(ctx, role).display(),
                        tail(&log_path(ctx, role), 8)
                    ));
                }
                _ => {}
            }
        }
        if let Some(what) = learner_killed {
            kill_all(&mut children).await;
            return Ok(Generation::LearnerKilled(what));
        }
        if stop_now {
            asked_to_stop = true;
        }
        let alive = children.iter().filter(|(_, c)| c.is_some()).count();
        if alive == 0 {
            break;
        }
        if let Some(at) = learner_done
            && at.elapsed() > GRACE
        {
            for (role, _) in children.iter().filter(|(_, c)| c.is_some()) {
                tracing::warn!(
                    role = role.name(),
                    "did not stop after the learner; killing it"
                );
            }
            kill_all(&mut children).await;
            break;
        }
    }
    if let Some(status) = learner_failed {
        bail!(
            "the learner exited with {status}; the last lines of {}:\n{}",
            log_path(ctx, Role::Learner).display(),
            tail(&log_path(ctx, Role::Learner), 12)
        );
    }
    if let Some(f) = failure {
        bail!("{f}");
    }
    Ok(Generation::Ended)
}

async fn run_threads(launch: &Launch, progress: &mut dyn Progress) -> anyhow::Result<()> {
    let ctx = &launch.ctx;
    let stop = StopFlag::new();
    let options = RoleOptions {
        lockstep: launch.lockstep,
        connect_timeout: launch.connect_timeout,
        stop: stop.clone(),
        until_solved: launch.until_solved,
        checkpoint_every: launch.checkpoint_every,
        restart: 0,
    };
    let mut threads = Vec::new();
    for role in roles_of(ctx) {
        let (ctx, options) = (ctx.clone(), options.clone());
        let handle = std::thread::Builder::new()
            .name(role.name())
            .spawn(move || -> anyhow::Result<()> {
                match role {
                    Role::Learner => {
                        roles::learner::run(&ctx, &options, &mut NoProgress).map(|_| ())
                    }
                    Role::ReplayServer => roles::replay_server::run(&ctx, &options).map(|_| ()),
                    Role::Actor(k) => roles::actor::run(&ctx, k, &options).map(|_| ()),
                }
            })
            .with_context(|| format!("cannot start the {} thread", role.name()))?;
        threads.push((role, Some(handle)));
    }
    tracing::info!(
        run = ctx.run.as_str(),
        roles = threads.len(),
        "roles started as threads"
    );
    let mut follower = Follower::new(ctx.run_dir.episodes_path(), ctx.config.episodes);
    let mut errors = Vec::new();
    let mut learner_done: Option<Instant> = None;
    loop {
        tokio::time::sleep(TICK).await;
        follower.poll(progress);
        if progress.interrupted() || !errors.is_empty() {
            stop.set();
        }
        for (role, slot) in threads.iter_mut() {
            if slot.as_ref().is_some_and(|h| h.is_finished())
                && let Some(handle) = slot.take()
            {
                let result = handle.join().unwrap_or_else(|_| {
                    Err(anyhow::anyhow!("the {} thread panicked", role.name()))
                });
                if *role == Role::Learner {
                    learner_done = Some(Instant::now());
                }
                if let Err(e) = result {
                    errors.push(format!("{}: {e:#}", role.name()));
                }
            }
        }
        if threads.iter().all(|(_, h)| h.is_none()) {
            break;
        }
        if learner_done.is_some_and(|at| at.elapsed() > GRACE) {
            // Threads cannot be killed: ask once more and leave them to end with the process.
            stop.set();
            let stuck: Vec<String> = threads
                .iter()
                .filter(|(_, h)| h.is_some())
                .map(|(r, _)| r.name())
                .collect();
            errors.push(format!(
                "roles did not stop after the learner: {}",
                stuck.join(", ")
            ));
            break;
        }
    }
    follower.poll(progress);
    if !errors.is_empty() {
        bail!("{}", errors.join("\n"));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::io::Write;

    #[derive(Default)]
    struct Seen(Vec<ProgressUpdate>);

    impl Progress for Seen {
        fn update(&mut self, u: &ProgressUpdate) {
            self.0.push(*u);
        }
    }

    fn line(episode: u64, ret: f32) -> String {
        format!(
            "{{\"actor\":0,\"episode\":{episode},\"return\":{ret},\"length\":3,\"env_steps\":{},\"params_version\":0,\"wall_s\":0.1}}\n",
            (episode + 1) * 3
        )
    }

    #[test]
    fn the_follower_reads_complete_lines_only_and_keeps_its_place() {
        let dir = tempfile::tempdir().expect("tempdir");
        let path = dir.path().join("episodes.jsonl");
        let mut file = File::create(&path).expect("create");
        let mut follower = Follower::new(path.clone(), 4);
        let mut seen = Seen::default();
        follower.poll(&mut seen);
        assert!(seen.0.is_empty());
        let (first, second) = (line(0, 10.0), line(1, 20.0));
        let (head, tail) = second.split_at(20);
        write!(file, "{first}{head}").expect("write");
        follower.poll(&mut seen);
        assert_eq!(seen.0.len(), 1, "the half-written line waits");
        write!(file, "{tail}").expect("write");
        follower.poll(&mut seen);
        assert_eq!(seen.0.len(), 2);
        let last = seen.0[1];
        assert_eq!((last.episodes, last.budget, last.env_steps), (2, 4, 6));
        assert_eq!(last.trailing_mean, 15.0);
        follower.poll(&mut seen);
        assert_eq!(seen.0.len(), 2, "nothing read twice");
    }
}
