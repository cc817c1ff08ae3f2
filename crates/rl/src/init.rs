//! A run's network at its start: the initial params (from the run's `Init` stream) and Adam with
//! the config's learning rates. Every backend and role starts from these two functions.

use nn::{Adam, Network};

use crate::config::Config;
use crate::seeds::{self, Stream};

/// The initial params of a run (the `Init` stream of its seed).
pub fn initial_params(config: &Config) -> Vec<f32> {
    let net = Network::new(config.net_spec()).expect("a validated config gives a valid network");
    net.init_params(&mut seeds::rng(config.seed, Stream::Init, 0))
}

/// Adam for the network of `config`, with the value head's own learning rate if set.
pub fn make_adam(config: &Config) -> Adam {
    let net = Network::new(config.net_spec()).expect("a validated config gives a valid network");
    let mut adam =
        Adam::new(net.n_params(), config.adam()).expect("a validated config gives a valid Adam");
    if let Some(value_lr) = config.optim.value_lr
        && config.has_value_head()
    {
        adam.set_group_lr(net.head_params(1), value_lr)
            .expect("a validated config gives a valid learning rate");
    }
    adam
}
