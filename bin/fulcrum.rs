//! `fulcrum`: the command line. Parses flags, runs one command, maps the outcome to an exit code.
//!
//! Exit codes: 0 success, 1 a check failed (e.g. parity found a mismatch), 2 an error (bad flags,
//! unreadable or malformed input), printed with its chain of causes.

use std::path::PathBuf;
use std::process::ExitCode;

use clap::{Parser, Subcommand, ValueEnum};

#[path = "fulcrum/bench.rs"]
mod bench;

/// Deep-RL on CartPole-v1 with actors and learners as separate processes.
#[derive(Debug, Parser)]
#[command(name = "fulcrum", version, about)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Replay recorded Gymnasium CartPole-v1 trajectories and report the maximum deviation.
    Parity {
        /// A reference file (JSON Lines, as tests/data/cartpole_v1_trajectories.jsonl).
        file: PathBuf,
        /// Largest deviation, in ULPs, still accepted (0: bit-exact, the expectation with glibc's
        /// libm; allow a few ULPs with another libm). Flag and reset mismatches are never accepted.
        #[arg(long, default_value_t = 0)]
        ulp_tolerance: u64,
    },
    /// Measure throughput; prints one machine-readable line per figure.
    Bench {
        /// What to measure.
        target: BenchTarget,
        /// Seconds to spend on each figure (the best of three rounds is reported).
        #[arg(long, default_value_t = 1.0, value_parser = positive_seconds, allow_negative_numbers = true)]
        seconds: f64,
    },
}

#[derive(Debug, Clone, Copy, ValueEnum)]
enum BenchTarget {
    /// CartPole steps per second, one env and a batch of 64.
    Env,
    /// DQN-style updates per second and inference latency.
    Nn,
}

fn positive_seconds(text: &str) -> Result<f64, String> {
    match text.parse::<f64>() {
        Ok(v) if v.is_finite() && v > 0.0 => Ok(v),
        _ => Err(format!(
            "expected a positive number of seconds, got {text:?}"
        )),
    }
}

fn run(cli: Cli) -> anyhow::Result<ExitCode> {
    match cli.command {
        Command::Parity {
            file,
            ulp_tolerance,
        } => {
            let report = cartpole::reference::check_file(&file)?;
            println!("{}", report.summary_line());
            if report.passed(ulp_tolerance) {
                Ok(ExitCode::SUCCESS)
            } else {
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
        }
        Command::Bench { target, seconds } => {
            match target {
                BenchTarget::Env => bench::env(seconds),
                BenchTarget::Nn => bench::nn(seconds)?,
            }
            Ok(ExitCode::SUCCESS)
        }
    }
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    match run(cli) {
        Ok(code) => code,
        Err(err) => {
            eprintln!("error: {err:#}");
            ExitCode::from(2)
        }
    }
}
