//! `fulcrum`'s command line as a library: [`main`] parses flags, runs one command and maps the
//! outcome to an exit code. The `fulcrum` binary is a call of it; a program of the user's may be
//! one too.
//!
//! Exit codes: 0 success, 1 a check failed (e.g. parity found a mismatch), 2 an error (bad flags,
//! unreadable or malformed input), printed with its chain of causes, 130 a training run
//! interrupted (Ctrl-C, SIGTERM). Output goes through `roles::say!`, so a closed pipe drops lines
//! instead of panicking.

use std::process::ExitCode;

use clap::{CommandFactory as _, FromArgMatches as _};

mod args;
mod export;
mod join;
mod local_runs;
mod plan;
mod reproduce;
mod sweep;
mod sweep_grid;
mod train;

use args::{BridgeSide, Cli, RoleCommand};
use plan::{Bench, Plan, Refusal};

/// Carries out `plan`: each arm calls the command's body.
fn run(plan: Plan) -> anyhow::Result<ExitCode> {
    match plan {
        Plan::Train(t) => return Ok(train::train(*t)?.exit_code()),
        Plan::Resume(r) => return Ok(train::resume(r)?.exit_code()),
        Plan::Join(j) => {
            let stop = roles::role::StopFlag::new();
            train::stop_on_signals(&stop)?;
            join::join(&j, &stop)?;
        }
        Plan::Clean { run_id } => train::clean(run_id.as_deref())?,
        Plan::Config(None) => roles::stdout::text(&rundir::config_reference::markdown()),
        Plan::Config(Some(config)) => roles::stdout::text(&rundir::config_reference::explained(
            &rundir::config_file::to_toml(&config)?,
        )),
        Plan::Eval {
            target,
            final_params,
            episodes,
        } => train::eval(&target, final_params, episodes)?,
        Plan::Export {
            target,
            final_params,
            format,
            out,
        } => export::export(&target, final_params, format, &out)?,
        Plan::Render {
            target,
            final_params,
            options,
            out,
        } => export::render(&target, final_params, options, &out)?,
        Plan::Reproduce(grid) => reproduce::reproduce(&grid)?,
        Plan::Sweep(sweep) => sweep::sweep(&sweep)?,
        Plan::Report { runs, out, band } => reproduce::report(&runs, &out, band)?,
        Plan::Parity {
            file,
            ulp_tolerance,
        } => return parity(&file, ulp_tolerance),
        Plan::Bench(b) => match b {
            Bench::Env { seconds, gym: None } => bench::kernels::env(seconds),
            Bench::Env {
                seconds,
                gym: Some(id),
            } => bench::kernels::gym_env(&id, seconds)?,
            Bench::Nn {
                seconds,
                against_torch,
            } => {
                let sb3 = against_torch
                    .map(|venv| bench::sb3::Sb3::prepare(venv.as_deref()))
                    .transpose()?;
                bench::kernels::nn(seconds, sb3.as_ref().map(|s| s.python()))?
            }
            Bench::Ipc { seconds } => bench::ipc::ipc(seconds)?,
            Bench::Faults { seeds, scenarios } => bench::faults::faults(seeds, &scenarios)?,
            Bench::Solve(s) => bench::solve::solve(&s)?,
            Bench::Scaling(s) => bench::scaling::scaling(&s)?,
            Bench::Bridge(b) => bench::bridge::run(&b)?,
        },
        Plan::BenchPeer { kind, run_id, args } => bench::ipc::peer(kind, &run_id, &args)?,
        Plan::BenchBridgePeer { side, args } => match side {
            BridgeSide::Learner => bench::bridge::peers::learner(&args)?,
            BridgeSide::Actor => bench::bridge::peers::actor(&args)?,
        },
        Plan::Role(role) => match role {
            RoleCommand::Learner(args) => {
                roles::role_flags::run_role(roles::role::Role::Learner, &args)?
            }
            RoleCommand::Actor { actor_idx, role } => {
                roles::role_flags::run_role(roles::role::Role::Actor(actor_idx), &role)?
            }
            RoleCommand::ReplayServer(args) => {
                roles::role_flags::run_role(roles::role::Role::ReplayServer, &args)?
            }
            RoleCommand::Bridge(args) => bridge::run_role(&args)?,
        },
    }
    Ok(ExitCode::SUCCESS)
}

/// `fulcrum parity`: 0 when the file is reproduced within the tolerance, 1 when it is not.
fn parity(file: &std::path::Path, ulp_tolerance: u64) -> anyhow::Result<ExitCode> {
    let report = envs::reference::check_file(file)?;
    roles::say!("{}", report.summary_line());
    if report.passed(ulp_tolerance) {
        return Ok(ExitCode::SUCCESS);
    }
    if let Some(first) = &report.first_mismatch {
        eprintln!("first mismatch: {first}");
    }
    if report.max_ulp > ulp_tolerance {
        eprintln!(
            "max_ulp {} exceeds the tolerance {ulp_tolerance}",
            report.max_ulp
        );
    }
    Ok(ExitCode::from(1))
}

/// The `fulcrum` command: parses the process's arguments, plans, runs the plan, and says how it
/// ended.
pub fn main() -> ExitCode {
    name_the_python();
    let matches = Cli::command().get_matches();
    let cli = Cli::from_arg_matches(&matches).unwrap_or_else(|e| e.exit());
    roles::role_flags::init_tracing();
    roles::role::quiet_env_failures();
    let outcome = Plan::new(cli, &matches).and_then(run);
    match outcome {
        Ok(code) => code,
        Err(err) => {
            if let Some(refusal) = err.downcast_ref::<Refusal>() {
                Cli::command()
                    .error(clap::error::ErrorKind::ArgumentConflict, refusal)
                    .exit();
            }
            eprintln!("error: {err:#}");
            ExitCode::from(2)
        }
    }
}

/// `--python PATH` (declared on [`Cli`], where help shows it) read before clap parses the rest:
/// a `gym:ID` env is made, to be checked, as its flag or config is parsed, by the interpreter
/// `FULCRUM_PYTHON` names, which the run's roles inherit too.
fn name_the_python() {
    let mut args = std::env::args_os().skip(1);
    let mut python = None;
    while let Some(arg) = args.next() {
        if arg == "--" {
            break;
        }
        if arg == "--python" {
            python = args.next();
        } else if let Some(path) = arg.to_str().and_then(|a| a.strip_prefix("--python=")) {
            python = Some(path.into());
        }
    }
    if let Some(path) = python.filter(|p| !p.is_empty()) {
        // SAFETY: the first thing `main` does, before any thread is started: nothing reads or
        // writes the environment at the same time.
        unsafe { std::env::set_var("FULCRUM_PYTHON", path) };
    }
}
