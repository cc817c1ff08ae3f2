//! The CartPole-v1 equations of motion, in Gymnasium's exact operation order.
//!
//! State `s = [x, x_dot, theta, theta_dot]` in float64. One step with force `F = ±10` (Euler):
//!
//! ```text
//! temp      = (F + ml * theta_dot² * sin θ) / M
//! theta_acc = (g sin θ - cos θ * temp) / (l * (4/3 - m cos² θ / M))
//! x_acc     = temp - ml * theta_acc * cos θ / M
//! x += τ x_dot;  x_dot += τ x_acc;  θ += τ theta_dot;  theta_dot += τ theta_acc
//! ```
//!
//! Every line is evaluated left to right exactly as `gymnasium/envs/classic_control/cartpole.py`
//! does (`np.square(v)` is `v * v`), so with glibc's `sin`/`cos` the result is bit-identical to
//! Gymnasium's. Integration always starts from the float64 state, never from the float32 observation.

/// Gravity (m/s²).
pub const GRAVITY: f64 = 9.8;
/// Mass of the cart (kg).
pub const MASS_CART: f64 = 1.0;
/// Mass of the pole (kg).
pub const MASS_POLE: f64 = 0.1;
/// `MASS_POLE + MASS_CART`, computed in the same order as Gymnasium (equals the literal 1.1).
pub const TOTAL_MASS: f64 = MASS_POLE + MASS_CART;
/// Half the pole's length (m).
pub const HALF_LENGTH: f64 = 0.5;
/// `MASS_POLE * HALF_LENGTH`.
pub const POLE_MASS_LENGTH: f64 = MASS_POLE * HALF_LENGTH;
/// Magnitude of the push (N).
pub const FORCE_MAG: f64 = 10.0;
/// Seconds between state updates.
pub const TAU: f64 = 0.02;
/// The pole has fallen beyond ±12° (`12 * 2 * pi / 360`, evaluated left to right).
pub const THETA_THRESHOLD_RADIANS: f64 = 12.0 * 2.0 * std::f64::consts::PI / 360.0;
/// The cart has left the track beyond ±2.4 m.
pub const X_THRESHOLD: f64 = 2.4;
/// CartPole-v1's `TimeLimit`: an episode is truncated after this many steps.
pub const MAX_EPISODE_STEPS: u32 = 500;
/// Gymnasium's registered "solved" threshold for CartPole-v1.
pub const REWARD_THRESHOLD: f64 = 475.0;
/// Number of actions: 0 pushes left, 1 pushes right.
pub const N_ACTIONS: usize = 2;
/// Length of an observation.
pub const OBS_DIM: usize = 4;

/// The internal float64 state `[x, x_dot, theta, theta_dot]`.
pub type State = [f64; 4];
/// The float32 observation an agent sees (the state cast to f32).
pub type Obs = [f32; 4];

/// Advances the state by one step for `action` (0 = push left, anything else = push right).
#[inline]
pub fn step_state(state: &State, action: u8) -> State {
    let [x, x_dot, theta, theta_dot] = *state;
    let force = if action == 1 { FORCE_MAG } else { -FORCE_MAG };
    let costheta = theta.cos();
    let sintheta = theta.sin();
    let temp = (force + POLE_MASS_LENGTH * (theta_dot * theta_dot) * sintheta) / TOTAL_MASS;
    let thetaacc = (GRAVITY * sintheta - costheta * temp)
        / (HALF_LENGTH * (4.0 / 3.0 - MASS_POLE * (costheta * costheta) / TOTAL_MASS));
    let xacc = temp - POLE_MASS_LENGTH * thetaacc * costheta / TOTAL_MASS;
    [
        x + TAU * x_dot,
        x_dot + TAU * xacc,
        theta + TAU * theta_dot,
        theta_dot + TAU * thetaacc,
    ]
}

/// Gymnasium's `terminated`: the cart left the track or the pole fell (strict comparisons on
/// the float64 state).
#[inline]
// Written as Gymnasium writes it: `!range.contains()` would differ for NaN (terminal instead of not).
#[allow(clippy::manual_range_contains)]
pub fn is_terminal(state: &State) -> bool {
    let [x, _, theta, _] = *state;
    x < -X_THRESHOLD
        || x > X_THRESHOLD
        || theta < -THETA_THRESHOLD_RADIANS
        || theta > THETA_THRESHOLD_RADIANS
}

/// The observation for a state: each component cast to f32 (round to nearest, as numpy does).
#[inline]
pub fn observe(state: &State) -> Obs {
    state.map(|v| v as f32)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn constants_equal_gymnasium_literals() {
        assert_eq!(TOTAL_MASS, 1.1);
        assert_eq!(POLE_MASS_LENGTH, 0.05);
        assert_eq!(THETA_THRESHOLD_RADIANS, 0.20943951023931953);
    }

    #[test]
    fn thresholds_are_strict() {
        assert!(!is_terminal(&[X_THRESHOLD, 0.0, 0.0, 0.0]));
        assert!(is_terminal(&[X_THRESHOLD.next_up(), 0.0, 0.0, 0.0]));
        assert!(!is_terminal(&[0.0, 0.0, -THETA_THRESHOLD_RADIANS, 0.0]));
        assert!(is_terminal(&[
            0.0,
            0.0,
            (-THETA_THRESHOLD_RADIANS).next_down(),
            0.0
        ]));
    }

    #[test]
    fn pushes_move_the_cart_the_right_way() {
        let rest = [0.0; 4];
        assert!(step_state(&rest, 1)[1] > 0.0);
        assert!(step_state(&rest, 0)[1] < 0.0);
        // Positions integrate the old velocities (explicit Euler).
        assert_eq!(step_state(&rest, 1)[0], 0.0);
    }
}
