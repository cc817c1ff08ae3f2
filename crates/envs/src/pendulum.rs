//! Pendulum-v1 exactly as Gymnasium 1.4 computes it: the inverted pendulum swung up and held with
//! a continuous torque.
//!
//! The state is `[θ, θ̇]` in float64 (θ = 0 upright, unbounded: it is normalised only inside the
//! cost), the observation `[cos θ, sin θ, θ̇]` in float32. One action, the torque, in [−2, 2]
//! (Gymnasium clips it in `step`). No termination; 200 steps. Reset: θ uniform in [−π, π], θ̇ in
//! [−1, 1]. A step, in Gymnasium's order and precisions (numpy 2's promotion rules: a float32
//! times a Python float stays float32, and meets float64 only where a float64 of the state
//! joins it):
//!
//! - `u = clip(a, −2, 2)` in float32;
//! - cost `angle_normalize(θ)² + 0.1·θ̇² + 0.001·u²`: the first two in float64 with numpy's
//!   `**2` (libm's `pow`), `0.001·u²` in float32 (`powf`, then a float32 product), the sum in
//!   float64; the reward is the cost negated;
//! - `θ̇' = θ̇ + (15·sin θ + 3·u)·0.05` (`3·u` in float32), clipped to ±8; `θ' = θ + θ̇'·0.05`.

use std::f64::consts::PI;

use crate::action::BoxSpace;
use crate::seeding::Pcg64;
use crate::{ActionSpace, Dynamics, RewardBounds};

/// `[θ, θ̇]`.
pub type State = [f64; 2];
/// `[cos θ, sin θ, θ̇]` in float32.
pub type Obs = [f32; 3];
/// Observation length.
pub const OBS_DIM: usize = 3;

const MAX_SPEED: f64 = 8.0;
const MAX_TORQUE: f32 = 2.0;
const DT: f64 = 0.05;
/// `3·g / (2·l)` with g = 10, l = 1, as Python folds it (exact).
const GRAVITY_TERM: f64 = 3.0 * 10.0 / (2.0 * 1.0);
/// The largest cost of a step, rounded up ([`PendulumV1::REWARD_BOUNDS`]).
const WORST_COST: f64 = 16.2737;
/// `3 / (m·l²)` with m = l = 1.
const TORQUE_TERM: f32 = 3.0;

/// `x**2` on a numpy float64 scalar: libm's `pow` (glibc's is within 0.52 ULP, not always
/// `x * x`); `black_box` keeps the compiler from turning it into a product.
fn numpy_square(x: f64) -> f64 {
    x.powf(std::hint::black_box(2.0))
}

/// `x**2` on a numpy float32 scalar: libm's `powf`.
fn numpy_square_f32(x: f32) -> f32 {
    x.powf(std::hint::black_box(2.0))
}

/// numpy's `%` on float64: C's `fmod`, moved into the divisor's sign (a zero takes the
/// divisor's sign too).
fn numpy_remainder(a: f64, b: f64) -> f64 {
    let m = a % b;
    if m == 0.0 {
        0.0f64.copysign(b)
    } else if (b < 0.0) != (m < 0.0) {
        m + b
    } else {
        m
    }
}

/// Gymnasium's `angle_normalize`: `((x + π) % 2π) − π`.
fn angle_normalize(x: f64) -> f64 {
    numpy_remainder(x + PI, 2.0 * PI) - PI
}

/// The torque Gymnasium's `step` applies: `np.clip(u, −2, 2)` in float32.
fn torque(action: [f32; 1]) -> f32 {
    action[0].clamp(-MAX_TORQUE, MAX_TORQUE)
}

/// Pendulum-v1.
#[derive(Debug, Clone, Copy)]
pub struct PendulumV1;

impl Dynamics for PendulumV1 {
    const ID: &'static str = "Pendulum-v1";
    const ACTIONS: ActionSpace = ActionSpace::Box(BoxSpace {
        low: &[-MAX_TORQUE],
        high: &[MAX_TORQUE],
    });
    const OBS_DIM: usize = OBS_DIM;
    const MAX_EPISODE_STEPS: u32 = 200;
    const REWARD_THRESHOLD: Option<f64> = None;
    // The cost is at least 0 and at most π² + 0.1·8² + 0.001·2² = 16.27360…, rounded up (the
    // float32 torque cost is a hair above 0.004); it never terminates.
    const REWARD_BOUNDS: RewardBounds = RewardBounds {
        step_low: -WORST_COST,
        step_high: 0.0,
        end_low: -WORST_COST,
        end_high: 0.0,
    };
    const OBS_BOUNDS: &'static [(f32, f32)] = &[
        (-1.0, 1.0),
        (-1.0, 1.0),
        (-MAX_SPEED as f32, MAX_SPEED as f32),
    ];
    type Action = [f32; 1];
    type State = State;
    type Obs = Obs;

    fn state_from(values: &[f64]) -> Option<State> {
        values.try_into().ok()
    }

    fn reset_state(rng: &mut Pcg64) -> State {
        // `uniform(low=-[π, 1], high=[π, 1])`: one draw per component, in order.
        let theta = rng.uniform(-PI, PI);
        let theta_dot = rng.uniform(-1.0, 1.0);
        [theta, theta_dot]
    }

    fn step(s: &State, action: [f32; 1]) -> State {
        let [theta, theta_dot] = *s;
        let u = torque(action);
        let push = GRAVITY_TERM * theta.sin() + f64::from(TORQUE_TERM * u);
        let new_theta_dot = (theta_dot + push * DT).clamp(-MAX_SPEED, MAX_SPEED);
        [theta + new_theta_dot * DT, new_theta_dot]
    }

    fn terminated(_s: &State) -> bool {
        false
    }

    fn reward(s: &State, action: [f32; 1], _terminated: bool) -> f64 {
        let [theta, theta_dot] = *s;
        let u = torque(action);
        let torque_cost = 0.001f32 * numpy_square_f32(u);
        let cost = numpy_square(angle_normalize(theta))
            + 0.1 * numpy_square(theta_dot)
            + f64::from(torque_cost);
        -cost
    }

    fn observe(s: &State) -> Obs {
        [s[0].cos() as f32, s[0].sin() as f32, s[1] as f32]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn remainder_follows_the_divisors_sign_as_numpy_does() {
        assert_eq!(numpy_remainder(7.0, 3.0), 1.0);
        assert_eq!(numpy_remainder(-7.0, 3.0), 2.0);
        assert_eq!(numpy_remainder(7.0, -3.0), -2.0);
        assert!(numpy_remainder(-6.0, 3.0).is_sign_positive());
        assert!(numpy_remainder(6.0, -3.0).is_sign_negative());
        // θ = 0 is upright, θ = ±π hanging: normalised into [−π, π).
        assert_eq!(angle_normalize(0.0), 0.0);
        assert!((angle_normalize(2.0 * PI + 0.5) - 0.5).abs() < 1e-12);
        assert!((angle_normalize(-0.5) + 0.5).abs() < 1e-12);
    }

    #[test]
    fn upright_and_still_costs_only_the_torque_and_hanging_is_worst() {
        assert_eq!(PendulumV1::reward(&[0.0, 0.0], [0.0], false), 0.0);
        let pushed = PendulumV1::reward(&[0.0, 0.0], [5.0], false);
        assert_eq!(
            pushed,
            -f64::from(0.001f32 * 4.0f32),
            "the torque is clipped to 2"
        );
        let hanging = PendulumV1::reward(&[PI, MAX_SPEED], [2.0], false);
        assert!((PendulumV1::REWARD_BOUNDS.step_low..-16.0).contains(&hanging));
    }
}
