//! Integration tests: the real `fulcrum` binary and the workspace's shape.
//!
//! One test binary for the whole root package (a cold link per test binary costs seconds on a
//! 2-core machine); each module covers one area.

mod architecture;
mod cli;
mod continuous;
mod distributed;
mod gym;
mod interop;
mod multihost;
mod own_env;
mod properties;
mod python;
mod recovery;
mod train;

use std::path::PathBuf;
use std::process::{Command, Output};

/// Runs `fulcrum` with `args` (warnings only on stderr) and waits for it.
pub fn fulcrum(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_fulcrum"))
        .args(args)
        .env("RUST_LOG", "warn")
        .output()
        .expect("fulcrum runs")
}

/// Output bytes as text.
pub fn text(bytes: &[u8]) -> String {
    String::from_utf8_lossy(bytes).into_owned()
}

/// The repository root (where `tests/data` lives).
pub fn repo_root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// The reference trajectories shipped with the tests.
pub fn reference_file() -> PathBuf {
    repo_root().join("tests/data/cartpole_v1_trajectories.jsonl")
}
