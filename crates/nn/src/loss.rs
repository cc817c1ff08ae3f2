//! Losses on head outputs, each returning the loss and writing dL/d(output).
//!
//! Shapes follow the network: `q`, `logits`: `(n_actions, batch)` and `values`: `(1, batch)`, one
//! sample per column. Every loss is a mean over the batch.
//!
//! ```text
//! Q regression     L = 1/B Σ_i w_i ℓ(δ_i),  δ_i = Q(s_i, a_i) - y_i
//!                  squared ℓ = δ²;  Huber ℓ = δ²/2 if |δ| ≤ κ else κ(|δ| - κ/2)
//! policy gradient  L = 1/B Σ_i [ -A_i log π(a_i|s_i) - β H(π(·|s_i)) ],  H = -Σ_a π log π
//! value            L = c/B Σ_i (V(s_i) - R_i)²
//! ```
//!
//! Only the taken action's Q value carries gradient. The log-softmax is computed stably
//! (`z - max z - log Σ exp(z - max z)`), so large logits never overflow.

/// The per-sample loss of a Q regression.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum QLoss {
    /// `δ²`.
    Squared,
    /// Huber with threshold `delta` (`δ²/2` inside, linear outside).
    Huber {
        /// The threshold κ > 0.
        delta: f32,
    },
}

/// Targets of a Q regression batch.
#[derive(Debug, Clone, Copy)]
pub struct QTargets<'a> {
    /// Action taken in each sample.
    pub actions: &'a [u32],
    /// Regression target `y_i` for the taken action.
    pub targets: &'a [f32],
    /// Per-sample weights (importance weights), or `None` for all ones.
    pub weights: Option<&'a [f32]>,
}

/// Regresses `Q(s_i, a_i)` towards `y_i`. Writes dL/dq into `d_q` and the TD errors
/// `y_i - Q(s_i, a_i)` into `td_errors`; returns the loss.
pub fn q_regression(
    q: &[f32],
    n_actions: usize,
    batch: QTargets,
    loss: QLoss,
    d_q: &mut [f32],
    td_errors: &mut [f32],
) -> f32 {
    let n = batch.actions.len();
    assert!(n > 0, "empty batch");
    assert_eq!(q.len(), n_actions * n, "q shape");
    assert_eq!(d_q.len(), q.len(), "d_q shape");
    assert_eq!(batch.targets.len(), n, "one target per sample");
    assert_eq!(td_errors.len(), n, "one TD error per sample");
    if let Some(w) = batch.weights {
        assert_eq!(w.len(), n, "one weight per sample");
    }
    let inv_n = 1.0 / n as f32;
    d_q.fill(0.0);
    let mut total = 0.0f32;
    for i in 0..n {
        let a = batch.actions[i] as usize;
        assert!(a < n_actions, "action {a} out of range");
        let weight = batch.weights.map_or(1.0, |w| w[i]);
        let delta = q[i * n_actions + a] - batch.targets[i];
        td_errors[i] = -delta;
        let (value, slope) = match loss {
            QLoss::Squared => (delta * delta, 2.0 * delta),
            QLoss::Huber { delta: kappa } => {
                if delta.abs() <= kappa {
                    (0.5 * delta * delta, delta)
                } else {
                    (kappa * (delta.abs() - 0.5 * kappa), kappa * delta.signum())
                }
            }
        };
        total += weight * value;
        d_q[i * n_actions + a] = weight * slope * inv_n;
    }
    total * inv_n
}

/// `log π(·|s)` from logits, stably, for one sample.
pub fn log_softmax(logits: &[f32], out: &mut [f32]) {
    assert_eq!(logits.len(), out.len());
    let max = logits.iter().copied().fold(f32::NEG_INFINITY, f32::max);
    let log_sum = logits.iter().map(|&z| (z - max).exp()).sum::<f32>().ln();
    for (o, &z) in out.iter_mut().zip(logits) {
        *o = z - max - log_sum;
    }
}

/// What a policy-gradient loss measured.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PolicyLoss {
    /// The loss, entropy bonus included.
    pub loss: f32,
    /// Mean entropy of the batch's policies (nats).
    pub entropy: f32,
}

/// Largest number of actions the policy loss handles without allocating.
pub const MAX_ACTIONS: usize = 16;

/// The shapes a policy loss's batch must have (one advantage per sample; a caller's bug
/// otherwise).
fn check_policy_batch(
    logits: &[f32],
    n_actions: usize,
    actions: &[u32],
    advantages: &[f32],
    d_logits: &[f32],
) {
    let n = actions.len();
    assert!(n > 0, "empty batch");
    assert_eq!(advantages.len(), n, "one advantage per sample");
    assert!(
        (1..=MAX_ACTIONS).contains(&n_actions),
        "1..={MAX_ACTIONS} actions"
    );
    assert_eq!(logits.len(), n_actions * n, "logits shape");
    assert_eq!(d_logits.len(), logits.len(), "d_logits shape");
}

/// One sample's `log π(·|s)` from its logits `z` into `log_pi`; returns the entropy H(π).
fn policy_of(z: &[f32], a: usize, log_pi: &mut [f32]) -> f32 {
    log_softmax(z, log_pi);
    assert!(a < log_pi.len(), "action {a} out of range");
    -log_pi.iter().map(|&lp| lp.exp() * lp).sum::<f32>()
}

/// One sample's dL/dlogits, for a loss `-c log π(a|s) - β H(π)` at this sample (`c` held
/// constant: the advantage, or PPO's ρA where its unclipped term counts), scaled by `inv_n`.
fn write_policy_gradient(
    d: &mut [f32],
    log_pi: &[f32],
    entropy: f32,
    a: usize,
    c: f32,
    entropy_coef: f32,
    inv_n: f32,
) {
    for (k, d_k) in d.iter_mut().enumerate() {
        let pi_k = log_pi[k].exp();
        let pg = c * (pi_k - if k == a { 1.0 } else { 0.0 });
        // dH/dz_k = -π_k (log π_k + H)
        let d_entropy = -pi_k * (log_pi[k] + entropy);
        *d_k = (pg - entropy_coef * d_entropy) * inv_n;
    }
}

/// `-A log π(a|s) - β H(π)`, averaged over the batch. Writes dL/dlogits into `d_logits`.
pub fn policy_gradient(
    logits: &[f32],
    n_actions: usize,
    actions: &[u32],
    advantages: &[f32],
    entropy_coef: f32,
    d_logits: &mut [f32],
) -> PolicyLoss {
    let n = actions.len();
    check_policy_batch(logits, n_actions, actions, advantages, d_logits);
    let inv_n = 1.0 / n as f32;
    let mut log_pi = [0.0f32; MAX_ACTIONS];
    let (mut loss, mut entropy_sum) = (0.0f32, 0.0f32);
    for i in 0..n {
        let z = &logits[i * n_actions..(i + 1) * n_actions];
        let log_pi = &mut log_pi[..n_actions];
        let a = actions[i] as usize;
        let entropy = policy_of(z, a, log_pi);
        loss += -advantages[i] * log_pi[a] - entropy_coef * entropy;
        entropy_sum += entropy;
        let d = &mut d_logits[i * n_actions..(i + 1) * n_actions];
        write_policy_gradient(d, log_pi, entropy, a, advantages[i], entropy_coef, inv_n);
    }
    PolicyLoss {
        loss: loss * inv_n,
        entropy: entropy_sum * inv_n,
    }
}

/// PPO's clipped surrogate on one batch: per sample the action taken, its advantage and its
/// log-probability under the params that acted (the behaviour policy, before this update).
#[derive(Debug, Clone, Copy)]
pub struct Surrogate<'a> {
    /// Actions taken.
    pub actions: &'a [u32],
    /// Their advantages.
    pub advantages: &'a [f32],
    /// `log π_old(a|s)`.
    pub old_log_probs: &'a [f32],
    /// ε: the ratio is clipped to [1 - ε, 1 + ε].
    pub clip: f32,
    /// Entropy bonus β.
    pub entropy_coef: f32,
}

/// What the clipped surrogate measured.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SurrogateLoss {
    /// The loss, entropy bonus included.
    pub loss: f32,
    /// Mean entropy of the batch's policies (nats).
    pub entropy: f32,
    /// Mean of `(ρ - 1) - ln ρ`, an estimate of KL(π_old ‖ π) that is never negative.
    pub approx_kl: f32,
    /// Fraction of samples whose ratio lies outside [1 - ε, 1 + ε].
    pub clip_fraction: f32,
}

/// `-min(ρ A, clip(ρ, 1 - ε, 1 + ε) A) - β H(π)` with `ρ = π(a|s) / π_old(a|s)`, averaged over
/// the batch. Writes dL/dlogits into `d_logits`: a sample whose clipped term is the smaller one
/// adds nothing but its entropy gradient.
pub fn clipped_surrogate(
    logits: &[f32],
    n_actions: usize,
    s: &Surrogate<'_>,
    d_logits: &mut [f32],
) -> SurrogateLoss {
    let n = s.actions.len();
    check_policy_batch(logits, n_actions, s.actions, s.advantages, d_logits);
    assert_eq!(
        s.old_log_probs.len(),
        n,
        "one old log-probability per sample"
    );
    let inv_n = 1.0 / n as f32;
    let mut log_pi = [0.0f32; MAX_ACTIONS];
    let (mut loss, mut entropy_sum, mut kl_sum, mut clipped) = (0.0f32, 0.0f32, 0.0f32, 0usize);
    for i in 0..n {
        let z = &logits[i * n_actions..(i + 1) * n_actions];
        let log_pi = &mut log_pi[..n_actions];
        let a = s.actions[i] as usize;
        let entropy = policy_of(z, a, log_pi);
        let log_ratio = log_pi[a] - s.old_log_probs[i];
        let ratio = log_ratio.exp();
        let adv = s.advantages[i];
        let bounded = ratio.clamp(1.0 - s.clip, 1.0 + s.clip);
        // The unclipped term is the smaller one (or they are equal): its gradient counts.
        let unclipped = ratio * adv <= bounded * adv;
        loss += -(ratio * adv).min(bounded * adv) - s.entropy_coef * entropy;
        entropy_sum += entropy;
        kl_sum += (ratio - 1.0) - log_ratio;
        clipped += usize::from((ratio - 1.0).abs() > s.clip);
        let d = &mut d_logits[i * n_actions..(i + 1) * n_actions];
        // d(-ρA)/dz = ρA d(-log π(a|s))/dz, with ρA held as the sample's weight.
        let c = if unclipped { ratio * adv } else { 0.0 };
        write_policy_gradient(d, log_pi, entropy, a, c, s.entropy_coef, inv_n);
    }
    SurrogateLoss {
        loss: loss * inv_n,
        entropy: entropy_sum * inv_n,
        approx_kl: kl_sum * inv_n,
        clip_fraction: clipped as f32 * inv_n,
    }
}

/// The shapes a value loss's batch must have (a caller's bug otherwise).
fn check_value_batch(values: &[f32], returns: &[f32], d_values: &[f32]) {
    let n = values.len();
    assert!(n > 0, "empty batch");
    assert_eq!(returns.len(), n, "one return per sample");
    assert_eq!(d_values.len(), n, "d_values shape");
}

/// PPO's clipped value loss: `coef · mean max((V - R)², (V_old + clip(V - V_old, ±ε) - R)²)`,
/// where `V_old` is the value before this update. Writes dL/dV into `d_values`.
pub fn clipped_value_regression(
    values: &[f32],
    old_values: &[f32],
    returns: &[f32],
    coef: f32,
    clip: f32,
    d_values: &mut [f32],
) -> f32 {
    let n = values.len();
    check_value_batch(values, returns, d_values);
    assert_eq!(old_values.len(), n, "one old value per sample");
    let inv_n = 1.0 / n as f32;
    let mut total = 0.0f32;
    for i in 0..n {
        let step = values[i] - old_values[i];
        let bounded = old_values[i] + step.clamp(-clip, clip);
        let (diff, diff_bounded) = (values[i] - returns[i], bounded - returns[i]);
        if diff * diff >= diff_bounded * diff_bounded {
            total += diff * diff;
            d_values[i] = coef * 2.0 * diff * inv_n;
        } else {
            total += diff_bounded * diff_bounded;
            // The bounded value moves with V only inside the clip.
            let inside = step.abs() < clip;
            d_values[i] = if inside {
                coef * 2.0 * diff_bounded * inv_n
            } else {
                0.0
            };
        }
    }
    coef * total * inv_n
}

/// `coef · mean (V - R)²`. Writes dL/dV into `d_values`.
pub fn value_regression(values: &[f32], returns: &[f32], coef: f32, d_values: &mut [f32]) -> f32 {
    let n = values.len();
    check_value_batch(values, returns, d_values);
    let inv_n = 1.0 / n as f32;
    let mut total = 0.0f32;
    for i in 0..n {
        let diff = values[i] - returns[i];
        total += diff * diff;
        d_values[i] = coef * 2.0 * diff * inv_n;
    }
    coef * total * inv_n
}

/// The gradient through a deterministic policy's squashing `a = tanh u` (TD3's actor): given
/// dL/da per component, writes dL/du = dL/da · sech² u into `d_pre` (`pre`: the head's `u`).
pub fn tanh_action_backward(pre: &[f32], d_actions: &[f32], d_pre: &mut [f32]) {
    assert_eq!(
        pre.len(),
        d_actions.len(),
        "one action gradient per component"
    );
    assert_eq!(pre.len(), d_pre.len(), "d_pre shape");
    for ((d, &u), &g) in d_pre.iter_mut().zip(pre).zip(d_actions) {
        // sech² u, not 1 − tanh² u: no cancellation where tanh saturates.
        let c = u.cosh();
        *d = g / (c * c);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn log_softmax_is_stable_for_huge_logits() {
        let mut out = [0.0; 2];
        log_softmax(&[1000.0, 0.0], &mut out);
        assert_eq!(out[0], 0.0);
        assert!(out[1] < -999.0 && out[1].is_finite());
        log_softmax(&[3.0, 3.0], &mut out);
        assert!((out[0] - (0.5f32).ln()).abs() < 1e-6);
    }

    #[test]
    fn huber_is_linear_outside_and_quadratic_inside() {
        let q = [0.0, 10.0, 0.0, 0.5];
        let mut d = [0.0; 4];
        let mut td = [0.0; 2];
        let loss = q_regression(
            &q,
            2,
            QTargets {
                actions: &[1, 1],
                targets: &[0.0, 0.0],
                weights: None,
            },
            QLoss::Huber { delta: 1.0 },
            &mut d,
            &mut td,
        );
        // (1 * (10 - 0.5) + 0.5 * 0.25) / 2
        assert!((loss - (9.5 + 0.125) / 2.0).abs() < 1e-6);
        assert_eq!(d, [0.0, 0.5, 0.0, 0.25]);
        assert_eq!(td, [-10.0, -0.5]);
    }
}
