//! Greedy evaluation: a policy's return over episodes of its own seed stream, one env, the
//! action with the largest output (Q value or logit) at every step. Every backend evaluates
//! through it, so a run's figure does not depend on how it was trained.

use nn::Network;

use crate::actor::greedy;
use crate::config::Config;
use crate::seeds::{self, Stream};

/// Greedy evaluation of `params`: `episodes` episodes, one env, seeds from the run's `Eval`
/// stream. Returns each episode's return.
pub fn evaluate(config: &Config, params: &[f32], episodes: u32) -> Vec<f32> {
    let net = Network::new(config.net_spec()).expect("a validated config gives a valid network");
    let mut ws = net.workspace(1);
    let seed = seeds::derive_seed(config.seed, Stream::Eval, 0) & 0xffff_ffff;
    let mut env = cartpole::CartPole::new(seed);
    let mut returns = Vec::with_capacity(episodes as usize);
    for _ in 0..episodes {
        let mut obs = env.reset_unseeded();
        let mut total = 0.0;
        loop {
            net.forward(params, &obs, 1, &mut ws);
            let step = env.step(greedy(ws.output(0)));
            total += step.reward;
            obs = step.obs;
            if step.done() {
                break;
            }
        }
        returns.push(total);
    }
    returns
}
