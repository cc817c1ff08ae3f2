//! The algorithms as pure parts, and the single-process reference trainer.
//!
//! - [`config`] and [`presets`]: the resolved configuration of a run, `paper` and `tuned`;
//! - [`transition`]: transitions, rollouts, episode statistics;
//! - [`actor`]: acting — ε-greedy on Q values, sampling from a softmax policy — on a batch of envs;
//! - [`replay`]: the replay table (uniform, prioritized sum tree) and the rate limiter;
//! - [`schedule`]: ε and β schedules;
//! - [`dqn`]: the DQN-family learner (DQN, double, dueling, PER);
//! - [`pg`]: actor-critic gradients (A2C, A3C) and the REINFORCE update;
//! - [`local`]: the reference trainer composing the same parts in one thread;
//! - [`metrics`]: the "solved" criterion, tracked incrementally;
//! - [`seeds`]: one run seed, many independent RNG streams;
//! - [`throughput`]: a model of a configuration's env steps/s from its actor and learner costs.
//!
//! Invariants: no IPC, no threads, no files, no clocks, no logging. Actor parts and learner parts
//! are separate values, because the distributed runtime runs them in different processes.

pub mod actor;
pub mod config;
pub mod dqn;
pub mod local;
pub mod metrics;
pub mod pg;
pub mod presets;
pub mod replay;
pub mod schedule;
pub mod seeds;
pub mod throughput;
pub mod transition;

pub use config::{Algo, Config, ConfigError, Preset};
pub use transition::{EpisodeStats, Rollout, Transition};
