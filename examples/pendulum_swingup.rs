//! A program of the user's: `fulcrum` with an env of its own.
//!
//! The env is a pendulum to swing up with three torques: Gymnasium's Pendulum-v1 dynamics
//! (g = 10, m = l = 1, dt = 0.05 s, speed clipped to ±8 rad/s), its torque made discrete
//! (−2, 0, +2 N·m), started hanging down, and ended when the pendulum is within 0.3 rad of
//! upright. Reward −1 a step, 0 on the step that gets there; 200 steps at most; "solved" at a
//! mean return of −100. The torque cannot lift the pendulum directly (gravity pulls at up to
//! 15 rad/s², the torque gives 6): an agent has to pump energy by swinging.
//!
//! Everything `fulcrum` does works on it — `train` on both backends (the roles it starts are this
//! program again, so they know the env), `eval`, `reproduce`, `report`, `export`:
//!
//! ```sh
//! cargo run --release --example pendulum_swingup -- train --env pendulum-swingup --algo dqn
//! ```

use std::f64::consts::PI;
use std::process::ExitCode;

use envs::seeding::Pcg64;
use envs::{ActionSpace, Dynamics, RewardBounds};

/// The discrete pendulum swing-up.
#[derive(Debug, Clone, Copy)]
struct PendulumSwingUp;

const GRAVITY: f64 = 10.0;
const MASS: f64 = 1.0;
const LENGTH: f64 = 1.0;
const DT: f64 = 0.05;
const MAX_SPEED: f64 = 8.0;
const TORQUES: [f64; 3] = [-2.0, 0.0, 2.0];
/// Within this angle of upright, the swing-up is done.
const UPRIGHT: f64 = 0.3;

/// The angle in [−π, π).
fn normalize(theta: f64) -> f64 {
    (theta + PI).rem_euclid(2.0 * PI) - PI
}

impl Dynamics for PendulumSwingUp {
    const ID: &'static str = "PendulumSwingUp-v0";
    const ACTIONS: ActionSpace = ActionSpace::Discrete(3);
    const OBS_DIM: usize = 3;
    const MAX_EPISODE_STEPS: u32 = 200;
    const REWARD_THRESHOLD: Option<f64> = Some(-100.0);
    /// −1 a step, 0 for the one that reaches upright.
    const REWARD_BOUNDS: RewardBounds = RewardBounds::constant(-1.0, 0.0);
    /// Left, none, right: the torque discretised (Pendulum-v1's own is continuous).
    type Action = u8;
    /// `[θ, θ̇]`, θ = 0 upright.
    type State = [f64; 2];
    /// `[cos θ, sin θ, θ̇]`, as Pendulum-v1 observes.
    type Obs = [f32; 3];

    fn state_from(values: &[f64]) -> Option<Self::State> {
        values.try_into().ok()
    }

    fn reset_state(rng: &mut Pcg64) -> Self::State {
        [PI + rng.uniform(-0.1, 0.1), 0.0]
    }

    fn step(&[theta, speed]: &Self::State, action: u8) -> Self::State {
        let torque = TORQUES[usize::from(action).min(2)];
        let accel =
            3.0 * GRAVITY / (2.0 * LENGTH) * theta.sin() + 3.0 / (MASS * LENGTH * LENGTH) * torque;
        let speed = (speed + accel * DT).clamp(-MAX_SPEED, MAX_SPEED);
        [normalize(theta + speed * DT), speed]
    }

    fn terminated(&[theta, _]: &Self::State) -> bool {
        normalize(theta).abs() < UPRIGHT
    }

    fn reward(_state: &Self::State, _action: u8, terminated: bool) -> f64 {
        if terminated { 0.0 } else { -1.0 }
    }

    fn observe(&[theta, speed]: &Self::State) -> Self::Obs {
        [theta.cos() as f32, theta.sin() as f32, speed as f32]
    }
}

fn main() -> ExitCode {
    // Registered before the command line reads a flag or a config file.
    if let Err(e) = envs::register::<PendulumSwingUp>("pendulum-swingup") {
        eprintln!("error: {e}");
        return ExitCode::from(2);
    }
    cli::main()
}
