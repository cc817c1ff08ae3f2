//! Small f32 neural networks for cart-pole agents, with hand-written backward passes.
//!
//! - [`network`]: a ReLU trunk with Q, dueling-Q, policy, value and Gaussian heads; every param of
//!   a network in one flat `Vec<f32>` with a known layout; forward and backward on a batch, and
//!   the gradient in the input (a critic's in its action);
//! - [`loss`]: squared and Huber Q regression with per-sample weights, the policy-gradient loss
//!   with an entropy bonus, the value loss; each writes the gradient of its head's output;
//! - [`gaussian`]: a diagonal Gaussian policy's losses (policy gradient, PPO's surrogate) and
//!   SAC's tanh-squashed sample with its gradient;
//! - [`adam`]: Adam with optional gradient-norm clipping and per-range learning rates;
//! - [`kernels`]: the three matrix products of a linear layer.
//!
//! Invariants: no IO, no logging, no clocks, no threads; forward and backward allocate nothing
//! once a [`Workspace`] exists. Matrices are column-major with one sample per column, on nalgebra
//! views.

pub mod adam;
pub mod gaussian;
pub mod kernels;
pub mod loss;
pub mod network;

pub use adam::{Adam, AdamConfig, AdamConfigError, AdamStats, LrDecay};
pub use loss::{PolicyLoss, QLoss, QTargets};
pub use network::{
    GaussianStd, HeadKind, HeadSpec, Init, InputNorm, LinearLayout, NetSpec, Network, SpecError,
    Workspace,
};

#[cfg(test)]
mod gradient_check;
