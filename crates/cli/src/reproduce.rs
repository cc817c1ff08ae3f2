//! `fulcrum reproduce` and `fulcrum report`.
//!
//! `reproduce` runs the grid (algorithms × hidden sizes × seeds) with the local backend, one run
//! per worker thread, each into its own run directory under `OUT/runs/`, then writes the report.
//! A run whose directory already has a `summary.json` of the same config is reused, so an
//! interrupted reproduction continues where it stopped (one of another config is refused, not
//! reused or overwritten); an unfinished run's directory is removed and the run redone (it is
//! deterministic, so nothing is lost).

use std::fs;
use std::io::IsTerminal;
use std::path::{Path, PathBuf};
use std::sync::Mutex;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::Instant;

use anyhow::Context;
use indicatif::{ProgressBar, ProgressStyle};
use roles::config_file::{self, Overrides};
use roles::local_run;
use roles::role::StopFlag;
use roles::run_dir::RunDir;
use roles::run_log::{Progress, ProgressUpdate};

/// One cell of the grid.
#[derive(Debug, Clone)]
struct Job {
    dir: PathBuf,
    /// The run's resolved config (its algorithm, hidden size and seed among it).
    config: rl::Config,
    /// `dir` already holds this run, finished.
    finished: bool,
}

struct Quiet;

impl Progress for Quiet {
    fn update(&mut self, _: &ProgressUpdate) {}
}

/// What `reproduce` was asked for.
#[derive(Debug, Clone)]
pub struct Grid {
    pub env: envs::EnvKind,
    pub algos: Vec<rl::Algo>,
    pub hidden: Vec<usize>,
    /// The seeds of every cell.
    pub seeds: std::ops::Range<u64>,
    /// Episodes per run (none: the preset's; CartPole's is the chapter's 500).
    pub episodes: Option<u64>,
    pub preset: rl::Preset,
    pub out: PathBuf,
    pub jobs: usize,
    pub band: f64,
    /// A TOML file overriding preset values of every run (as `train --config`).
    pub config: Option<PathBuf>,
}

/// The config of the grid's run of `algo` at `hidden` with `seed`.
fn job_config(algo: rl::Algo, hidden: usize, seed: u64, grid: &Grid) -> anyhow::Result<rl::Config> {
    let overrides = Overrides {
        env: Some(grid.env),
        algo: Some(algo),
        preset: Some(grid.preset),
        hidden: Some(hidden),
        seed: Some(seed),
        episodes: grid.episodes,
        ..Overrides::default()
    };
    config_file::resolve(grid.config.as_deref(), &overrides)
}

/// True when `dir` holds a finished run of `config`; an error when it holds a finished run of
/// another config (another --config, or an older build's preset), whose numbers must not go into
/// this report, nor be overwritten.
fn finished(dir: &Path, config: &rl::Config) -> anyhow::Result<bool> {
    if !dir.join("summary.json").is_file() {
        return Ok(false);
    }
    let existing = RunDir::open_existing(dir)?.read_config()?;
    anyhow::ensure!(
        existing.config_hash() == config.config_hash(),
        "{} holds a finished run of another config than this reproduction's; pass another --out, or remove the directory to run it again",
        dir.display()
    );
    Ok(true)
}

fn run_job(job: &Job) -> anyhow::Result<()> {
    if job.finished {
        return Ok(());
    }
    if job.dir.exists() {
        fs::remove_dir_all(&job.dir)
            .with_context(|| format!("removing the unfinished run {}", job.dir.display()))?;
    }
    let run_dir = RunDir::create_new(&job.dir)?;
    // The chapter's protocol: every run to its budget (the best evaluated params are kept
    // and reported beside the final ones all the same).
    local_run::run(
        &job.config,
        &run_dir,
        roles::run_log::EndsEarly::default(),
        true,
        &mut Quiet,
        &StopFlag::new(),
    )?;
    Ok(())
}

pub fn reproduce(grid: &Grid) -> anyhow::Result<()> {
    let runs_root = grid.out.join("runs");
    fs::create_dir_all(&runs_root)
        .with_context(|| format!("cannot create {}", runs_root.display()))?;
    // Every config is resolved and every existing run checked before any run starts: a bad
    // --config, or finished runs of another config in OUT, stop the reproduction here.
    let mut jobs = Vec::new();
    // Slowest first (the DQN family at hidden 64), so the workers finish together.
    let mut hidden = grid.hidden.clone();
    hidden.sort_unstable_by(|a, b| b.cmp(a));
    for &h in &hidden {
        for &algo in &grid.algos {
            for seed in grid.seeds.clone() {
                // CartPole's runs keep the names they had before there were other envs.
                let env = match grid.env {
                    envs::EnvKind::CartPole => String::new(),
                    other => format!("{other}-"),
                };
                let dir = runs_root.join(format!(
                    "{env}{}-{}-h{h}-s{seed}",
                    algo.name(),
                    grid.preset.name()
                ));
                let config = job_config(algo, h, seed, grid)?;
                let finished = finished(&dir, &config)?;
                jobs.push(Job {
                    dir,
                    config,
                    finished,
                });
            }
        }
    }
    jobs.sort_by_key(|j| {
        (
            !j.config.algo.is_value_based(),
            std::cmp::Reverse(j.config.hidden),
        )
    });
    let start = Instant::now();
    let next = AtomicUsize::new(0);
    let done = AtomicUsize::new(0);
    let failures: Mutex<Vec<String>> = Mutex::new(Vec::new());
    let bar = std::io::stderr().is_terminal().then(|| {
        let bar = ProgressBar::new(jobs.len() as u64);
        bar.set_style(
            ProgressStyle::with_template(
                "{elapsed_precise} [{bar:30}] {pos}/{len} runs (eta {eta})",
            )
            .unwrap_or_else(|_| ProgressStyle::default_bar())
            .progress_chars("=> "),
        );
        bar
    });
    tracing::info!(runs = jobs.len(), workers = grid.jobs, out = %grid.out.display(), "reproducing");
    std::thread::scope(|scope| {
        for _ in 0..grid.jobs.max(1) {
            scope.spawn(|| {
                loop {
                    let i = next.fetch_add(1, Ordering::Relaxed);
                    let Some(job) = jobs.get(i) else { break };
                    if let Err(e) = run_job(job) {
                        failures
                            .lock()
                            .unwrap_or_else(|p| p.into_inner())
                            .push(format!("{}: {e:#}", job.dir.display()));
                    }
                    let finished = done.fetch_add(1, Ordering::Relaxed) + 1;
                    match &bar {
                        Some(bar) => bar.set_position(finished as u64),
                        None => {
                            if finished.is_multiple_of(10) || finished == jobs.len() {
                                tracing::info!(
                                    finished,
                                    runs = jobs.len(),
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
    let wall_s = start.elapsed().as_secs_f64();
    let dirs: Vec<PathBuf> = jobs.iter().map(|j| j.dir.clone()).collect();
    report(&dirs, &grid.out, grid.band)?;
    roles::say!(
        "reproduce: {} runs in {wall_s:.1} s with {} workers; report in {}",
        jobs.len(),
        grid.jobs,
        grid.out.display()
    );
    Ok(())
}

pub fn report(dirs: &[PathBuf], out: &Path, band: f64) -> anyhow::Result<()> {
    anyhow::ensure!(!dirs.is_empty(), "no run directories given");
    let runs = dirs
        .iter()
        .map(|d| report::load_run(d))
        .collect::<anyhow::Result<Vec<_>>>()?;
    let groups = report::group_runs(&runs, band)?;
    let written = report::write_report(&groups, out)?;
    roles::stdout::text(&report::table_md(&groups));
    for path in written {
        roles::say!("wrote {}", path.display());
    }
    Ok(())
}
