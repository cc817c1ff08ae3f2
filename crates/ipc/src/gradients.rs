//! The gradients channel: A3C actors send the gradient of their own rollout to the learner.
//!
//! Publish-subscribe of `[f32]` (the flat gradient, same layout as the params) with a
//! [`GradientHeader`] carrying the params version it was computed at (so the learner can measure
//! policy lag) and the rollout's loss statistics. Many senders, one reader, no overflow; the
//! sender wakes the learner. A received gradient is checked for the run's hashes, its length, the
//! sender's index and finite values; a bad one is dropped and counted and never reaches Adam.

use bytemuck::{Pod, Zeroable};
use iceoryx2::prelude::*;

use crate::channel::{Channel, Qos, Rejection, all_finite};
use crate::names::{InboxName, RunId};
use crate::params::Expect;
use crate::port::{PortError, Receiver, Sender};

/// What travels with every gradient.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend, Pod, Zeroable)]
#[type_name("fulcrum::GradientHeader")]
pub struct GradientHeader {
    /// Hash of the run's resolved config.
    pub config_hash: u64,
    /// Hash of the network layout.
    pub layout_hash: u64,
    /// Params version the gradient was computed at.
    pub params_version: u64,
    /// Per-actor sequence number.
    pub seq: u64,
    /// The sending actor process: with `seq`, what tells a copy sent again from a new message.
    pub incarnation: u64,
    /// Number of f32 that follow.
    pub n_params: u64,
    /// Sending actor.
    pub actor_idx: u32,
    /// Env steps in the rollout behind the gradient.
    pub n_transitions: u32,
    /// The rollout's policy loss.
    pub policy_loss: f32,
    /// The rollout's value loss.
    pub value_loss: f32,
    /// The rollout's mean policy entropy.
    pub entropy: f32,
    /// Zero.
    pub reserved: u32,
}

/// What the learner accepts.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct GradientLimits {
    /// The run's hashes and the network's param count.
    pub expect: Expect,
    /// Actors in the run (valid indices are below).
    pub n_actors: usize,
}

/// The gradients channel.
#[derive(Debug)]
pub struct GradientsChannel;

impl Channel for GradientsChannel {
    const NAME: &'static str = "gradient";
    const SERVICE: &'static str = "gradients";
    type Header = GradientHeader;
    type Record = f32;
    type Limits = GradientLimits;
    type Decoded = ();

    fn qos(n_actors: usize) -> Qos {
        Qos::to_one_reader(n_actors, 64)
    }

    /// Checks the run's hashes, the sender, the length and that every value is finite.
    fn validate(h: &GradientHeader, grads: &[f32], lim: &GradientLimits) -> Result<(), Rejection> {
        let expect = &lim.expect;
        if h.config_hash != expect.config_hash {
            return Err(Rejection::ConfigHash);
        }
        if h.layout_hash != expect.layout_hash {
            return Err(Rejection::LayoutHash);
        }
        if h.actor_idx as usize >= lim.n_actors {
            return Err(Rejection::Index);
        }
        if h.n_params != expect.n_params as u64 || grads.len() != expect.n_params {
            return Err(Rejection::Size);
        }
        if !(all_finite(grads) && all_finite(&[h.policy_loss, h.value_loss, h.entropy])) {
            return Err(Rejection::NonFinite);
        }
        Ok(())
    }
}

/// An actor's end.
pub type GradientSender = Sender<GradientsChannel>;
/// The learner's end.
pub type GradientReceiver = Receiver<GradientsChannel>;

/// Opens the gradients service of `run` for sending gradients of `expect`'s shape to the learner.
pub fn sender(
    node: &Node<ipc::Service>,
    run: &RunId,
    expect: &Expect,
    n_actors: usize,
) -> Result<GradientSender, PortError> {
    Sender::open(
        node,
        run,
        n_actors,
        expect.n_params,
        Some(InboxName::Learner),
    )
}

/// Opens the gradients service of `run` for reading gradients of `expect`'s shape.
pub fn receiver(
    node: &Node<ipc::Service>,
    run: &RunId,
    expect: Expect,
    n_actors: usize,
) -> Result<GradientReceiver, PortError> {
    Receiver::open(node, run, n_actors, GradientLimits { expect, n_actors })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn checks_name_each_problem() {
        let expect = Expect {
            config_hash: 1,
            layout_hash: 2,
            n_params: 3,
        };
        let good = GradientHeader {
            config_hash: 1,
            layout_hash: 2,
            n_params: 3,
            actor_idx: 1,
            ..GradientHeader::default()
        };
        let g = [0.5f32, -1.0, 2.0];
        let lim = GradientLimits {
            expect,
            n_actors: 2,
        };
        assert_eq!(GradientsChannel::validate(&good, &g, &lim), Ok(()));
        let bad = |h: GradientHeader, g: &[f32]| GradientsChannel::validate(&h, g, &lim);
        assert_eq!(
            bad(
                GradientHeader {
                    config_hash: 9,
                    ..good
                },
                &g
            ),
            Err(Rejection::ConfigHash)
        );
        assert_eq!(
            bad(
                GradientHeader {
                    layout_hash: 9,
                    ..good
                },
                &g
            ),
            Err(Rejection::LayoutHash)
        );
        assert_eq!(
            bad(
                GradientHeader {
                    actor_idx: 2,
                    ..good
                },
                &g
            ),
            Err(Rejection::Index)
        );
        assert_eq!(bad(good, &g[..2]), Err(Rejection::Size));
        assert_eq!(
            bad(good, &[0.0, f32::INFINITY, 0.0]),
            Err(Rejection::NonFinite)
        );
        assert_eq!(
            bad(
                GradientHeader {
                    entropy: f32::NAN,
                    ..good
                },
                &g
            ),
            Err(Rejection::NonFinite)
        );
    }
}
