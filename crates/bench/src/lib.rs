//! Everything that measures fulcrum as a whole (`fulcrum bench ...`), kept out of the binary and
//! out of the production crates, as ripgrep keeps its whole-tool benchmarks apart:
//!
//! - [`kernels`]: `bench env|nn`, the env and network kernels everything else stands on;
//! - [`ipc`]: `bench ipc`, the run's real channels between processes and threads against memcpy,
//!   with its peers (`fulcrum bench-peer`);
//! - [`faults`]: `bench faults`, runs that lose processes on purpose;
//! - [`solve`]: `bench solve`, time and env steps to solve, local and distributed, optionally
//!   beside [`sb3`], Stable-Baselines3's PPO in a venv of its own;
//! - [`scaling`]: `bench scaling`, costs, runs with 1–8 actors, and a prediction for bigger
//!   machines from [`throughput`], the model;
//! - [`bridge`]: `bench bridge`, whole runs with actors on another (simulated) host against all on
//!   one, over [`hosts`], two network namespaces as two machines (shared with the tests);
//! - [`measure`]: what they share (the best of three rounds, quiet child runs);
//! - [`venv`]: a Python venv from pinned requirements, built once (the SB3 anchor's; the tests'
//!   cross-checks use it too).
//!
//! Every bench prints one machine-readable line per figure (`bench <group> <case> key=value ...`).
//! Invariant: nothing but the root package depends on this crate (the architecture test checks).

pub mod bridge;
pub mod faults;
pub mod hosts;
pub mod ipc;
pub mod kernels;
pub mod measure;
pub mod sb3;
pub mod scaling;
pub mod solve;
pub mod throughput;
pub mod venv;
