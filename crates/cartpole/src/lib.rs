//! CartPole-v1 exactly as Gymnasium 1.x computes it, alone and in batches.
//!
//! - [`dynamics`]: the equations of motion on the float64 state, in Gymnasium's operation order;
//! - [`seeding`]: numpy's `SeedSequence` + `PCG64`, so `reset(seed)` gives Gymnasium's initial state;
//! - [`env`]: one env with the 500-step time limit, `terminated` and `truncated` kept apart;
//! - [`batch`]: M envs stepped together with auto-reset that keeps each episode's final observation;
//! - [`reference`]: replays recorded Gymnasium trajectories and measures the deviation in ULPs.
//!
//! The crate knows nothing of learning, networks or processes: it is the environment and only that.

pub mod batch;
pub mod dynamics;
pub mod env;
pub mod reference;
pub mod seeding;

pub use batch::{CartPoleBatch, FinishedEpisode};
pub use dynamics::{MAX_EPISODE_STEPS, N_ACTIONS, OBS_DIM, Obs, REWARD_THRESHOLD, State};
pub use env::{CartPole, Step};
