//! The environments, exactly as Gymnasium 1.x computes them: its classic-control family.
//!
//! - [`cartpole`]: CartPole-v1, the chapter's inverted pendulum;
//! - [`acrobot`]: Acrobot-v1 (book dynamics, RK4), with its float32 reset;
//! - [`mountain_car`]: MountainCar-v0, the car that must rock out of a valley;
//! - [`pendulum`]: Pendulum-v1, the inverted pendulum swung up with a continuous torque, and
//!   [`mountain_car_continuous`]: MountainCarContinuous-v0 — the two envs with a `Box` action
//!   space ([`action`]: the spaces, and one action of each), stepped by [`Env`] and checked
//!   against Gymnasium like the others; they do not train yet (an [`EnvKind`] is discrete);
//! - [`env`]: one env of any of them with Gymnasium's time limit; [`batch`]: M of them stepped
//!   together with auto-reset that keeps each episode's final observation;
//! - [`kind`]: which env a run trains on ([`EnvKind`]), and its envs behind one statically
//!   dispatched type — what the layers above work through; [`observation`]: one observation of
//!   any env, inline; [`dynamic`]: envs behind a box;
//! - [`registry`]: a program's own envs, registered by name, and [`gym`]: any Gymnasium env
//!   (`gym:ID`), stepped by a Python worker per batch;
//! - [`seeding`]: numpy's `SeedSequence` + `PCG64`, so `reset(seed)` gives Gymnasium's initial
//!   state for every env;
//! - [`reference`]: replays recorded Gymnasium trajectories of any of them (the env named by the
//!   file's meta line) and measures the deviation in ULPs.
//!
//! The crate knows nothing of learning or networks: it is the environments and only that — a
//! Gymnasium env's batch starts its Python worker, the one process it knows.

pub mod acrobot;
pub mod action;
pub mod batch;
pub mod cartpole;
pub mod dynamic;
pub mod env;
pub mod gym;
pub mod kind;
pub mod mountain_car;
pub mod mountain_car_continuous;
pub mod observation;
pub mod pendulum;
pub mod reference;
pub mod registry;
pub mod seeding;

pub use action::{
    Action, ActionSpace, Actions, BoxSpace, Continuous, MAX_ACTION_DIM, RewardBounds,
};
pub use batch::{Batch, FinishedEpisode};
pub use env::{Env, Step};
pub use kind::{EnvBatch, EnvKind, SingleEnv, UnknownEnv};
pub use observation::{MAX_OBS_DIM, Observation};
pub use registry::{RegisterError, register};

/// An environment's dynamics as pure functions on its float64 state: what every env of this
/// crate is, and what the reference check replays. `reset_state`/`step` are exactly Gymnasium's
/// `reset`/`step` without the time limit (`MAX_EPISODE_STEPS` truncates).
pub trait Dynamics: Copy + std::fmt::Debug + Send + Sync + 'static {
    /// Gymnasium's id (`CartPole-v1`), as reference files name it.
    const ID: &'static str;
    /// Gymnasium's action space: `Discrete(n)` (`Action = u8`) or a `Box` (`Action = [f32; N]`).
    const ACTIONS: ActionSpace;
    /// Length of an observation.
    const OBS_DIM: usize;
    /// The time limit (truncation) of Gymnasium's registration.
    const MAX_EPISODE_STEPS: u32;
    /// The return at which Gymnasium's registration calls the env solved (`None`: it names none,
    /// as for Pendulum-v1).
    const REWARD_THRESHOLD: Option<f64>;
    /// The rewards a step can give, for [`EnvKind::return_range`].
    const REWARD_BOUNDS: RewardBounds;
    /// The reset observation is computed by numpy in float32 (whose `cos`/`sin` are not
    /// correctly rounded), not from the float64 state: a one-ULP difference there is the one
    /// deviation a port may show, and the reference check counts it apart.
    const FLOAT32_RESET_OBSERVATION: bool = false;
    /// Gymnasium's observation space, `(low, high)` per component as float32, an unbounded
    /// component's bounds `f32::INFINITY` (write that where Gymnasium writes float32's largest
    /// value); empty when the env declares none. What `network.obs_norm = "bounds"` maps onto
    /// [−1, 1] (a component too wide or too narrow for a normal float32 scale stays as it is).
    const OBS_BOUNDS: &'static [(f32, f32)] = &[];
    /// One action: `u8` for a discrete space, `[f32; N]` for a box (the values as handed to
    /// Gymnasium's `step`, which clips them itself).
    type Action: action::EnvAction;
    /// The float64 state.
    type State: Copy + PartialEq + std::fmt::Debug + AsRef<[f64]> + Send + Sync;
    /// The float32 observation.
    type Obs: Copy + AsRef<[f32]>;

    /// The state from its components (`None`: not the state's length).
    fn state_from(values: &[f64]) -> Option<Self::State>;
    /// The initial state `reset` draws from `rng`.
    fn reset_state(rng: &mut seeding::Pcg64) -> Self::State;
    /// The state after `action` from `state`.
    fn step(state: &Self::State, action: Self::Action) -> Self::State;
    /// The episode is over (not by the time limit) in `state`.
    fn terminated(state: &Self::State) -> bool;
    /// The reward of the step that took `action` from `state` into a state that is (or is not)
    /// terminal, in float64 as Gymnasium computes it.
    fn reward(state: &Self::State, action: Self::Action, terminated: bool) -> f64;
    /// The observation of `state`.
    fn observe(state: &Self::State) -> Self::Obs;
}
