//! Evaluation during training: every `eval.every_episodes` episodes the learner's current params
//! are played greedily on the run's validation episodes (`rl::eval`); each evaluation is a line
//! of `eval.jsonl`, the best one's params are `snapshot_best.bin`, and `--stop-on-eval R` ends
//! the run when an evaluation's mean return reaches R.
//!
//! The local backend evaluates in the trainer's thread, at the point the params were taken, so a
//! seed still gives exactly one run, its stop included. The distributed learner hands a copy of its
//! params to a thread of its own and goes on learning; while that thread is busy no new
//! evaluation is started (the next publication after it is free is evaluated), so evaluation
//! never queues up behind a fast learner.

use std::path::PathBuf;
use std::sync::mpsc::{self, Receiver, SyncSender, TryRecvError, TrySendError};
use std::thread::JoinHandle;

use anyhow::Context;
use rl::ValidConfig;
use rl::eval::{EpisodeSet, GreedyEvaluator, Returns};
use runfiles::EvalLine;

use crate::run_dir::{JsonlWriter, RunDir};
use crate::snapshot::{self, Snapshot};

/// Where in the run a copy of the params was taken.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Taken {
    /// Their version.
    pub params_version: u64,
    /// The run's env steps.
    pub env_steps: u64,
    /// Episodes logged.
    pub episodes: u64,
    /// Seconds since the start of the run.
    pub wall_s: f64,
}

/// Where the evaluation runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Placement {
    /// In the trainer's thread, when the params are taken (the local backend: deterministic).
    Inline,
    /// In a thread of its own (the distributed learner: off its hot path).
    Thread,
}

/// The best evaluation so far and its params.
#[derive(Debug, Clone, PartialEq)]
pub struct Best {
    /// Its line of `eval.jsonl`.
    pub line: EvalLine,
    /// The params it evaluated.
    pub params: Vec<f32>,
}

/// What plays the episodes and writes the files: owned by the trainer's thread or by the
/// evaluation thread.
struct Judge {
    config: ValidConfig,
    evaluator: GreedyEvaluator,
    log: JsonlWriter,
    best_path: PathBuf,
    best: Option<Best>,
}

impl Judge {
    fn judge(&mut self, taken: Taken, params: Vec<f32>) -> anyhow::Result<EvalLine> {
        let returns = Returns::of(&self.evaluator.returns(&params, self.config.eval.episodes));
        let better = self
            .best
            .as_ref()
            .is_none_or(|b| (returns.mean, returns.min) > (b.line.mean, b.line.min));
        let line = EvalLine {
            params_version: taken.params_version,
            env_steps: taken.env_steps,
            episodes: taken.episodes,
            wall_s: taken.wall_s,
            mean: returns.mean,
            min: returns.min,
            max: returns.max,
            best: better,
        };
        if better {
            // The snapshot first: a line that says "best" always has its params on disk.
            let snap = Snapshot::of(&self.config, taken.params_version, params);
            snapshot::write(&self.best_path, &snap)?;
            self.best = Some(Best {
                line,
                params: snap.params,
            });
        }
        self.log.write(&line)?;
        Ok(line)
    }
}

enum Worker {
    Inline(Box<Judge>),
    Thread {
        requests: SyncSender<(Taken, Vec<f32>)>,
        results: Receiver<anyhow::Result<EvalLine>>,
        handle: JoinHandle<Judge>,
    },
}

/// Evaluation during training, for the role that owns the run's logs.
pub struct Evaluation {
    every: u64,
    next_at: u64,
    stop_at: Option<f32>,
    worker: Option<Worker>,
    /// Evaluations finished (in the whole run).
    count: u64,
    /// The best line so far, as this side knows it.
    best: Option<EvalLine>,
    reached: bool,
    /// Evaluations finished and not yet taken ([`Evaluation::take_finished`]).
    finished: Vec<EvalLine>,
}

impl std::fmt::Debug for Evaluation {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Evaluation")
            .field("next_at", &self.next_at)
            .field("count", &self.count)
            .finish_non_exhaustive()
    }
}

impl Evaluation {
    /// Opens the evaluation of a run whose logs hold `episodes` episodes already (0 for a new
    /// run): a resumed run keeps its `eval.jsonl` and its best snapshot, and evaluates on from
    /// its next multiple of `eval.every_episodes`. `stop_at` ends the run at an evaluation whose
    /// mean return reaches it.
    pub fn open(
        config: &ValidConfig,
        run_dir: &RunDir,
        episodes: u64,
        stop_at: Option<f32>,
        placement: Placement,
    ) -> anyhow::Result<Self> {
        check_stop(config, stop_at)?;
        let every = config.eval.every_episodes;
        let mut this = Self {
            every,
            next_at: next_due(episodes, every),
            stop_at,
            worker: None,
            count: 0,
            best: None,
            reached: false,
            finished: Vec::new(),
        };
        if every == 0 {
            return Ok(this);
        }
        let path = run_dir.eval_path();
        crate::run_dir::repair_jsonl_tail(&path)?;
        let earlier = read_evaluations(&path)?;
        this.count = earlier.len() as u64;
        let best = match earlier.iter().rev().find(|l| l.best) {
            Some(line) => {
                let snap = snapshot::read(&run_dir.best_snapshot_path())
                    .context("resuming the run's evaluation")?;
                Some(Best {
                    line: *line,
                    params: snap.params,
                })
            }
            None => None,
        };
        this.best = best.as_ref().map(|b| b.line);
        let judge = Judge {
            config: config.clone(),
            evaluator: GreedyEvaluator::new(config, EpisodeSet::Validation),
            log: JsonlWriter::append(&path)?,
            best_path: run_dir.best_snapshot_path(),
            best,
        };
        this.worker = Some(match placement {
            Placement::Inline => Worker::Inline(Box::new(judge)),
            Placement::Thread => {
                let (requests, inbox) = mpsc::sync_channel::<(Taken, Vec<f32>)>(0);
                let (outbox, results) = mpsc::channel();
                let handle = std::thread::Builder::new()
                    .name("evaluation".into())
                    .spawn(move || {
                        let mut judge = judge;
                        for (taken, params) in inbox {
                            if outbox.send(judge.judge(taken, params)).is_err() {
                                break;
                            }
                        }
                        judge
                    })
                    .context("starting the evaluation thread")?;
                Worker::Thread {
                    requests,
                    results,
                    handle,
                }
            }
        });
        Ok(this)
    }

    /// True when params taken after `episodes` episodes would be evaluated.
    pub fn due(&self, episodes: u64) -> bool {
        episodes >= self.next_at
    }

    /// Evaluates `params` if an evaluation is due at `taken` (and, in a thread, the thread is
    /// free); true if it started. Returns an error only for a failed write of the evaluation's
    /// files.
    pub fn offer(&mut self, taken: Taken, params: &[f32]) -> anyhow::Result<bool> {
        self.poll()?;
        if !self.due(taken.episodes) {
            return Ok(false);
        }
        let accepted = match &mut self.worker {
            None => false,
            Some(Worker::Inline(judge)) => {
                let line = judge.judge(taken, params.to_vec())?;
                self.judged(line);
                true
            }
            Some(Worker::Thread { requests, .. }) => {
                match requests.try_send((taken, params.to_vec())) {
                    Ok(()) => true,
                    Err(TrySendError::Full(_)) => false,
                    Err(TrySendError::Disconnected(_)) => return Err(self.thread_gone()),
                }
            }
        };
        if accepted {
            self.next_at = next_due(taken.episodes, self.every);
        }
        Ok(accepted)
    }

    /// Takes the evaluations the thread finished.
    pub fn poll(&mut self) -> anyhow::Result<()> {
        while let Some(Worker::Thread { results, .. }) = &self.worker {
            match results.try_recv() {
                Ok(line) => self.judged(line?),
                Err(TryRecvError::Empty) => break,
                Err(TryRecvError::Disconnected) => return Err(self.thread_gone()),
            }
        }
        Ok(())
    }

    /// Why the evaluation thread ended (it only ends early by a panic): its message.
    fn thread_gone(&mut self) -> anyhow::Error {
        match self.worker.take() {
            Some(Worker::Thread { handle, .. }) => match handle.join() {
                Err(panic) => {
                    // A Gymnasium env that failed in its worker is an error of its own.
                    if let Some(failure) = panic.downcast_ref::<envs::gym::EnvFailure>() {
                        return anyhow::anyhow!("evaluating the params: {failure}");
                    }
                    let why = panic
                        .downcast_ref::<&str>()
                        .map(|s| (*s).to_owned())
                        .or_else(|| panic.downcast_ref::<String>().cloned())
                        .unwrap_or_else(|| "no message".to_owned());
                    anyhow::anyhow!("the evaluation thread panicked: {why}")
                }
                Ok(_) => anyhow::anyhow!("the evaluation thread ended early"),
            },
            _ => anyhow::anyhow!("the evaluation thread is gone"),
        }
    }

    fn judged(&mut self, line: EvalLine) {
        self.count += 1;
        self.finished.push(line);
        if line.best {
            self.best = Some(line);
        }
        if let Some(r) = self.stop_at
            && line.mean >= f64::from(r)
        {
            self.reached = true;
        }
    }

    /// The evaluations finished since the last call.
    pub fn take_finished(&mut self) -> Vec<EvalLine> {
        std::mem::take(&mut self.finished)
    }

    /// True once an evaluation reached `--stop-on-eval`.
    pub fn reached(&self) -> bool {
        self.reached
    }

    /// The best evaluation so far.
    pub fn best(&self) -> Option<&EvalLine> {
        self.best.as_ref()
    }

    /// Ends the evaluation (waiting for one in progress): how many there were, the best, and
    /// the evaluations finished since [`Evaluation::take_finished`] was last called.
    pub fn finish(mut self) -> anyhow::Result<(u64, Option<Best>, Vec<EvalLine>)> {
        let judge = match self.worker.take() {
            None => return Ok((self.count, None, self.finished)),
            Some(Worker::Inline(judge)) => *judge,
            Some(Worker::Thread {
                requests,
                results,
                handle,
            }) => {
                drop(requests);
                let judge = handle
                    .join()
                    .map_err(|_| anyhow::anyhow!("the evaluation thread panicked"))?;
                for line in results.try_iter() {
                    self.judged(line?);
                }
                judge
            }
        };
        Ok((self.count, judge.best, self.finished))
    }
}

/// The first multiple of `every` after `episodes` (never, for `every` 0): when the next
/// evaluation is due.
fn next_due(episodes: u64, every: u64) -> u64 {
    episodes
        .checked_div(every)
        .map_or(u64::MAX, |k| (k + 1) * every)
}

/// `--stop-on-eval` is a return the env's episodes can have, and needs evaluation during
/// training: the one check, made by `train` before it writes anything and by every learner that
/// opens a run.
pub fn check_stop(config: &rl::Config, stop_at: Option<f32>) -> anyhow::Result<()> {
    let Some(r) = stop_at else {
        return Ok(());
    };
    let (lo, hi) = config.env.return_range();
    if !(lo..=hi).contains(&r) {
        anyhow::bail!(
            "--stop-on-eval {r}: {}'s returns are {lo} to {hi} (give a return among them, or off)",
            config.env.gym_id()
        );
    }
    if config.eval.every_episodes == 0 {
        anyhow::bail!(
            "--stop-on-eval {r} needs evaluation during training, but the config's \
             eval.every_episodes is 0 (give --stop-on-eval off, or an eval.every_episodes)"
        );
    }
    Ok(())
}

/// Reads `eval.jsonl` (missing: no evaluation yet); a bad line is an error naming it.
pub fn read_evaluations(path: &std::path::Path) -> anyhow::Result<Vec<EvalLine>> {
    let text = match std::fs::read_to_string(path) {
        Ok(t) => t,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(Vec::new()),
        Err(e) => return Err(e).with_context(|| format!("cannot read {}", path.display())),
    };
    runfiles::parse_evaluations(&text).with_context(|| format!("reading {}", path.display()))
}

#[cfg(test)]
mod tests {
    use super::*;
    use rl::{Algo, Preset};

    fn setup() -> (tempfile::TempDir, RunDir, ValidConfig) {
        let dir = tempfile::tempdir().expect("tempdir");
        let run_dir = RunDir::create_new(&dir.path().join("run")).expect("run dir");
        let mut config = rl::presets::preset(Algo::Dqn, Preset::Tuned, 16);
        config.eval.every_episodes = 10;
        config.eval.episodes = 3;
        (dir, run_dir, ValidConfig::new(config).expect("valid"))
    }

    fn at(episodes: u64, version: u64) -> Taken {
        Taken {
            params_version: version,
            env_steps: episodes * 20,
            episodes,
            wall_s: 0.1,
        }
    }

    #[test]
    fn due_every_so_many_episodes_best_kept_and_a_resume_goes_on() {
        let (_dir, run_dir, config) = setup();
        let params = rl::init::initial_params(&config);
        let mut eval =
            Evaluation::open(&config, &run_dir, 0, None, Placement::Inline).expect("open");
        assert!(!eval.due(9));
        eval.offer(at(9, 1), &params).expect("not due");
        assert_eq!(eval.count, 0);
        eval.offer(at(12, 2), &params).expect("due");
        eval.offer(at(13, 3), &params)
            .expect("not due again until 20");
        assert_eq!(eval.count, 1);
        assert!(eval.due(20));
        // Equal figures are not better: the first params that reached them stay the best.
        eval.offer(at(20, 4), &params).expect("due");
        let (count, best, finished) = eval.finish().expect("finish");
        assert_eq!(count, 2);
        assert_eq!(finished.len(), 2);
        let best = best.expect("a best");
        assert_eq!(best.line.params_version, 2);
        let lines = read_evaluations(&run_dir.eval_path()).expect("read");
        assert_eq!(
            lines
                .iter()
                .map(|l| (l.params_version, l.best))
                .collect::<Vec<_>>(),
            [(2, true), (4, false)]
        );
        let snap = snapshot::read(&run_dir.best_snapshot_path()).expect("best snapshot");
        assert_eq!((snap.params_version, snap.params), (2, params.clone()));

        // Resumed after 25 episodes: the best and the count go on; next due at 30.
        let mut eval =
            Evaluation::open(&config, &run_dir, 25, Some(1.0), Placement::Thread).expect("open");
        assert_eq!(eval.best().map(|l| l.params_version), Some(2));
        assert!(!eval.due(29) && eval.due(30));
        // The thread takes params only once it waits for them.
        let start = std::time::Instant::now();
        while !eval.offer(at(30, 5), &params).expect("offered") {
            assert!(
                start.elapsed().as_secs() < 60,
                "the thread never took params"
            );
            std::thread::sleep(std::time::Duration::from_millis(1));
        }
        let (count, best, _) = eval.finish().expect("finish");
        assert_eq!(count, 3);
        assert_eq!(best.expect("best").line.params_version, 2);
    }

    #[test]
    fn stop_on_eval_is_reached_and_needs_evaluation() {
        let (_dir, run_dir, config) = setup();
        let params = rl::init::initial_params(&config);
        let mut eval =
            Evaluation::open(&config, &run_dir, 0, Some(1.0), Placement::Inline).expect("open");
        eval.offer(at(10, 1), &params).expect("due");
        assert!(eval.reached(), "every episode returns at least 1");
        // A return the env's episodes cannot have, named with the env's range.
        for (env, bad) in [
            (envs::EnvKind::CartPole, 0.0),
            (envs::EnvKind::CartPole, 501.0),
            (envs::EnvKind::Acrobot, 1.0),
            (envs::EnvKind::MountainCar, -201.0),
        ] {
            let other = rl::Config {
                env,
                ..config.config().clone()
            };
            let e = check_stop(&other, Some(bad)).expect_err("out of range");
            assert!(
                format!("{e}").contains(&format!("{}'s returns are", env.gym_id())),
                "{e}"
            );
        }
        check_stop(
            &rl::Config {
                env: envs::EnvKind::Acrobot,
                ..config.config().clone()
            },
            Some(-100.0),
        )
        .expect("Acrobot's threshold is a return it can have");
        let mut never = config.into_config();
        never.eval.every_episodes = 0;
        let never = ValidConfig::new(never).expect("valid");
        let e = Evaluation::open(&never, &run_dir, 0, Some(400.0), Placement::Inline)
            .expect_err("no evaluation to stop on");
        assert!(format!("{e}").contains("eval.every_episodes is 0"), "{e}");
    }
}
