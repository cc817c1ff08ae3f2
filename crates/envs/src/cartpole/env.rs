//! One CartPole-v1 environment: Gymnasium's `gym.make("CartPole-v1")` with its `TimeLimit`.
//!
//! `reset(seed)` re-creates the RNG like `env.reset(seed=seed)`; `reset_unseeded()` continues the
//! current stream like `env.reset()`. Every step gives reward 1.0, the terminating one included.
//! `terminated` (pole fell, cart left) and `truncated` (500 steps) are kept apart: learners must
//! bootstrap through a truncation and must not through a termination.

use crate::cartpole::dynamics::{MAX_EPISODE_STEPS, Obs, State, is_terminal, observe, step_state};
use crate::seeding::Pcg64;

/// What one `step` returns.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Step {
    /// The observation after the step.
    pub obs: Obs,
    /// 1.0 on every step of an episode, the terminating one included; 0.0 when stepping an env
    /// whose episode already ended (Gymnasium does the same and warns).
    pub reward: f32,
    /// The pole fell or the cart left the track.
    pub terminated: bool,
    /// The 500-step time limit was reached (the episode ended without failing).
    pub truncated: bool,
}

impl Step {
    /// The episode is over, for either reason.
    pub fn done(&self) -> bool {
        self.terminated || self.truncated
    }
}

/// A CartPole-v1 env with its own numpy-compatible RNG stream.
#[derive(Debug, Clone)]
pub struct CartPole {
    state: State,
    rng: Pcg64,
    elapsed_steps: u32,
    done: bool,
}

const INITIAL_LOW: f64 = -0.05;
const INITIAL_HIGH: f64 = 0.05;

/// The state `reset` draws: four `uniform(-0.05, 0.05)` in order.
pub(crate) fn initial_state(rng: &mut Pcg64) -> State {
    std::array::from_fn(|_| rng.uniform(INITIAL_LOW, INITIAL_HIGH))
}

impl CartPole {
    /// A new env, already reset with `seed` (as `env.reset(seed=seed)`).
    pub fn new(seed: u64) -> Self {
        let mut env = Self {
            state: [0.0; 4],
            rng: Pcg64::from_seed(seed),
            elapsed_steps: 0,
            done: false,
        };
        env.reset_unseeded();
        env
    }

    /// `env.reset(seed=seed)`: a fresh RNG stream, then a new initial state.
    pub fn reset(&mut self, seed: u64) -> Obs {
        self.rng = Pcg64::from_seed(seed);
        self.reset_unseeded()
    }

    /// `env.reset()`: a new initial state from the continuing RNG stream.
    pub fn reset_unseeded(&mut self) -> Obs {
        self.state = initial_state(&mut self.rng);
        self.elapsed_steps = 0;
        self.done = false;
        observe(&self.state)
    }

    /// Applies `action` (0 = push left, 1 = push right).
    pub fn step(&mut self, action: u8) -> Step {
        let was_done = self.done;
        self.state = step_state(&self.state, action);
        self.elapsed_steps = self.elapsed_steps.saturating_add(1);
        let terminated = is_terminal(&self.state);
        let truncated = self.elapsed_steps >= MAX_EPISODE_STEPS;
        self.done = was_done || terminated || truncated;
        Step {
            obs: observe(&self.state),
            reward: if was_done { 0.0 } else { 1.0 },
            terminated,
            truncated,
        }
    }

    /// The internal float64 state.
    pub fn state(&self) -> &State {
        &self.state
    }

    /// Sets the internal state (for replaying recorded trajectories); the step counter is kept.
    pub fn set_state(&mut self, state: State) {
        self.state = state;
    }

    /// The current observation.
    pub fn obs(&self) -> Obs {
        observe(&self.state)
    }

    /// Steps taken since the last reset.
    pub fn elapsed_steps(&self) -> u32 {
        self.elapsed_steps
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn same_seed_same_initial_state_and_stream_continues() {
        let a = CartPole::new(3);
        let mut b = CartPole::new(0);
        b.reset(3);
        assert_eq!(a.state(), b.state());
        let first = *b.state();
        b.reset_unseeded();
        assert_ne!(&first, b.state());
        for v in b.state() {
            assert!((-0.05..0.05).contains(v));
        }
    }

    #[test]
    fn truncates_at_500_steps_without_terminating() {
        // Alternating pushes keep the pole up for a while; put the state back to rest each step
        // so that only the step counter decides.
        let mut env = CartPole::new(0);
        for t in 1..=MAX_EPISODE_STEPS {
            env.set_state([0.0; 4]);
            let step = env.step((t % 2) as u8);
            assert!(!step.terminated);
            assert_eq!(step.truncated, t == MAX_EPISODE_STEPS, "step {t}");
            assert_eq!(step.reward, 1.0);
        }
        let after = env.step(0);
        assert_eq!(after.reward, 0.0);
    }

    #[test]
    fn falling_pole_terminates_with_reward_one() {
        let mut env = CartPole::new(1);
        let mut last = None;
        for _ in 0..200 {
            let step = env.step(1);
            if step.done() {
                last = Some(step);
                break;
            }
        }
        let last = last.expect("always pushing right must end the episode");
        assert!(last.terminated && !last.truncated);
        assert_eq!(last.reward, 1.0);
    }
}
