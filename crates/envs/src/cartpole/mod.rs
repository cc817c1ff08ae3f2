//! CartPole-v1 exactly as Gymnasium 1.x computes it, alone and in batches.
//!
//! - [`dynamics`]: the equations of motion on the float64 state, in Gymnasium's operation order;
//! - [`env`]: one env with the 500-step time limit, `terminated` and `truncated` kept apart;
//! - [`batch`]: M envs stepped together with auto-reset that keeps each episode's final observation.

pub mod batch;
pub mod dynamics;
pub mod env;

pub use batch::{CartPoleBatch, FinishedEpisode};
pub use dynamics::{MAX_EPISODE_STEPS, N_ACTIONS, OBS_DIM, Obs, REWARD_THRESHOLD, State};
pub use env::{CartPole, Step};

use crate::Dynamics;
use crate::seeding::Pcg64;

/// CartPole-v1 as pure dynamics (what [`CartPole`] steps, and the reference check replays).
#[derive(Debug, Clone, Copy)]
pub struct CartPoleV1;

impl Dynamics for CartPoleV1 {
    const ID: &'static str = "CartPole-v1";
    const N_ACTIONS: usize = N_ACTIONS;
    const OBS_DIM: usize = OBS_DIM;
    const MAX_EPISODE_STEPS: u32 = MAX_EPISODE_STEPS;
    const REWARD_THRESHOLD: f64 = REWARD_THRESHOLD;
    type State = State;
    type Obs = Obs;

    fn state_from(values: &[f64]) -> Option<State> {
        values.try_into().ok()
    }

    fn reset_state(rng: &mut Pcg64) -> State {
        env::initial_state(rng)
    }

    fn step(state: &State, action: u8) -> State {
        dynamics::step_state(state, action)
    }

    fn terminated(state: &State) -> bool {
        dynamics::is_terminal(state)
    }

    fn reward(_terminated: bool) -> f32 {
        1.0
    }

    fn observe(state: &State) -> Obs {
        dynamics::observe(state)
    }
}
