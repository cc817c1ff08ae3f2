//! Restart intensity: at most `burst` restarts within any `window`, as OTP supervisors
//! (`intensity`, `period`) and systemd (`StartLimitBurst`, `StartLimitIntervalSec`) count them.
//! A lifetime count would end a long, healthy run whose roles die now and then; a window ends
//! only a crash loop, or a failure rate faster than the run can recover from.

use std::collections::VecDeque;
use std::time::{Duration, Instant};

/// At most `burst` restarts within any `window`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Limit {
    /// Restarts allowed within a window.
    pub burst: usize,
    /// The window.
    pub window: Duration,
}

impl std::fmt::Display for Limit {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "{} within {:.0} s",
            self.burst,
            self.window.as_secs_f64()
        )
    }
}

/// The restarts of one kind of role, counted against a [`Limit`].
#[derive(Debug, Clone)]
pub struct Intensity {
    limit: Limit,
    /// When the restarts still inside the window happened, oldest first.
    recent: VecDeque<Instant>,
    /// Restarts over the whole run.
    total: u64,
}

impl Intensity {
    /// No restart yet.
    pub fn new(limit: Limit) -> Self {
        Self {
            limit,
            recent: VecDeque::new(),
            total: 0,
        }
    }

    /// Takes one more restart at `now` if the limit allows it (true), or refuses it (false).
    pub fn allow(&mut self, now: Instant) -> bool {
        while self
            .recent
            .front()
            .is_some_and(|&t| now.duration_since(t) >= self.limit.window)
        {
            self.recent.pop_front();
        }
        if self.recent.len() >= self.limit.burst {
            return false;
        }
        self.recent.push_back(now);
        self.total += 1;
        true
    }

    /// Restarts allowed over the whole run.
    pub fn total(&self) -> u64 {
        self.total
    }

    /// The limit.
    pub fn limit(&self) -> Limit {
        self.limit
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_steady_rate_below_the_limit_never_runs_out() {
        let limit = Limit {
            burst: 3,
            window: Duration::from_secs(10),
        };
        let mut intensity = Intensity::new(limit);
        let start = Instant::now();
        // One restart every 4 s for an hour: never more than 3 in any 10 s.
        for k in 0..900u64 {
            assert!(
                intensity.allow(start + Duration::from_secs(4 * k)),
                "restart {k}"
            );
        }
        assert_eq!(intensity.total(), 900);
    }

    #[test]
    fn a_burst_over_the_limit_is_refused_until_the_window_moves_on() {
        let limit = Limit {
            burst: 3,
            window: Duration::from_secs(10),
        };
        let mut intensity = Intensity::new(limit);
        let t0 = Instant::now();
        let at = |ms| t0 + Duration::from_millis(ms);
        assert!(intensity.allow(at(0)));
        assert!(intensity.allow(at(100)));
        assert!(intensity.allow(at(200)));
        assert!(!intensity.allow(at(300)), "a fourth within 10 s");
        assert!(!intensity.allow(at(9_999)));
        assert!(intensity.allow(at(10_000)), "the first has left the window");
        assert!(!intensity.allow(at(10_050)));
        assert_eq!(intensity.total(), 4);
        assert_eq!(limit.to_string(), "3 within 10 s");
    }
}
