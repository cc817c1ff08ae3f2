//! MountainCar-v0 exactly as Gymnasium 1.4 computes it.
//!
//! The state is `[position, velocity]` in float64, the observation the same cast to float32.
//! Three actions: push left, none, push right. Reward −1 every step; the episode terminates when
//! the car reaches the flag (`position ≥ 0.5` with `velocity ≥ 0`), 200 steps at most. Reset:
//! `position = uniform(−0.6, −0.4)`, `velocity = 0`. A step, in Gymnasium's order:
//! `velocity += (action − 1)·0.001 + cos(3·position)·(−0.0025)`, clipped to ±0.07;
//! `position += velocity`, clipped to [−1.2, 0.6]; at the left wall a car still moving left
//! stops.

use crate::seeding::Pcg64;
use crate::{ActionSpace, Dynamics, RewardBounds};

/// `[position, velocity]`.
pub type State = [f64; 2];
/// The state in float32.
pub type Obs = [f32; 2];
/// Observation length.
pub const OBS_DIM: usize = 2;

const MIN_POSITION: f64 = -1.2;
const MAX_POSITION: f64 = 0.6;
const MAX_SPEED: f64 = 0.07;
const GOAL_POSITION: f64 = 0.5;
const GOAL_VELOCITY: f64 = 0.0;
const FORCE: f64 = 0.001;
const GRAVITY: f64 = 0.0025;

/// MountainCar-v0.
#[derive(Debug, Clone, Copy)]
pub struct MountainCarV0;

impl Dynamics for MountainCarV0 {
    const ID: &'static str = "MountainCar-v0";
    const ACTIONS: ActionSpace = ActionSpace::Discrete(3);
    const OBS_DIM: usize = OBS_DIM;
    const MAX_EPISODE_STEPS: u32 = 200;
    const REWARD_THRESHOLD: Option<f64> = Some(-110.0);
    const REWARD_BOUNDS: RewardBounds = RewardBounds::constant(-1.0, -1.0);
    const OBS_BOUNDS: &'static [(f32, f32)] = &[
        (MIN_POSITION as f32, MAX_POSITION as f32),
        (-MAX_SPEED as f32, MAX_SPEED as f32),
    ];
    type Action = u8;
    type State = State;
    type Obs = Obs;

    fn state_from(values: &[f64]) -> Option<State> {
        values.try_into().ok()
    }

    fn reset_state(rng: &mut Pcg64) -> State {
        [rng.uniform(-0.6, -0.4), 0.0]
    }

    fn step(s: &State, action: u8) -> State {
        let [mut position, mut velocity] = *s;
        let push = f64::from(i32::from(action.min(2)) - 1) * FORCE;
        velocity += push + (3.0 * position).cos() * (-GRAVITY);
        // np.clip; for the finite values a step produces, clamp is the same comparison.
        velocity = velocity.clamp(-MAX_SPEED, MAX_SPEED);
        position += velocity;
        position = position.clamp(MIN_POSITION, MAX_POSITION);
        if position == MIN_POSITION && velocity < 0.0 {
            velocity = 0.0;
        }
        [position, velocity]
    }

    fn terminated(s: &State) -> bool {
        s[0] >= GOAL_POSITION && s[1] >= GOAL_VELOCITY
    }

    fn reward(_state: &State, _action: u8, _terminated: bool) -> f64 {
        -1.0
    }

    fn observe(s: &State) -> Obs {
        [s[0] as f32, s[1] as f32]
    }
}
