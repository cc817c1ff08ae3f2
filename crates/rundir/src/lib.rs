//! A run's directory: every file a run writes and reads, and the one place that knows how.
//!
//! - [`config_file`]: a run's configuration as text — a config file resolved over its preset and
//!   the flags, validated once, and the resolved `config.toml` every role reads;
//! - [`config_reference`]: every config key with its meaning, read from `rl::config`'s own doc
//!   comments (`fulcrum config`, `docs/config.md`);
//! - [`run_dir`]: the directory and its paths, the resolved `config.toml`, atomic writes, JSON
//!   Lines (and the repair of a last line a killed process left half written);
//! - [`run_log`]: what every backend writes while a run goes on (`episodes.jsonl`,
//!   `learner.jsonl`, TensorBoard), and its end (`snapshot.bin`, `summary.json`);
//! - [`evaluation`]: greedy evaluation of the learner's params during training (`eval.jsonl`,
//!   `snapshot_best.bin`), inline or in a thread of its own;
//! - [`snapshot`]: params with their network's shape, for evaluation and export;
//! - [`checkpoint`]: the learner's whole state, to resume a run, written by a thread of its own;
//! - [`binfile`]: the framing of both binary files (the one module that knows the encoding).
//!
//! The JSON lines' schema is `runfiles`'s; this crate writes and reads it. It knows nothing of
//! processes, IPC or the roles: the local backend and the distributed learner write the very same
//! files through it.

pub mod binfile;
pub mod checkpoint;
pub mod config_file;
pub mod config_reference;
pub mod evaluation;
pub mod run_dir;
pub mod run_log;
pub mod snapshot;
