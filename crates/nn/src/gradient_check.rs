//! Finite-difference gradient checks of every layer, head and loss, against an f64 reference.
//!
//! The reference is written independently of `network.rs`: plain loops over the documented params
//! layout (per layer `W` column-major `n_out × n_in`, then `b`), in f64. For every network shape the
//! algorithms use and every loss, at hidden sizes 24, 32 and 64, the test checks that
//!
//! 1. the f32 forward pass equals the f64 reference forward pass (to f32 rounding), and
//! 2. every analytic f32 gradient equals the central difference `(L(p + h) - L(p - h)) / 2h` of
//!    the f64 reference loss, with `h = 1e-6`.

use rand::{RngExt, SeedableRng};
use rand_pcg::Pcg64Mcg;

use crate::gaussian::{self, GaussianSurrogate, SQUASHED_LOG_STD};
use crate::loss::{self, QLoss, QTargets};
use crate::network::{GaussianStd, HeadKind, HeadSpec, Init, NetSpec, Network};

/// The loss attached to each head in a check.
#[derive(Debug, Clone, Copy)]
enum HeadLoss {
    Q {
        loss: QLoss,
        weighted: bool,
    },
    Policy {
        entropy_coef: f32,
    },
    Value {
        coef: f32,
    },
    Surrogate {
        clip: f32,
        entropy_coef: f32,
    },
    ClippedValue {
        coef: f32,
        clip: f32,
    },
    /// A Gaussian head's policy gradient (continuous actions of [`CONT_DIM`]).
    GaussianPolicy {
        entropy_coef: f32,
    },
    /// A Gaussian head's PPO surrogate.
    GaussianSurrogate {
        clip: f32,
        entropy_coef: f32,
    },
    /// SAC's actor loss through a squashed sample, `α log π(ã|s) − Σ_k c_k ã_k` (the `c_k`
    /// standing in for a critic's dQ/dã).
    Squashed {
        alpha: f32,
    },
    /// TD3's actor loss through its deterministic action, `−Σ_k c_k tanh(u_k)`.
    Deterministic,
}

/// Action components of the Gaussian checks.
const CONT_DIM: usize = 2;

struct Batch {
    inputs: Vec<f32>,
    actions: Vec<u32>,
    targets: Vec<f32>,
    weights: Vec<f32>,
    advantages: Vec<f32>,
    /// Behaviour log-probabilities of the actions: offsets in ±0.6 until [`behaviour_near`]
    /// puts them around the policy's own, so that ratios fall on both sides of a clip of 0.2.
    old_log_probs: Vec<f32>,
    old_values: Vec<f32>,
    /// Continuous actions, [`CONT_DIM`] per sample.
    cont_actions: Vec<f32>,
    /// SAC's standard normal draws, [`CONT_DIM`] per sample.
    noise: Vec<f32>,
    /// The stand-in for dQ/dã, [`CONT_DIM`] per sample.
    action_coefs: Vec<f32>,
    n: usize,
}

fn make_batch(rng: &mut Pcg64Mcg, n_inputs: usize, n: usize) -> Batch {
    let mut sym = |scale: f32| (rng.random::<f32>() * 2.0 - 1.0) * scale;
    let inputs = (0..n_inputs * n).map(|_| sym(1.5)).collect();
    let targets = (0..n).map(|_| sym(3.0)).collect();
    let weights = (0..n).map(|_| 0.2 + sym(1.0).abs()).collect();
    let advantages = (0..n).map(|_| sym(2.0)).collect();
    let actions = (0..n).map(|i| (i % 2) as u32).collect();
    let old_log_probs = (0..n).map(|_| sym(0.6)).collect();
    let old_values = (0..n).map(|_| sym(3.0)).collect();
    let cont_actions = (0..n * CONT_DIM).map(|_| sym(1.5)).collect();
    let noise = (0..n * CONT_DIM).map(|_| sym(1.8)).collect();
    let action_coefs = (0..n * CONT_DIM).map(|_| sym(2.0)).collect();
    Batch {
        inputs,
        actions,
        targets,
        weights,
        advantages,
        old_log_probs,
        old_values,
        cont_actions,
        noise,
        action_coefs,
        n,
    }
}

// ---------------------------------------------------------------- f64 reference

fn ref_linear(
    params: &[f64],
    offset: &mut usize,
    x: &[f64],
    n_in: usize,
    n_out: usize,
) -> Vec<f64> {
    let w = &params[*offset..*offset + n_in * n_out];
    let b = &params[*offset + n_in * n_out..*offset + n_in * n_out + n_out];
    *offset += n_in * n_out + n_out;
    (0..n_out)
        .map(|o| b[o] + (0..n_in).map(|i| w[i * n_out + o] * x[i]).sum::<f64>())
        .collect()
}

fn relu(v: Vec<f64>) -> Vec<f64> {
    v.into_iter().map(|x| x.max(0.0)).collect()
}

/// Head outputs for one sample.
fn ref_forward(spec: &NetSpec, params: &[f64], x: &[f64]) -> Vec<Vec<f64>> {
    let mut offset = 0;
    let mut h = x.to_vec();
    let mut width = spec.n_inputs;
    for &n_out in &spec.trunk {
        h = relu(ref_linear(params, &mut offset, &h, width, n_out));
        width = n_out;
    }
    let mut outs = Vec::new();
    for head in &spec.heads {
        let mut z = h.clone();
        let mut w = width;
        for &n_out in &head.hidden {
            z = relu(ref_linear(params, &mut offset, &z, w, n_out));
            w = n_out;
        }
        let out = match head.kind {
            HeadKind::Q { n_actions } | HeadKind::Policy { n_actions } => {
                ref_linear(params, &mut offset, &z, w, n_actions)
            }
            HeadKind::Value => ref_linear(params, &mut offset, &z, w, 1),
            HeadKind::DuelingQ { n_actions } => {
                let raw = ref_linear(params, &mut offset, &z, w, 1 + n_actions);
                let mean = raw[1..].iter().sum::<f64>() / n_actions as f64;
                raw[1..].iter().map(|a| raw[0] + a - mean).collect()
            }
            HeadKind::Gaussian {
                dim,
                std: GaussianStd::FromState,
            } => ref_linear(params, &mut offset, &z, w, 2 * dim),
            HeadKind::Deterministic { dim } => ref_linear(params, &mut offset, &z, w, dim),
            HeadKind::Gaussian {
                dim,
                std: GaussianStd::Free,
            } => {
                // The means from the layer, then the head's own log σ after it.
                let mut out = ref_linear(params, &mut offset, &z, w, dim);
                out.extend_from_slice(&params[offset..offset + dim]);
                offset += dim;
                out
            }
        };
        outs.push(out);
    }
    assert_eq!(offset, params.len(), "reference layout covers every param");
    outs
}

fn ref_loss(spec: &NetSpec, losses: &[HeadLoss], params: &[f64], batch: &Batch) -> f64 {
    let n_in = spec.n_inputs;
    let mut total = 0.0;
    for i in 0..batch.n {
        let x: Vec<f64> = batch.inputs[i * n_in..(i + 1) * n_in]
            .iter()
            .map(|&v| f64::from(v))
            .collect();
        let outs = ref_forward(spec, params, &x);
        let a = batch.actions[i] as usize;
        for (out, head_loss) in outs.iter().zip(losses) {
            total += match *head_loss {
                HeadLoss::Q { loss, weighted } => {
                    let delta = out[a] - f64::from(batch.targets[i]);
                    let w = if weighted {
                        f64::from(batch.weights[i])
                    } else {
                        1.0
                    };
                    w * match loss {
                        QLoss::Squared => delta * delta,
                        QLoss::Huber { delta: kappa } => {
                            let kappa = f64::from(kappa);
                            if delta.abs() <= kappa {
                                0.5 * delta * delta
                            } else {
                                kappa * (delta.abs() - 0.5 * kappa)
                            }
                        }
                    }
                }
                HeadLoss::Policy { entropy_coef } => {
                    let max = out.iter().copied().fold(f64::NEG_INFINITY, f64::max);
                    let lse = max + out.iter().map(|z| (z - max).exp()).sum::<f64>().ln();
                    let log_pi: Vec<f64> = out.iter().map(|z| z - lse).collect();
                    let entropy = -log_pi.iter().map(|lp| lp.exp() * lp).sum::<f64>();
                    -f64::from(batch.advantages[i]) * log_pi[a] - f64::from(entropy_coef) * entropy
                }
                HeadLoss::Value { coef } => {
                    let diff = out[0] - f64::from(batch.targets[i]);
                    f64::from(coef) * diff * diff
                }
                HeadLoss::Surrogate { clip, entropy_coef } => {
                    let max = out.iter().copied().fold(f64::NEG_INFINITY, f64::max);
                    let lse = max + out.iter().map(|z| (z - max).exp()).sum::<f64>().ln();
                    let log_pi: Vec<f64> = out.iter().map(|z| z - lse).collect();
                    let entropy = -log_pi.iter().map(|lp| lp.exp() * lp).sum::<f64>();
                    let ratio = (log_pi[a] - f64::from(batch.old_log_probs[i])).exp();
                    let adv = f64::from(batch.advantages[i]);
                    let clip = f64::from(clip);
                    let bounded = ratio.clamp(1.0 - clip, 1.0 + clip);
                    -(ratio * adv).min(bounded * adv) - f64::from(entropy_coef) * entropy
                }
                HeadLoss::ClippedValue { coef, clip } => {
                    let (v, old) = (out[0], f64::from(batch.old_values[i]));
                    let r = f64::from(batch.targets[i]);
                    let clip = f64::from(clip);
                    let bounded = old + (v - old).clamp(-clip, clip);
                    f64::from(coef) * ((v - r).powi(2)).max((bounded - r).powi(2))
                }
                HeadLoss::GaussianPolicy { entropy_coef } => {
                    let a = &batch.cont_actions[i * CONT_DIM..(i + 1) * CONT_DIM];
                    -f64::from(batch.advantages[i]) * ref_gaussian_log_prob(out, a)
                        - f64::from(entropy_coef) * ref_gaussian_entropy(out)
                }
                HeadLoss::GaussianSurrogate { clip, entropy_coef } => {
                    let a = &batch.cont_actions[i * CONT_DIM..(i + 1) * CONT_DIM];
                    let log_ratio =
                        ref_gaussian_log_prob(out, a) - f64::from(batch.old_log_probs[i]);
                    let ratio = log_ratio.exp();
                    let adv = f64::from(batch.advantages[i]);
                    let clip = f64::from(clip);
                    let bounded = ratio.clamp(1.0 - clip, 1.0 + clip);
                    -(ratio * adv).min(bounded * adv)
                        - f64::from(entropy_coef) * ref_gaussian_entropy(out)
                }
                HeadLoss::Deterministic => (0..CONT_DIM)
                    .map(|k| -f64::from(batch.action_coefs[i * CONT_DIM + k]) * out[k].tanh())
                    .sum(),
                HeadLoss::Squashed { alpha } => {
                    let mut loss = 0.0;
                    for k in 0..CONT_DIM {
                        let xi = f64::from(batch.noise[i * CONT_DIM + k]);
                        let log_std = out[CONT_DIM + k]
                            .clamp(f64::from(SQUASHED_LOG_STD.0), f64::from(SQUASHED_LOG_STD.1));
                        let a = (out[k] + log_std.exp() * xi).tanh();
                        let log_pi = -0.5 * xi * xi
                            - log_std
                            - 0.5 * (2.0 * std::f64::consts::PI).ln()
                            - (1.0 - a * a + 1e-6).ln();
                        loss += f64::from(alpha) * log_pi
                            - f64::from(batch.action_coefs[i * CONT_DIM + k]) * a;
                    }
                    loss
                }
            };
        }
    }
    total / batch.n as f64
}

fn ref_gaussian_log_prob(out: &[f64], action: &[f32]) -> f64 {
    let dim = action.len();
    (0..dim)
        .map(|k| {
            let (mean, log_std) = (out[k], out[dim + k]);
            let z = (f64::from(action[k]) - mean) / log_std.exp();
            -0.5 * z * z - log_std - 0.5 * (2.0 * std::f64::consts::PI).ln()
        })
        .sum()
}

fn ref_gaussian_entropy(out: &[f64]) -> f64 {
    let dim = out.len() / 2;
    out[dim..]
        .iter()
        .map(|s| s + 0.5 * (2.0 * std::f64::consts::PI * std::f64::consts::E).ln())
        .sum()
}

// ---------------------------------------------------------------- the check

fn analytic(
    net: &Network,
    losses: &[HeadLoss],
    params: &[f32],
    batch: &Batch,
) -> (Vec<Vec<f32>>, Vec<f32>) {
    let mut ws = net.workspace(batch.n + 3);
    net.forward(params, &batch.inputs, batch.n, &mut ws);
    let outputs: Vec<Vec<f32>> = (0..net.n_heads()).map(|h| ws.output(h).to_vec()).collect();
    for (h, head_loss) in losses.iter().enumerate() {
        let (out, d_out) = ws.output_and_grad_mut(h);
        match *head_loss {
            HeadLoss::Q { loss, weighted } => {
                let mut td = vec![0.0; batch.n];
                loss::q_regression(
                    out,
                    2,
                    QTargets {
                        actions: &batch.actions,
                        targets: &batch.targets,
                        weights: weighted.then_some(&batch.weights[..]),
                    },
                    loss,
                    d_out,
                    &mut td,
                );
            }
            HeadLoss::Policy { entropy_coef } => {
                loss::policy_gradient(
                    out,
                    2,
                    &batch.actions,
                    &batch.advantages,
                    entropy_coef,
                    d_out,
                );
            }
            HeadLoss::Value { coef } => {
                loss::value_regression(out, &batch.targets, coef, d_out);
            }
            HeadLoss::Surrogate { clip, entropy_coef } => {
                let s = loss::Surrogate {
                    actions: &batch.actions,
                    advantages: &batch.advantages,
                    old_log_probs: &batch.old_log_probs,
                    clip,
                    entropy_coef,
                };
                let measured = loss::clipped_surrogate(out, 2, &s, d_out);
                assert!(
                    measured.clip_fraction > 0.0 && measured.clip_fraction < 1.0,
                    "both sides of the clip are checked: {measured:?}"
                );
            }
            HeadLoss::ClippedValue { coef, clip } => {
                loss::clipped_value_regression(
                    out,
                    &batch.old_values,
                    &batch.targets,
                    coef,
                    clip,
                    d_out,
                );
            }
            HeadLoss::GaussianPolicy { entropy_coef } => {
                gaussian::policy_gradient(
                    out,
                    CONT_DIM,
                    &batch.cont_actions,
                    &batch.advantages,
                    entropy_coef,
                    d_out,
                );
            }
            HeadLoss::GaussianSurrogate { clip, entropy_coef } => {
                let s = GaussianSurrogate {
                    actions: &batch.cont_actions,
                    advantages: &batch.advantages,
                    old_log_probs: &batch.old_log_probs,
                    clip,
                    entropy_coef,
                };
                let measured = gaussian::clipped_surrogate(out, CONT_DIM, &s, d_out);
                assert!(
                    measured.clip_fraction > 0.0 && measured.clip_fraction < 1.0,
                    "both sides of the clip are checked: {measured:?}"
                );
            }
            HeadLoss::Deterministic => {
                let inv_n = 1.0 / batch.n as f32;
                let d_actions: Vec<f32> = batch.action_coefs.iter().map(|c| -c * inv_n).collect();
                loss::tanh_action_backward(out, &d_actions, d_out);
            }
            HeadLoss::Squashed { alpha } => {
                let mut actions = vec![0.0; batch.n * CONT_DIM];
                let mut log_probs = vec![0.0; batch.n];
                gaussian::squashed_sample(
                    out,
                    CONT_DIM,
                    &batch.noise,
                    &mut actions,
                    &mut log_probs,
                );
                let inv_n = 1.0 / batch.n as f32;
                let d_actions: Vec<f32> = batch.action_coefs.iter().map(|c| -c * inv_n).collect();
                let d_log_probs = vec![alpha * inv_n; batch.n];
                gaussian::squashed_backward(
                    out,
                    CONT_DIM,
                    &batch.noise,
                    &d_actions,
                    &d_log_probs,
                    d_out,
                );
            }
        }
    }
    let mut grads = vec![f32::NAN; net.n_params()];
    net.backward(params, &mut ws, &mut grads);
    (outputs, grads)
}

fn check(spec: NetSpec, losses: &[HeadLoss], seed: u64) {
    let mut rng = Pcg64Mcg::seed_from_u64(seed);
    let net = Network::new(spec.clone()).expect("valid spec");
    let mut params = net.init_params(&mut rng);
    // Non-zero biases, so that their gradients and the ReLU masks are exercised.
    for layer in net.layers() {
        for b in &mut params[layer.biases_offset..layer.biases_offset + layer.n_out] {
            *b = (rng.random::<f32>() - 0.5) * 0.2;
        }
    }
    let mut batch = make_batch(&mut rng, spec.n_inputs, 7);
    behaviour_near(&spec, &params, &mut batch);
    let (outputs, grads) = analytic(&net, losses, &params, &batch);

    let p64: Vec<f64> = params.iter().map(|&p| f64::from(p)).collect();
    for i in 0..batch.n {
        let x: Vec<f64> = batch.inputs[i * spec.n_inputs..(i + 1) * spec.n_inputs]
            .iter()
            .map(|&v| f64::from(v))
            .collect();
        for (h, reference) in ref_forward(&spec, &p64, &x).iter().enumerate() {
            let width = reference.len();
            for (k, &r) in reference.iter().enumerate() {
                let ours = f64::from(outputs[h][i * width + k]);
                assert!(
                    (ours - r).abs() <= 1e-4 * (1.0 + r.abs()),
                    "forward head {h} sample {i}: {ours} vs {r}"
                );
            }
        }
    }

    let step = 1e-6;
    let mut probe = p64.clone();
    let numeric: Vec<f64> = (0..p64.len())
        .map(|j| {
            probe[j] = p64[j] + step;
            let plus = ref_loss(&spec, losses, &probe, &batch);
            probe[j] = p64[j] - step;
            let minus = ref_loss(&spec, losses, &probe, &batch);
            probe[j] = p64[j];
            (plus - minus) / (2.0 * step)
        })
        .collect();
    let scale = numeric.iter().fold(0.0f64, |m, g| m.max(g.abs()));
    assert!(scale > 1e-3, "the loss must depend on the params");
    for (j, (&a, &n)) in grads.iter().zip(&numeric).enumerate() {
        let a = f64::from(a);
        let tol = 2e-3 * n.abs() + 1e-4 * scale;
        assert!(
            (a - n).abs() <= tol,
            "param {j}: analytic {a} vs numeric {n} ({spec:?})"
        );
    }
}

/// The behaviour log-probabilities: the first head's own `log π(a|s)` (when it is a policy) plus
/// each sample's offset.
fn behaviour_near(spec: &NetSpec, params: &[f32], batch: &mut Batch) {
    let p64: Vec<f64> = params.iter().map(|&p| f64::from(p)).collect();
    let n_in = spec.n_inputs;
    for i in 0..batch.n {
        let x: Vec<f64> = batch.inputs[i * n_in..(i + 1) * n_in]
            .iter()
            .map(|&v| f64::from(v))
            .collect();
        let out = &ref_forward(spec, &p64, &x)[0];
        let own = if let HeadKind::Gaussian { .. } = spec.heads[0].kind {
            ref_gaussian_log_prob(out, &batch.cont_actions[i * CONT_DIM..(i + 1) * CONT_DIM])
        } else {
            let max = out.iter().copied().fold(f64::NEG_INFINITY, f64::max);
            let lse = max + out.iter().map(|z| (z - max).exp()).sum::<f64>().ln();
            out[batch.actions[i] as usize] - lse
        };
        batch.old_log_probs[i] += own as f32;
    }
}

fn head(kind: HeadKind, hidden: Vec<usize>, init: Init) -> HeadSpec {
    HeadSpec { kind, hidden, init }
}

const SIZES: [usize; 3] = [24, 32, 64];

#[test]
fn q_network_squared_and_huber_losses() {
    for (s, &h) in SIZES.iter().enumerate() {
        let spec = NetSpec {
            n_inputs: 4,
            trunk: vec![h, h],
            trunk_init: Init::HeUniform,
            heads: vec![head(HeadKind::Q { n_actions: 2 }, vec![], Init::HeUniform)],
            input_norm: None,
        };
        let squared = HeadLoss::Q {
            loss: QLoss::Squared,
            weighted: false,
        };
        let huber = HeadLoss::Q {
            loss: QLoss::Huber { delta: 1.0 },
            weighted: true,
        };
        check(spec.clone(), &[squared], 10 + s as u64);
        check(spec, &[huber], 20 + s as u64);
    }
}

#[test]
fn dueling_q_network_weighted_losses() {
    for (s, &h) in SIZES.iter().enumerate() {
        let spec = NetSpec {
            n_inputs: 4,
            trunk: vec![h, h],
            trunk_init: Init::GlorotUniform,
            heads: vec![head(
                HeadKind::DuelingQ { n_actions: 2 },
                vec![],
                Init::GlorotUniform,
            )],
            input_norm: None,
        };
        check(
            spec.clone(),
            &[HeadLoss::Q {
                loss: QLoss::Squared,
                weighted: true,
            }],
            30 + s as u64,
        );
        check(
            spec,
            &[HeadLoss::Q {
                loss: QLoss::Huber { delta: 0.7 },
                weighted: true,
            }],
            40 + s as u64,
        );
    }
}

#[test]
fn actor_critic_with_shared_trunk_and_head_layers() {
    for (s, &h) in SIZES.iter().enumerate() {
        // A3C's paper shape: shared layer, then a hidden layer per head.
        let spec = NetSpec {
            n_inputs: 4,
            trunk: vec![h],
            trunk_init: Init::GlorotUniform,
            heads: vec![
                head(
                    HeadKind::Policy { n_actions: 2 },
                    vec![h],
                    Init::GlorotUniform,
                ),
                head(HeadKind::Value, vec![h], Init::HeUniform),
            ],
            input_norm: None,
        };
        let losses = [
            HeadLoss::Policy { entropy_coef: 0.1 },
            HeadLoss::Value { coef: 0.5 },
        ];
        check(spec, &losses, 50 + s as u64);
    }
}

#[test]
fn ppo_clipped_surrogate_and_clipped_value_losses() {
    for (s, &h) in SIZES.iter().enumerate() {
        // PPO on A2C's shapes: separate heads, and a shared trunk.
        for trunk in [vec![], vec![h]] {
            let spec = NetSpec {
                n_inputs: 4,
                trunk_init: Init::HeUniform,
                heads: vec![
                    head(HeadKind::Policy { n_actions: 2 }, vec![h], Init::HeUniform),
                    head(HeadKind::Value, vec![h], Init::HeUniform),
                ],
                trunk,
                input_norm: None,
            };
            let losses = [
                HeadLoss::Surrogate {
                    clip: 0.2,
                    entropy_coef: 0.01,
                },
                HeadLoss::ClippedValue {
                    coef: 0.5,
                    clip: 0.5,
                },
            ];
            check(spec, &losses, 80 + s as u64);
        }
    }
}

#[test]
fn separate_actor_and_critic_and_policy_alone() {
    for (s, &h) in SIZES.iter().enumerate() {
        // A2C's paper shape: no shared layer, one hidden layer each.
        let separate = NetSpec {
            n_inputs: 4,
            trunk: vec![],
            trunk_init: Init::HeUniform,
            heads: vec![
                head(HeadKind::Policy { n_actions: 2 }, vec![h], Init::HeUniform),
                head(HeadKind::Value, vec![h], Init::HeUniform),
            ],
            input_norm: None,
        };
        let losses = [
            HeadLoss::Policy { entropy_coef: 0.0 },
            HeadLoss::Value { coef: 1.0 },
        ];
        check(separate, &losses, 60 + s as u64);
        // REINFORCE's shape: a policy on a two-layer trunk.
        let reinforce = NetSpec {
            n_inputs: 4,
            trunk: vec![h, h],
            trunk_init: Init::GlorotUniform,
            heads: vec![head(
                HeadKind::Policy { n_actions: 2 },
                vec![],
                Init::GlorotUniform,
            )],
            input_norm: None,
        };
        check(
            reinforce,
            &[HeadLoss::Policy { entropy_coef: 0.05 }],
            70 + s as u64,
        );
    }
}

#[test]
fn gaussian_policies_free_and_state_dependent_with_their_losses() {
    let gaussian = |std| HeadKind::Gaussian { dim: CONT_DIM, std };
    for (s, &h) in SIZES.iter().enumerate() {
        // Continuous PPO and A2C: a free log σ, a separate critic.
        let ppo = NetSpec {
            n_inputs: 3,
            trunk: vec![],
            trunk_init: Init::HeUniform,
            heads: vec![
                head(gaussian(GaussianStd::Free), vec![h, h], Init::GlorotUniform),
                head(HeadKind::Value, vec![h, h], Init::HeUniform),
            ],
            input_norm: None,
        };
        check(
            ppo.clone(),
            &[
                HeadLoss::GaussianSurrogate {
                    clip: 0.2,
                    entropy_coef: 0.01,
                },
                HeadLoss::Value { coef: 0.5 },
            ],
            110 + s as u64,
        );
        check(
            ppo,
            &[
                HeadLoss::GaussianPolicy { entropy_coef: 0.02 },
                HeadLoss::Value { coef: 0.5 },
            ],
            103 + s as u64,
        );
        // SAC's actor: log σ from the state, on a shared trunk, through a squashed sample.
        let sac = NetSpec {
            n_inputs: 3,
            trunk: vec![h, h],
            trunk_init: Init::HeUniform,
            heads: vec![head(
                gaussian(GaussianStd::FromState),
                vec![],
                Init::GlorotUniform,
            )],
            input_norm: None,
        };
        check(sac, &[HeadLoss::Squashed { alpha: 0.2 }], 106 + s as u64);
        // TD3's actor: a deterministic head through its tanh.
        let td3 = NetSpec {
            n_inputs: 3,
            trunk: vec![h, h],
            trunk_init: Init::HeUniform,
            heads: vec![head(
                HeadKind::Deterministic { dim: CONT_DIM },
                vec![],
                Init::GlorotUniform,
            )],
            input_norm: None,
        };
        check(td3, &[HeadLoss::Deterministic], 109 + s as u64);
    }
}

/// `coef · mean (V − R)²` summed over the value heads of `spec` at f64 `inputs` (the input map
/// applied first, as the network does): a critic's loss, differentiated in its inputs.
fn ref_critic_loss(
    spec: &NetSpec,
    params: &[f64],
    inputs: &[f64],
    targets: &[f32],
    coef: f64,
) -> f64 {
    let n_in = spec.n_inputs;
    let n = inputs.len() / n_in;
    let mut total = 0.0;
    for (i, x) in inputs.chunks_exact(n_in).enumerate() {
        let mapped: Vec<f64> = match &spec.input_norm {
            None => x.to_vec(),
            Some(norm) => x
                .iter()
                .zip(norm.center.iter().zip(&norm.scale))
                .map(|(&v, (&c, &s))| (v - f64::from(c)) * f64::from(s))
                .collect(),
        };
        for out in ref_forward(spec, params, &mapped) {
            let diff = out[0] - f64::from(targets[i]);
            total += coef * diff * diff;
        }
    }
    total / n as f64
}

/// dL/dinput from [`Network::backward_to_input`] against central differences of the f64
/// reference in the inputs, for value heads (twin critics `Q(s, a)` read their action there).
fn check_input_grad(spec: NetSpec, seed: u64) {
    let mut rng = Pcg64Mcg::seed_from_u64(seed);
    let net = Network::new(spec.clone()).expect("valid spec");
    let mut params = net.init_params(&mut rng);
    for layer in net.layers() {
        for b in &mut params[layer.biases_offset..layer.biases_offset + layer.n_out] {
            *b = (rng.random::<f32>() - 0.5) * 0.2;
        }
    }
    let batch = make_batch(&mut rng, spec.n_inputs, 5);
    let coef = 0.5;
    let mut ws = net.workspace(batch.n);
    net.forward(&params, &batch.inputs, batch.n, &mut ws);
    for h in 0..net.n_heads() {
        let (out, d_out) = ws.output_and_grad_mut(h);
        loss::value_regression(out, &batch.targets, coef, d_out);
    }
    let mut grads = vec![f32::NAN; net.n_params()];
    net.backward_to_input(&params, &mut ws, &mut grads);
    let analytic = ws.input_grad().to_vec();
    // The params' gradients are backward's, to the bit.
    let mut plain = vec![f32::NAN; net.n_params()];
    net.forward(&params, &batch.inputs, batch.n, &mut ws);
    for h in 0..net.n_heads() {
        let (out, d_out) = ws.output_and_grad_mut(h);
        loss::value_regression(out, &batch.targets, coef, d_out);
    }
    net.backward(&params, &mut ws, &mut plain);
    assert_eq!(grads, plain);

    let p64: Vec<f64> = params.iter().map(|&p| f64::from(p)).collect();
    let x64: Vec<f64> = batch.inputs.iter().map(|&v| f64::from(v)).collect();
    let step = 1e-6;
    let mut probe = x64.clone();
    let numeric: Vec<f64> = (0..x64.len())
        .map(|j| {
            probe[j] = x64[j] + step;
            let plus = ref_critic_loss(&spec, &p64, &probe, &batch.targets, f64::from(coef));
            probe[j] = x64[j] - step;
            let minus = ref_critic_loss(&spec, &p64, &probe, &batch.targets, f64::from(coef));
            probe[j] = x64[j];
            (plus - minus) / (2.0 * step)
        })
        .collect();
    let scale = numeric.iter().fold(0.0f64, |m, g| m.max(g.abs()));
    assert!(scale > 1e-3, "the loss must depend on the inputs");
    assert_eq!(analytic.len(), numeric.len());
    for (j, (&a, &n)) in analytic.iter().zip(&numeric).enumerate() {
        let a = f64::from(a);
        assert!(
            (a - n).abs() <= 2e-3 * n.abs() + 1e-4 * scale,
            "input {j}: analytic {a} vs numeric {n} ({spec:?})"
        );
    }
}

#[test]
fn critics_input_gradients_with_and_without_a_trunk_and_an_input_map() {
    for (s, &h) in SIZES.iter().enumerate() {
        // Twin critics Q(s, a) of SAC and TD3: no shared layer, two hidden layers each, over an
        // observation of 3 and an action of 1.
        let twin = NetSpec {
            n_inputs: 4,
            trunk: vec![],
            trunk_init: Init::HeUniform,
            heads: vec![
                head(HeadKind::Value, vec![h, h], Init::HeUniform),
                head(HeadKind::Value, vec![h, h], Init::HeUniform),
            ],
            input_norm: None,
        };
        check_input_grad(twin.clone(), 90 + s as u64);
        // The same behind an input map (the observation's bounds; the action left as it is).
        let mapped = NetSpec {
            input_norm: crate::InputNorm::from_bounds(
                4,
                &[
                    (-1.0, 1.0),
                    (-1.0, 1.0),
                    (-8.0, 8.0),
                    (f32::NEG_INFINITY, f32::INFINITY),
                ],
            ),
            ..twin
        };
        assert!(mapped.input_norm.is_some());
        check_input_grad(mapped, 93 + s as u64);
        // One critic on a shared trunk.
        let trunk = NetSpec {
            n_inputs: 5,
            trunk: vec![h, h],
            trunk_init: Init::HeUniform,
            heads: vec![head(HeadKind::Value, vec![], Init::GlorotUniform)],
            input_norm: None,
        };
        check_input_grad(trunk, 96 + s as u64);
    }
}

#[test]
fn initialisers_match_keras_limits() {
    let spec = NetSpec {
        n_inputs: 4,
        trunk: vec![64],
        trunk_init: Init::HeUniform,
        heads: vec![head(
            HeadKind::Q { n_actions: 2 },
            vec![],
            Init::GlorotUniform,
        )],
        input_norm: None,
    };
    let net = Network::new(spec).expect("valid");
    let params = net.init_params(&mut Pcg64Mcg::seed_from_u64(1));
    let layers: Vec<_> = net.layers().copied().collect();
    let he = (6.0f32 / 4.0).sqrt();
    let glorot = (6.0f32 / (64.0 + 2.0)).sqrt();
    for (layer, limit) in layers.iter().zip([he, glorot]) {
        let w = &params[layer.weights_offset..layer.biases_offset];
        let max = w.iter().fold(0.0f32, |m, v| m.max(v.abs()));
        assert!(
            max <= limit && max > 0.8 * limit,
            "max |w| {max} vs limit {limit}"
        );
        let b = &params[layer.biases_offset..layer.biases_offset + layer.n_out];
        assert!(b.iter().all(|&v| v == 0.0));
    }
}

#[test]
fn bad_specs_are_refused() {
    let ok_head = || head(HeadKind::Value, vec![], Init::HeUniform);
    let base = NetSpec {
        n_inputs: 4,
        trunk: vec![8],
        trunk_init: Init::HeUniform,
        heads: vec![ok_head()],
        input_norm: None,
    };
    assert!(Network::new(base.clone()).is_ok());
    assert!(
        Network::new(NetSpec {
            n_inputs: 0,
            ..base.clone()
        })
        .is_err()
    );
    assert!(
        Network::new(NetSpec {
            trunk: vec![8, 0],
            ..base.clone()
        })
        .is_err()
    );
    assert!(
        Network::new(NetSpec {
            heads: vec![],
            ..base.clone()
        })
        .is_err()
    );
    let no_actions = head(HeadKind::Q { n_actions: 0 }, vec![], Init::HeUniform);
    assert!(
        Network::new(NetSpec {
            heads: vec![no_actions],
            ..base
        })
        .is_err()
    );
}

#[test]
fn layout_hash_tells_layouts_apart() {
    let make = |trunk: Vec<usize>, kind| {
        Network::new(NetSpec {
            n_inputs: 4,
            trunk,
            trunk_init: Init::HeUniform,
            heads: vec![head(kind, vec![], Init::HeUniform)],
            input_norm: None,
        })
        .expect("valid")
        .layout_hash()
    };
    let q = HeadKind::Q { n_actions: 2 };
    assert_eq!(make(vec![32, 32], q), make(vec![32, 32], q));
    assert_ne!(make(vec![32, 32], q), make(vec![32, 24], q));
    assert_ne!(
        make(vec![32, 32], q),
        make(vec![32, 32], HeadKind::DuelingQ { n_actions: 2 })
    );
    let gaussian = |std| HeadKind::Gaussian { dim: 2, std };
    assert_ne!(
        make(vec![32], gaussian(GaussianStd::Free)),
        make(vec![32], gaussian(GaussianStd::FromState))
    );
}

#[test]
fn a_free_gaussian_heads_log_std_are_params_of_its_own_starting_at_zero() {
    let net = Network::new(NetSpec {
        n_inputs: 3,
        trunk: vec![8],
        trunk_init: Init::HeUniform,
        heads: vec![
            head(
                HeadKind::Gaussian {
                    dim: 2,
                    std: GaussianStd::Free,
                },
                vec![],
                Init::GlorotUniform,
            ),
            head(HeadKind::Value, vec![], Init::GlorotUniform),
        ],
        input_norm: None,
    })
    .expect("valid");
    // Trunk 3·8 + 8, means 8·2 + 2, log σ 2, value 8 + 1.
    assert_eq!(net.n_params(), 32 + 18 + 2 + 9);
    let free = net.head_free_params(0);
    assert_eq!(free, 50..52);
    assert_eq!(net.head_params(0), 32..52);
    assert!(net.head_free_params(1).is_empty());
    let params = net.init_params(&mut Pcg64Mcg::seed_from_u64(1));
    assert_eq!(&params[free], &[0.0, 0.0]);
    // Every sample's output carries them after its means.
    let mut ws = net.workspace(2);
    net.forward(&params, &[0.1, 0.2, 0.3, -0.1, -0.2, -0.3], 2, &mut ws);
    let out = ws.output(0);
    assert_eq!((out[2], out[3], out[6], out[7]), (0.0, 0.0, 0.0, 0.0));
}
