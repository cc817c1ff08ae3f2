//! The figures like the chapter's 10.7 (value-based) and 10.8 (policy-based).

use crate::metrics::SMOOTHING;
use crate::plot::{Chart, PALETTE, Series};
use crate::{GroupReport, paper_name, return_floor};

/// The figures: per env and preset, the value-based and the policy-based algorithms, each at its
/// best hidden size (largest mean reward), with the env's solved threshold drawn. CartPole's
/// file stems are the chapter's figure names; another env's name follows. Returns (file stem,
/// chart).
pub fn figures(groups: &[GroupReport]) -> Vec<(String, Chart)> {
    let mut out = Vec::new();
    for env in envs::EnvKind::all() {
        let of_env: Vec<&GroupReport> = groups.iter().filter(|g| g.env == env).collect();
        out.extend(env_figures(env, &of_env));
    }
    out
}

fn env_figures(env: envs::EnvKind, groups: &[&GroupReport]) -> Vec<(String, Chart)> {
    let mut out = Vec::new();
    let mut presets: Vec<&str> = groups.iter().map(|g| g.preset.as_str()).collect();
    presets.sort_unstable();
    presets.dedup();
    let reference = env
        .reward_threshold()
        .map(|threshold| (threshold, format!("solved ({threshold})")));
    // The axis spans the env's returns from its floor, with a margin above a best above zero
    // (CartPole: 0 to 520).
    let top = f64::from(env.return_range().1);
    let (y_min, y_max) = (return_floor(env), if top > 0.0 { top * 1.04 } else { 0.0 });
    // CartPole's titles are the chapter's; another env's name leads (the title has the room of
    // CartPole's).
    let (suffix, env_prefix, algorithms) = if env == envs::EnvKind::CartPole {
        (String::new(), String::new(), " algorithms")
    } else {
        (
            format!("_{}", env.name()),
            format!("{}: ", env.gym_id()),
            "",
        )
    };
    let families: [(&str, &str, &[&str]); 2] = [
        (
            "fig_10_7_value_based",
            "value-based",
            &["dqn", "per", "ddqn", "d3qn"],
        ),
        (
            "fig_10_8_policy_based",
            "policy-based",
            &["reinforce", "a3c", "a2c", "ppo", "impala"],
        ),
    ];
    for preset in presets {
        for (stem, family, algos) in families {
            let mut series = Vec::new();
            let mut eval_series = Vec::new();
            let mut seeds = Vec::new();
            for (k, algo) in algos.iter().enumerate() {
                let best = groups
                    .iter()
                    .filter(|g| g.preset == preset && g.algo == *algo)
                    .max_by(|a, b| a.mean_reward.total_cmp(&b.mean_reward));
                if let Some(g) = best {
                    seeds.push(g.seeds);
                    let label = format!("{}, hidden {}", paper_name(algo), g.hidden);
                    if let Some([mean, low, high]) = &g.eval_curve {
                        eval_series.push(Series {
                            label: label.clone(),
                            color: PALETTE[k],
                            mean: mean.clone(),
                            low: low.clone(),
                            high: high.clone(),
                        });
                    }
                    series.push(Series {
                        label,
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
            // The seeds of the curves drawn (not of the preset's other groups).
            let (fewest, most) = (
                seeds.iter().min().copied().unwrap_or(0),
                seeds.iter().max().copied().unwrap_or(0),
            );
            let seeds = match (fewest, most) {
                (1, 1) => "1 seed".to_owned(),
                (a, b) if a == b => format!("{a} seeds"),
                (a, b) => format!("{a}-{b} seeds"),
            };
            out.push((
                format!("{stem}_{preset}{suffix}"),
                Chart {
                    title: format!(
                        "{env_prefix}{family}{algorithms}, {preset} preset, mean of {seeds} (band: min-max)"
                    ),
                    x_label: "episode".to_owned(),
                    y_label: format!("return ({SMOOTHING}-episode trailing mean)"),
                    y_min,
                    y_max,
                    reference: reference.clone(),
                    series,
                },
            ));
            // The greedy policy's curve, where the runs evaluated during training.
            if !eval_series.is_empty() {
                out.push((
                    format!("{stem}_{preset}{suffix}_eval"),
                    Chart {
                        title: format!(
                            "{env_prefix}{family}{algorithms}, {preset} preset: greedy evaluation, mean of {seeds} (band: min-max)"
                        ),
                        x_label: "episode".to_owned(),
                        y_label: "greedy return (latest evaluation)".to_owned(),
                        y_min,
                        y_max,
                        reference: reference.clone(),
                        series: eval_series,
                    },
                ));
            }
        }
    }
    out
}
