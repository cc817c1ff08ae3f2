//! Exploration and importance-sampling schedules.
//!
//! ε-greedy: `ε(t) = max(end, start · factorᵗ)` (exponential) or the straight line from `start`
//! to `end` over `ticks` (linear), where a tick is an env step of the actor or a learner step,
//! as the config says. PER's β rises linearly from `start` to 1 over `steps` learner steps.

use crate::config::{Decay, EpsilonConfig};

/// ε after `ticks` ticks.
pub fn epsilon(config: &EpsilonConfig, ticks: u64) -> f64 {
    match config.decay {
        Decay::Exponential { factor } => {
            // powi takes an i32; beyond that ε has long reached its floor for any factor < 1.
            let t = i32::try_from(ticks).unwrap_or(i32::MAX);
            (config.start * factor.powi(t)).max(config.end)
        }
        Decay::Linear { ticks: total } => {
            if ticks >= total {
                return config.end;
            }
            let progress = ticks as f64 / total as f64;
            config.start + (config.end - config.start) * progress
        }
    }
}

/// β at learner step `learner_steps`.
pub fn per_beta(start: f64, steps: u64, learner_steps: u64) -> f64 {
    if start <= 0.0 {
        return 0.0;
    }
    if steps == 0 {
        return start;
    }
    if learner_steps >= steps {
        return 1.0;
    }
    start + (1.0 - start) * (learner_steps as f64 / steps as f64)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::ScheduleClock;

    #[test]
    fn paper_dqn_epsilon_reaches_the_floor_after_about_4603_steps() {
        let config = EpsilonConfig {
            start: 1.0,
            end: 0.01,
            decay: Decay::Exponential { factor: 0.999 },
            clock: ScheduleClock::EnvSteps,
        };
        assert_eq!(epsilon(&config, 0), 1.0);
        assert!((epsilon(&config, 1000) - 0.3677).abs() < 1e-3);
        assert!(epsilon(&config, 4602) > 0.01);
        assert_eq!(epsilon(&config, 4603), 0.01);
    }

    #[test]
    fn linear_epsilon_and_beta() {
        let config = EpsilonConfig {
            start: 1.0,
            end: 0.1,
            decay: Decay::Linear { ticks: 100 },
            clock: ScheduleClock::EnvSteps,
        };
        assert!((epsilon(&config, 50) - 0.55).abs() < 1e-12);
        assert_eq!(epsilon(&config, 1000), 0.1);
        assert!((per_beta(0.4, 100, 50) - 0.7).abs() < 1e-12);
        assert_eq!(per_beta(0.4, 100, 500), 1.0);
        assert_eq!(per_beta(0.0, 100, 50), 0.0);
    }
}
