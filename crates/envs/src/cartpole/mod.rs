//! CartPole-v1 exactly as Gymnasium 1.x computes it: [`dynamics`] holds the equations of motion
//! on the float64 state, in Gymnasium's operation order; [`CartPoleV1`] is them as [`Dynamics`]
//! (one env is `Env<CartPoleV1>`, a batch `Batch<CartPoleV1>`). Reset draws four
//! `uniform(−0.05, 0.05)`; every step gives reward 1.0, the terminating one included.

pub mod dynamics;

pub use dynamics::{MAX_EPISODE_STEPS, N_ACTIONS, OBS_DIM, Obs, REWARD_THRESHOLD, State};

use dynamics::{THETA_THRESHOLD_RADIANS, X_THRESHOLD};

use crate::seeding::Pcg64;
use crate::{ActionSpace, Dynamics, RewardBounds};

/// CartPole-v1 as pure dynamics.
#[derive(Debug, Clone, Copy)]
pub struct CartPoleV1;

impl Dynamics for CartPoleV1 {
    const ID: &'static str = "CartPole-v1";
    const ACTIONS: ActionSpace = ActionSpace::Discrete(N_ACTIONS);
    const OBS_DIM: usize = OBS_DIM;
    const MAX_EPISODE_STEPS: u32 = MAX_EPISODE_STEPS;
    const REWARD_THRESHOLD: Option<f64> = Some(REWARD_THRESHOLD);
    // 1 for every step, the one where the pole falls too.
    const REWARD_BOUNDS: RewardBounds = RewardBounds::constant(1.0, 1.0);
    // Twice the termination thresholds for position and angle (so an observation past them is
    // still inside); the velocities are unbounded.
    const OBS_BOUNDS: &'static [(f32, f32)] = &[
        (-(X_THRESHOLD * 2.0) as f32, (X_THRESHOLD * 2.0) as f32),
        (f32::NEG_INFINITY, f32::INFINITY),
        (
            -(THETA_THRESHOLD_RADIANS * 2.0) as f32,
            (THETA_THRESHOLD_RADIANS * 2.0) as f32,
        ),
        (f32::NEG_INFINITY, f32::INFINITY),
    ];
    type Action = u8;
    type State = State;
    type Obs = Obs;

    fn state_from(values: &[f64]) -> Option<State> {
        values.try_into().ok()
    }

    fn reset_state(rng: &mut Pcg64) -> State {
        std::array::from_fn(|_| rng.uniform(-0.05, 0.05))
    }

    fn step(state: &State, action: u8) -> State {
        dynamics::step_state(state, action)
    }

    fn terminated(state: &State) -> bool {
        dynamics::is_terminal(state)
    }

    fn reward(_state: &State, _action: u8, _terminated: bool) -> f64 {
        1.0
    }

    fn observe(state: &State) -> Obs {
        dynamics::observe(state)
    }
}
