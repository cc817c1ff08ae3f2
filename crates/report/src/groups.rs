//! Runs grouped by (env, algorithm, preset, hidden) in the chapter's order, and each group's
//! metrics across seeds.

use std::collections::BTreeMap;

use anyhow::{Context, bail};

use crate::LoadedRun;
use crate::metrics::{
    SMOOTHING, bootstrap_ci, bootstrap_ci_of, iqm, mean_curve, median, median_with_unsolved,
    rise_time, settling_time, trailing_mean,
};

/// The chapter's algorithms in its table's order, with its names; then PPO and IMPALA (not in
/// the chapter).
pub const ALGOS: [(&str, &str); 9] = [
    ("dqn", "DQN"),
    ("per", "DQN + Per"),
    ("ddqn", "DDQN"),
    ("d3qn", "D3QN"),
    ("reinforce", "Reinforce"),
    ("a3c", "A3C"),
    ("a2c", "A2C"),
    ("ppo", "PPO"),
    ("impala", "IMPALA"),
];

/// The metrics of one (env, algorithm, preset, hidden) group.
#[derive(Debug, Clone, PartialEq)]
pub struct GroupReport {
    /// The env.
    pub env: envs::EnvKind,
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
    /// Median evaluation return of the final params.
    pub eval_return_median: Option<f64>,
    /// The evaluation curve: per episode index, the mean over seeds of each run's latest
    /// evaluation during training (held from its first before it), with the min and max over
    /// seeds; none unless every run of the group evaluated.
    pub eval_curve: Option<[Vec<f64>; 3]>,
    /// Median evaluation return of the best evaluated params (none: no run evaluated during
    /// training).
    pub best_eval_return_median: Option<f64>,
    /// IQM of the per-run mean returns.
    pub mean_reward_iqm: f64,
    /// 95 % bootstrap interval of the mean of per-run mean returns.
    pub mean_reward_ci: (f64, f64),
    /// 95 % bootstrap interval of the IQM of per-run mean returns (the table's column: an
    /// interval beside a statistic is that statistic's own).
    pub mean_reward_iqm_ci: (f64, f64),
    /// The smoothed mean learning curve.
    pub curve: Vec<f64>,
    /// Per episode, the smallest smoothed per-run curve.
    pub curve_low: Vec<f64>,
    /// Per episode, the largest smoothed per-run curve.
    pub curve_high: Vec<f64>,
    /// Every run follows the chapter's protocol (500 episodes, no early stop), so the row may
    /// stand beside the chapter's.
    pub follows_the_chapter: bool,
}

/// Metrics of a group of runs of one (algorithm, preset, hidden); `band` is the settling band.
/// Runs that cannot make one row are refused by name ([`check_group`]).
pub fn group_report(runs: &[&LoadedRun], band: f64) -> anyhow::Result<GroupReport> {
    let first = runs.first().context("a group needs at least one run")?;
    check_group(runs)?;
    let series: Vec<Vec<f64>> = runs.iter().map(|r| r.returns.clone()).collect();
    let episodes = first.returns.len();
    if episodes == 0 {
        bail!("run {} has no episodes", first.dir.display());
    }
    let all: Vec<f64> = series.iter().flatten().copied().collect();
    let mean_reward = all.iter().sum::<f64>() / all.len() as f64;
    let max_reward = all.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    let curve = trailing_mean(&mean_curve(&series), SMOOTHING);
    let smoothed: Vec<Vec<f64>> = series.iter().map(|s| trailing_mean(s, SMOOTHING)).collect();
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
    let per_run_means: Vec<f64> = series
        .iter()
        .map(|s| s.iter().sum::<f64>() / s.len() as f64)
        .collect();
    let evals: Vec<f64> = runs.iter().filter_map(|r| r.eval_return_mean).collect();
    let best_evals: Vec<f64> = runs
        .iter()
        .filter_map(|r| r.best_eval_return_mean)
        .collect();
    let floor = return_floor(first.env);
    Ok(GroupReport {
        env: first.env,
        algo: first.algo.clone(),
        preset: first.preset.clone(),
        hidden: first.hidden,
        seeds: runs.len(),
        follows_the_chapter: runs.iter().all(|r| r.follows_the_chapter()),
        episodes,
        mean_reward,
        max_reward,
        rise_time: rise_time(&curve, floor),
        settling_time: settling_time(&curve, band, floor),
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
        eval_curve: eval_curve(runs, episodes),
        best_eval_return_median: median(&best_evals),
        mean_reward_iqm: iqm(&per_run_means).unwrap_or(mean_reward),
        mean_reward_ci: bootstrap_ci(&per_run_means, 2000).unwrap_or((mean_reward, mean_reward)),
        mean_reward_iqm_ci: bootstrap_ci_of(&per_run_means, 2000, |v| {
            iqm(v).unwrap_or(mean_reward)
        })
        .unwrap_or((mean_reward, mean_reward)),
        curve,
        curve_low,
        curve_high,
    })
}

/// The lowest return `env` has, or 0 if that is higher: the level rise and settling times are
/// measured from (CartPole's 0 keeps the chapter's definitions; Acrobot −500, MountainCar −200).
pub fn return_floor(env: envs::EnvKind) -> f64 {
    f64::from(env.return_range().0).min(0.0)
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

/// Refuses a group whose runs cannot make one row: the same seed twice (two backends of one
/// seed are not two seeds), configs that differ beyond the seed, or runs of different lengths
/// (the metrics average episode by episode). The message names the runs.
fn check_group(runs: &[&LoadedRun]) -> anyhow::Result<()> {
    let Some(first) = runs.first() else {
        return Ok(());
    };
    let what = format!(
        "{} on {} ({} preset, hidden {})",
        first.algo,
        first.env.gym_id(),
        first.preset,
        first.hidden
    );
    let list = |runs: &[&LoadedRun], describe: &dyn Fn(&LoadedRun) -> String| {
        runs.iter()
            .map(|r| format!("{} ({})", r.dir.display(), describe(r)))
            .collect::<Vec<_>>()
            .join(", ")
    };
    let mut by_seed: BTreeMap<u64, Vec<&LoadedRun>> = BTreeMap::new();
    for r in runs {
        by_seed.entry(r.seed).or_default().push(r);
    }
    if let Some((seed, twice)) = by_seed.iter().find(|(_, rs)| rs.len() > 1) {
        bail!(
            "{what}: seed {seed} appears {} times — {}; a row's runs are its seeds: report one of them",
            twice.len(),
            list(twice, &|r| format!("{} backend", r.backend))
        );
    }
    let known: Vec<&LoadedRun> = runs
        .iter()
        .copied()
        .filter(|r| !r.setup_hash.is_empty())
        .collect();
    if known.iter().any(|r| r.setup_hash != known[0].setup_hash) {
        bail!(
            "{what}: runs of different configs (not only their seeds) — {}; report them apart",
            list(&known, &|r| format!("setup {}", r.setup_hash))
        );
    }
    if runs.iter().any(|r| r.returns.len() != first.returns.len()) {
        bail!(
            "{what}: runs of different lengths — {}; the metrics compare runs episode by episode: \
             report them apart, or continue an interrupted run with `train --resume`",
            list(runs, &LoadedRun::describe_length)
        );
    }
    Ok(())
}

/// Groups runs by (env, algorithm, preset, hidden), in the chapter's order within an env; a
/// group whose runs cannot make one row is refused ([`check_group`]).
pub fn group_runs(runs: &[LoadedRun], band: f64) -> anyhow::Result<Vec<GroupReport>> {
    type Key = (usize, usize, String, String, usize);
    let mut groups: BTreeMap<Key, Vec<&LoadedRun>> = BTreeMap::new();
    for run in runs {
        let env_rank = envs::EnvKind::all()
            .iter()
            .position(|&e| e == run.env)
            .unwrap_or(0);
        groups
            .entry((
                env_rank,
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

/// Each run's latest evaluation at every episode index below `episodes` (held from the first
/// before it), then their mean, min and max across runs; none unless every run evaluated.
fn eval_curve(runs: &[&LoadedRun], episodes: usize) -> Option<[Vec<f64>; 3]> {
    if runs.is_empty() || runs.iter().any(|r| r.evaluations.is_empty()) {
        return None;
    }
    let held: Vec<Vec<f64>> = runs
        .iter()
        .map(|r| {
            let mut k = 0;
            let mut value = r.evaluations[0].1;
            (0..episodes as u64)
                .map(|e| {
                    while k < r.evaluations.len() && r.evaluations[k].0 <= e {
                        value = r.evaluations[k].1;
                        k += 1;
                    }
                    value
                })
                .collect()
        })
        .collect();
    let at = |i: usize| held.iter().map(move |h| h[i]);
    let n = held.len() as f64;
    Some([
        (0..episodes).map(|i| at(i).sum::<f64>() / n).collect(),
        (0..episodes)
            .map(|i| at(i).fold(f64::INFINITY, f64::min))
            .collect(),
        (0..episodes)
            .map(|i| at(i).fold(f64::NEG_INFINITY, f64::max))
            .collect(),
    ])
}

#[cfg(test)]
mod eval_curve_tests {
    use super::*;

    #[test]
    fn the_latest_evaluation_is_held_and_averaged_over_runs() {
        let run = |evaluations: Vec<(u64, f64)>| LoadedRun {
            dir: std::path::PathBuf::new(),
            env: envs::EnvKind::CartPole,
            algo: "a2c".into(),
            preset: "tuned".into(),
            hidden: 32,
            seed: 0,
            returns: vec![1.0; 6],
            env_steps: 6,
            solved_episode: None,
            solved_env_steps: None,
            solved_wall_s: None,
            eval_return_mean: None,
            best_eval_return_mean: None,
            stop_on_eval: None,
            evaluations,
            stopped_early: false,
            until_solved: false,
            setup_hash: String::new(),
            backend: "local".into(),
        };
        let (a, b) = (run(vec![(2, 10.0), (4, 30.0)]), run(vec![(1, 20.0)]));
        let [mean, low, high] = eval_curve(&[&a, &b], 6).expect("both evaluated");
        assert_eq!(mean, [15.0, 15.0, 15.0, 15.0, 25.0, 25.0]);
        assert_eq!(low, [10.0, 10.0, 10.0, 10.0, 20.0, 20.0]);
        assert_eq!(high, [20.0, 20.0, 20.0, 20.0, 30.0, 30.0]);
        assert!(eval_curve(&[&run(vec![])], 6).is_none());
    }
}
