//! A run's network at its start: the initial params (from the run's `Init` stream) and Adam with
//! the config's learning rates. Every backend and role starts from these two functions.

use nn::Adam;

use crate::seeds::{self, Stream};
use crate::valid_config::ValidConfig;

/// The initial params of a run (the `Init` stream of its seed).
pub fn initial_params(config: &ValidConfig) -> Vec<f32> {
    config
        .network()
        .init_params(&mut seeds::rng(config.seed, Stream::Init, 0))
}

/// Adam for the network of `config`, with the value head's own learning rate if set.
pub fn make_adam(config: &ValidConfig) -> Adam {
    config.fresh_adam()
}
