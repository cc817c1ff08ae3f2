//! Adam (Kingma & Ba, Algorithm 1) on a flat params vector, with optional gradient-norm clipping.
//!
//! ```text
//! g ← g · min(1, c / (‖g‖ + 1e-6))              (only with max_grad_norm = c)
//! t ← t + 1
//! m ← β1 m + (1 - β1) g
//! v ← β2 v + (1 - β2) g²
//! p ← p - lr · (m / (1 - β1ᵗ)) / (sqrt(v / (1 - β2ᵗ)) + ε)
//! ```
//!
//! This is PyTorch's form (ε added after the bias correction). Keras 2.0.3 folds the correction
//! into the step size instead (`lr_t = lr sqrt(1-β2ᵗ)/(1-β1ᵗ)`, ε not corrected); the two differ
//! only in how ε is scaled, which is 1e-8 against gradients of order 1e-3 and up.
//!
//! With `lr_decay`, every learning rate is scaled by `1 - (1 - f)·min(t₀/T, 1)` at the step whose
//! counter was `t₀` before it (the first step at full rate; `f` of it from step `T + 1` on).
//!
//! Learning rates can differ by params range (e.g. an actor head at 1e-3 and a critic head at 5e-3
//! in one network); the moments and the step counter are shared plain data, so a checkpoint is just
//! these vectors.

use std::ops::Range;

/// Adam's hyperparameters.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AdamConfig {
    /// Step size.
    pub lr: f32,
    /// Decay of the first moment.
    pub beta1: f32,
    /// Decay of the second moment.
    pub beta2: f32,
    /// Added to the denominator.
    pub eps: f32,
    /// Clip the gradient to this global L2 norm, if set.
    pub max_grad_norm: Option<f32>,
    /// Anneal every learning rate linearly, if set.
    pub lr_decay: Option<LrDecay>,
}

/// Linear learning-rate decay over the optimiser's steps.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LrDecay {
    /// Fraction of each learning rate left at the end, in (0, 1].
    pub final_fraction: f32,
    /// Steps over which the rates fall, at least 1.
    pub steps: u64,
}

impl LrDecay {
    /// The factor of the step taken when the counter is `t` (steps already taken).
    pub fn factor(&self, t: u64) -> f32 {
        let progress = (t as f64 / self.steps as f64).min(1.0);
        (1.0 - (1.0 - f64::from(self.final_fraction)) * progress) as f32
    }
}

impl Default for AdamConfig {
    fn default() -> Self {
        Self {
            lr: 1e-3,
            beta1: 0.9,
            beta2: 0.999,
            eps: 1e-8,
            max_grad_norm: None,
            lr_decay: None,
        }
    }
}

/// An Adam hyperparameter out of range.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum AdamConfigError {
    /// The learning rate is not a finite positive number.
    #[error("learning rate must be finite and positive, got {0}")]
    LearningRate(f32),
    /// A β outside [0, 1).
    #[error("{name} must be in [0, 1), got {value}")]
    Beta {
        /// `beta1` or `beta2`.
        name: &'static str,
        /// The value given.
        value: f32,
    },
    /// ε not finite and positive.
    #[error("eps must be finite and positive, got {0}")]
    Eps(f32),
    /// Clip norm not finite and positive.
    #[error("max_grad_norm must be finite and positive, got {0}")]
    MaxGradNorm(f32),
    /// A decay whose final fraction is outside (0, 1] or that lasts no step.
    #[error(
        "lr_decay needs final_fraction in (0, 1] and at least 1 step, got {final_fraction} over {steps}"
    )]
    LrDecay {
        /// The fraction given.
        final_fraction: f32,
        /// The steps given.
        steps: u64,
    },
}

impl AdamConfigError {
    /// The config field at fault (`lr`, `beta1`, `beta2`, `eps`, `max_grad_norm`).
    pub fn field(&self) -> &'static str {
        match self {
            Self::LearningRate(_) => "lr",
            Self::Beta { name, .. } => name,
            Self::Eps(_) => "eps",
            Self::MaxGradNorm(_) => "max_grad_norm",
            Self::LrDecay { .. } => "lr_decay",
        }
    }
}

impl AdamConfig {
    /// Checks every field once, so the optimiser never has to.
    pub fn validate(&self) -> Result<(), AdamConfigError> {
        check_lr(self.lr)?;
        for (name, value) in [("beta1", self.beta1), ("beta2", self.beta2)] {
            if !(0.0..1.0).contains(&value) {
                return Err(AdamConfigError::Beta { name, value });
            }
        }
        if !(self.eps.is_finite() && self.eps > 0.0) {
            return Err(AdamConfigError::Eps(self.eps));
        }
        if let Some(c) = self.max_grad_norm
            && !(c.is_finite() && c > 0.0)
        {
            return Err(AdamConfigError::MaxGradNorm(c));
        }
        if let Some(d) = self.lr_decay
            && !(d.final_fraction > 0.0 && d.final_fraction <= 1.0 && d.steps >= 1)
        {
            return Err(AdamConfigError::LrDecay {
                final_fraction: d.final_fraction,
                steps: d.steps,
            });
        }
        Ok(())
    }
}

fn check_lr(lr: f32) -> Result<(), AdamConfigError> {
    if lr.is_finite() && lr > 0.0 {
        Ok(())
    } else {
        Err(AdamConfigError::LearningRate(lr))
    }
}

/// What one step measured.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AdamStats {
    /// L2 norm of the gradient before clipping.
    pub grad_norm: f32,
}

/// Adam's state: plain data.
#[derive(Debug, Clone, PartialEq)]
pub struct Adam {
    /// The hyperparameters.
    pub config: AdamConfig,
    /// `m`, one per param.
    pub first_moment: Vec<f32>,
    /// `v`, one per param.
    pub second_moment: Vec<f32>,
    /// Steps taken.
    pub t: u64,
    /// Ranges of params with their own learning rate (others use `config.lr`), sorted, disjoint.
    pub lr_groups: Vec<(Range<usize>, f32)>,
}

impl Adam {
    /// A fresh optimiser for `n_params` params.
    pub fn new(n_params: usize, config: AdamConfig) -> Result<Self, AdamConfigError> {
        config.validate()?;
        Ok(Self {
            config,
            first_moment: vec![0.0; n_params],
            second_moment: vec![0.0; n_params],
            t: 0,
            lr_groups: Vec::new(),
        })
    }

    /// A fresh optimiser for `n_params` params with this one's settings (no learning-rate
    /// groups): another network of the same run.
    pub fn fresh_like(&self, n_params: usize) -> Self {
        Self {
            config: self.config,
            first_moment: vec![0.0; n_params],
            second_moment: vec![0.0; n_params],
            t: 0,
            lr_groups: Vec::new(),
        }
    }

    /// Gives `range` its own learning rate. Groups may not overlap.
    pub fn set_group_lr(&mut self, range: Range<usize>, lr: f32) -> Result<(), AdamConfigError> {
        check_lr(lr)?;
        assert!(
            range.start < range.end && range.end <= self.first_moment.len(),
            "group {range:?} outside the params"
        );
        assert!(
            self.lr_groups
                .iter()
                .all(|(r, _)| r.end <= range.start || range.end <= r.start),
            "learning-rate groups overlap"
        );
        let at = self
            .lr_groups
            .partition_point(|(r, _)| r.start < range.start);
        self.lr_groups.insert(at, (range, lr));
        Ok(())
    }

    /// One update of `params` from `grads`.
    pub fn step(&mut self, params: &mut [f32], grads: &[f32]) -> AdamStats {
        let n = self.first_moment.len();
        assert_eq!(params.len(), n, "params length");
        assert_eq!(grads.len(), n, "grads length");
        let grad_norm = grads.iter().map(|g| g * g).sum::<f32>().sqrt();
        let scale = match self.config.max_grad_norm {
            Some(c) if grad_norm > c => c / (grad_norm + 1e-6),
            _ => 1.0,
        };
        let lr_factor = self.config.lr_decay.map_or(1.0, |d| d.factor(self.t));
        self.t += 1;
        let AdamConfig {
            beta1, beta2, eps, ..
        } = self.config;
        let t = i32::try_from(self.t).unwrap_or(i32::MAX);
        let correction1 = (1.0 - f64::from(beta1).powi(t)) as f32;
        let correction2 = (1.0 - f64::from(beta2).powi(t)) as f32;
        let mut update = |range: Range<usize>, lr: f32| {
            let m = &mut self.first_moment[range.clone()];
            let v = &mut self.second_moment[range.clone()];
            for ((p, &g), (m, v)) in params[range.clone()]
                .iter_mut()
                .zip(&grads[range])
                .zip(m.iter_mut().zip(v.iter_mut()))
            {
                let g = g * scale;
                *m = flush_tiny(beta1 * *m + (1.0 - beta1) * g);
                *v = flush_tiny(beta2 * *v + (1.0 - beta2) * g * g);
                *p -= lr * lr_factor * (*m / correction1) / ((*v / correction2).sqrt() + eps);
            }
        };
        // Walk the params in order (groups are kept sorted and disjoint); params outside every
        // group use the default rate.
        let mut cursor = 0;
        for (range, lr) in &self.lr_groups {
            update(cursor..range.start, self.config.lr);
            update(range.clone(), *lr);
            cursor = range.end;
        }
        update(cursor..n, self.config.lr);
        AdamStats { grad_norm }
    }
}

/// Moments of params whose gradient stays zero (weights into a dead ReLU) decay geometrically
/// into the subnormal range, where every arithmetic operation costs ~100 cycles on x86: measured,
/// this made Adam 40 % of a DQN learner step. Below 1e-30 a moment contributes nothing to an
/// update (lr · 1e-30 / (sqrt(v) + ε) < 1e-25), so it is set to zero. Compiles to a blend.
#[inline]
fn flush_tiny(x: f32) -> f32 {
    if x.abs() < 1e-30 { 0.0 } else { x }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn first_steps_match_hand_computation() {
        // Two params, lr 0.1, default betas, eps 1e-8.
        // Step 1, g = [0.5, -2]: m = [0.05, -0.2], v = [0.00025, 0.004];
        //   m̂ = [0.5, -2], v̂ = [0.25, 4] → p -= 0.1 * m̂ / (sqrt(v̂) + 1e-8) = 0.1 * [1, -1] (to 1e-8)
        // Step 2, g = [0.5, 0]: m = [0.095, -0.18], v = [0.00049975, 0.003996];
        //   m̂ = m / 0.19 = [0.5, -0.947368...], v̂ = v / 0.001999 = [0.25, 1.998999...]
        //   p -= 0.1 * [0.5/0.5, -0.947368/1.413860] = 0.1 * [1, -0.670057]
        let config = AdamConfig {
            lr: 0.1,
            ..AdamConfig::default()
        };
        let mut adam = Adam::new(2, config).expect("valid config");
        let mut p = [1.0f32, 1.0];
        adam.step(&mut p, &[0.5, -2.0]);
        assert!(
            (p[0] - 0.9).abs() < 1e-6 && (p[1] - 1.1).abs() < 1e-6,
            "{p:?}"
        );
        adam.step(&mut p, &[0.5, 0.0]);
        assert!((p[0] - 0.8).abs() < 1e-6, "{p:?}");
        assert!((p[1] - (1.1 + 0.0670057)).abs() < 1e-5, "{p:?}");
        assert_eq!(adam.t, 2);
    }

    #[test]
    fn clipping_scales_the_gradient_to_the_norm() {
        let config = AdamConfig {
            lr: 1.0,
            max_grad_norm: Some(1.0),
            ..AdamConfig::default()
        };
        let mut clipped = Adam::new(2, config).expect("valid");
        let mut p = [0.0f32; 2];
        let stats = clipped.step(&mut p, &[3.0, 4.0]);
        assert_eq!(stats.grad_norm, 5.0);
        // After clipping, g = [0.6, 0.8] (to 1e-6), so m = 0.1 g.
        assert!((clipped.first_moment[0] - 0.06).abs() < 1e-6);
        assert!((clipped.first_moment[1] - 0.08).abs() < 1e-6);
    }

    #[test]
    fn groups_get_their_own_rate() {
        let mut adam = Adam::new(3, AdamConfig::default()).expect("valid");
        adam.set_group_lr(1..2, 0.01).expect("valid lr");
        let mut p = [0.0f32; 3];
        adam.step(&mut p, &[1.0, 1.0, 1.0]);
        // The first step moves every param by (about) its learning rate.
        assert!(
            (p[0] + 1e-3).abs() < 1e-7 && (p[2] + 1e-3).abs() < 1e-7,
            "{p:?}"
        );
        assert!((p[1] + 1e-2).abs() < 1e-7, "{p:?}");
    }

    #[test]
    fn decay_scales_every_rate_linearly_then_holds() {
        let decay = LrDecay {
            final_fraction: 0.25,
            steps: 4,
        };
        let factors: Vec<f32> = (0..7).map(|t| decay.factor(t)).collect();
        assert_eq!(factors, [1.0, 0.8125, 0.625, 0.4375, 0.25, 0.25, 0.25]);
        // Against an undecayed twin: with a constant gradient Adam's normalised step is the same
        // every step, so each step of the decayed one is the factor times the twin's.
        let config = AdamConfig {
            lr: 0.1,
            ..AdamConfig::default()
        };
        let mut plain = Adam::new(2, config).expect("valid");
        let mut decayed = Adam::new(
            2,
            AdamConfig {
                lr_decay: Some(decay),
                ..config
            },
        )
        .expect("valid");
        decayed.set_group_lr(1..2, 0.2).expect("valid lr");
        plain.set_group_lr(1..2, 0.2).expect("valid lr");
        let (mut p, mut q) = ([0.0f32; 2], [0.0f32; 2]);
        for &factor in &factors {
            let (p0, q0) = (p, q);
            plain.step(&mut p, &[1.0, 1.0]);
            decayed.step(&mut q, &[1.0, 1.0]);
            for i in 0..2 {
                let expected = factor * (p[i] - p0[i]);
                assert!(((q[i] - q0[i]) - expected).abs() < 1e-6, "{i}: {q:?} {p:?}");
            }
        }
    }

    #[test]
    fn vanishing_moments_become_zero_instead_of_subnormal() {
        let mut adam = Adam::new(1, AdamConfig::default()).expect("valid");
        let mut p = [0.0f32];
        adam.step(&mut p, &[1e-3]);
        for _ in 0..2000 {
            adam.step(&mut p, &[0.0]);
        }
        assert_eq!(adam.first_moment[0], 0.0);
        assert!(adam.second_moment[0] == 0.0 || adam.second_moment[0].is_normal());
    }

    #[test]
    fn bad_hyperparameters_are_refused() {
        let bad = [
            AdamConfig {
                lr: -1e-3,
                ..AdamConfig::default()
            },
            AdamConfig {
                lr: f32::NAN,
                ..AdamConfig::default()
            },
            AdamConfig {
                beta1: 1.0,
                ..AdamConfig::default()
            },
            AdamConfig {
                eps: 0.0,
                ..AdamConfig::default()
            },
            AdamConfig {
                max_grad_norm: Some(0.0),
                ..AdamConfig::default()
            },
            AdamConfig {
                lr_decay: Some(LrDecay {
                    final_fraction: 0.0,
                    steps: 10,
                }),
                ..AdamConfig::default()
            },
            AdamConfig {
                lr_decay: Some(LrDecay {
                    final_fraction: 0.5,
                    steps: 0,
                }),
                ..AdamConfig::default()
            },
        ];
        for config in bad {
            assert!(Adam::new(1, config).is_err(), "{config:?}");
        }
    }
}
