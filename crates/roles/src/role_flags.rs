//! The flags of a role process, defined once: the `learner`, `actor` and `replay-server` binaries
//! and `fulcrum role ...` read them ([`RoleArgs`], with clap), the launcher writes them
//! ([`RoleArgs::to_args`]), and a round-trip test keeps the two sides in step. Parsed flags
//! become [`RoleOptions`] once ([`RoleArgs::options`]); no code past that reads a flag.

use std::ffi::OsString;
use std::path::PathBuf;
use std::time::Duration;

use anyhow::Context;

use crate::role::{CHECKPOINT_EVERY, Role, RoleOptions, RunContext, StopFlag};
use rundir::run_log::EndsEarly;

/// Flags every role takes.
#[derive(Debug, Clone, PartialEq, clap::Args)]
pub struct RoleArgs {
    /// The run directory (its config.toml is the run's resolved config).
    #[arg(long)]
    pub run_dir: PathBuf,
    /// The run id [default: derived from the run directory, the same for every role].
    #[arg(long)]
    pub run_id: Option<String>,
    /// Actors wait for the learner after every message, in turn (exact equality with the local
    /// backend).
    #[arg(long)]
    pub lockstep: bool,
    /// The learner ends the run as soon as it is solved (trailing 10-episode mean at the env's
    /// threshold).
    #[arg(long)]
    pub until_solved: bool,
    /// The learner ends the run at an evaluation during training whose mean greedy return
    /// reaches R (a return the env's episodes can have), or `off`.
    #[arg(
        long,
        value_name = "R|off",
        default_value = "off",
        allow_negative_numbers = true
    )]
    pub stop_on_eval: StopOnEval,
    /// The learner writes no TensorBoard event files (RUN_DIR/tb/).
    #[arg(long)]
    pub no_tensorboard: bool,
    /// Seconds to wait for a peer (the learner's first params, the replay server) before giving up.
    #[arg(long, default_value_t = 30.0, value_parser = seconds, allow_negative_numbers = true)]
    pub connect_timeout: f64,
    /// Learner: steps between two checkpoints (checkpoint.bin in the run directory; a learner
    /// started on a run directory that holds one resumes the run from it).
    #[arg(long, default_value_t = CHECKPOINT_EVERY, value_parser = clap::value_parser!(u64).range(1..))]
    pub checkpoint_every: u64,
    /// Actor: how many processes of this actor index ran before this one (a supervisor that
    /// restarts it counts them); a replacement draws fresh random streams.
    #[arg(long, default_value_t = 0)]
    pub restart: u64,
}

/// `--stop-on-eval`: a mean greedy return that ends the run, or `off` (the return is checked
/// against the env's returns once the config is known: [`rundir::evaluation::check_stop`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StopOnEval(pub Option<f32>);

impl std::str::FromStr for StopOnEval {
    type Err = String;

    fn from_str(text: &str) -> Result<Self, String> {
        if text == "off" {
            return Ok(Self(None));
        }
        match text.parse::<f32>() {
            Ok(r) if r.is_finite() => Ok(Self(Some(r))),
            _ => Err(format!("expected a mean return or off, got {text:?}")),
        }
    }
}

impl std::fmt::Display for StopOnEval {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self.0 {
            Some(r) => write!(f, "{r}"),
            None => f.write_str("off"),
        }
    }
}

/// Parses a number of seconds: positive, finite, under a million (`--connect-timeout`).
pub fn seconds(text: &str) -> Result<f64, String> {
    match text.parse::<f64>() {
        Ok(v) if v.is_finite() && v > 0.0 && v < 1e6 => Ok(v),
        _ => Err(format!(
            "expected a positive number of seconds, got {text:?}"
        )),
    }
}

impl RoleArgs {
    /// The flags that start a process of a role of `ctx` with `options` (its restart count
    /// included).
    pub fn of(ctx: &RunContext, options: &RoleOptions) -> Self {
        Self {
            run_dir: ctx.run_dir.path().to_owned(),
            run_id: Some(ctx.run.as_str().to_owned()),
            lockstep: options.lockstep,
            until_solved: options.ends_early.when_solved,
            stop_on_eval: StopOnEval(options.ends_early.at_eval),
            no_tensorboard: !options.tensorboard,
            connect_timeout: options.connect_timeout.as_secs_f64(),
            checkpoint_every: options.checkpoint_every,
            restart: options.restart,
        }
    }

    /// The command line that parses back into `self` (the launcher's side).
    pub fn to_args(&self) -> Vec<OsString> {
        let mut args: Vec<OsString> = vec!["--run-dir".into(), self.run_dir.clone().into()];
        if let Some(id) = &self.run_id {
            args.extend(["--run-id".into(), id.into()]);
        }
        if self.lockstep {
            args.push("--lockstep".into());
        }
        if self.until_solved {
            args.push("--until-solved".into());
        }
        if self.no_tensorboard {
            args.push("--no-tensorboard".into());
        }
        args.extend([
            // One argument: a return below zero (Acrobot's) would read as a flag.
            format!("--stop-on-eval={}", self.stop_on_eval).into(),
            "--connect-timeout".into(),
            self.connect_timeout.to_string().into(),
            "--checkpoint-every".into(),
            self.checkpoint_every.to_string().into(),
            "--restart".into(),
            self.restart.to_string().into(),
        ]);
        args
    }

    /// The role options these flags mean, with `stop` as the role's stop flag.
    pub fn options(&self, stop: StopFlag) -> RoleOptions {
        RoleOptions {
            lockstep: self.lockstep,
            connect_timeout: Duration::from_secs_f64(self.connect_timeout),
            stop,
            ends_early: EndsEarly {
                when_solved: self.until_solved,
                at_eval: self.stop_on_eval.0,
            },
            tensorboard: !self.no_tensorboard,
            checkpoint_every: self.checkpoint_every,
            restart: self.restart,
        }
    }
}

/// Logs to stderr (a role's log file when the launcher started it: no colour codes then), at the
/// level `RUST_LOG` says (info by default). Called once by each binary's `main`.
pub fn init_tracing() {
    use std::io::IsTerminal as _;
    let wanted = std::env::var("RUST_LOG").unwrap_or_else(|_| "info".into());
    // Zenoh's own lines in a bridge (its id, its listeners, the warning that gossip is off, which
    // the bridge turns off on purpose) are noise; its errors are not. RUST_LOG naming zenoh wins.
    let directives = if wanted.contains("zenoh") {
        wanted
    } else {
        format!("{wanted},zenoh=error")
    };
    tracing_subscriber::fmt()
        .with_ansi(std::io::stderr().is_terminal())
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_new(directives)
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info,zenoh=error")),
        )
        .with_writer(std::io::stderr)
        .with_target(false)
        .init();
}

/// Runs `role` of the run in `args.run_dir` to its end; Ctrl-C or SIGTERM asks it to finish
/// cleanly.
pub fn run_role(role: Role, args: &RoleArgs) -> anyhow::Result<()> {
    let ctx = RunContext::open(&args.run_dir, args.run_id.as_deref())?;
    let stop = StopFlag::new();
    let flag = stop.clone();
    ctrlc::set_handler(move || flag.set()).context("installing the Ctrl-C/SIGTERM handler")?;
    let result = crate::start::run(role, &ctx, &args.options(stop));
    // The last role of a run to leave removes its files, however it ended (an actor that gave up
    // waiting for a learner leaves nothing behind either); while others live this is refused.
    if let Err(e) = crate::role::clean_run(&ctx.run) {
        tracing::debug!("run files left to the other roles: {e:#}");
    }
    result
}

/// The flags of [`RoleArgs`] that `role` does not read. They are accepted (the launcher writes
/// one set of flags to every role) but hidden from its `--help`.
fn unread_by(role: Role) -> &'static [&'static str] {
    match role {
        Role::Learner => &["restart"],
        Role::Actor(_) => &[
            "until_solved",
            "stop_on_eval",
            "no_tensorboard",
            "checkpoint_every",
        ],
        Role::ReplayServer => &[
            "lockstep",
            "until_solved",
            "stop_on_eval",
            "no_tensorboard",
            "checkpoint_every",
            "restart",
        ],
    }
}

/// `command` (a role binary's clap command, with [`RoleArgs`] flattened in) with the flags `role`
/// does not read hidden from its `--help`.
fn command_for(role: Role, mut command: clap::Command) -> clap::Command {
    for id in unread_by(role) {
        command = command.mut_arg(*id, |arg| arg.hide(true));
    }
    command
}

/// Parses a role binary's command line: `C` flattens [`RoleArgs`] in, and its `--help` shows only
/// the flags `role` reads.
pub fn parse_for<C: clap::Parser>(role: Role) -> C {
    let matches = command_for(role, C::command()).get_matches();
    C::from_arg_matches(&matches).unwrap_or_else(|e| e.exit())
}

/// The whole `main` of a role binary once its flags are parsed: installs the log subscriber, runs
/// the role, and maps the outcome to the exit code (0, or 2 with the error and its causes).
pub fn role_main(role: Role, args: &RoleArgs) -> std::process::ExitCode {
    init_tracing();
    crate::role::quiet_env_failures();
    match run_role(role, args) {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(err) => {
            eprintln!("error: {err:#}");
            std::process::ExitCode::from(2)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::Parser;

    #[derive(Debug, Parser)]
    struct Cli {
        #[command(flatten)]
        role: RoleArgs,
    }

    fn parse(args: &RoleArgs) -> RoleArgs {
        let mut argv: Vec<OsString> = vec!["role".into()];
        argv.extend(args.to_args());
        Cli::try_parse_from(argv)
            .expect("the launcher's flags parse")
            .role
    }

    #[test]
    fn what_the_launcher_writes_a_role_reads() {
        let all = RoleArgs {
            run_dir: PathBuf::from("runs/a b"),
            run_id: Some("r0123456789ab".into()),
            lockstep: true,
            until_solved: true,
            stop_on_eval: StopOnEval(Some(487.5)),
            no_tensorboard: true,
            connect_timeout: 2.5,
            checkpoint_every: 17,
            restart: 3,
        };
        assert_eq!(parse(&all), all);
        // A return below zero (Acrobot's threshold) is a value, not a flag.
        let negative = RoleArgs {
            stop_on_eval: StopOnEval(Some(-100.0)),
            ..all.clone()
        };
        assert_eq!(parse(&negative), negative);
        let defaults = RoleArgs {
            run_id: None,
            lockstep: false,
            until_solved: false,
            stop_on_eval: StopOnEval(None),
            no_tensorboard: false,
            connect_timeout: 30.0,
            checkpoint_every: CHECKPOINT_EVERY,
            restart: 0,
            ..all.clone()
        };
        assert_eq!(parse(&defaults), defaults);
        let options = all.options(StopFlag::new());
        assert_eq!(options.connect_timeout, Duration::from_millis(2500));
        assert_eq!((options.checkpoint_every, options.restart), (17, 3));
    }

    #[test]
    fn bad_flags_are_refused_by_name() {
        for bad in [
            &["--run-dir", "d", "--connect-timeout", "0"][..],
            &["--run-dir", "d", "--connect-timeout", "-1"],
            &["--run-dir", "d", "--checkpoint-every", "0"],
            &["--run-dir", "d", "--stop-on-eval", "inf"],
            &["--run-dir", "d", "--stop-on-eval", "NaN"],
            &["--run-dir", "d", "--stop-on-eval", "never"],
            &["--lockstep"],
        ] {
            let argv = std::iter::once("role").chain(bad.iter().copied());
            let err = Cli::try_parse_from(argv).expect_err("refused").to_string();
            assert!(err.contains("--"), "{bad:?}: {err}");
        }
    }
}
