//! "Solved": the trailing 10-episode mean return first reaches the env's threshold (Gymnasium's
//! `reward_threshold`: CartPole-v1 475, Acrobot-v1 −100, MountainCar-v0 −110).
//!
//! Tracked incrementally, so a learner can put it in its summary without keeping the whole log.
//! Only full windows count: a single 500-step episode among the first ten does not solve a run.

/// Episodes in the trailing window.
pub const SOLVE_WINDOW: usize = 10;

/// Watches episode returns for the first full window whose mean reaches the threshold.
#[derive(Debug, Clone)]
pub struct SolveTracker {
    /// `None`: the env names no threshold (Pendulum-v1), so no run of it is "solved".
    threshold: Option<f64>,
    window: [f32; SOLVE_WINDOW],
    seen: u64,
    sum: f64,
    solved_at: Option<u64>,
}

impl SolveTracker {
    /// A tracker of `threshold` (`None`: never solved) that has seen nothing.
    pub fn new(threshold: Option<f64>) -> Self {
        Self {
            threshold,
            window: [0.0; SOLVE_WINDOW],
            seen: 0,
            sum: 0.0,
            solved_at: None,
        }
    }

    /// Takes the next episode's return; returns true on the episode that solves the run.
    pub fn push(&mut self, episode_return: f32) -> bool {
        let slot = (self.seen % SOLVE_WINDOW as u64) as usize;
        if self.seen >= SOLVE_WINDOW as u64 {
            self.sum -= f64::from(self.window[slot]);
        }
        self.window[slot] = episode_return;
        self.sum += f64::from(episode_return);
        self.seen += 1;
        if self.solved_at.is_none()
            && self.seen >= SOLVE_WINDOW as u64
            && self
                .threshold
                .is_some_and(|t| self.sum / SOLVE_WINDOW as f64 >= t)
        {
            self.solved_at = Some(self.seen);
            return true;
        }
        false
    }

    /// Episodes run (1-based count) when the run was solved.
    pub fn solved_at(&self) -> Option<u64> {
        self.solved_at
    }

    /// The mean of the last (up to) ten returns.
    pub fn trailing_mean(&self) -> f64 {
        let n = self.seen.min(SOLVE_WINDOW as u64);
        if n == 0 { 0.0 } else { self.sum / n as f64 }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn needs_a_full_window_at_the_threshold() {
        let mut t = SolveTracker::new(Some(475.0));
        for _ in 0..9 {
            assert!(!t.push(500.0));
        }
        assert!(t.push(500.0));
        assert_eq!(t.solved_at(), Some(10));
        assert!(!t.push(500.0), "only the first solving episode reports");

        let mut t = SolveTracker::new(Some(475.0));
        for _ in 0..10 {
            t.push(474.0);
        }
        assert_eq!(t.solved_at(), None);
        for _ in 0..5 {
            t.push(476.0);
        }
        // Window: five of 474 and five of 476: mean 475.
        assert_eq!(t.solved_at(), Some(15));

        // A threshold below zero (Acrobot's −100): reached from below.
        let mut t = SolveTracker::new(Some(-100.0));
        for _ in 0..10 {
            t.push(-101.0);
        }
        assert_eq!(t.solved_at(), None);
        for _ in 0..10 {
            t.push(-99.0);
        }
        assert!(t.solved_at().is_some());

        // No threshold: never solved, whatever the returns.
        let mut t = SolveTracker::new(None);
        for _ in 0..20 {
            t.push(0.0);
        }
        assert_eq!(t.solved_at(), None);
    }
}
