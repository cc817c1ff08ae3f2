//! Losses of a diagonal Gaussian policy over continuous actions ([`HeadKind::Gaussian`]'s output:
//! per sample `dim` means, then `dim` log standard deviations), and SAC's tanh-squashed sample.
//! Each writes dL/d(head output); every loss is a mean over the batch.
//!
//! ```text
//! log π(a|s)        Σ_k  −½ z_k² − log σ_k − ½ log 2π,   z_k = (a_k − μ_k) / σ_k
//! entropy H         Σ_k  log σ_k + ½ log 2πe
//! policy gradient   L = 1/B Σ_i [ −A_i log π(a_i|s_i) − β H_i ]
//! PPO surrogate     L = 1/B Σ_i [ −min(ρ_i A_i, clip(ρ_i, 1 ± ε) A_i) − β H_i ],  ρ = π / π_old
//! squashed sample   u = μ + σ·ξ (ξ ~ N(0, 1) given),  a = tanh u,
//!                   log π(a|s) = Σ_k −½ ξ_k² − log σ_k − ½ log 2π − log(1 − a_k² + 10⁻⁶)
//! ```
//!
//! The actions a policy gradient sees are the ones sampled (before the env clips them to its
//! bounds), so their log-probability is the one the behaviour policy had. SAC's log standard
//! deviations are clamped to [`SQUASHED_LOG_STD`] (no gradient beyond it), its actions live in
//! (−1, 1) and are scaled to an env's bounds by the caller.
//!
//! [`HeadKind::Gaussian`]: crate::HeadKind::Gaussian

use crate::loss::{PolicyLoss, SurrogateLoss};

/// `½ log 2π`.
const HALF_LN_2PI: f32 = 0.918_938_5;

/// The range SAC keeps its log standard deviations in (Stable-Baselines3's, from the paper's
/// code): below, σ vanishes; above, exploration swamps the mean.
pub const SQUASHED_LOG_STD: (f32, f32) = (-20.0, 2.0);

/// Keeps `log(1 − tanh² u)` finite where tanh saturates (the SAC paper's code).
const SQUASH_EPS: f32 = 1e-6;

/// `log π(a|s)` of one sample's head output `out` (`2·dim` values) at `action` (`dim`).
pub fn log_prob(out: &[f32], action: &[f32]) -> f32 {
    let dim = action.len();
    assert_eq!(
        out.len(),
        2 * dim,
        "a Gaussian head's output is 2·dim values"
    );
    let (mean, log_std) = out.split_at(dim);
    (0..dim)
        .map(|k| {
            let z = (action[k] - mean[k]) * (-log_std[k]).exp();
            -0.5 * z * z - log_std[k] - HALF_LN_2PI
        })
        .sum()
}

/// The entropy of one sample's Gaussian (`log_std`: its `dim` log standard deviations).
pub fn entropy(log_std: &[f32]) -> f32 {
    log_std.iter().map(|s| s + HALF_LN_2PI + 0.5).sum()
}

fn check_batch(out: &[f32], dim: usize, actions: &[f32], per_sample: &[f32], d_out: &[f32]) {
    let n = per_sample.len();
    assert!(n > 0 && dim > 0, "empty batch or action");
    assert_eq!(out.len(), 2 * dim * n, "head output shape");
    assert_eq!(
        actions.len(),
        dim * n,
        "one action of dim values per sample"
    );
    assert_eq!(d_out.len(), out.len(), "d_out shape");
}

/// Writes one sample's gradient of `−c log π(a|s) − β H` into `d` (`2·dim`), scaled by `inv_n`
/// (`c` held constant: the advantage, or PPO's ρA where its unclipped term counts).
fn write_gradient(d: &mut [f32], out: &[f32], action: &[f32], c: f32, beta: f32, inv_n: f32) {
    let dim = action.len();
    for k in 0..dim {
        let (mean, log_std) = (out[k], out[dim + k]);
        let inv_std = (-log_std).exp();
        let z = (action[k] - mean) * inv_std;
        // d log π / dμ = z/σ;  d log π / d log σ = z² − 1;  dH / d log σ = 1.
        d[k] = -c * z * inv_std * inv_n;
        d[dim + k] = (-c * (z * z - 1.0) - beta) * inv_n;
    }
}

/// `−A log π(a|s) − β H(π(·|s))`, averaged over the batch (A2C's and REINFORCE's policy loss).
/// `out`: the head's output, `2·dim` per sample; `actions`: `dim` per sample.
pub fn policy_gradient(
    out: &[f32],
    dim: usize,
    actions: &[f32],
    advantages: &[f32],
    entropy_coef: f32,
    d_out: &mut [f32],
) -> PolicyLoss {
    check_batch(out, dim, actions, advantages, d_out);
    let n = advantages.len();
    let inv_n = 1.0 / n as f32;
    let (mut loss, mut entropy_sum) = (0.0f32, 0.0f32);
    for i in 0..n {
        let o = &out[i * 2 * dim..(i + 1) * 2 * dim];
        let a = &actions[i * dim..(i + 1) * dim];
        let h = entropy(&o[dim..]);
        loss += -advantages[i] * log_prob(o, a) - entropy_coef * h;
        entropy_sum += h;
        let d = &mut d_out[i * 2 * dim..(i + 1) * 2 * dim];
        write_gradient(d, o, a, advantages[i], entropy_coef, inv_n);
    }
    PolicyLoss {
        loss: loss * inv_n,
        entropy: entropy_sum * inv_n,
    }
}

/// PPO's clipped surrogate for a Gaussian policy: per sample the action taken (`dim` values), its
/// advantage and its log-probability under the params that acted.
#[derive(Debug, Clone, Copy)]
pub struct GaussianSurrogate<'a> {
    /// Actions taken, `dim` per sample.
    pub actions: &'a [f32],
    /// Their advantages.
    pub advantages: &'a [f32],
    /// `log π_old(a|s)`.
    pub old_log_probs: &'a [f32],
    /// ε: the ratio is clipped to [1 − ε, 1 + ε].
    pub clip: f32,
    /// Entropy bonus β.
    pub entropy_coef: f32,
}

/// `−min(ρ A, clip(ρ, 1 − ε, 1 + ε) A) − β H(π)` with `ρ = π(a|s) / π_old(a|s)`, averaged over
/// the batch; a sample whose clipped term is the smaller one adds only its entropy gradient.
pub fn clipped_surrogate(
    out: &[f32],
    dim: usize,
    s: &GaussianSurrogate<'_>,
    d_out: &mut [f32],
) -> SurrogateLoss {
    check_batch(out, dim, s.actions, s.advantages, d_out);
    let n = s.advantages.len();
    assert_eq!(
        s.old_log_probs.len(),
        n,
        "one old log-probability per sample"
    );
    let inv_n = 1.0 / n as f32;
    let (mut loss, mut entropy_sum, mut kl_sum, mut clipped) = (0.0f32, 0.0f32, 0.0f32, 0usize);
    for i in 0..n {
        let o = &out[i * 2 * dim..(i + 1) * 2 * dim];
        let a = &s.actions[i * dim..(i + 1) * dim];
        let h = entropy(&o[dim..]);
        let log_ratio = log_prob(o, a) - s.old_log_probs[i];
        let ratio = log_ratio.exp();
        let adv = s.advantages[i];
        let bounded = ratio.clamp(1.0 - s.clip, 1.0 + s.clip);
        let unclipped = ratio * adv <= bounded * adv;
        loss += -(ratio * adv).min(bounded * adv) - s.entropy_coef * h;
        entropy_sum += h;
        kl_sum += (ratio - 1.0) - log_ratio;
        clipped += usize::from((ratio - 1.0).abs() > s.clip);
        let c = if unclipped { ratio * adv } else { 0.0 };
        let d = &mut d_out[i * 2 * dim..(i + 1) * 2 * dim];
        write_gradient(d, o, a, c, s.entropy_coef, inv_n);
    }
    SurrogateLoss {
        loss: loss * inv_n,
        entropy: entropy_sum * inv_n,
        approx_kl: kl_sum * inv_n,
        clip_fraction: clipped as f32 * inv_n,
    }
}

/// SAC's reparameterised samples of a batch: `a = tanh(μ + σ·ξ)` into `actions` (`dim` per
/// sample, in (−1, 1)) and their log-probabilities, the squashing's correction included, into
/// `log_probs`. `noise` is ξ, `dim` standard normal draws per sample (the caller's stream).
pub fn squashed_sample(
    out: &[f32],
    dim: usize,
    noise: &[f32],
    actions: &mut [f32],
    log_probs: &mut [f32],
) {
    let n = log_probs.len();
    check_batch(out, dim, noise, log_probs, out);
    assert_eq!(
        actions.len(),
        dim * n,
        "one action of dim values per sample"
    );
    for i in 0..n {
        let o = &out[i * 2 * dim..(i + 1) * 2 * dim];
        let mut log_pi = 0.0f32;
        for k in 0..dim {
            let xi = noise[i * dim + k];
            let log_std = o[dim + k].clamp(SQUASHED_LOG_STD.0, SQUASHED_LOG_STD.1);
            let u = o[k] + log_std.exp() * xi;
            actions[i * dim + k] = u.tanh();
            log_pi += -0.5 * xi * xi - log_std - HALF_LN_2PI - (sech_squared(u) + SQUASH_EPS).ln();
        }
        log_probs[i] = log_pi;
    }
}

/// `1 − tanh² u` as `1 / cosh² u`: no cancellation where tanh saturates (`1 − a²` of a float32
/// `a` near ±1 keeps only a few bits).
fn sech_squared(u: f32) -> f32 {
    let c = u.cosh();
    1.0 / (c * c)
}

/// The gradient through [`squashed_sample`] (of the same `out` and `noise`): given dL/da
/// (`d_actions`, `dim` per sample) and dL/d log π (`d_log_probs`, one per sample) — SAC's actor
/// loss `α log π − Q(s, a)` gives `−dQ/da` and `α`, each over the batch size — writes
/// dL/d(head output) into `d_out`.
pub fn squashed_backward(
    out: &[f32],
    dim: usize,
    noise: &[f32],
    d_actions: &[f32],
    d_log_probs: &[f32],
    d_out: &mut [f32],
) {
    let n = d_log_probs.len();
    check_batch(out, dim, noise, d_log_probs, d_out);
    assert_eq!(d_actions.len(), dim * n, "dim action gradients per sample");
    for i in 0..n {
        let o = &out[i * 2 * dim..(i + 1) * 2 * dim];
        let d = &mut d_out[i * 2 * dim..(i + 1) * 2 * dim];
        let g_log_pi = d_log_probs[i];
        for k in 0..dim {
            let xi = noise[i * dim + k];
            let raw = o[dim + k];
            let sigma = raw.clamp(SQUASHED_LOG_STD.0, SQUASHED_LOG_STD.1).exp();
            let u = o[k] + sigma * xi;
            let (a, s) = (u.tanh(), sech_squared(u));
            // da/du = sech² u; d(−log(sech² u + ε))/du = 2a·sech² u / (sech² u + ε).
            let d_u = d_actions[i * dim + k] * s + g_log_pi * 2.0 * a * s / (s + SQUASH_EPS);
            d[k] = d_u;
            // u = μ + σξ: du/d log σ = σξ; the Gaussian's own term is −log σ; nothing flows
            // beyond the clamp.
            let inside = (SQUASHED_LOG_STD.0..=SQUASHED_LOG_STD.1).contains(&raw);
            d[dim + k] = if inside {
                d_u * sigma * xi - g_log_pi
            } else {
                0.0
            };
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn log_prob_and_entropy_of_a_standard_normal() {
        // N(0, 1) at 0: −½ log 2π; its entropy ½ log 2πe.
        assert!((log_prob(&[0.0, 0.0], &[0.0]) + HALF_LN_2PI).abs() < 1e-6);
        assert!((entropy(&[0.0]) - (HALF_LN_2PI + 0.5)).abs() < 1e-6);
        // σ = e: the density at the mean falls by a factor e per component.
        let wide = log_prob(&[1.0, 1.0, 1.0, 1.0], &[1.0, 1.0]);
        assert!((wide - 2.0 * (-1.0 - HALF_LN_2PI)).abs() < 1e-5);
    }

    #[test]
    fn a_squashed_sample_lies_inside_and_saturates_without_infinities() {
        let out = [0.0, 50.0, 0.0, 0.0];
        let (mut a, mut lp) = ([0.0; 2], [0.0; 1]);
        squashed_sample(&out, 2, &[0.5, 0.0], &mut a, &mut lp);
        assert!((a[0] - 0.5f32.tanh()).abs() < 1e-6);
        assert_eq!(a[1], 1.0f32, "tanh(50) is 1 in float32");
        assert!(lp[0].is_finite());
        // Clamped log σ: beyond the range the sample uses the bound.
        let clamped = [0.0, 10.0];
        squashed_sample(&clamped, 1, &[1.0], &mut a[..1], &mut lp);
        assert!((a[0] - (2.0f32.exp()).tanh()).abs() < 1e-6);
    }
}
