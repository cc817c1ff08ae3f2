//! The thin iceoryx2 layer of fulcrum: names, headers and validated ports. It knows no RL.
//!
//! - [`names`]: every service name and the iceoryx2 config of a run, built from its run id;
//! - [`params`]: the params channel (learner → actors, latest only), with validation;
//! - [`rollouts`]: the rollouts channel (actors → learner or replay server), with validation.
//!
//! Invariants: no dependency on `rl` or `nn`; every service name comes from `names`; every received
//! message is validated before use and a bad one is dropped and counted, never a panic.

pub mod names;
pub mod params;
pub mod rollouts;
