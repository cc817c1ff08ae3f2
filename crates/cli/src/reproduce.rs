//! `fulcrum reproduce` and `fulcrum report`.
//!
//! `reproduce` runs the grid (algorithms × hidden sizes × seeds) with the local backend, one run
//! per worker thread, each into its own run directory under `OUT/runs/`, then writes the report.
//! Finished runs of the same config are reused, so an interrupted reproduction continues where
//! it stopped ([`crate::local_runs`]).

use std::fs;
use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::Context;
use rundir::config_file::{self, Overrides};

use crate::local_runs::{self, LocalRun};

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
fn job_config(
    algo: rl::Algo,
    hidden: usize,
    seed: u64,
    grid: &Grid,
) -> anyhow::Result<rl::ValidConfig> {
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
                // The chapter's protocol: every run to its budget (the best evaluated params
                // are kept and reported beside the final ones all the same).
                jobs.push(LocalRun::new(
                    dir,
                    config,
                    rundir::run_log::EndsEarly::default(),
                    true,
                )?);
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
    tracing::info!(out = %grid.out.display(), "reproducing");
    local_runs::run_all(&jobs, grid.jobs)?;
    let wall_s = start.elapsed().as_secs_f64();
    let dirs: Vec<PathBuf> = jobs.iter().map(|j| j.dir.clone()).collect();
    write_report(&dirs, &grid.out, grid.band)?;
    roles::say!(
        "reproduce: {} runs in {wall_s:.1} s with {} workers; report in {}",
        jobs.len(),
        grid.jobs,
        grid.out.display()
    );
    Ok(())
}

/// `fulcrum report`: the report of `dirs` into `out`, which must not hold a report already (as
/// `render` and `export` refuse an existing output: nothing is overwritten).
pub fn report(dirs: &[PathBuf], out: &Path, band: f64) -> anyhow::Result<()> {
    if let Some(existing) = ["table.md", "table.csv", "curves.csv"]
        .iter()
        .map(|name| out.join(name))
        .find(|path| path.exists())
    {
        anyhow::bail!(
            "{} holds a report already ({} exists): give another --out or remove the report first (nothing is overwritten)",
            out.display(),
            existing.display()
        );
    }
    write_report(dirs, out, band)
}

/// The report of `dirs` into `out` (`reproduce` rewrites its own directory's).
fn write_report(dirs: &[PathBuf], out: &Path, band: f64) -> anyhow::Result<()> {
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
