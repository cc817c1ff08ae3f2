//! Acrobot-v1 exactly as Gymnasium 1.4 computes it ("book" dynamics, no torque noise).
//!
//! The state is `[θ1, θ2, θ̇1, θ̇2]` in float64; the observation `[cos θ1, sin θ1, cos θ2, sin θ2,
//! θ̇1, θ̇2]` in float32. Three actions: torque −1, 0, +1 on the joint between the links. Reward
//! −1 a step, 0 on the step that reaches the line (`−cos θ1 − cos(θ1 + θ2) > 1`); 500 steps at
//! most. Reset draws four `uniform(−0.1, 0.1)` and **casts them to float32** (the state holds
//! those values); the reset observation is computed by numpy in float32, which this port
//! computes as the float64 `cos`/`sin` rounded to float32 (numpy's float32 SIMD `cos`/`sin` are
//! not correctly rounded: one float32 ULP apart on about 0.07 % of angles near 0). From the
//! first step on, everything is float64: one classic RK4 step of 0.2 s on the state with the
//! torque appended, the angles wrapped into [−π, π], the velocities clipped, each expression in
//! Gymnasium's order of operations.

use std::f64::consts::PI;

use crate::seeding::Pcg64;
use crate::{ActionSpace, Dynamics, RewardBounds};

/// `[θ1, θ2, θ̇1, θ̇2]`.
pub type State = [f64; 4];
/// `[cos θ1, sin θ1, cos θ2, sin θ2, θ̇1, θ̇2]`.
pub type Obs = [f32; 6];
/// Observation length.
pub const OBS_DIM: usize = 6;

const DT: f64 = 0.2;
const LINK_LENGTH_1: f64 = 1.0;
const LINK_MASS_1: f64 = 1.0;
const LINK_MASS_2: f64 = 1.0;
const LINK_COM_POS_1: f64 = 0.5;
const LINK_COM_POS_2: f64 = 0.5;
const LINK_MOI: f64 = 1.0;
const GRAVITY: f64 = 9.8;
const AVAIL_TORQUE: [f64; 3] = [-1.0, 0.0, 1.0];

/// Acrobot-v1.
#[derive(Debug, Clone, Copy)]
pub struct AcrobotV1;

/// `x**2` on a numpy float64 scalar, as Gymnasium's `_dsdt` squares: numpy calls libm's `pow`,
/// and glibc's `pow` is not correctly rounded (within 0.52 ULP), so it differs from `x * x` on
/// about 0.08 % of arguments. The exponent is hidden from the optimiser, which would otherwise
/// turn `pow(x, 2.0)` into `x * x`.
fn numpy_square(x: f64) -> f64 {
    x.powf(std::hint::black_box(2.0))
}

/// `_dsdt`: the derivative of the state with the torque appended. The link constants are Python
/// floats, whose squares (`lc1**2`) are exact; the state's components are numpy scalars.
fn dsdt(s: &[f64; 5]) -> [f64; 5] {
    let (m1, m2, l1) = (LINK_MASS_1, LINK_MASS_2, LINK_LENGTH_1);
    let (lc1, lc2, i1, i2, g) = (LINK_COM_POS_1, LINK_COM_POS_2, LINK_MOI, LINK_MOI, GRAVITY);
    let a = s[4];
    let (theta1, theta2, dtheta1, dtheta2) = (s[0], s[1], s[2], s[3]);
    let d1 =
        m1 * (lc1 * lc1) + m2 * (l1 * l1 + lc2 * lc2 + 2.0 * l1 * lc2 * theta2.cos()) + i1 + i2;
    let d2 = m2 * (lc2 * lc2 + l1 * lc2 * theta2.cos()) + i2;
    let phi2 = m2 * lc2 * g * (theta1 + theta2 - PI / 2.0).cos();
    let phi1 = -m2 * l1 * lc2 * numpy_square(dtheta2) * theta2.sin()
        - 2.0 * m2 * l1 * lc2 * dtheta2 * dtheta1 * theta2.sin()
        + (m1 * lc1 + m2 * l1) * g * (theta1 - PI / 2.0).cos()
        + phi2;
    let ddtheta2 =
        (a + d2 / d1 * phi1 - m2 * l1 * lc2 * numpy_square(dtheta1) * theta2.sin() - phi2)
            / (m2 * (lc2 * lc2) + i2 - numpy_square(d2) / d1);
    let ddtheta1 = -(d2 * ddtheta2 + phi1) / d1;
    [dtheta1, dtheta2, ddtheta1, ddtheta2, 0.0]
}

/// `y + h·k`, elementwise.
fn axpy(y: &[f64; 5], h: f64, k: &[f64; 5]) -> [f64; 5] {
    std::array::from_fn(|i| y[i] + h * k[i])
}

/// One classic RK4 step over `[0, DT]` (Gymnasium's `rk4` with `t = [0, dt]`).
fn rk4(y0: &[f64; 5]) -> [f64; 5] {
    let dt = DT - 0.0;
    let dt2 = dt / 2.0;
    let k1 = dsdt(y0);
    let k2 = dsdt(&axpy(y0, dt2, &k1));
    let k3 = dsdt(&axpy(y0, dt2, &k2));
    let k4 = dsdt(&axpy(y0, dt, &k3));
    let sixth = dt / 6.0;
    std::array::from_fn(|i| y0[i] + sixth * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]))
}

/// Gymnasium's `wrap`: into `[m, M]` by whole turns.
fn wrap(mut x: f64, m: f64, big_m: f64) -> f64 {
    let diff = big_m - m;
    while x > big_m {
        x -= diff;
    }
    while x < m {
        x += diff;
    }
    x
}

impl Dynamics for AcrobotV1 {
    const ID: &'static str = "Acrobot-v1";
    const ACTIONS: ActionSpace = ActionSpace::Discrete(3);
    const OBS_DIM: usize = OBS_DIM;
    const MAX_EPISODE_STEPS: u32 = 500;
    const REWARD_THRESHOLD: Option<f64> = Some(-100.0);
    // −1 a step, 0 for the one that reaches the line.
    const REWARD_BOUNDS: RewardBounds = RewardBounds::constant(-1.0, 0.0);
    const FLOAT32_RESET_OBSERVATION: bool = true;
    // cos θ1, sin θ1, cos θ2, sin θ2, then the clipped velocities.
    const OBS_BOUNDS: &'static [(f32, f32)] = &[
        (-1.0, 1.0),
        (-1.0, 1.0),
        (-1.0, 1.0),
        (-1.0, 1.0),
        (-(4.0 * PI) as f32, (4.0 * PI) as f32),
        (-(9.0 * PI) as f32, (9.0 * PI) as f32),
    ];
    type Action = u8;
    type State = State;
    type Obs = Obs;

    fn state_from(values: &[f64]) -> Option<State> {
        values.try_into().ok()
    }

    fn reset_state(rng: &mut Pcg64) -> State {
        std::array::from_fn(|_| f64::from(rng.uniform(-0.1, 0.1) as f32))
    }

    fn step(s: &State, action: u8) -> State {
        let torque = AVAIL_TORQUE[usize::from(action).min(2)];
        let ns = rk4(&[s[0], s[1], s[2], s[3], torque]);
        let (max_vel_1, max_vel_2) = (4.0 * PI, 9.0 * PI);
        [
            wrap(ns[0], -PI, PI),
            wrap(ns[1], -PI, PI),
            // Gymnasium's `bound`, `min(max(x, m), M)`: clamp for finite values.
            ns[2].clamp(-max_vel_1, max_vel_1),
            ns[3].clamp(-max_vel_2, max_vel_2),
        ]
    }

    fn terminated(s: &State) -> bool {
        -s[0].cos() - (s[1] + s[0]).cos() > 1.0
    }

    fn reward(_state: &State, _action: u8, terminated: bool) -> f64 {
        if terminated { 0.0 } else { -1.0 }
    }

    fn observe(s: &State) -> Obs {
        [
            s[0].cos() as f32,
            s[0].sin() as f32,
            s[1].cos() as f32,
            s[1].sin() as f32,
            s[2] as f32,
            s[3] as f32,
        ]
    }
}
