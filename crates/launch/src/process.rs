//! Roles as child processes of the running binary (`<exe> role <name> FLAGS`, the same code as
//! the standalone `learner`, `actor` and `replay-server` binaries, so a launch never runs a stale
//! sibling build), each with its log in `RUN_DIR/logs/<role>.log`.
//!
//! Each child is watched by a task of its own, which reports its exit to the supervisor and takes
//! its signals: the task holds the child until it is reaped, so a signal never reaches a process
//! id that has been reused.

use std::fs::File;
use std::path::{Path, PathBuf};
use std::process::Stdio;

use anyhow::Context;
use roles::role::{Role, RoleOptions, RunContext};
use roles::role_flags::RoleArgs;
use tokio::sync::mpsc::{UnboundedSender, unbounded_channel};

use crate::supervisor::{Exit, Outcome, Workers};
use crate::{Launch, Member, Site};

/// What the supervisor asks of a child.
#[derive(Debug, Clone, Copy)]
enum Signal {
    /// SIGTERM: finish cleanly.
    Term,
    /// SIGKILL.
    Kill,
}

/// The run's roles as child processes.
pub(crate) struct Processes<'a> {
    launch: &'a Launch,
    exits: UnboundedSender<Exit>,
    /// The signal channel of each running child.
    children: Vec<(Member, UnboundedSender<Signal>)>,
}

impl<'a> Processes<'a> {
    /// Workers for `launch`, reporting exits on `exits`.
    pub(crate) fn new(launch: &'a Launch, exits: UnboundedSender<Exit>) -> Self {
        Self {
            launch,
            exits,
            children: Vec::new(),
        }
    }

    fn signal_all(&mut self, signal: Signal, only: Option<Member>) {
        self.children.retain(|(_, tx)| !tx.is_closed());
        for (member, tx) in &self.children {
            if only.is_none_or(|m| m == *member) {
                let _ = tx.send(signal);
            }
        }
    }
}

/// Creates the run's log directory; a new run starts every role's log afresh (a restarted or
/// resumed role appends to its own).
pub(crate) fn prepare_logs(launch: &Launch) -> anyhow::Result<()> {
    let ctx = &launch.ctx;
    let logs = ctx.run_dir.logs_dir();
    std::fs::create_dir_all(&logs).with_context(|| format!("cannot create {}", logs.display()))?;
    if !launch.resume {
        for member in crate::supervisor::members_of(ctx, &launch.site) {
            File::create(log_path(ctx, member))
                .with_context(|| format!("cannot create the log of {member}"))?;
        }
    }
    Ok(())
}

/// The log of `member` in the run.
pub(crate) fn log_path(ctx: &RunContext, member: Member) -> PathBuf {
    ctx.run_dir.logs_dir().join(format!("{member}.log"))
}

/// The last lines of a role's log, for an error message.
fn tail(path: &Path, lines: usize) -> String {
    let text = std::fs::read_to_string(path).unwrap_or_default();
    let all: Vec<&str> = text.lines().collect();
    all[all.len().saturating_sub(lines)..].join("\n")
}

impl Workers for Processes<'_> {
    fn start(&mut self, member: Member, restart: u64) -> anyhow::Result<()> {
        let launch = self.launch;
        let ctx = &launch.ctx;
        let log = std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(log_path(ctx, member))
            .with_context(|| format!("cannot open the log of {member}"))?;
        let mut cmd = tokio::process::Command::new(&launch.exe);
        cmd.arg("role");
        let role = match member {
            Member::Role(role) => role,
            Member::Bridge => {
                let (Site::Hub { bridge, .. } | Site::ActorHost { bridge, .. }) = &launch.site
                else {
                    anyhow::bail!("a run on one host has no bridge");
                };
                cmd.arg("bridge").args(bridge);
                return self.spawn(member, cmd, log);
            }
        };
        match role {
            Role::Learner => cmd.arg("learner"),
            Role::ReplayServer => cmd.arg("replay-server"),
            Role::Actor(k) => cmd.args(["actor", "--actor-idx", &k.to_string()]),
        };
        let options = RoleOptions {
            restart,
            ..launch.options.clone()
        };
        cmd.args(RoleArgs::of(ctx, &options).to_args());
        self.spawn(member, cmd, log)
    }

    fn ask_to_stop(&mut self, member: Member) {
        self.signal_all(Signal::Term, Some(member));
    }

    fn end_all(&mut self) -> bool {
        self.signal_all(Signal::Kill, None);
        true
    }

    fn restartable(&self) -> bool {
        true
    }

    fn describe_failure(&self, member: Member, what: &str) -> String {
        let path = log_path(&self.launch.ctx, member);
        let lines = if member == Member::Role(Role::Learner) {
            12
        } else {
            8
        };
        format!(
            "{member} exited with {what}; the last lines of {}:\n{}",
            path.display(),
            tail(&path, lines)
        )
    }
}

impl Processes<'_> {
    /// Starts `cmd` as `member`, its output in `log`, watched by a task of its own.
    fn spawn(
        &mut self,
        member: Member,
        mut cmd: tokio::process::Command,
        log: File,
    ) -> anyhow::Result<()> {
        // Role logs are files: info level unless FULCRUM_ROLE_LOG says otherwise.
        let level = std::env::var("FULCRUM_ROLE_LOG").unwrap_or_else(|_| "info".into());
        cmd.env("RUST_LOG", level)
            .stdin(Stdio::null())
            .stdout(log.try_clone().context("duplicating a log file")?)
            .stderr(log)
            .kill_on_drop(true);
        let mut child = cmd
            .spawn()
            .with_context(|| format!("cannot start {member} ({})", self.launch.exe.display()))?;
        let (signals, mut signal_rx) = unbounded_channel();
        let exits = self.exits.clone();
        tokio::spawn(async move {
            let status = loop {
                tokio::select! {
                    status = child.wait() => break status,
                    signal = signal_rx.recv() => match signal {
                        Some(Signal::Term) => {
                            // Not reaped yet (the task holds the child), so the pid is its own.
                            if let Some(pid) = child.id() {
                                // SAFETY: kill(2) on a child this task owns and has not reaped.
                                unsafe {
                                    libc::kill(pid as libc::pid_t, libc::SIGTERM);
                                }
                            }
                        }
                        Some(Signal::Kill) => {
                            let _ = child.start_kill();
                        }
                        // The supervisor is gone (it failed): the child goes with it. Waiting on
                        // a closed channel again would spin.
                        None => {
                            let _ = child.start_kill();
                            break child.wait().await;
                        }
                    },
                }
            };
            let outcome = match status {
                Ok(s) if s.success() => Outcome::Success,
                Ok(s) => {
                    use std::os::unix::process::ExitStatusExt as _;
                    if s.signal().is_some() {
                        Outcome::Killed(s.to_string())
                    } else {
                        Outcome::Failed(s.to_string())
                    }
                }
                Err(e) => Outcome::Failed(format!("could not be watched: {e}")),
            };
            let _ = exits.send(Exit { member, outcome });
        });
        self.children.push((member, signals));
        Ok(())
    }
}
