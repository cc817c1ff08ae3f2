//! Roles as threads of the launcher's process: the same role functions the processes run, with
//! one stop flag for all of them (set on Ctrl-C or when a role fails; the learner then stops the
//! others as it does between processes). A thread cannot be killed, so roles that outlive the
//! learner are reported, not ended, and a failed thread is not restarted.

use std::panic::AssertUnwindSafe;

use anyhow::Context;
use roles::role::{RoleOptions, RunContext};
use tokio::sync::mpsc::UnboundedSender;

use crate::Member;
use crate::supervisor::{Exit, Outcome, Workers};

/// The run's roles as threads.
pub(crate) struct Threads {
    ctx: RunContext,
    /// Every thread's options; their stop flag is the one the threads share.
    options: RoleOptions,
    exits: UnboundedSender<Exit>,
}

impl Threads {
    /// Workers for the run `ctx` with `options` (whose stop flag they set), reporting exits on
    /// `exits`.
    pub(crate) fn new(ctx: RunContext, options: RoleOptions, exits: UnboundedSender<Exit>) -> Self {
        Self {
            ctx,
            options,
            exits,
        }
    }
}

impl Workers for Threads {
    fn start(&mut self, member: Member, restart: u64) -> anyhow::Result<()> {
        let Member::Role(role) = member else {
            anyhow::bail!("the bridge runs as a process, not on a thread");
        };
        let (ctx, exits) = (self.ctx.clone(), self.exits.clone());
        let options = RoleOptions {
            restart,
            ..self.options.clone()
        };
        std::thread::Builder::new()
            .name(role.name())
            .spawn(move || {
                let result = std::panic::catch_unwind(AssertUnwindSafe(|| {
                    roles::start::run(role, &ctx, &options)
                }));
                let outcome = match result {
                    Ok(Ok(())) => Outcome::Success,
                    Ok(Err(e)) => Outcome::Failed(format!("{e:#}")),
                    Err(_) => Outcome::Failed("the thread panicked".into()),
                };
                let _ = exits.send(Exit { member, outcome });
            })
            .with_context(|| format!("cannot start the {role} thread"))?;
        Ok(())
    }

    fn ask_to_stop(&mut self, _member: Member) {
        // One stop flag for every thread: the learner stops the others.
        self.options.stop.set();
    }

    fn end_all(&mut self) -> bool {
        // Threads cannot be killed: ask once more and leave them to end with the process.
        self.options.stop.set();
        false
    }

    fn restartable(&self) -> bool {
        false
    }

    fn describe_failure(&self, member: Member, what: &str) -> String {
        format!("{member}: {what}")
    }
}
