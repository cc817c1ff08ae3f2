//! A role's wait for another role: said in its log once it has lasted a while (who waits, for
//! what, for how long, and when it will give up), and given up with an error naming both after
//! the run's `--connect-timeout`. A role never waits for another in silence, nor for ever.

use std::time::{Duration, Instant};

/// How long a wait lasts before the log says so (or half the limit, when that is shorter).
pub const SAY_AFTER: Duration = Duration::from_secs(5);

/// One kind of wait of one role.
#[derive(Debug)]
pub struct Patience {
    waiter: String,
    awaited: &'static str,
    limit: Duration,
    since: Instant,
    said: bool,
}

impl Patience {
    /// `waiter` (e.g. "learner") waits for `awaited` (e.g. "a message from any actor"), at most
    /// `limit` at a stretch; the wait starts now.
    pub fn new(waiter: impl Into<String>, awaited: &'static str, limit: Duration) -> Self {
        Self {
            waiter: waiter.into(),
            awaited,
            limit,
            since: Instant::now(),
            said: false,
        }
    }

    /// What was awaited came: a later wait starts from now.
    pub fn heard(&mut self) {
        if self.said {
            tracing::info!(
                "{}: {} came after {:.1} s",
                self.waiter,
                self.awaited,
                self.since.elapsed().as_secs_f64()
            );
        }
        self.since = Instant::now();
        self.said = false;
    }

    /// How long the wait has lasted.
    pub fn waited(&self) -> Duration {
        self.since.elapsed()
    }

    /// Called while still waiting (in `what()`, e.g. the run's description, made only for the
    /// error): says so in the log once the wait has lasted [`SAY_AFTER`], and is an error once it
    /// has lasted the limit.
    pub fn still_waiting(&mut self, what: impl FnOnce() -> String) -> anyhow::Result<()> {
        if self.since.elapsed() > self.limit {
            anyhow::bail!(
                "{} waited {:.0} s in {} for {}; giving up (--connect-timeout)",
                self.waiter,
                self.limit.as_secs_f64(),
                what(),
                self.awaited
            );
        }
        self.notice();
        Ok(())
    }

    /// Says in the log, once per wait, that the wait has lasted [`SAY_AFTER`] (for a role that
    /// gives up with an error of its own).
    pub fn notice(&mut self) {
        let waited = self.since.elapsed();
        if !self.said && waited > SAY_AFTER.min(self.limit / 2) {
            self.said = true;
            tracing::warn!(
                "{}: waiting for {} for {:.0} s (gives up after {:.0} s: --connect-timeout)",
                self.waiter,
                self.awaited,
                waited.as_secs_f64(),
                self.limit.as_secs_f64()
            );
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_wait_is_an_error_only_past_its_limit_and_hearing_restarts_it() {
        let mut p = Patience::new(
            "learner",
            "a message from any actor",
            Duration::from_millis(40),
        );
        let what = || "run r".to_owned();
        assert!(p.still_waiting(what).is_ok());
        std::thread::sleep(Duration::from_millis(60));
        let err = p.still_waiting(what).expect_err("past the limit");
        assert_eq!(
            format!("{err:#}"),
            "learner waited 0 s in run r for a message from any actor; giving up (--connect-timeout)"
        );
        p.heard();
        assert!(p.waited() < Duration::from_millis(40));
        assert!(p.still_waiting(what).is_ok());
    }
}
