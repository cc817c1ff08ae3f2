//! From episode logs to the chapter's Table 10.6, statistics across seeds and learning curves.
//!
//! - [`metrics`]: mean/max reward, the smoothed learning curve, rise and settling time, median,
//!   IQM, bootstrap intervals;
//! - [`plot`]: figures like the chapter's 10.7 (value-based) and 10.8 (policy-based) as SVG and PNG.
//!
//! A report reads run directories (`summary.json` + `episodes.jsonl`), groups them by
//! (algorithm, preset, hidden), and writes `table.csv`, `table.md`, `curves.csv` and the figures.
//! It knows the file formats, not the code that wrote them.

pub mod metrics;
pub mod plot;

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::fs;
use std::path::{Path, PathBuf};

use anyhow::{Context, bail};

use crate::metrics::{
    DEFAULT_BAND, SMOOTHING, bootstrap_ci, iqm, mean_curve, median, median_with_unsolved,
    rise_time, settling_time, trailing_mean,
};
use crate::plot::{Chart, PALETTE, Series};

/// The chapter's algorithms in its table's order, with its names.
pub const ALGOS: [(&str, &str); 7] = [
    ("dqn", "DQN"),
    ("per", "DQN + Per"),
    ("ddqn", "DDQN"),
    ("d3qn", "D3QN"),
    ("reinforce", "Reinforce"),
    ("a3c", "A3C"),
    ("a2c", "A2C"),
];

/// The chapter's Table 10.6: (algo, hidden, mean reward, max reward, rise time, settling time).
pub const PAPER_TABLE: [(&str, usize, f64, f64, u32, u32); 21] = [
    ("dqn", 24, 112.64, 500.0, 114, 140),
    ("dqn", 32, 86.79, 500.0, 83, 100),
    ("dqn", 64, 179.02, 500.0, 141, 180),
    ("per", 24, 137.47, 500.0, 232, 300),
    ("per", 32, 147.57, 500.0, 161, 430),
    ("per", 64, 206.34, 500.0, 250, 300),
    ("ddqn", 24, 140.30, 500.0, 108, 180),
    ("ddqn", 32, 207.12, 500.0, 46, 80),
    ("ddqn", 64, 191.64, 500.0, 99, 180),
    ("d3qn", 24, 122.02, 500.0, 120, 320),
    ("d3qn", 32, 201.04, 500.0, 99, 280),
    ("d3qn", 64, 244.09, 500.0, 125, 400),
    ("reinforce", 24, 126.43, 500.0, 364, 450),
    ("reinforce", 32, 120.02, 500.0, 293, 450),
    ("reinforce", 64, 102.50, 500.0, 250, 355),
    ("a3c", 24, 156.62, 500.0, 257, 430),
    ("a3c", 32, 191.50, 500.0, 244, 255),
    ("a3c", 64, 161.17, 500.0, 240, 500),
    ("a2c", 24, 130.35, 500.0, 202, 440),
    ("a2c", 32, 101.45, 500.0, 191, 379),
    ("a2c", 64, 179.44, 500.0, 78, 260),
];

/// One run as a report sees it.
#[derive(Debug, Clone, PartialEq)]
pub struct RunLog {
    /// Where it was read from.
    pub dir: PathBuf,
    /// Algorithm name.
    pub algo: String,
    /// Preset name.
    pub preset: String,
    /// Hidden width.
    pub hidden: usize,
    /// Seed.
    pub seed: u64,
    /// Episode returns in order.
    pub returns: Vec<f64>,
    /// Episodes to solve (None: never).
    pub solved_episode: Option<f64>,
    /// Env steps to solve.
    pub solved_env_steps: Option<f64>,
    /// Seconds to solve.
    pub solved_wall_s: Option<f64>,
    /// Mean greedy evaluation return.
    pub eval_return_mean: Option<f64>,
}

/// Reads a run directory through the run files' schema (`runfiles`).
pub fn load_run(dir: &Path) -> anyhow::Result<RunLog> {
    let summary_path = dir.join(runfiles::SUMMARY);
    let text = fs::read_to_string(&summary_path).with_context(|| {
        format!(
            "{} is not a finished run (cannot read {})",
            dir.display(),
            runfiles::SUMMARY
        )
    })?;
    let summary: runfiles::Summary = serde_json::from_str(&text)
        .with_context(|| format!("{} is not a run's summary", summary_path.display()))?;
    let episodes_path = dir.join(runfiles::EPISODES);
    let text = fs::read_to_string(&episodes_path)
        .with_context(|| format!("cannot read {}", episodes_path.display()))?;
    let episodes = runfiles::parse_episodes(&text)
        .with_context(|| format!("reading {}", episodes_path.display()))?;
    Ok(RunLog {
        dir: dir.to_owned(),
        algo: summary.algo,
        preset: summary.preset,
        hidden: summary.hidden,
        seed: summary.seed,
        returns: episodes
            .iter()
            .map(|e| f64::from(e.record.episode_return))
            .collect(),
        solved_episode: summary.solved_episode.map(|v| v as f64),
        solved_env_steps: summary.solved_env_steps.map(|v| v as f64),
        solved_wall_s: summary.solved_wall_s,
        eval_return_mean: Some(summary.eval_return_mean),
    })
}

/// The metrics of one (algorithm, preset, hidden) group.
#[derive(Debug, Clone, PartialEq)]
pub struct GroupReport {
    /// Algorithm name.
    pub algo: String,
    /// Preset name.
    pub preset: String,
    /// Hidden width.
    pub hidden: usize,
    /// Runs (seeds) in the group.
    pub seeds: usize,
    /// Episodes per run used (the shortest run's).
    pub episodes: usize,
    /// Mean of all returns.
    pub mean_reward: f64,
    /// Largest return.
    pub max_reward: f64,
    /// Rise time of the smoothed mean curve.
    pub rise_time: Option<usize>,
    /// Settling time of the smoothed mean curve.
    pub settling_time: Option<usize>,
    /// Runs that solved.
    pub solved_runs: usize,
    /// Median episodes to solve (unsolved counted as never).
    pub solved_episode_median: Option<f64>,
    /// Median env steps to solve.
    pub solved_env_steps_median: Option<f64>,
    /// Median seconds to solve.
    pub solved_wall_s_median: Option<f64>,
    /// Median evaluation return.
    pub eval_return_median: Option<f64>,
    /// IQM of the per-run mean returns.
    pub mean_reward_iqm: f64,
    /// 95 % bootstrap interval of the mean of per-run mean returns.
    pub mean_reward_ci: (f64, f64),
    /// The smoothed mean learning curve.
    pub curve: Vec<f64>,
    /// Per episode, the smallest smoothed per-run curve.
    pub curve_low: Vec<f64>,
    /// Per episode, the largest smoothed per-run curve.
    pub curve_high: Vec<f64>,
}

/// Metrics of a group of runs of one (algorithm, preset, hidden); `band` is the settling band.
pub fn group_report(runs: &[&RunLog], band: f64) -> anyhow::Result<GroupReport> {
    let first = runs.first().context("a group needs at least one run")?;
    let series: Vec<Vec<f64>> = runs.iter().map(|r| r.returns.clone()).collect();
    let episodes = series.iter().map(Vec::len).min().unwrap_or(0);
    if episodes == 0 {
        bail!("run {} has no episodes", first.dir.display());
    }
    let truncated: Vec<Vec<f64>> = series.iter().map(|s| s[..episodes].to_vec()).collect();
    let all: Vec<f64> = truncated.iter().flatten().copied().collect();
    let mean_reward = all.iter().sum::<f64>() / all.len() as f64;
    let max_reward = all.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    let curve = trailing_mean(&mean_curve(&truncated), SMOOTHING);
    let smoothed: Vec<Vec<f64>> = truncated
        .iter()
        .map(|s| trailing_mean(s, SMOOTHING))
        .collect();
    let curve_low = (0..episodes)
        .map(|i| smoothed.iter().map(|s| s[i]).fold(f64::INFINITY, f64::min))
        .collect();
    let curve_high = (0..episodes)
        .map(|i| {
            smoothed
                .iter()
                .map(|s| s[i])
                .fold(f64::NEG_INFINITY, f64::max)
        })
        .collect();
    let per_run_means: Vec<f64> = truncated
        .iter()
        .map(|s| s.iter().sum::<f64>() / s.len() as f64)
        .collect();
    let evals: Vec<f64> = runs.iter().filter_map(|r| r.eval_return_mean).collect();
    Ok(GroupReport {
        algo: first.algo.clone(),
        preset: first.preset.clone(),
        hidden: first.hidden,
        seeds: runs.len(),
        episodes,
        mean_reward,
        max_reward,
        rise_time: rise_time(&curve),
        settling_time: settling_time(&curve, band),
        solved_runs: runs.iter().filter(|r| r.solved_episode.is_some()).count(),
        solved_episode_median: median_with_unsolved(
            &runs.iter().map(|r| r.solved_episode).collect::<Vec<_>>(),
        ),
        solved_env_steps_median: median_with_unsolved(
            &runs.iter().map(|r| r.solved_env_steps).collect::<Vec<_>>(),
        ),
        solved_wall_s_median: median_with_unsolved(
            &runs.iter().map(|r| r.solved_wall_s).collect::<Vec<_>>(),
        ),
        eval_return_median: median(&evals),
        mean_reward_iqm: iqm(&per_run_means).unwrap_or(mean_reward),
        mean_reward_ci: bootstrap_ci(&per_run_means, 2000).unwrap_or((mean_reward, mean_reward)),
        curve,
        curve_low,
        curve_high,
    })
}

fn algo_rank(algo: &str) -> usize {
    ALGOS
        .iter()
        .position(|(a, _)| *a == algo)
        .unwrap_or(ALGOS.len())
}

/// Display name of an algorithm.
pub fn paper_name(algo: &str) -> &str {
    ALGOS
        .iter()
        .find(|(a, _)| *a == algo)
        .map_or(algo, |(_, n)| n)
}

/// Groups runs by (algorithm, preset, hidden), in the chapter's order.
pub fn group_runs(runs: &[RunLog], band: f64) -> anyhow::Result<Vec<GroupReport>> {
    let mut groups: BTreeMap<(usize, String, String, usize), Vec<&RunLog>> = BTreeMap::new();
    for run in runs {
        groups
            .entry((
                algo_rank(&run.algo),
                run.algo.clone(),
                run.preset.clone(),
                run.hidden,
            ))
            .or_default()
            .push(run);
    }
    groups.values().map(|g| group_report(g, band)).collect()
}

fn opt(v: Option<f64>, digits: usize) -> String {
    v.map_or(String::new(), |x| format!("{x:.digits$}"))
}

fn opt_usize(v: Option<usize>) -> String {
    v.map_or(String::new(), |x| x.to_string())
}

/// `table.csv`.
pub fn table_csv(groups: &[GroupReport]) -> String {
    let mut s = String::from(
        "algo,preset,hidden,seeds,episodes,mean_reward,max_reward,rise_time,settling_time,solved_episode_median,solved_env_steps_median,solved_wall_s_median,eval_return_median\n",
    );
    for g in groups {
        let _ = writeln!(
            s,
            "{},{},{},{},{},{:.2},{:.0},{},{},{},{},{},{}",
            g.algo,
            g.preset,
            g.hidden,
            g.seeds,
            g.episodes,
            g.mean_reward,
            g.max_reward,
            opt_usize(g.rise_time),
            opt_usize(g.settling_time),
            opt(g.solved_episode_median, 1),
            opt(g.solved_env_steps_median, 0),
            opt(g.solved_wall_s_median, 3),
            opt(g.eval_return_median, 1),
        );
    }
    s
}

/// `table.md`: the chapter's Table 10.6 beside ours.
pub fn table_md(groups: &[GroupReport]) -> String {
    let mut s = String::from(
        "| Method | Hidden | Preset | Seeds | Mean reward (chapter / ours) | IQM [95 % CI] of run means | Max reward (chapter / ours) | Rise time (chapter / ours) | Settling time (chapter / ours) | Solved runs | Median episodes to solve |\n|---|---|---|---|---|---|---|---|---|---|---|\n",
    );
    for g in groups {
        let paper = PAPER_TABLE
            .iter()
            .find(|(a, h, ..)| *a == g.algo && *h == g.hidden);
        let (pm, px, pr, ps) = paper.map_or(
            (
                "–".to_owned(),
                "–".to_owned(),
                "–".to_owned(),
                "–".to_owned(),
            ),
            |p| {
                (
                    format!("{:.2}", p.2),
                    format!("{:.0}", p.3),
                    p.4.to_string(),
                    p.5.to_string(),
                )
            },
        );
        let dash = |v: String| if v.is_empty() { "–".to_owned() } else { v };
        let _ = writeln!(
            s,
            "| {} | {} | {} | {} | {pm} / {:.2} | {:.1} [{:.1}, {:.1}] | {px} / {:.0} | {pr} / {} | {ps} / {} | {}/{} | {} |",
            paper_name(&g.algo),
            g.hidden,
            g.preset,
            g.seeds,
            g.mean_reward,
            g.mean_reward_iqm,
            g.mean_reward_ci.0,
            g.mean_reward_ci.1,
            g.max_reward,
            dash(opt_usize(g.rise_time)),
            dash(opt_usize(g.settling_time)),
            g.solved_runs,
            g.seeds,
            dash(opt(g.solved_episode_median, 1)),
        );
    }
    s.push_str(&format!(
        "\nMean reward: mean of all episode returns over all episodes and seeds. Curves: mean over seeds per episode, {SMOOTHING}-episode trailing mean. Rise time: episodes from 10 % to 90 % of the steady state (mean of the curve's last 50 points). Settling time: first episode from which the curve stays within ±{:.0} % of the steady state. Solved: trailing 10-episode mean return ≥ 475; the median counts unsolved runs as never.\n",
        DEFAULT_BAND * 100.0
    ));
    s
}

/// `curves.csv`: the smoothed mean curve and its min–max band per group.
pub fn curves_csv(groups: &[GroupReport]) -> String {
    let mut s = String::from("algo,preset,hidden,episode,mean,low,high\n");
    for g in groups {
        for i in 0..g.curve.len() {
            let _ = writeln!(
                s,
                "{},{},{},{i},{:.3},{:.3},{:.3}",
                g.algo, g.preset, g.hidden, g.curve[i], g.curve_low[i], g.curve_high[i]
            );
        }
    }
    s
}

/// The figures: per preset, the value-based and the policy-based algorithms, each at its best
/// hidden size (largest mean reward). Returns (file stem, chart).
pub fn figures(groups: &[GroupReport]) -> Vec<(String, Chart)> {
    let mut out = Vec::new();
    let mut presets: Vec<&str> = groups.iter().map(|g| g.preset.as_str()).collect();
    presets.sort_unstable();
    presets.dedup();
    let families: [(&str, &str, &[&str]); 2] = [
        (
            "fig_10_7_value_based",
            "value-based",
            &["dqn", "per", "ddqn", "d3qn"],
        ),
        (
            "fig_10_8_policy_based",
            "policy-based",
            &["reinforce", "a3c", "a2c"],
        ),
    ];
    for preset in presets {
        for (stem, family, algos) in families {
            let mut series = Vec::new();
            for (k, algo) in algos.iter().enumerate() {
                let best = groups
                    .iter()
                    .filter(|g| g.preset == preset && g.algo == *algo)
                    .max_by(|a, b| a.mean_reward.total_cmp(&b.mean_reward));
                if let Some(g) = best {
                    series.push(Series {
                        label: format!("{} ({})", paper_name(algo), g.hidden),
                        color: PALETTE[k],
                        mean: g.curve.clone(),
                        low: g.curve_low.clone(),
                        high: g.curve_high.clone(),
                    });
                }
            }
            if series.is_empty() {
                continue;
            }
            let seeds = groups
                .iter()
                .filter(|g| g.preset == preset)
                .map(|g| g.seeds)
                .max()
                .unwrap_or(0);
            out.push((
                format!("{stem}_{preset}"),
                Chart {
                    title: format!("{family} algorithms, {preset} preset, mean of {seeds} seeds (band: min-max)"),
                    x_label: "episode".to_owned(),
                    y_label: "return".to_owned(),
                    y_max: 520.0,
                    series,
                },
            ));
        }
    }
    out
}

/// Writes every report file for `groups` into `out`; returns the paths written.
pub fn write_report(groups: &[GroupReport], out: &Path) -> anyhow::Result<Vec<PathBuf>> {
    fs::create_dir_all(out).with_context(|| format!("cannot create {}", out.display()))?;
    let mut written = Vec::new();
    let mut put = |name: &str, bytes: &[u8]| -> anyhow::Result<()> {
        let path = out.join(name);
        fs::write(&path, bytes).with_context(|| format!("cannot write {}", path.display()))?;
        written.push(path);
        Ok(())
    };
    put("table.csv", table_csv(groups).as_bytes())?;
    put("table.md", table_md(groups).as_bytes())?;
    put("curves.csv", curves_csv(groups).as_bytes())?;
    for (stem, chart) in figures(groups) {
        put(&format!("{stem}.svg"), plot::render_svg(&chart).as_bytes())?;
        put(&format!("{stem}.png"), &plot::render_png(&chart)?)?;
    }
    Ok(written)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn run(algo: &str, hidden: usize, seed: u64, returns: Vec<f64>) -> RunLog {
        RunLog {
            dir: PathBuf::from(format!("{algo}-{seed}")),
            algo: algo.to_owned(),
            preset: "paper".to_owned(),
            hidden,
            seed,
            solved_episode: None,
            solved_env_steps: None,
            solved_wall_s: None,
            eval_return_mean: Some(500.0),
            returns,
        }
    }

    #[test]
    fn groups_tables_and_figures() {
        let runs = vec![
            run(
                "ddqn",
                32,
                0,
                (0..200).map(|i| (i as f64 * 5.0).min(500.0)).collect(),
            ),
            run(
                "ddqn",
                32,
                1,
                (0..200).map(|i| (i as f64 * 5.0).min(500.0)).collect(),
            ),
            run("a2c", 64, 0, vec![20.0; 200]),
        ];
        let groups = group_runs(&runs, DEFAULT_BAND).expect("groups");
        assert_eq!(groups.len(), 2);
        assert_eq!(groups[0].algo, "ddqn", "chapter order: DDQN before A2C");
        assert_eq!(groups[0].seeds, 2);
        assert_eq!(groups[0].max_reward, 500.0);
        let csv = table_csv(&groups);
        assert_eq!(csv.lines().count(), 3);
        assert!(
            csv.lines()
                .nth(1)
                .expect("row")
                .starts_with("ddqn,paper,32,2,200,")
        );
        let md = table_md(&groups);
        assert!(md.contains("| DDQN | 32 | paper | 2 | 207.12 / "), "{md}");
        let figs = figures(&groups);
        assert_eq!(figs.len(), 2);
        let dir = tempfile::tempdir().expect("tempdir");
        let written = write_report(&groups, dir.path()).expect("written");
        assert_eq!(written.len(), 3 + 4);
    }
}
