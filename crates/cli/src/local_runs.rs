//! Many runs of the local backend at once, each into a directory of its own: what `reproduce`
//! and `sweep` run.
//!
//! A directory that already holds a finished run of the same config is reused, so an
//! interrupted grid continues where it stopped; one of another config is refused, not reused or
//! overwritten; an unfinished run's directory is removed and the run done again (the local
//! backend is deterministic, so nothing is lost).

use std::fs;
use std::io::IsTerminal;
use std::path::{Path, PathBuf};
use std::sync::Mutex;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::Instant;

use anyhow::Context;
use indicatif::{ProgressBar, ProgressStyle};
use roles::local_run;
use roles::role::StopFlag;
use rundir::run_dir::RunDir;
use rundir::run_log::{EndsEarly, Progress, ProgressUpdate};

/// One run to do (or reuse).
#[derive(Debug, Clone)]
pub struct LocalRun {
    pub dir: PathBuf,
    /// The run's resolved config.
    pub config: rl::ValidConfig,
    /// When it ends before its budget.
    pub ends_early: EndsEarly,
    /// Write TensorBoard event files.
    pub tensorboard: bool,
    /// `dir` already holds this run, finished.
    pub finished: bool,
}

impl LocalRun {
    /// The run of `config` into `dir`, reused if `dir` holds it finished; an error when `dir`
    /// holds a finished run of another config (another config file, or an older build's
    /// preset), whose numbers must not be reported as this one's, nor be overwritten.
    pub fn new(
        dir: PathBuf,
        config: rl::ValidConfig,
        ends_early: EndsEarly,
        tensorboard: bool,
    ) -> anyhow::Result<Self> {
        let finished = finished(&dir, &config)?;
        Ok(LocalRun {
            dir,
            config,
            ends_early,
            tensorboard,
            finished,
        })
    }
}

fn finished(dir: &Path, config: &rl::Config) -> anyhow::Result<bool> {
    if !dir.join("summary.json").is_file() {
        return Ok(false);
    }
    let existing = RunDir::open_existing(dir)?.read_config()?;
    anyhow::ensure!(
        existing.config_hash() == config.config_hash(),
        "{} holds a finished run of another config than this one's; pass another --out, or remove the directory to run it again",
        dir.display()
    );
    Ok(true)
}

struct Quiet;

impl Progress for Quiet {
    fn update(&mut self, _: &ProgressUpdate) {}
}

fn run_one(run: &LocalRun) -> anyhow::Result<()> {
    if run.finished {
        return Ok(());
    }
    if run.dir.exists() {
        fs::remove_dir_all(&run.dir)
            .with_context(|| format!("removing the unfinished run {}", run.dir.display()))?;
    }
    let run_dir = RunDir::create_new(&run.dir)?;
    local_run::run(
        &run.config,
        &run_dir,
        run.ends_early,
        run.tensorboard,
        &mut Quiet,
        &StopFlag::new(),
    )?;
    Ok(())
}

/// Does every run not finished yet, `workers` at once in the order given (a progress bar on a
/// terminal, a log line every 10 runs otherwise); an error listing every run that failed, after
/// all have been tried.
pub fn run_all(runs: &[LocalRun], workers: usize) -> anyhow::Result<()> {
    let start = Instant::now();
    let next = AtomicUsize::new(0);
    let done = AtomicUsize::new(0);
    let failures: Mutex<Vec<String>> = Mutex::new(Vec::new());
    let bar = std::io::stderr().is_terminal().then(|| {
        let bar = ProgressBar::new(runs.len() as u64);
        bar.set_style(
            ProgressStyle::with_template(
                "{elapsed_precise} [{bar:30}] {pos}/{len} runs (eta {eta})",
            )
            .unwrap_or_else(|_| ProgressStyle::default_bar())
            .progress_chars("=> "),
        );
        bar
    });
    let reused = runs.iter().filter(|r| r.finished).count();
    tracing::info!(runs = runs.len(), reused, workers, "running");
    std::thread::scope(|scope| {
        for _ in 0..workers.max(1) {
            scope.spawn(|| {
                loop {
                    let i = next.fetch_add(1, Ordering::Relaxed);
                    let Some(run) = runs.get(i) else { break };
                    if let Err(e) = run_one(run) {
                        failures
                            .lock()
                            .unwrap_or_else(|p| p.into_inner())
                            .push(format!("{}: {e:#}", run.dir.display()));
                    }
                    let finished = done.fetch_add(1, Ordering::Relaxed) + 1;
                    match &bar {
                        Some(bar) => bar.set_position(finished as u64),
                        None => {
                            if finished.is_multiple_of(10) || finished == runs.len() {
                                tracing::info!(
                                    finished,
                                    runs = runs.len(),
                                    wall_s = format!("{:.0}", start.elapsed().as_secs_f64()),
                                    "progress"
                                );
                            }
                        }
                    }
                }
            });
        }
    });
    if let Some(bar) = &bar {
        bar.finish_and_clear();
    }
    let failures = failures.into_inner().unwrap_or_else(|p| p.into_inner());
    if !failures.is_empty() {
        anyhow::bail!("{} runs failed:\n{}", failures.len(), failures.join("\n"));
    }
    Ok(())
}
