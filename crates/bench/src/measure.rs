//! How the whole-system benches measure: a rate as the best of three rounds (the machine is
//! shared; the best round is the one least disturbed), and runs of `fulcrum train` as quiet child
//! processes.

use std::time::Instant;

use anyhow::Context as _;

/// Runs `fulcrum train ARGS --run-dir DIR` (this binary) quietly and waits for it: the runs of
/// `bench solve` and `bench scaling`. `stop_on_eval`: `off` where the bench measures the run to
/// its solve or budget, not to a verified agent; a greedy return where that is the goal.
pub fn quiet_train(
    exe: &std::path::Path,
    args: &[&str],
    stop_on_eval: &str,
    dir: &std::path::Path,
) -> anyhow::Result<std::process::ExitStatus> {
    use std::process::{Command, Stdio};
    Command::new(exe)
        .arg("train")
        .args(["--stop-on-eval", stop_on_eval])
        .args(args)
        .arg("--run-dir")
        .arg(dir)
        .env("RUST_LOG", "error")
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .status()
        .context("running fulcrum train")
}

/// Runs `chunk` (which does some work and returns how many units it did) repeatedly for three
/// rounds of `seconds / 3` each; returns the best rate in units per second.
pub fn best_rate(seconds: f64, mut chunk: impl FnMut() -> u64) -> f64 {
    let round = seconds / 3.0;
    let mut best = 0.0f64;
    for _ in 0..3 {
        let start = Instant::now();
        let mut units = 0u64;
        while start.elapsed().as_secs_f64() < round {
            units += chunk();
        }
        best = best.max(units as f64 / start.elapsed().as_secs_f64());
    }
    best
}

/// One run's outcome (fulcrum's or the SB3 anchor's).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Outcome {
    /// Seconds from the trainer's start to the solving episode (its own clock; SB3: from the
    /// start of learning).
    pub solve_s: Option<f64>,
    pub env_steps: Option<u64>,
    pub episodes: Option<u64>,
    /// Seconds of the whole command (process start to exit: roles started, solved, evaluated;
    /// SB3: the Python process, its imports included).
    pub command_s: f64,
    /// Where the goal is a greedy return (Pendulum-v1): the mean of the solving params over 100
    /// fresh episodes.
    pub final_mean: Option<f64>,
}

impl Outcome {
    /// `solved=... solve_s=... env_steps=... episodes=...`, the fields every run line has.
    pub(crate) fn fields(&self) -> String {
        let count = |v: Option<u64>| v.map_or("none".into(), |v| v.to_string());
        let final_mean = self
            .final_mean
            .map_or(String::new(), |m| format!(" final_mean={m:.1}"));
        format!(
            "solved={} solve_s={} env_steps={} episodes={}{final_mean}",
            self.solve_s.is_some(),
            fmt(self.solve_s, 3),
            count(self.env_steps),
            count(self.episodes)
        )
    }
}

/// `v` with `digits` decimals, or `none`.
pub(crate) fn fmt(v: Option<f64>, digits: usize) -> String {
    v.map_or("none".to_owned(), |v| format!("{v:.digits$}"))
}
