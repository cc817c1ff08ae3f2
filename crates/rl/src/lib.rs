//! The algorithms as pure parts, and the single-process reference trainer.
//!
//! - [`config`] and [`presets`]: the resolved configuration of a run, `paper` and `tuned`;
//! - [`transition`]: transitions, rollouts, episode statistics;
//! - [`actor`]: acting — ε-greedy on Q values, sampling from a softmax policy — on a batch of envs;
//! - [`adder`]: n-step transitions from one-step ones;
//! - [`replay`]: the replay table (uniform, prioritized sum tree) and the rate limiter;
//! - [`schedule`]: ε and β schedules;
//! - [`dqn`]: the DQN-family learner (DQN, double, dueling, PER);
//! - [`pg`]: actor-critic gradients (A2C, A3C), PPO's and IMPALA's updates, REINFORCE's;
//! - [`vtrace`]: IMPALA's V-trace targets and advantages, per env;
//! - [`collect`]: a policy actor's rollouts and whole episodes, as actors send them;
//! - [`eval`]: greedy evaluation of a policy;
//! - [`init`]: a run's initial params and its Adam;
//! - [`record`]: what a trainer reports (episode and learner records);
//! - [`local`]: the reference trainer composing the same parts in one thread;
//! - [`metrics`]: the "solved" criterion, tracked incrementally;
//! - [`pacing`]: acks, slack, target-copy schedule and params publication, as pure counting;
//! - [`seeds`]: one run seed, many independent RNG streams.
//!
//! Invariants: no IPC, no threads, no files, no clocks, no logging. Actor parts and learner parts
//! are separate values, because the distributed runtime runs them in different processes.

pub mod actor;
pub mod adder;
pub mod collect;
pub mod config;
pub mod continuous;
pub mod dqn;
pub mod eval;
pub mod init;
pub mod local;
pub mod metrics;
pub mod off_policy;
pub mod off_policy_state;
pub mod pacing;
pub mod pg;
pub mod presets;
pub mod record;
pub mod replay;
pub mod sac;
pub mod schedule;
pub mod seeds;
pub mod td3;
pub mod transition;
pub mod valid_config;
pub mod vtrace;

pub use config::{Algo, Config, ConfigError, Family, Preset};
pub use transition::{BatchedAction, EpisodeStats, Rollout, Transition};
pub use valid_config::ValidConfig;
