//! Table 10.6 as CSV and Markdown (beside the chapter's numbers), and the mean curves as CSV.

use std::fmt::Write as _;

use crate::load::CHAPTER_EPISODES;
use crate::metrics::{DEFAULT_BAND, SMOOTHING};
use crate::{GroupReport, paper_name};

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

fn opt(v: Option<f64>, digits: usize) -> String {
    v.map_or(String::new(), |x| format!("{x:.digits$}"))
}

fn opt_usize(v: Option<usize>) -> String {
    v.map_or(String::new(), |x| x.to_string())
}

/// `table.csv`.
pub fn table_csv(groups: &[GroupReport]) -> String {
    let mut s = String::from(
        "env,algo,preset,hidden,seeds,episodes,mean_reward,max_reward,rise_time,settling_time,solved_episode_median,solved_env_steps_median,solved_wall_s_median,eval_return_median,best_eval_return_median,mean_reward_ci_low,mean_reward_ci_high,mean_reward_iqm,mean_reward_iqm_ci_low,mean_reward_iqm_ci_high\n",
    );
    for g in groups {
        let _ = writeln!(
            s,
            "{},{},{},{},{},{},{:.2},{:.0},{},{},{},{},{},{},{},{:.2},{:.2},{:.2},{:.2},{:.2}",
            g.env,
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
            opt(g.best_eval_return_median, 1),
            g.mean_reward_ci.0,
            g.mean_reward_ci.1,
            g.mean_reward_iqm,
            g.mean_reward_iqm_ci.0,
            g.mean_reward_iqm_ci.1,
        );
    }
    s
}

/// `table.md`: the chapter's Table 10.6 beside ours.
pub fn table_md(groups: &[GroupReport]) -> String {
    let mut s = String::from(
        "| Method | Hidden | Preset | Seeds | Mean reward (chapter / ours) | IQM [95 % CI] of run means | Max reward (chapter / ours) | Rise time (chapter / ours) | Settling time (chapter / ours) | Solved runs | Median episodes to solve | Greedy return, final / best params (median) |\n|---|---|---|---|---|---|---|---|---|---|---|---|\n",
    );
    for g in groups {
        // The chapter's numbers stand beside runs of its protocol only.
        let paper = PAPER_TABLE
            .iter()
            .find(|(a, h, ..)| *a == g.algo && *h == g.hidden)
            .filter(|_| g.follows_the_chapter);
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
        let method = if g.env == envs::EnvKind::CartPole {
            paper_name(&g.algo).to_owned()
        } else {
            format!("{} ({})", paper_name(&g.algo), g.env.gym_id())
        };
        let _ = writeln!(
            s,
            "| {method} | {} | {} | {} | {pm} / {:.2} | {:.1} [{:.1}, {:.1}] | {px} / {:.0} | {pr} / {} | {ps} / {} | {}/{} | {} | {} / {} |",
            g.hidden,
            g.preset,
            g.seeds,
            g.mean_reward,
            g.mean_reward_iqm,
            g.mean_reward_iqm_ci.0,
            g.mean_reward_iqm_ci.1,
            g.max_reward,
            dash(opt_usize(g.rise_time)),
            dash(opt_usize(g.settling_time)),
            g.solved_runs,
            g.seeds,
            dash(opt(g.solved_episode_median, 1)),
            dash(opt(g.eval_return_median, 1)),
            dash(opt(g.best_eval_return_median, 1)),
        );
    }
    s.push_str(&format!(
        "\nMean reward: mean of all episode returns over all episodes and seeds. IQM: the interquartile mean of the runs' mean returns, with its 95 % percentile bootstrap interval (2 000 resamples of the runs). Curves: mean over seeds per episode, {SMOOTHING}-episode trailing mean. Rise time: episodes from 10 % to 90 % of the steady state (mean of the curve's last 50 points), measured above the env's lowest return (CartPole 0, Acrobot −500, MountainCar −200). Settling time: first episode from which the curve stays within ±{:.0} % of the steady state (of its height above that floor). Solved: trailing 10-episode mean return at the env's threshold (CartPole ≥ 475, Acrobot ≥ −100, MountainCar ≥ −110); the median counts unsolved runs as never. Greedy return: each run's params evaluated greedily on its final episodes (100 fresh ones), the final params and the best of its evaluations during training.\n",
        DEFAULT_BAND * 100.0
    ));
    let apart: Vec<String> = groups
        .iter()
        .filter(|g| !g.follows_the_chapter && g.env == envs::EnvKind::CartPole)
        .map(|g| {
            format!(
                "{} hidden {} ({} episodes)",
                paper_name(&g.algo),
                g.hidden,
                g.episodes
            )
        })
        .collect();
    if !apart.is_empty() {
        let _ = writeln!(
            s,
            "\nNot beside the chapter's numbers (its protocol is CartPole, {CHAPTER_EPISODES} episodes, no early stop): {}.",
            apart.join(", ")
        );
    }
    s
}

/// `curves.csv`: the smoothed mean curve and its min–max band per group.
pub fn curves_csv(groups: &[GroupReport]) -> String {
    let mut s = String::from("env,algo,preset,hidden,episode,mean,low,high\n");
    for g in groups {
        for i in 0..g.curve.len() {
            let _ = writeln!(
                s,
                "{},{},{},{},{i},{:.3},{:.3},{:.3}",
                g.env, g.algo, g.preset, g.hidden, g.curve[i], g.curve_low[i], g.curve_high[i]
            );
        }
    }
    s
}
