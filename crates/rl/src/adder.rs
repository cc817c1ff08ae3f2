//! The n-step adder: turns one env's stream of one-step transitions into n-step transitions.
//!
//! For each step `t` of an env it emits `(s_t, a_t, Σ_{k<m} γ^k r_{t+k}, discount = d·γ^(m-1),
//! s_{t+m})` with `m = n`, or fewer when the episode ends first (`d` is the last one-step
//! transition's discount: 0 if the episode terminated, 1 if it was truncated, when `s_{t+m}` is
//! the true final observation). A learner's target `r + γ·discount·V(s')` is then the n-step
//! target. A transition leaves the adder `n - 1` steps late; an episode's last ones all leave at
//! its end, the very last flagged `episode_end`. Over whole episodes it emits one transition per
//! env step, as with `n = 1`. Returns never flow across an episode end.

use std::collections::VecDeque;

use crate::transition::Transition;

/// An n-step adder for a batch of envs.
#[derive(Debug, Clone)]
pub struct NStepAdder {
    n_step: usize,
    gamma: f32,
    /// Per env, the one-step transitions not yet emitted.
    pending: Vec<VecDeque<Transition>>,
}

impl NStepAdder {
    /// For `n_envs` envs, returns over `n_step` ≥ 1 steps discounted by `gamma`.
    pub fn new(n_envs: usize, n_step: usize, gamma: f32) -> Self {
        Self {
            n_step,
            gamma,
            pending: (0..n_envs)
                .map(|_| VecDeque::with_capacity(n_step))
                .collect(),
        }
    }

    /// Takes one batch step (one one-step transition per env, in env order) and appends the
    /// n-step transitions it completes: between none and all of an env's pending ones.
    pub fn add_step(&mut self, step: &[Transition], out: &mut Vec<Transition>) {
        for (pending, t) in self.pending.iter_mut().zip(step) {
            pending.push_back(*t);
            if t.episode_end {
                while !pending.is_empty() {
                    out.push(n_step_transition(pending, self.gamma, pending.len() == 1));
                    pending.pop_front();
                }
            } else if pending.len() == self.n_step {
                out.push(n_step_transition(pending, self.gamma, false));
                pending.pop_front();
            }
        }
    }

    /// One-step transitions held back, over all envs.
    pub fn held_back(&self) -> usize {
        self.pending.iter().map(VecDeque::len).sum()
    }
}

/// The n-step transition from the first of `window` (consecutive one-step transitions of one env,
/// only the last of which may end the episode) to the end of the window.
fn n_step_transition(window: &VecDeque<Transition>, gamma: f32, episode_end: bool) -> Transition {
    let (first, last) = (window[0], window[window.len() - 1]);
    let mut reward = 0.0f32;
    let mut discount = 1.0f32;
    for (k, t) in window.iter().enumerate() {
        if k > 0 {
            discount *= gamma;
        }
        reward += discount * t.reward;
    }
    Transition {
        obs: first.obs,
        action: first.action,
        log_prob: first.log_prob,
        reward,
        discount: discount * last.discount,
        next_obs: last.next_obs,
        episode_end,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A one-step transition from state `s` to `s + 1` with reward `r`; `end` 0: none, 1:
    /// terminated, 2: truncated.
    fn step(s: f32, r: f32, end: u8) -> Transition {
        Transition {
            obs: [s; 4].into(),
            action: (s as u8) % 2,
            log_prob: 0.0,
            reward: r,
            discount: if end == 1 { 0.0 } else { 1.0 },
            next_obs: [s + 1.0; 4].into(),
            episode_end: end != 0,
        }
    }

    /// (first state, last next state, reward, discount, episode_end) of a transition.
    type Summary = (f32, f32, f32, f32, bool);

    fn summary(out: &[Transition]) -> Vec<Summary> {
        out.iter()
            .map(|t| (t.obs[0], t.next_obs[0], t.reward, t.discount, t.episode_end))
            .collect()
    }

    #[test]
    fn golden_three_step_transitions_of_one_env() {
        // γ = 0.5, n = 3; rewards 1, 2, 4, 8, then a termination with reward -16, then a new
        // episode truncated after two steps (rewards 1, 1).
        let mut adder = NStepAdder::new(1, 3, 0.5);
        let steps = [
            step(0.0, 1.0, 0),
            step(1.0, 2.0, 0),
            step(2.0, 4.0, 0),
            step(3.0, 8.0, 0),
            step(4.0, -16.0, 1),
            step(10.0, 1.0, 0),
            step(11.0, 1.0, 2),
        ];
        // steps in -> transitions out after each step.
        let expected: [&[Summary]; 7] = [
            &[],
            &[],
            &[(0.0, 3.0, 1.0 + 1.0 + 1.0, 0.25, false)],
            &[(1.0, 4.0, 2.0 + 2.0 + 2.0, 0.25, false)],
            &[
                (2.0, 5.0, 4.0 + 4.0 - 4.0, 0.0, false),
                (3.0, 5.0, 8.0 - 8.0, 0.0, false),
                (4.0, 5.0, -16.0, 0.0, true),
            ],
            &[],
            &[
                (10.0, 12.0, 1.0 + 0.5, 0.5, false),
                (11.0, 12.0, 1.0, 1.0, true),
            ],
        ];
        for (s, want) in steps.iter().zip(expected) {
            let mut out = Vec::new();
            adder.add_step(std::slice::from_ref(s), &mut out);
            assert_eq!(summary(&out), want, "after state {}", s.obs[0]);
        }
        assert_eq!(adder.held_back(), 0);
    }

    #[test]
    fn envs_of_a_batch_are_added_apart_and_in_env_order() {
        let mut adder = NStepAdder::new(2, 2, 1.0);
        let mut out = Vec::new();
        adder.add_step(&[step(0.0, 1.0, 0), step(100.0, 5.0, 1)], &mut out);
        assert_eq!(summary(&out), [(100.0, 101.0, 5.0, 0.0, true)]);
        assert_eq!(adder.held_back(), 1);
        out.clear();
        adder.add_step(&[step(1.0, 2.0, 0), step(200.0, 7.0, 0)], &mut out);
        assert_eq!(summary(&out), [(0.0, 2.0, 3.0, 1.0, false)]);
        assert_eq!(adder.held_back(), 2);
    }

    #[test]
    fn one_step_is_the_identity() {
        let mut adder = NStepAdder::new(1, 1, 0.9);
        let steps = [step(0.0, 1.0, 0), step(1.0, 2.0, 1), step(5.0, 3.0, 2)];
        let mut out = Vec::new();
        for s in &steps {
            adder.add_step(std::slice::from_ref(s), &mut out);
        }
        assert_eq!(out, steps);
    }
}
