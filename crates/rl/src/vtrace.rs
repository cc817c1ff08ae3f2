//! V-trace (Espeholt et al., 2018, §4.1): value targets and policy-gradient advantages of a
//! trajectory acted on by a behaviour policy μ, for the learner's policy π.
//!
//! ```text
//! ρ_t = min(ρ̄, π(a_t|x_t) / μ(a_t|x_t))        c_t = λ min(c̄, π(a_t|x_t) / μ(a_t|x_t))
//! δ_t = ρ_t (r_t + γ_t V(x'_t) - V(x_t))       (γ_t = γ, or 0 after a termination)
//! v_t = V(x_t) + δ_t + γ_t c_t (v_{t+1} - V(x_{t+1}))     (the trace stops at an episode's
//!                                                          end and at the trajectory's)
//! A_t = ρ_t (r_t + γ_t v'_{t+1} - V(x_t))      (v'_{t+1} = v_{t+1}, or V(x'_t) where the trace
//!                                              stops)
//! ```
//!
//! `x'_t` is the observation after step t (the true final one at a truncation, so a truncated
//! episode bootstraps through it). On-policy (π = μ) with ρ̄, c̄ ≥ 1 the targets are GAE(λ)'s
//! returns, and with λ = 1 the n-step returns to the trace's end.
//!
//! Pure and per env: [`vtrace`] takes one env's steps in time order.

/// One step of one env, as V-trace reads it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct VtraceStep {
    /// V(x_t) under the learner's params.
    pub value: f32,
    /// V(x'_t): the value of the observation after the step.
    pub next_value: f32,
    /// r_t.
    pub reward: f32,
    /// γ_t: γ times the step's discount (0 after a termination).
    pub discount: f32,
    /// log π(a_t|x_t) - log μ(a_t|x_t).
    pub log_ratio: f32,
    /// The step ended an episode: the trace stops here.
    pub episode_end: bool,
}

/// V-trace's truncation levels and λ.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Truncation {
    /// ρ̄.
    pub rho_bar: f32,
    /// c̄.
    pub c_bar: f32,
    /// λ.
    pub lambda: f32,
}

/// The targets `v_t` and advantages `A_t` of `steps` (one env, in time order), written into
/// `targets` and `advantages` (as long as `steps`); returns the mean truncated weight ρ.
pub fn vtrace(
    steps: &[VtraceStep],
    truncation: Truncation,
    targets: &mut [f32],
    advantages: &mut [f32],
) -> f32 {
    assert!(targets.len() == steps.len() && advantages.len() == steps.len());
    let mut rho_sum = 0.0f32;
    // v_{t+1} - V(x_{t+1}), and v_{t+1}, of the step after the current one (if the trace goes on).
    let mut correction_after = 0.0f32;
    let mut target_after = 0.0f32;
    let last = steps.len().saturating_sub(1);
    for t in (0..steps.len()).rev() {
        let s = &steps[t];
        let ratio = s.log_ratio.exp();
        let rho = ratio.min(truncation.rho_bar);
        let c = truncation.lambda * ratio.min(truncation.c_bar);
        let stops = s.episode_end || t == last;
        let (carry, next_target) = if stops {
            (0.0, s.next_value)
        } else {
            (c * correction_after, target_after)
        };
        let delta = rho * (s.reward + s.discount * s.next_value - s.value);
        let correction = delta + s.discount * carry;
        targets[t] = s.value + correction;
        advantages[t] = rho * (s.reward + s.discount * next_target - s.value);
        correction_after = correction;
        target_after = targets[t];
        rho_sum += rho;
    }
    rho_sum / steps.len().max(1) as f32
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{RngExt, SeedableRng};

    /// Steps with varied values, rewards, ratios both sides of 1, a termination and a truncation.
    fn random_steps(n: usize, seed: u64, on_policy: bool) -> Vec<VtraceStep> {
        let mut rng = rand_pcg::Pcg64Mcg::seed_from_u64(seed);
        let values: Vec<f32> = (0..=n).map(|_| rng.random_range(-2.0..2.0)).collect();
        (0..n)
            .map(|t| {
                let terminated = t == n / 3;
                let truncated = t == 2 * n / 3;
                VtraceStep {
                    value: values[t],
                    // After an episode's end the next step's observation is a new episode's
                    // first: x'_t is not x_{t+1} there.
                    next_value: if terminated || truncated {
                        rng.random_range(-2.0..2.0)
                    } else {
                        values[t + 1]
                    },
                    reward: rng.random_range(-1.0..1.0),
                    discount: if terminated { 0.0 } else { 0.9 },
                    log_ratio: if on_policy {
                        0.0
                    } else {
                        rng.random_range(-1.5..1.5)
                    },
                    episode_end: terminated || truncated,
                }
            })
            .collect()
    }

    /// The paper's definition, summed out: v_s = V(x_s) + Σ_{t=s}^{e} (Π_{i=s}^{t-1} γ_i c_i)
    /// δ_t, where e is the first step at or after s where the trace stops.
    fn naive(steps: &[VtraceStep], tr: Truncation) -> (Vec<f32>, Vec<f32>) {
        let n = steps.len();
        let rho = |s: &VtraceStep| s.log_ratio.exp().min(tr.rho_bar);
        let c = |s: &VtraceStep| tr.lambda * s.log_ratio.exp().min(tr.c_bar);
        let delta = |s: &VtraceStep| rho(s) * (s.reward + s.discount * s.next_value - s.value);
        let stops = |t: usize| steps[t].episode_end || t == n - 1;
        let targets: Vec<f32> = (0..n)
            .map(|s| {
                let mut sum = 0.0f64;
                let mut weight = 1.0f64;
                let mut t = s;
                loop {
                    sum += weight * f64::from(delta(&steps[t]));
                    if stops(t) {
                        break;
                    }
                    weight *= f64::from(steps[t].discount * c(&steps[t]));
                    t += 1;
                }
                (f64::from(steps[s].value) + sum) as f32
            })
            .collect();
        let advantages = (0..n)
            .map(|s| {
                let st = &steps[s];
                let next = if stops(s) {
                    st.next_value
                } else {
                    targets[s + 1]
                };
                rho(st) * (st.reward + st.discount * next - st.value)
            })
            .collect();
        (targets, advantages)
    }

    fn close(a: &[f32], b: &[f32], what: &str) {
        for (t, (x, y)) in a.iter().zip(b).enumerate() {
            assert!(
                (x - y).abs() <= 1e-5 * (1.0 + y.abs()),
                "{what} at t={t}: {x} against {y}"
            );
        }
    }

    #[test]
    fn the_recursion_equals_the_summed_definition() {
        for (seed, tr) in [
            (
                1,
                Truncation {
                    rho_bar: 1.0,
                    c_bar: 1.0,
                    lambda: 1.0,
                },
            ),
            (
                2,
                Truncation {
                    rho_bar: 2.0,
                    c_bar: 0.5,
                    lambda: 1.0,
                },
            ),
            (
                3,
                Truncation {
                    rho_bar: 1.0,
                    c_bar: 1.0,
                    lambda: 0.8,
                },
            ),
            (
                4,
                Truncation {
                    rho_bar: 10.0,
                    c_bar: 10.0,
                    lambda: 0.95,
                },
            ),
        ] {
            let steps = random_steps(30, seed, false);
            let (mut v, mut a) = (vec![0.0; 30], vec![0.0; 30]);
            vtrace(&steps, tr, &mut v, &mut a);
            let (nv, na) = naive(&steps, tr);
            close(&v, &nv, "target");
            close(&a, &na, "advantage");
        }
    }

    /// On-policy, untruncated, λ = 1: every target is the n-step return to the trace's end,
    /// bootstrapped from V(x') there.
    #[test]
    fn on_policy_targets_are_n_step_returns() {
        let steps = random_steps(25, 7, true);
        let tr = Truncation {
            rho_bar: 1.0,
            c_bar: 1.0,
            lambda: 1.0,
        };
        let (mut v, mut a) = (vec![0.0; 25], vec![0.0; 25]);
        let mean_rho = vtrace(&steps, tr, &mut v, &mut a);
        assert_eq!(mean_rho, 1.0);
        let mut expected = vec![0.0f32; 25];
        for s in 0..25 {
            let (mut ret, mut weight, mut t) = (0.0f32, 1.0f32, s);
            loop {
                ret += weight * steps[t].reward;
                weight *= steps[t].discount;
                if steps[t].episode_end || t == 24 {
                    ret += weight * steps[t].next_value;
                    break;
                }
                t += 1;
            }
            expected[s] = ret;
        }
        close(&v, &expected, "n-step return");
        // And the advantage is the return less the value.
        let returns_less_values: Vec<f32> = expected
            .iter()
            .zip(&steps)
            .map(|(g, s)| g - s.value)
            .collect();
        close(&a, &returns_less_values, "advantage");
    }

    /// Truncated weights: a ratio far above ρ̄ counts as ρ̄, one below stays.
    #[test]
    fn weights_are_truncated_at_rho_bar() {
        let step = |log_ratio| VtraceStep {
            value: 0.0,
            next_value: 0.0,
            reward: 1.0,
            discount: 0.9,
            log_ratio,
            episode_end: true,
        };
        let tr = Truncation {
            rho_bar: 1.0,
            c_bar: 1.0,
            lambda: 1.0,
        };
        let (mut v, mut a) = (vec![0.0; 2], vec![0.0; 2]);
        vtrace(&[step(3.0), step(-1.0)], tr, &mut v, &mut a);
        assert_eq!(v[0], 1.0);
        assert!((v[1] - (-1.0f32).exp()).abs() < 1e-7);
    }
}
