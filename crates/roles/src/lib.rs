//! The roles of a run — learner, actors, replay server — and the local backend: the crate where
//! `rl`'s parts meet the run's channels (`ipc`) and its directory (`rundir`).
//!
//! - [`role`]: what every role stands on — its view of the run (config, run id, message shapes),
//!   options, stop flag, the run's shared memory;
//! - [`start`]: what starts them — a role of a run to its end;
//! - [`role_flags`]: the flags of a role process, read by the role binaries and written by the
//!   launcher;
//! - [`learner`], [`actor`], [`replay_server`]: the distributed roles, each one driver over its
//!   family's part, built from the `rl` parts and the `ipc` channels;
//! - [`wire`]: rl ↔ wire conversions;
//! - [`local_run`]: the local backend (the reference trainer writing a run directory);
//! - [`patience`]: a wait for another role, said in the log and given up after a limit;
//! - [`stdout`]: a command's lines for its user ([`say!`]), which a closed pipe does not break.
//!
//! `rl` stays pure: files, clocks, logging and IPC are met here (and in `rundir`).

pub mod actor;
pub mod learner;
pub mod local_run;
pub mod patience;
pub mod replay_server;
pub mod role;
pub mod role_flags;
pub mod start;
pub mod stdout;
pub mod wire;
