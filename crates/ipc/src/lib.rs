//! The thin iceoryx2 layer of fulcrum: names, headers and validated ports. It knows no RL.
//!
//! - [`names`]: every service name and the iceoryx2 config of a run, built from its run id;
//! - [`channel`]: what a channel is, as data ([`channel::Channel`]: service, header and record
//!   types, quality of service, the check that decodes a message), apart from any transport;
//! - [`error`]: [`error::PortError`], what every port operation fails with;
//! - [`port`]: the validated publish-subscribe port pair that carries any channel over iceoryx2;
//! - [`wake`]: one inbox per receiving role, so every role blocks instead of polling;
//! - [`record`]: the transition record, as wide as the run's shape (its observation and action),
//!   and its check — what rollouts and replay answers are made of;
//! - channels: [`params`] (learner → actors, latest only), [`rollouts`] (actors → learner or
//!   replay server), [`gradients`] (A3C actors → learner), [`episodes`] (actors → learner),
//!   [`replay`] (learner ↔ replay server: sample request–response and priorities), [`control`]
//!   (readiness and stop, every role);
//! - [`cleanup`]: the run's nodes, dead-node cleanup and leftover shared-memory files.
//!
//! Invariants: no dependency on `rl` or `nn`; every service name comes from `names`; every received
//! message is validated before use and a bad one is dropped and counted, never a panic.

pub mod channel;
pub mod cleanup;
pub mod control;
pub mod episodes;
pub mod error;
pub mod gradients;
pub mod names;
pub mod params;
pub mod port;
pub mod record;
pub mod replay;
pub mod rollouts;
pub mod wake;
