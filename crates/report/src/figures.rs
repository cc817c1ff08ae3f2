//! The figures like the chapter's 10.7 (value-based) and 10.8 (policy-based).

use crate::metrics::SMOOTHING;
use crate::plot::{Chart, PALETTE, Series};
use crate::{GroupReport, paper_name};

/// The trailing mean return at which a run counts as solved, drawn on every figure.
const SOLVED_RETURN: f64 = 475.0;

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
                format!("{stem}_{preset}"),
                Chart {
                    title: format!(
                        "{family} algorithms, {preset} preset, mean of {seeds} (band: min-max)"
                    ),
                    x_label: "episode".to_owned(),
                    y_label: format!("return ({SMOOTHING}-episode trailing mean)"),
                    y_max: 520.0,
                    reference: Some((SOLVED_RETURN, format!("solved ({SOLVED_RETURN})"))),
                    series,
                },
            ));
            // The greedy policy's curve, where the runs evaluated during training.
            if !eval_series.is_empty() {
                out.push((
                    format!("{stem}_{preset}_eval"),
                    Chart {
                        title: format!(
                            "{family} algorithms, {preset} preset: greedy evaluation, mean of {seeds} (band: min-max)"
                        ),
                        x_label: "episode".to_owned(),
                        y_label: "greedy return (latest evaluation)".to_owned(),
                        y_max: 520.0,
                        reference: Some((SOLVED_RETURN, format!("solved ({SOLVED_RETURN})"))),
                        series: eval_series,
                    },
                ));
            }
        }
    }
    out
}
