//! One environment with Gymnasium's `TimeLimit`: `gym.make(id)` for any [`Dynamics`].
//!
//! `reset(seed)` re-creates the RNG like `env.reset(seed=seed)`; `reset_unseeded()` continues the
//! current stream like `env.reset()`. `terminated` (the dynamics ended the episode) and
//! `truncated` (the time limit) are kept apart: learners must bootstrap through a truncation and
//! must not through a termination. Stepping an env whose episode already ended gives reward 0
//! (Gymnasium warns and does the same for CartPole).

use crate::Dynamics;
use crate::seeding::Pcg64;

/// What one `step` returns.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Step<O> {
    /// The observation after the step.
    pub obs: O,
    /// The env's reward for the step (0 when stepping an env whose episode already ended).
    pub reward: f32,
    /// The dynamics ended the episode (CartPole's pole fell, Acrobot's tip reached the line).
    pub terminated: bool,
    /// The time limit was reached (the episode ended without terminating).
    pub truncated: bool,
}

impl<O> Step<O> {
    /// The episode is over, for either reason.
    pub fn done(&self) -> bool {
        self.terminated || self.truncated
    }
}

/// An env of dynamics `D` with its own numpy-compatible RNG stream.
#[derive(Debug, Clone)]
pub struct Env<D: Dynamics> {
    state: D::State,
    rng: Pcg64,
    elapsed_steps: u32,
    done: bool,
}

impl<D: Dynamics> Env<D> {
    /// A new env, already reset with `seed` (as `env.reset(seed=seed)`).
    pub fn new(seed: u64) -> Self {
        let mut rng = Pcg64::from_seed(seed);
        Self {
            state: D::reset_state(&mut rng),
            rng,
            elapsed_steps: 0,
            done: false,
        }
    }

    /// `env.reset(seed=seed)`: a fresh RNG stream, then a new initial state.
    pub fn reset(&mut self, seed: u64) -> D::Obs {
        self.rng = Pcg64::from_seed(seed);
        self.reset_unseeded()
    }

    /// `env.reset()`: a new initial state from the continuing RNG stream.
    pub fn reset_unseeded(&mut self) -> D::Obs {
        self.state = D::reset_state(&mut self.rng);
        self.elapsed_steps = 0;
        self.done = false;
        D::observe(&self.state)
    }

    /// Applies `action` (a discrete one below the space's count; a box one as given, the
    /// dynamics clip it as Gymnasium's do).
    pub fn step(&mut self, action: D::Action) -> Step<D::Obs> {
        let was_done = self.done;
        let before = self.state;
        self.state = D::step(&before, action);
        self.elapsed_steps = self.elapsed_steps.saturating_add(1);
        let terminated = D::terminated(&self.state);
        let truncated = self.elapsed_steps >= D::MAX_EPISODE_STEPS;
        self.done = was_done || terminated || truncated;
        Step {
            obs: D::observe(&self.state),
            reward: if was_done {
                0.0
            } else {
                D::reward(&before, action, terminated) as f32
            },
            terminated,
            truncated,
        }
    }

    /// The internal float64 state.
    pub fn state(&self) -> &D::State {
        &self.state
    }

    /// Sets the internal state (for replaying recorded trajectories); the step counter is kept.
    pub fn set_state(&mut self, state: D::State) {
        self.state = state;
    }

    /// The current observation.
    pub fn obs(&self) -> D::Obs {
        D::observe(&self.state)
    }

    /// Steps taken since the last reset.
    pub fn elapsed_steps(&self) -> u32 {
        self.elapsed_steps
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::acrobot::AcrobotV1;
    use crate::cartpole::CartPoleV1;
    use crate::mountain_car::MountainCarV0;

    #[test]
    fn same_seed_same_initial_state_and_stream_continues() {
        let a = Env::<CartPoleV1>::new(3);
        let mut b = Env::<CartPoleV1>::new(0);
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
    fn truncates_at_the_time_limit_without_terminating() {
        // Put the state back to rest each step so that only the step counter decides.
        let mut env = Env::<CartPoleV1>::new(0);
        for t in 1..=CartPoleV1::MAX_EPISODE_STEPS {
            env.set_state([0.0; 4]);
            let step = env.step((t % 2) as u8);
            assert!(!step.terminated);
            assert_eq!(
                step.truncated,
                t == CartPoleV1::MAX_EPISODE_STEPS,
                "step {t}"
            );
            assert_eq!(step.reward, 1.0);
        }
        let after = env.step(0);
        assert_eq!(after.reward, 0.0);
        // MountainCar's limit is its own: 200 steps of −1, never reaching the flag by standing.
        let mut car = Env::<MountainCarV0>::new(0);
        let steps: Vec<_> = (0..200).map(|_| car.step(1)).collect();
        assert!(steps.iter().all(|s| s.reward == -1.0 && !s.terminated));
        assert!(steps[199].truncated && !steps[198].truncated);
    }

    #[test]
    fn a_box_env_steps_with_its_float32_action_and_truncates_at_its_limit() {
        use crate::pendulum::PendulumV1;
        let mut env = Env::<PendulumV1>::new(7);
        for t in 1..=PendulumV1::MAX_EPISODE_STEPS {
            let before = *env.state();
            // Beyond the bound every third step: the dynamics clip it.
            let action = [if t % 3 == 0 { 3.5 } else { -0.25 }];
            let step = env.step(action);
            assert_eq!(
                step.reward,
                PendulumV1::reward(&before, action, false) as f32
            );
            assert_eq!(env.state(), &PendulumV1::step(&before, action));
            assert!(!step.terminated);
            assert_eq!(
                step.truncated,
                t == PendulumV1::MAX_EPISODE_STEPS,
                "step {t}"
            );
        }
    }

    #[test]
    fn falling_pole_terminates_with_reward_one() {
        let mut env = Env::<CartPoleV1>::new(1);
        let last = (0..200)
            .map(|_| env.step(1))
            .find(Step::done)
            .expect("always pushing right must end the episode");
        assert!(last.terminated && !last.truncated);
        assert_eq!(last.reward, 1.0);
    }

    #[test]
    fn acrobot_rewards_minus_one_until_the_step_that_reaches_the_line() {
        // Pumping energy (torque in the direction of the second joint's velocity)
        // reaches the line well within the limit.
        let mut env = Env::<AcrobotV1>::new(0);
        let mut last = None;
        for _ in 0..500 {
            let action = if env.state()[3] >= 0.0 { 2 } else { 0 };
            let step = env.step(action);
            if step.done() {
                last = Some(step);
                break;
            }
            assert_eq!(step.reward, -1.0);
        }
        let last = last.expect("the swing-up policy reaches the line");
        assert!(last.terminated);
        assert_eq!(last.reward, 0.0);
    }
}
