//! The roles of a run and what they share: the only crate that sees both `rl` and `ipc`.
//!
//! - [`role`]: a role's view of its run (config, run id, message shapes), options, stop flag;
//! - [`cli`]: the flags of a role process, read by the role binaries and written by the launcher;
//! - [`learner`], [`actor`], [`replay_server`]: the distributed roles' loops, built from the `rl`
//!   parts and the `ipc` channels;
//! - [`wire`]: rl ↔ wire conversions;
//! - [`run_log`]: the files every backend writes while a run goes on, and its summary;
//! - [`evaluation`]: greedy evaluation of the learner's params during training, the best kept;
//! - [`local_run`]: the local backend (the reference trainer writing a run directory);
//! - [`config_file`]: preset, then config file, then flags, validated once;
//! - [`sweep_grid`]: a sweep file's points, each a config file's keys;
//! - [`run_dir`]: the run directory's files, atomic writes, JSON Lines;
//! - [`snapshot`]: final params with their layout;
//! - [`checkpoint`]: the learner's whole state, to resume a run;
//! - [`binfile`]: the framing of both (the one module that knows the encoding);
//! - [`patience`]: a wait for another role, said in the log and given up after a limit;
//! - [`stdout`]: a command's lines for its user ([`say!`]), which a closed pipe does not break.
//!
//! This crate is where `rl` meets the outside world (files, clocks, logging, IPC); `rl` stays pure.

pub mod actor;
pub mod binfile;
pub mod checkpoint;
pub mod cli;
pub mod config_file;
pub mod evaluation;
pub mod learner;
pub mod local_run;
pub mod patience;
pub mod replay_server;
pub mod role;
pub mod run_dir;
pub mod run_log;
pub mod snapshot;
pub mod stdout;
pub mod sweep_grid;
pub mod wire;
