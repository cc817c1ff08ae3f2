//! What SAC's or TD3's learner holds beyond its actor's params, Adam and random stream: the state
//! a checkpoint carries so that a resumed learner goes on as the one that stopped, and its check
//! against the run's config (a checkpoint is outside input).

use nn::Adam;
use serde::{Deserialize, Serialize};

use crate::Algo;
use crate::valid_config::ValidConfig;

/// Adam's moments and step count: the part of an optimiser a checkpoint carries (its settings
/// come from the config).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct AdamMoments {
    /// `m`, one per param.
    pub first_moment: Vec<f32>,
    /// `v`, one per param.
    pub second_moment: Vec<f32>,
    /// Steps taken.
    pub t: u64,
}

impl AdamMoments {
    /// The moments of `adam`.
    pub fn of(adam: &Adam) -> Self {
        Self {
            first_moment: adam.first_moment.clone(),
            second_moment: adam.second_moment.clone(),
            t: adam.t,
        }
    }

    /// Puts them into `adam` (of as many params: [`OffPolicyState::check`]).
    pub fn restore_into(&self, adam: &mut Adam) {
        adam.first_moment.copy_from_slice(&self.first_moment);
        adam.second_moment.copy_from_slice(&self.second_moment);
        adam.t = self.t;
    }

    fn check(&self, what: &str, n: usize) -> Result<(), String> {
        check_values(&format!("{what} Adam first moments"), &self.first_moment, n)?;
        check_values(
            &format!("{what} Adam second moments"),
            &self.second_moment,
            n,
        )?;
        if self.second_moment.iter().any(|&v| v < 0.0) {
            return Err(format!("its {what} Adam second moments are negative"));
        }
        Ok(())
    }
}

/// What SAC's or TD3's learner holds beyond the actor's params, its Adam and the learner's random
/// stream (a checkpoint's other fields): the twin critics with their targets and Adam, TD3's
/// target actor, SAC's temperature with its Adam.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct OffPolicyState {
    /// The twin critics' params.
    pub critics: Vec<f32>,
    /// Their Polyak targets.
    pub critics_target: Vec<f32>,
    /// The critics' Adam.
    pub critics_adam: AdamMoments,
    /// TD3's target actor.
    pub actor_target: Option<Vec<f32>>,
    /// SAC's `log α` and its Adam.
    pub temperature: Option<(f32, AdamMoments)>,
}

impl OffPolicyState {
    /// Whether this state fits a learner of `config` (sizes, finite values, the parts its
    /// algorithm has); the message names what does not.
    pub fn check(&self, config: &ValidConfig) -> Result<(), String> {
        let critic = config
            .critic()
            .ok_or_else(|| format!("{} has no critics", config.algo.name()))?
            .n_params();
        check_values("critics", &self.critics, critic)?;
        check_values("target critics", &self.critics_target, critic)?;
        self.critics_adam.check("critics'", critic)?;
        match (config.algo, &self.actor_target, &self.temperature) {
            (Algo::Td3, Some(target), None) => {
                check_values("target actor", target, config.network().n_params())
            }
            (Algo::Sac, None, Some((log_alpha, adam))) => {
                if !log_alpha.is_finite() {
                    return Err("its temperature is not a finite number".into());
                }
                adam.check("temperature's", 1)
            }
            (algo, ..) => Err(format!("its parts are not those of {}", algo.name())),
        }
    }
}

fn check_values(what: &str, values: &[f32], n: usize) -> Result<(), String> {
    if values.len() != n {
        return Err(format!(
            "it has {} {what}, the network needs {n}",
            values.len()
        ));
    }
    if let Some(i) = values.iter().position(|v| !v.is_finite()) {
        return Err(format!("its {what} number {i} is not finite"));
    }
    Ok(())
}
