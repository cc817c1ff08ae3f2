//! The local backend: `rl::local` in this process, writing a run directory through [`RunLog`].

use rl::ValidConfig;
use rl::local::{self, Current, Observer};
use rl::record::{EpisodeRecord, LearnerRecord};

use crate::role::StopFlag;
use rundir::run_dir::RunDir;
use runfiles::Summary;

use rundir::run_log::{Ending, EndsEarly, LogOptions, Placement, Progress, RunLog};

/// The trainer's observer: forwards to the run log, keeps the first write error.
struct FileObserver<'a> {
    log: RunLog<'a>,
    error: Option<anyhow::Error>,
    stop: &'a StopFlag,
}

impl Observer for FileObserver<'_> {
    fn episode(&mut self, record: &EpisodeRecord) {
        if let Err(e) = self.log.episode(record)
            && self.error.is_none()
        {
            self.error = Some(e);
        }
    }

    fn learner(&mut self, record: &LearnerRecord) {
        self.log.policy_lag(record.policy_lag);
        if let Err(e) = self.log.learner(record, 0, 0, 0)
            && self.error.is_none()
        {
            self.error = Some(e);
        }
    }

    fn stop_requested(&mut self, current: Current<'_>) -> bool {
        if let Err(e) = self
            .log
            .params(current.params, current.params_version, current.env_steps)
            && self.error.is_none()
        {
            self.error = Some(e);
        }
        self.error.is_some() || self.log.full() || self.stop.is_set()
    }
}

/// Trains `config` with the local backend into a new run directory (its budget, or earlier as
/// `ends_early` says; `stop` ends it early, between steps), with TensorBoard event files if
/// `tensorboard`. Evaluation during training is inline: the run stays one run per seed.
pub fn run(
    config: &ValidConfig,
    run_dir: &RunDir,
    ends_early: EndsEarly,
    tensorboard: bool,
    progress: &mut dyn Progress,
    stop: &StopFlag,
) -> anyhow::Result<Summary> {
    crate::role::catching_env_failures(|| {
        train(config, run_dir, ends_early, tensorboard, progress, stop)
    })
}

fn train(
    config: &ValidConfig,
    run_dir: &RunDir,
    ends_early: EndsEarly,
    tensorboard: bool,
    progress: &mut dyn Progress,
    stop: &StopFlag,
) -> anyhow::Result<Summary> {
    run_dir.write_config(config)?;
    let options = LogOptions {
        ends_early,
        placement: Placement::Inline,
        tensorboard,
    };
    let mut observer = FileObserver {
        log: RunLog::open(config, run_dir, options, progress)?,
        error: None,
        stop,
    };
    tracing::info!(
        algo = config.algo.name(),
        preset = config.preset.name(),
        hidden = config.hidden,
        seed = config.seed,
        "training (local backend)"
    );
    let outcome = local::train(config, &mut observer);
    if let Some(e) = observer.error.take() {
        return Err(e.context("writing the run's logs"));
    }
    // Stopping because the run is solved (until-solved) is finishing, not stopping early.
    let stopped_early = outcome.stopped_early && !observer.log.full();
    observer.log.finish(
        config,
        run_dir,
        Ending {
            params: outcome.params,
            env_steps: outcome.env_steps,
            learner_steps: outcome.learner_steps,
            stopped_early,
            backend: "local",
            rejected_messages: 0,
            actor_restarts: 0,
            replay_server_restarts: 0,
            messages_lost: 0,
            resumes: 0,
            reproducible: true,
        },
    )
}
