//! The roles of a run and what they share: run directories, snapshots, configuration files.
//!
//! - [`config_file`]: preset, then config file, then flags, validated once;
//! - [`run_dir`]: the run directory's files, atomic writes, JSON Lines;
//! - [`snapshot`]: final params with their layout (the one module that knows the encoding);
//! - [`local_run`]: the local backend (the reference trainer writing a run directory).
//!
//! This crate is where `rl` meets the outside world (files, clocks, logging); `rl` stays pure.

pub mod config_file;
pub mod local_run;
pub mod run_dir;
pub mod snapshot;
