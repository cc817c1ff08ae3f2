//! A config that passed validation, with the network and the optimiser it describes built once.
//!
//! Everything that builds a run's parts (initial params, Adam, learners, actors, evaluators)
//! takes a [`ValidConfig`], so none of them re-asserts that the config is valid: the only way to
//! get one is [`ValidConfig::new`], which validates and lays out the network. It reads as the
//! [`Config`] it holds (`Deref`); a changed config is a new `ValidConfig`.

use std::ops::Deref;

use nn::{Adam, Network};

use crate::config::{Config, ConfigError};

/// A validated [`Config`] with its network layout and a fresh Adam.
#[derive(Debug, Clone)]
pub struct ValidConfig {
    config: Config,
    network: Network,
    /// SAC's critics (none for the other algorithms).
    critic: Option<Network>,
    fresh_adam: Adam,
}

impl ValidConfig {
    /// Validates `config` and builds its network and Adam.
    pub fn new(config: Config) -> Result<Self, ConfigError> {
        config.validate()?;
        let network_error = |e: nn::SpecError| ConfigError {
            field: "network",
            problem: e.to_string(),
        };
        let network = Network::new(config.net_spec()).map_err(network_error)?;
        let critic = config
            .critic_spec()
            .map(Network::new)
            .transpose()
            .map_err(network_error)?;
        // `validate` checked these values; a refusal here still names its field, not a panic.
        let adam_error = |field: &'static str| {
            move |e: nn::AdamConfigError| ConfigError {
                field,
                problem: e.to_string(),
            }
        };
        let mut fresh_adam =
            Adam::new(network.n_params(), config.adam()).map_err(adam_error("optim"))?;
        if let Some(value_lr) = config.optim.value_lr
            && config.has_value_head()
        {
            fresh_adam
                .set_group_lr(network.head_params(1), value_lr)
                .map_err(adam_error("optim.value_lr"))?;
        }
        Ok(Self {
            config,
            network,
            critic,
            fresh_adam,
        })
    }

    /// The config.
    pub fn config(&self) -> &Config {
        &self.config
    }

    /// The config, to change and validate again.
    pub fn into_config(self) -> Config {
        self.config
    }

    /// The network's layout.
    pub fn network(&self) -> &Network {
        &self.network
    }

    /// SAC's twin critics (`None` for every other algorithm).
    pub fn critic(&self) -> Option<&Network> {
        self.critic.as_ref()
    }

    /// Adam at its first step, with the value head's own learning rate if the config sets one.
    pub fn fresh_adam(&self) -> Adam {
        self.fresh_adam.clone()
    }
}

/// Equal when their configs are: the network and Adam are functions of the config.
impl PartialEq for ValidConfig {
    fn eq(&self, other: &Self) -> bool {
        self.config == other.config
    }
}

impl Deref for ValidConfig {
    type Target = Config;

    fn deref(&self) -> &Config {
        &self.config
    }
}

/// `config` validated, for tests that change a preset and then build parts from it.
#[cfg(test)]
pub(crate) fn valid(config: &Config) -> ValidConfig {
    ValidConfig::new(config.clone()).expect("a valid config")
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::presets::preset_for;
    use crate::{Algo, Preset};

    #[test]
    fn refuses_what_validation_refuses_and_names_the_field() {
        let mut config = preset_for(envs::EnvKind::CartPole, Algo::A2c, Preset::Fast, 32);
        config.optim.lr = -1.0;
        let err = ValidConfig::new(config).expect_err("a negative learning rate");
        assert!(err.to_string().contains("optim.lr"), "{err}");
    }

    #[test]
    fn holds_the_network_the_config_describes_and_adam_with_the_value_lr() {
        let mut config = preset_for(envs::EnvKind::CartPole, Algo::A2c, Preset::Fast, 32);
        config.optim.value_lr = Some(0.5);
        let valid = ValidConfig::new(config.clone()).expect("valid");
        assert_eq!(valid.network().spec(), &config.net_spec());
        let mut by_hand = Adam::new(valid.network().n_params(), config.adam()).expect("adam");
        by_hand
            .set_group_lr(valid.network().head_params(1), 0.5)
            .expect("lr");
        assert_eq!(valid.fresh_adam(), by_hand);
        assert_eq!(valid.config(), &config);
    }
}
