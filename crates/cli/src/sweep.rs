//! `fulcrum sweep`: every point of a sweep file ([`crate::sweep_grid`]) on the same seeds, with
//! the local backend, one run per worker, then one table row per point.
//!
//! Runs go to `OUT/runs/<point>-s<seed>/` (the point's directory name comes from its label, so a
//! sweep run again finds its finished runs whatever order its points are in, and one grown by an
//! axis value runs only the new points); each point's keys are written as a config file,
//! `OUT/configs/<point>.toml`, which `train --config` takes as it is. The table is
//! `OUT/sweep.md` and `OUT/sweep.csv`, and printed.
//!
//! The protocol is the chapter's by default (every run to its budget, so mean reward, rise and
//! settling are defined; the episode each run solved at is known all the same), or
//! `--until-solved` (each run ends when solved: time and env steps to solve only, in less time).

use std::fmt::Write as _;
use std::fs;
use std::path::{Path, PathBuf};
use std::time::Instant;

use crate::sweep_grid::{Point, SweepGrid};
use anyhow::{Context, bail};
use clap::ValueEnum;
use report::metrics::{median, median_with_unsolved};
use rundir::config_file::{self, Overrides};
use rundir::run_log::EndsEarly;

use crate::local_runs::{self, LocalRun};

/// The column a sweep's table is ordered by.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum RankBy {
    /// Mean return over every episode of every run, highest first (the chapter's "mean reward").
    Mean,
    /// Most runs solved, then the fewest episodes to solve (median, an unsolved run as never).
    Episodes,
    /// Most runs solved, then the fewest env steps to solve.
    EnvSteps,
    /// Most runs solved, then the fewest seconds to solve.
    Seconds,
    /// Greedy return of the final params (median over runs), highest first.
    Final,
    /// Greedy return of the best evaluated params (median over runs), highest first.
    Best,
}

/// What `sweep` was asked for.
#[derive(Debug, Clone)]
pub struct Sweep {
    pub file: PathBuf,
    pub out: PathBuf,
    pub seeds: std::ops::Range<u64>,
    pub jobs: usize,
    pub until_solved: bool,
    /// Points to run (their indices, from 1); none: all.
    pub points: Option<Vec<usize>>,
    /// The table's order; none: mean reward, or env steps to solve with `--until-solved`.
    pub rank_by: Option<RankBy>,
    pub band: f64,
}

/// The chapter's metrics of a point whose runs went to their budget.
#[derive(Debug, Clone, Copy)]
struct Chapter {
    mean: f64,
    ci: (f64, f64),
    rise: Option<usize>,
    settling: Option<usize>,
}

/// One point's row.
#[derive(Debug, Clone)]
struct Row {
    point: Point,
    seeds: usize,
    solved: usize,
    episodes_to_solve: Option<f64>,
    env_steps_to_solve: Option<f64>,
    seconds_to_solve: Option<f64>,
    /// Median env steps of a whole run.
    env_steps: f64,
    chapter: Option<Chapter>,
    final_greedy: Option<f64>,
    best_greedy: Option<f64>,
}

fn row(point: Point, dirs: &[PathBuf], until_solved: bool, band: f64) -> anyhow::Result<Row> {
    let runs = dirs
        .iter()
        .map(|d| report::load_run(d))
        .collect::<anyhow::Result<Vec<_>>>()?;
    let of = |field: fn(&report::LoadedRun) -> Option<f64>| {
        median_with_unsolved(&runs.iter().map(field).collect::<Vec<_>>())
    };
    let chapter = if until_solved {
        None
    } else {
        let refs: Vec<&report::LoadedRun> = runs.iter().collect();
        let g = report::group_report(&refs, band)
            .with_context(|| format!("point {} ({})", point.index, point.label))?;
        Some(Chapter {
            mean: g.mean_reward,
            ci: g.mean_reward_ci,
            rise: g.rise_time,
            settling: g.settling_time,
        })
    };
    let steps: Vec<f64> = runs.iter().map(|r| r.env_steps as f64).collect();
    let finals: Vec<f64> = runs.iter().filter_map(|r| r.eval_return_mean).collect();
    let bests: Vec<f64> = runs
        .iter()
        .filter_map(|r| r.best_eval_return_mean)
        .collect();
    Ok(Row {
        seeds: runs.len(),
        solved: runs.iter().filter(|r| r.solved_episode.is_some()).count(),
        // Episodes are counted from 1 here, as `bench solve` does.
        episodes_to_solve: of(|r| r.solved_episode.map(|e| e + 1.0)),
        env_steps_to_solve: of(|r| r.solved_env_steps),
        seconds_to_solve: of(|r| r.solved_wall_s),
        env_steps: median(&steps).unwrap_or(0.0),
        chapter,
        final_greedy: median(&finals),
        best_greedy: median(&bests),
        point,
    })
}

/// Orders rows best first by `rank` (ties: the grid's order).
fn rank(rows: &mut [Row], rank: RankBy) {
    let fewest = |v: Option<f64>| v.unwrap_or(f64::INFINITY);
    let most = |v: Option<f64>| -v.unwrap_or(f64::NEG_INFINITY);
    rows.sort_by(|a, b| {
        let key = |r: &Row| -> (i64, f64) {
            match rank {
                RankBy::Mean => (0, most(r.chapter.map(|c| c.mean))),
                RankBy::Episodes => (-(r.solved as i64), fewest(r.episodes_to_solve)),
                RankBy::EnvSteps => (-(r.solved as i64), fewest(r.env_steps_to_solve)),
                RankBy::Seconds => (-(r.solved as i64), fewest(r.seconds_to_solve)),
                RankBy::Final => (0, most(r.final_greedy)),
                RankBy::Best => (0, most(r.best_greedy)),
            }
        };
        let (ka, kb) = (key(a), key(b));
        ka.0.cmp(&kb.0)
            .then(ka.1.total_cmp(&kb.1))
            .then(a.point.index.cmp(&b.point.index))
    });
}

fn opt(v: Option<f64>, digits: usize) -> String {
    v.map_or_else(|| "–".to_owned(), |x| format!("{x:.digits$}"))
}

fn opt_usize(v: Option<usize>) -> String {
    v.map_or_else(|| "–".to_owned(), |x| x.to_string())
}

fn csv_opt(v: Option<f64>, digits: usize) -> String {
    v.map_or_else(String::new, |x| format!("{x:.digits$}"))
}

fn table_md(rows: &[Row], heading: &str) -> String {
    let mut s = format!("{heading}\n\n");
    s.push_str(
        "| # | point | solved | median episodes to solve | median env steps to solve | median s to solve | mean reward [95 % CI] | rise | settling | env steps a run | greedy final / best |\n|---|---|---|---|---|---|---|---|---|---|---|\n",
    );
    for r in rows {
        let chapter = r.chapter.map_or_else(
            || ("–".to_owned(), "–".to_owned(), "–".to_owned()),
            |c| {
                (
                    format!("{:.1} [{:.1}, {:.1}]", c.mean, c.ci.0, c.ci.1),
                    opt_usize(c.rise),
                    opt_usize(c.settling),
                )
            },
        );
        let _ = writeln!(
            s,
            "| {} | {} | {}/{} | {} | {} | {} | {} | {} | {} | {:.0} | {} / {} |",
            r.point.index,
            r.point.label,
            r.solved,
            r.seeds,
            opt(r.episodes_to_solve, 1),
            opt(r.env_steps_to_solve, 0),
            opt(r.seconds_to_solve, 3),
            chapter.0,
            chapter.1,
            chapter.2,
            r.env_steps,
            opt(r.final_greedy, 1),
            opt(r.best_greedy, 1),
        );
    }
    s
}

fn csv_field(text: &str) -> String {
    if text.contains([',', '"', '\n']) {
        format!("\"{}\"", text.replace('"', "\"\""))
    } else {
        text.to_owned()
    }
}

fn table_csv(rows: &[Row]) -> String {
    let mut s = String::from(
        "rank,point,label,config,seeds,solved,episodes_to_solve_median,env_steps_to_solve_median,seconds_to_solve_median,mean_reward,mean_reward_ci_low,mean_reward_ci_high,rise_time,settling_time,env_steps_median,final_greedy_median,best_greedy_median\n",
    );
    for (i, r) in rows.iter().enumerate() {
        let c = r.chapter;
        let _ = writeln!(
            s,
            "{},{},{},{},{},{},{},{},{},{},{},{},{},{},{:.0},{},{}",
            i + 1,
            r.point.index,
            csv_field(&r.point.label),
            csv_field(&format!("configs/{}.toml", r.point.dir_name())),
            r.seeds,
            r.solved,
            csv_opt(r.episodes_to_solve, 1),
            csv_opt(r.env_steps_to_solve, 0),
            csv_opt(r.seconds_to_solve, 3),
            csv_opt(c.map(|c| c.mean), 2),
            csv_opt(c.map(|c| c.ci.0), 2),
            csv_opt(c.map(|c| c.ci.1), 2),
            c.and_then(|c| c.rise)
                .map_or(String::new(), |v| v.to_string()),
            c.and_then(|c| c.settling)
                .map_or(String::new(), |v| v.to_string()),
            r.env_steps,
            csv_opt(r.final_greedy, 1),
            csv_opt(r.best_greedy, 1),
        );
    }
    s
}

fn write_file(path: &Path, text: &str) -> anyhow::Result<()> {
    fs::write(path, text).with_context(|| format!("cannot write {}", path.display()))
}

pub fn sweep(sweep: &Sweep) -> anyhow::Result<()> {
    let text = fs::read_to_string(&sweep.file)
        .with_context(|| format!("cannot read the sweep file {}", sweep.file.display()))?;
    let grid = SweepGrid::parse(&text)
        .with_context(|| format!("in the sweep file {}", sweep.file.display()))?;
    let mut points = grid.points();
    if let Some(chosen) = &sweep.points {
        if let Some(bad) = chosen.iter().find(|&&i| i == 0 || i > points.len()) {
            bail!(
                "--points {bad}: {} has points 1 to {}",
                sweep.file.display(),
                points.len()
            );
        }
        points.retain(|p| chosen.contains(&p.index));
    }
    let rank_by = match sweep.rank_by {
        Some(RankBy::Mean) if sweep.until_solved => bail!(
            "--rank-by mean needs every run to its budget: with --until-solved rank by episodes, env-steps or seconds"
        ),
        Some(r) => r,
        None if sweep.until_solved => RankBy::EnvSteps,
        None => RankBy::Mean,
    };
    let (runs_root, configs) = (sweep.out.join("runs"), sweep.out.join("configs"));
    for dir in [&runs_root, &configs] {
        fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
    }
    let ends_early = EndsEarly {
        when_solved: sweep.until_solved,
        at_eval: None,
    };
    // Every point is resolved, and every existing run checked, before any run starts: a bad
    // value, two points of one config or finished runs of another config stop the sweep here.
    let mut runs = Vec::new();
    let mut seen: Vec<(u64, &Point)> = Vec::new();
    for point in &points {
        // A point's runs differ only in their seed (a sweep file may not set it).
        let config = config_file::resolve_table(point.table.clone(), &Overrides::default())
            .with_context(|| format!("sweep point {} ({})", point.index, point.label))?;
        let name = point.dir_name();
        for seed in sweep.seeds.clone() {
            let dir = runs_root.join(format!("{name}-s{seed}"));
            let run = rl::ValidConfig::new(rl::Config {
                seed,
                ..config.config().clone()
            })?;
            // A sweep compares configs, not tools: no TensorBoard files.
            runs.push(LocalRun::new(dir, run, ends_early, false)?);
        }
        let setup = config.setup_hash();
        if let Some((_, twin)) = seen.iter().find(|(h, _)| *h == setup) {
            bail!(
                "sweep points {} ({}) and {} ({}) are the same config: drop one",
                twin.index,
                twin.label,
                point.index,
                point.label
            );
        }
        seen.push((setup, point));
        write_file(
            &configs.join(format!("{name}.toml")),
            &point.config_file_text(config.actors)?,
        )?;
    }
    let start = Instant::now();
    let reused = runs.iter().filter(|r| r.finished).count();
    tracing::info!(points = points.len(), out = %sweep.out.display(), "sweeping");
    local_runs::run_all(&runs, sweep.jobs)?;
    let wall_s = start.elapsed().as_secs_f64();
    let per_point = sweep.seeds.clone().count();
    let mut rows = points
        .iter()
        .zip(runs.chunks(per_point))
        .map(|(p, runs)| {
            let dirs: Vec<PathBuf> = runs.iter().map(|r| r.dir.clone()).collect();
            row(p.clone(), &dirs, sweep.until_solved, sweep.band)
        })
        .collect::<anyhow::Result<Vec<_>>>()?;
    rank(&mut rows, rank_by);
    let protocol = if sweep.until_solved {
        "each run until solved (--until-solved)"
    } else {
        "each run to its budget"
    };
    let heading = format!(
        "Sweep {}: {} points, seeds {}–{}, {protocol}, ranked by {}; medians count an unsolved run as never; seconds measured with {} runs at once; greedy returns are the final evaluation's mean (100 fresh episodes), median over seeds.",
        sweep.file.display(),
        rows.len(),
        sweep.seeds.start,
        sweep.seeds.end - 1,
        rank_by
            .to_possible_value()
            .map_or("?".to_owned(), |v| v.get_name().to_owned()),
        sweep.jobs,
    );
    let md = table_md(&rows, &heading);
    write_file(&sweep.out.join("sweep.md"), &md)?;
    write_file(&sweep.out.join("sweep.csv"), &table_csv(&rows))?;
    roles::stdout::text(&md);
    roles::say!(
        "sweep: {} runs ({reused} reused) in {wall_s:.1} s with {} workers; table in {}",
        runs.len(),
        sweep.jobs,
        sweep.out.join("sweep.md").display()
    );
    Ok(())
}
