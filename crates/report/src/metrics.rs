//! The chapter's Table 10.6 metrics and statistics across seeds.
//!
//! For one (algorithm, preset, hidden) group of runs, each a series of episode returns:
//!
//! - **mean reward**: mean of every episode return of every run;
//! - **max reward**: the largest episode return seen;
//! - **learning curve**: the mean over runs per episode index (over the episodes all runs have),
//!   smoothed with a 10-episode trailing mean (`c_i = mean(m_{i-9..=i})`, shorter at the start);
//! - **steady state** `y_ss`: mean of the last 50 points of that curve;
//! - **rise time**: first episode where the curve reaches `0.9 y_ss` minus first episode where it
//!   reaches `0.1 y_ss`;
//! - **settling time**: the first episode index from which the curve stays within `± band · y_ss`
//!   of `y_ss` to the end (undefined when even the last point is outside).
//!
//! Levels are measured above the env's floor, the lowest return it has (`y - floor`): CartPole's
//! is 0, so these are the chapter's definitions there; Acrobot's (−500) and MountainCar's (−200)
//! make "10 % of the way up" mean the same on envs whose returns are negative.
//!
//! Episode indices are 0-based, so a settling time of 80 means the curve was inside the band from
//! the 81st episode on.

/// Points of the trailing mean that smooths the learning curve.
pub const SMOOTHING: usize = 10;
/// Points of the curve's tail that define the steady state.
pub const STEADY_STATE_TAIL: usize = 50;
/// The default settling band (±5 %).
pub const DEFAULT_BAND: f64 = 0.05;

/// Trailing mean over `window` points (shorter windows at the start).
pub fn trailing_mean(values: &[f64], window: usize) -> Vec<f64> {
    let mut out = Vec::with_capacity(values.len());
    let mut sum = 0.0;
    for (i, &v) in values.iter().enumerate() {
        sum += v;
        if i >= window {
            sum -= values[i - window];
        }
        out.push(sum / (i + 1).min(window) as f64);
    }
    out
}

/// The mean over runs per episode index, over the episodes every run has.
pub fn mean_curve(runs: &[Vec<f64>]) -> Vec<f64> {
    let n = runs.iter().map(Vec::len).min().unwrap_or(0);
    (0..n)
        .map(|i| runs.iter().map(|r| r[i]).sum::<f64>() / runs.len() as f64)
        .collect()
}

/// Mean of the last `STEADY_STATE_TAIL` points (all points if fewer).
pub fn steady_state(curve: &[f64]) -> Option<f64> {
    if curve.is_empty() {
        return None;
    }
    let tail = &curve[curve.len().saturating_sub(STEADY_STATE_TAIL)..];
    Some(tail.iter().sum::<f64>() / tail.len() as f64)
}

/// Rise time of a smoothed curve (10 % to 90 % of the way from `floor` to the steady state), in
/// episodes.
pub fn rise_time(curve: &[f64], floor: f64) -> Option<usize> {
    let y_ss = steady_state(curve)? - floor;
    if y_ss <= 0.0 {
        return None;
    }
    let first = |level: f64| curve.iter().position(|&c| c - floor >= level);
    let low = first(0.1 * y_ss)?;
    let high = first(0.9 * y_ss)?;
    Some(high.saturating_sub(low))
}

/// Settling time of a smoothed curve: first index from which it stays within the band (a
/// fraction of the steady state's height above `floor`).
pub fn settling_time(curve: &[f64], band: f64, floor: f64) -> Option<usize> {
    let y_ss = steady_state(curve)?;
    // A curve that never left the floor has settled nowhere: a band of zero height around it
    // would call it settled from the start.
    if y_ss <= floor {
        return None;
    }
    let tolerance = band * (y_ss - floor);
    let inside = |c: f64| (c - y_ss).abs() <= tolerance;
    if !inside(*curve.last()?) {
        return None;
    }
    let last_outside = curve.iter().rposition(|&c| !inside(c));
    Some(last_outside.map_or(0, |i| i + 1))
}

/// Quantile `q` (0 to 1) of `values` by linear interpolation between the closest ranks (numpy's
/// default, Hyndman & Fan's type 7); `None` for no values. The one quantile of the workspace:
/// medians, quartiles and latency percentiles all use it.
pub fn quantile(values: &[f64], q: f64) -> Option<f64> {
    if values.is_empty() {
        return None;
    }
    let mut v = values.to_vec();
    v.sort_by(f64::total_cmp);
    let pos = q.clamp(0.0, 1.0) * (v.len() - 1) as f64;
    let (lo, hi) = (pos.floor() as usize, pos.ceil() as usize);
    if lo == hi {
        return Some(v[lo]);
    }
    // At 0.5 this is exactly the mean of the two middle values (halving is exact).
    let frac = pos - lo as f64;
    Some(v[lo] * (1.0 - frac) + v[hi] * frac)
}

/// Median (mean of the two middle values for an even count).
pub fn median(values: &[f64]) -> Option<f64> {
    quantile(values, 0.5)
}

/// Median where `None` counts as +∞ (e.g. "never solved"): undefined when more than half are None.
pub fn median_with_unsolved(values: &[Option<f64>]) -> Option<f64> {
    if values.is_empty() {
        return None;
    }
    let mut v: Vec<f64> = values.iter().map(|x| x.unwrap_or(f64::INFINITY)).collect();
    v.sort_by(f64::total_cmp);
    let m = median(&v)?;
    m.is_finite().then_some(m)
}

/// Interquartile mean: the mean of the middle 50 % (Agarwal et al. 2021), with fractional
/// weights at the quartile boundaries.
pub fn iqm(values: &[f64]) -> Option<f64> {
    if values.is_empty() {
        return None;
    }
    let mut v = values.to_vec();
    v.sort_by(f64::total_cmp);
    let n = v.len() as f64;
    let (lo, hi) = (0.25 * n, 0.75 * n);
    let mut sum = 0.0;
    for (i, &x) in v.iter().enumerate() {
        let (a, b) = (i as f64, i as f64 + 1.0);
        let weight = (b.min(hi) - a.max(lo)).max(0.0);
        sum += weight * x;
    }
    Some(sum / (hi - lo))
}

/// A 95 % percentile bootstrap interval of the mean, with a fixed-seed resampler so reports are
/// reproducible.
pub fn bootstrap_ci(values: &[f64], resamples: usize) -> Option<(f64, f64)> {
    bootstrap_ci_of(values, resamples, |v| {
        v.iter().sum::<f64>() / v.len() as f64
    })
}

/// A 95 % percentile bootstrap interval of `statistic` (e.g. [`iqm`]): the statistic of
/// `resamples` resamples of `values` with replacement, drawn by a fixed-seed xorshift, their
/// 2.5th and 97.5th percentiles.
pub fn bootstrap_ci_of(
    values: &[f64],
    resamples: usize,
    statistic: impl Fn(&[f64]) -> f64,
) -> Option<(f64, f64)> {
    if values.is_empty() || resamples == 0 {
        return None;
    }
    let mut state = 0x2545_f491_4f6c_dd1du64;
    let mut next = || {
        state ^= state << 13;
        state ^= state >> 7;
        state ^= state << 17;
        state
    };
    let n = values.len();
    let mut resample = vec![0.0; n];
    let mut stats: Vec<f64> = (0..resamples)
        .map(|_| {
            for x in &mut resample {
                *x = values[(next() % n as u64) as usize];
            }
            statistic(&resample)
        })
        .collect();
    stats.sort_by(f64::total_cmp);
    let at = |q: f64| stats[((q * (resamples - 1) as f64).round() as usize).min(resamples - 1)];
    Some((at(0.025), at(0.975)))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_step_rises_at_once_and_settles_after_smoothing() {
        // 0 for 100 episodes, then 500.
        let raw: Vec<f64> = (0..300)
            .map(|i| if i < 100 { 0.0 } else { 500.0 })
            .collect();
        let curve = trailing_mean(&raw, SMOOTHING);
        assert_eq!(steady_state(&curve), Some(500.0));
        // The smoothed step crosses 50 at index 100 (one tenth in) and 450 at index 108.
        assert_eq!(rise_time(&curve, 0.0), Some(8));
        // Within ±5 % (475..525) from index 108 (mean of nine 500s and one 0 = 450: outside) on:
        // index 108 has 9/10 of the window at 500 = 450, index 109 is 500.
        assert_eq!(settling_time(&curve, 0.05, 0.0), Some(109));
    }

    #[test]
    fn a_ramp_rises_over_eighty_percent_of_its_length() {
        // Linear 0 -> 500 over 200 episodes, then flat.
        let raw: Vec<f64> = (0..400).map(|i| (i as f64 * 2.5).min(500.0)).collect();
        let y_ss = steady_state(&raw).expect("defined");
        assert_eq!(y_ss, 500.0);
        // Reaches 50 at index 20, 450 at index 180.
        assert_eq!(rise_time(&raw, 0.0), Some(160));
        // Inside 475..525 from 475 / 2.5 = 190 on.
        assert_eq!(settling_time(&raw, 0.05, 0.0), Some(190));
    }

    #[test]
    fn levels_are_measured_above_the_floor() {
        // Acrobot-like: from the floor of -500 to a plateau of -100, a ramp over 200 episodes.
        // The same ramp as the one from 0 to 400: the same rise and settling.
        let raw: Vec<f64> = (0..400).map(|i| (i as f64 * 2.0).min(400.0)).collect();
        let shifted: Vec<f64> = raw.iter().map(|v| v - 500.0).collect();
        assert_eq!(rise_time(&raw, 0.0), Some(160));
        assert_eq!(rise_time(&shifted, -500.0), rise_time(&raw, 0.0));
        assert_eq!(
            settling_time(&shifted, 0.05, -500.0),
            settling_time(&raw, 0.05, 0.0)
        );
        // Measured from 0, a curve below zero has no rise.
        assert_eq!(rise_time(&shifted, 0.0), None);
        // A curve that never leaves the floor (MountainCar's -200 every episode) neither rises
        // nor settles.
        assert_eq!(rise_time(&[-200.0; 100], -200.0), None);
        assert_eq!(settling_time(&[-200.0; 100], 0.05, -200.0), None);
    }

    #[test]
    fn a_noisy_plateau_settles_only_with_a_wide_enough_band() {
        // Alternating 450 / 550 around 500.
        let raw: Vec<f64> = (0..200)
            .map(|i| if i % 2 == 0 { 450.0 } else { 550.0 })
            .collect();
        assert_eq!(steady_state(&raw), Some(500.0));
        assert_eq!(settling_time(&raw, 0.05, 0.0), None);
        assert_eq!(settling_time(&raw, 0.10, 0.0), Some(0));
        // Smoothing averages the noise away after the first point (450 alone is outside).
        let smoothed = trailing_mean(&raw, SMOOTHING);
        assert_eq!(settling_time(&smoothed, 0.05, 0.0), Some(1));
    }

    #[test]
    fn a_curve_that_never_settles() {
        // Keeps growing: the last point is outside ±5 % of the tail mean? Exponential growth.
        let raw: Vec<f64> = (0..300).map(|i| 1.05f64.powi(i / 4)).collect();
        assert_eq!(settling_time(&raw, 0.05, 0.0), None);
        // A curve at zero has no rise.
        assert_eq!(rise_time(&[0.0; 100], 0.0), None);
        assert_eq!(rise_time(&[], 0.0), None);
    }

    #[test]
    fn statistics_across_seeds() {
        assert_eq!(median(&[3.0, 1.0, 2.0]), Some(2.0));
        assert_eq!(median(&[4.0, 1.0, 2.0, 3.0]), Some(2.5));
        // Type 7 against a naive loop over ranks: numpy.quantile([1, 2, 4, 8, 16], q).
        let v = [16.0, 1.0, 8.0, 2.0, 4.0];
        for (q, want) in [
            (0.0, 1.0),
            (0.25, 2.0),
            (0.3, 2.4),
            (0.5, 4.0),
            (0.9, 12.8),
            (1.0, 16.0),
        ] {
            let got = quantile(&v, q).expect("values");
            assert!((got - want).abs() < 1e-12, "q {q}: {got} against {want}");
        }
        assert_eq!(quantile(&[], 0.5), None);
        assert_eq!(
            median_with_unsolved(&[Some(1.0), None, Some(3.0)]),
            Some(3.0)
        );
        assert_eq!(median_with_unsolved(&[Some(1.0), None, None]), None);
        // IQM of 1..=8: mean of 3, 4, 5, 6.
        let v: Vec<f64> = (1..=8).map(f64::from).collect();
        assert_eq!(iqm(&v), Some(4.5));
        // IQM of 10 values uses 2.5..7.5: half of the 3rd and 8th.
        let ten: Vec<f64> = (1..=10).map(f64::from).collect();
        assert!((iqm(&ten).expect("defined") - 5.5).abs() < 1e-12);
        let (lo, hi) = bootstrap_ci(&ten, 2000).expect("defined");
        assert!(lo < 5.5 && 5.5 < hi && lo > 3.0 && hi < 8.0, "{lo} {hi}");
        assert_eq!(
            mean_curve(&[vec![1.0, 2.0, 3.0], vec![3.0, 4.0]]),
            vec![2.0, 3.0]
        );
    }

    #[test]
    fn the_bootstrap_of_a_statistic_is_its_percentiles_over_resamples() {
        // A naive loop with the same resampler: draw, compute, sort, read the 2.5th and 97.5th.
        let values = [3.0, -1.0, 8.5, 2.0, 2.0, 7.25, 0.5, 11.0, -4.0, 6.0];
        let naive = |statistic: &dyn Fn(&[f64]) -> f64| {
            let mut state = 0x2545_f491_4f6c_dd1du64;
            let mut stats = Vec::new();
            for _ in 0..500 {
                let mut resample = Vec::new();
                for _ in 0..values.len() {
                    state ^= state << 13;
                    state ^= state >> 7;
                    state ^= state << 17;
                    resample.push(values[(state % values.len() as u64) as usize]);
                }
                stats.push(statistic(&resample));
            }
            stats.sort_by(f64::total_cmp);
            (stats[12], stats[487])
        };
        let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len() as f64;
        let iqm_of = |v: &[f64]| iqm(v).expect("values");
        assert_eq!(bootstrap_ci(&values, 500), Some(naive(&mean)));
        assert_eq!(bootstrap_ci_of(&values, 500, iqm_of), Some(naive(&iqm_of)));
        // The IQM's interval is not the mean's: the outliers 11 and -4 weigh less in it.
        assert_ne!(
            bootstrap_ci(&values, 500),
            bootstrap_ci_of(&values, 500, iqm_of)
        );
        assert_eq!(bootstrap_ci_of(&[], 500, iqm_of), None);
        assert_eq!(bootstrap_ci_of(&values, 0, iqm_of), None);
    }
}
