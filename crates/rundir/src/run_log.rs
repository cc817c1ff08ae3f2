//! What every backend writes while a run goes on, and how it ends.
//!
//! [`RunLog`] stamps wall times, writes `episodes.jsonl` and `learner.jsonl` line by line, tracks
//! when the run is solved, evaluates the learner's params during training ([`Evaluation`]:
//! `eval.jsonl`, `snapshot_best.bin`) and drives a [`Progress`] display. [`RunLog::finish`]
//! evaluates the final params, and the best ones, greedily on the final episodes and writes
//! `snapshot.bin` and `summary.json`. The local backend and the distributed learner write the
//! very same files through it.

use std::path::Path;
use std::time::Instant;

use rl::ValidConfig;
use rl::eval::Returns;
use rl::metrics::SolveTracker;
use rl::record::{EpisodeRecord, LearnerRecord};
use runfiles::{BestEval, EpisodeLine, LearnerLine, Summary};

use anyhow::Context;

pub use crate::evaluation::Placement;
use crate::evaluation::{Evaluation, Taken};
use crate::run_dir::{JsonlWriter, RunDir, repair_jsonl_tail};
use crate::snapshot::{self, Snapshot};

/// How a run's logs are kept, beyond its config.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LogOptions {
    /// When the run ends before its budget.
    pub ends_early: EndsEarly,
    /// Where evaluation during training runs.
    pub placement: Placement,
    /// TensorBoard event files in `RUN_DIR/tb/` (`--no-tensorboard` turns them off).
    pub tensorboard: bool,
}

/// When a run ends before its episode budget (besides a stop request).
#[derive(Debug, Clone, Copy, PartialEq, Default, serde::Serialize, serde::Deserialize)]
pub struct EndsEarly {
    /// As soon as it is solved (trailing 10-episode mean first at 475): `--until-solved`.
    pub when_solved: bool,
    /// At an evaluation whose mean return reaches this: `--stop-on-eval`.
    pub at_eval: Option<f32>,
}

/// The policy lags of a run's learner records so far (a checkpoint carries them on, so the
/// summary's mean is over the whole run).
#[derive(Debug, Clone, Copy, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct LagTotals {
    /// Their sum.
    pub sum: f64,
    /// How many.
    pub count: u64,
}

impl LagTotals {
    /// Their mean, 0 with none.
    pub fn mean(&self) -> f64 {
        if self.count == 0 {
            0.0
        } else {
            self.sum / self.count as f64
        }
    }
}

/// What a progress display is told.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ProgressUpdate {
    /// Episodes so far.
    pub episodes: u64,
    /// Episode budget.
    pub budget: u64,
    /// Env steps so far.
    pub env_steps: u64,
    /// Mean return of the last ten episodes.
    pub trailing_mean: f64,
    /// Seconds since the start.
    pub wall_s: f64,
    /// Episodes run when the run was solved (trailing 10-episode mean first at 475), if it was.
    pub solved_at: Option<u64>,
}

impl ProgressUpdate {
    /// What a progress bar says beside the bar: the trailing mean, env steps and their rate, and
    /// the solve once it happened.
    pub fn describe(&self) -> String {
        let rate = if self.wall_s > 0.0 {
            self.env_steps as f64 / self.wall_s
        } else {
            0.0
        };
        let solved = self
            .solved_at
            .map_or_else(String::new, |e| format!("  solved at episode {e}"));
        format!(
            "mean10 {:.1}  {} env steps ({rate:.0}/s){solved}",
            self.trailing_mean, self.env_steps
        )
    }
}

/// Shows progress (a bar on a terminal, log lines otherwise); implemented by the binary.
pub trait Progress {
    /// Called after every episode.
    fn update(&mut self, update: &ProgressUpdate);
}

/// A display that shows nothing.
#[derive(Debug, Clone, Copy, Default)]
pub struct NoProgress;

impl Progress for NoProgress {
    fn update(&mut self, _: &ProgressUpdate) {}
}

/// How a run ended, as its trainer knows it.
#[derive(Debug, Clone, PartialEq)]
pub struct Ending {
    /// Final params.
    pub params: Vec<f32>,
    /// Env steps taken.
    pub env_steps: u64,
    /// Learner steps taken.
    pub learner_steps: u64,
    /// The run was stopped before its budget.
    pub stopped_early: bool,
    /// `local` or `distributed`.
    pub backend: &'static str,
    /// Messages rejected.
    pub rejected_messages: u64,
    /// Actor restarts seen.
    pub actor_restarts: u64,
    /// Replay server restarts seen.
    pub replay_server_restarts: u64,
    /// Actors' messages lost on their way (counted as consumed).
    pub messages_lost: u64,
    /// Times the run was resumed.
    pub resumes: u64,
    /// The run's episodes follow from its seed alone ([`rl::Algo::reproducible_from_seed`]).
    pub reproducible: bool,
}

/// The run whose summary is `summary` is complete under `config`: it ended on its own (its
/// budget, a solve, an evaluation at its goal; not interrupted) with the budget `config` gives
/// it. A run resumed with a new budget (`train --resume --episodes N`) is not. A summary written
/// before budgets were recorded counts as complete whatever the budget.
pub fn is_complete(summary: &Summary, config: &rl::Config) -> bool {
    !summary.stopped_early
        && (summary.episode_budget == config.episodes || summary.episode_budget == 0)
}

/// Reads `episodes.jsonl` (after [`repair_jsonl_tail`]): every line must be an episode record,
/// numbered from 0 in order.
pub fn read_episodes(path: &Path) -> anyhow::Result<Vec<EpisodeLine>> {
    repair_jsonl_tail(path)?;
    let text = match std::fs::read_to_string(path) {
        Ok(t) => t,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => String::new(),
        Err(e) => return Err(e).with_context(|| format!("cannot read {}", path.display())),
    };
    runfiles::parse_episodes(&text).with_context(|| format!("reading {}", path.display()))
}

/// The run's logs while it goes on.
pub struct RunLog<'a> {
    episodes: JsonlWriter,
    learner: JsonlWriter,
    progress: &'a mut dyn Progress,
    start: Instant,
    /// Seconds the run had already lasted when this learner took it over (resumed runs).
    wall_base: f64,
    budget: u64,
    ends_early: EndsEarly,
    evaluation: Evaluation,
    tensorboard: Option<Board>,
    solve: SolveTracker,
    solved_env_steps: Option<u64>,
    solved_wall_s: Option<f64>,
    return_sum: f64,
    episode_count: u64,
    lags: LagTotals,
    across_hosts: AcrossHosts,
}

/// The bridge's counters of a run across hosts, read from `bridge.json` at most once a second.
#[derive(Debug)]
struct AcrossHosts {
    run_dir: RunDir,
    read_at: Option<Instant>,
    last: Option<runfiles::HostLinks>,
}

impl AcrossHosts {
    fn new(run_dir: &RunDir) -> Self {
        Self {
            run_dir: run_dir.clone(),
            read_at: None,
            last: None,
        }
    }

    /// The latest counters (none for a run on one host); `fresh` reads the file whatever its age.
    fn get(&mut self, fresh: bool) -> Option<runfiles::HostLinks> {
        if fresh
            || self
                .read_at
                .is_none_or(|t| t.elapsed() > std::time::Duration::from_secs(1))
        {
            self.read_at = Some(Instant::now());
            // A file being replaced reads as the old one or the new one (atomic rename); one
            // that does not parse keeps the last counters.
            if let Some(links) = self.run_dir.read_host_links() {
                self.last = Some(links);
            }
        }
        self.last
    }
}

impl std::fmt::Debug for RunLog<'_> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("RunLog")
            .field("episodes", &self.episode_count)
            .finish_non_exhaustive()
    }
}

impl<'a> RunLog<'a> {
    /// Opens the logs of `run_dir` for appending; the clock starts now. The run is complete at
    /// `config.episodes` episodes, or earlier as `options.ends_early` says.
    pub fn open(
        config: &ValidConfig,
        run_dir: &RunDir,
        options: LogOptions,
        progress: &'a mut dyn Progress,
    ) -> anyhow::Result<Self> {
        Self::open_after(config, run_dir, options, progress, 0)
    }

    fn open_after(
        config: &ValidConfig,
        run_dir: &RunDir,
        options: LogOptions,
        progress: &'a mut dyn Progress,
        episodes: u64,
    ) -> anyhow::Result<Self> {
        let ends_early = options.ends_early;
        Ok(Self {
            evaluation: Evaluation::open(
                config,
                run_dir,
                episodes,
                ends_early.at_eval,
                options.placement,
            )?,
            tensorboard: if options.tensorboard {
                Some(Board::create(run_dir, config)?)
            } else {
                None
            },
            episodes: JsonlWriter::append(&run_dir.episodes_path())?,
            learner: JsonlWriter::append(&run_dir.learner_path())?,
            progress,
            start: Instant::now(),
            wall_base: 0.0,
            budget: config.episodes,
            ends_early,
            solve: SolveTracker::new(config.env.reward_threshold()),
            solved_env_steps: None,
            solved_wall_s: None,
            return_sum: 0.0,
            episode_count: 0,
            lags: LagTotals::default(),
            across_hosts: AcrossHosts::new(run_dir),
        })
    }

    /// Opens the logs of a run that is resumed: the episodes already in `episodes.jsonl` count
    /// (for the budget, the solved test and the summary's mean), the clock goes on from
    /// `wall_base` seconds (or the last episode's time, if later), and the policy lags of the
    /// steps before are `lags`. A line cut short when the last learner died is
    /// removed (it was never a whole record); any other bad line is an error naming it.
    pub fn resume(
        config: &ValidConfig,
        run_dir: &RunDir,
        options: LogOptions,
        progress: &'a mut dyn Progress,
        wall_base: f64,
        lags: LagTotals,
    ) -> anyhow::Result<(Self, Option<EpisodeLine>)> {
        let episodes = read_episodes(&run_dir.episodes_path())?;
        repair_jsonl_tail(&run_dir.learner_path())?;
        let mut log = Self::open_after(config, run_dir, options, progress, episodes.len() as u64)?;
        for e in &episodes {
            if log.solve.push(e.record.episode_return) {
                log.solved_env_steps = Some(e.record.env_steps);
                log.solved_wall_s = Some(e.wall_s);
            }
            log.return_sum += f64::from(e.record.episode_return);
        }
        log.episode_count = episodes.len() as u64;
        log.wall_base = episodes
            .last()
            .map_or(wall_base, |e| e.wall_s.max(wall_base));
        log.lags = lags;
        Ok((log, episodes.last().cloned()))
    }

    /// Seconds since the start of the run.
    pub fn wall_s(&self) -> f64 {
        self.wall_base + self.start.elapsed().as_secs_f64()
    }

    /// The policy lags so far (for a checkpoint).
    pub fn policy_lag_totals(&self) -> LagTotals {
        self.lags
    }

    /// Episodes logged.
    pub fn episodes(&self) -> u64 {
        self.episode_count
    }

    /// True once the run is complete: its budget logged, solved when it runs until solved, or
    /// an evaluation reached `--stop-on-eval`.
    pub fn full(&self) -> bool {
        self.episode_count >= self.budget
            || (self.ends_early.when_solved && self.solve.solved_at().is_some())
            || self.evaluation.reached()
    }

    /// Writes to the TensorBoard file; a failed write is said once and ends the file, not the
    /// run (TensorBoard is a view of the logs, which stay whole).
    fn board(&mut self, write: impl FnOnce(&mut Board) -> anyhow::Result<()>) {
        if let Some(board) = &mut self.tensorboard
            && let Err(e) = write(board)
        {
            tracing::warn!("TensorBoard file not written further: {e:#}");
            self.tensorboard = None;
        }
    }

    /// Takes the evaluations a thread finished (so that [`RunLog::full`] sees one that reached
    /// `--stop-on-eval`).
    pub fn poll_evaluations(&mut self) -> anyhow::Result<()> {
        self.evaluation.poll()?;
        self.board_evaluations()
    }

    /// The evaluations finished since the last call, on TensorBoard.
    fn board_evaluations(&mut self) -> anyhow::Result<()> {
        let lines = self.evaluation.take_finished();
        for line in lines {
            self.board(|b| b.evaluation(&line));
        }
        Ok(())
    }

    /// The learner's current params, at `params_version` and the run's `env_steps`: evaluated if
    /// an evaluation is due (in a thread, if the evaluation has one and it is free). Also takes
    /// the evaluations a thread finished. An error is a failed write of the evaluation's files.
    pub fn params(
        &mut self,
        params: &[f32],
        params_version: u64,
        env_steps: u64,
    ) -> anyhow::Result<()> {
        if !self.evaluation.due(self.episode_count) || self.full() {
            return self.poll_evaluations();
        }
        let taken = Taken {
            params_version,
            env_steps,
            episodes: self.episode_count,
            wall_s: self.wall_s(),
        };
        self.evaluation.offer(taken, params)?;
        self.board_evaluations()
    }

    /// Logs one finished episode (none once the run is complete).
    pub fn episode(&mut self, record: &EpisodeRecord) -> anyhow::Result<()> {
        if self.full() {
            return Ok(());
        }
        let wall_s = self.wall_s();
        if self.solve.push(record.episode_return) {
            self.solved_env_steps = Some(record.env_steps);
            self.solved_wall_s = Some(wall_s);
        }
        self.return_sum += f64::from(record.episode_return);
        self.episode_count += 1;
        self.episodes.write(&EpisodeLine {
            record: *record,
            wall_s,
        })?;
        self.board(|b| b.episode(record));
        self.progress.update(&ProgressUpdate {
            episodes: record.episode + 1,
            budget: self.budget,
            env_steps: record.env_steps,
            trailing_mean: self.solve.trailing_mean(),
            wall_s,
            solved_at: self.solve.solved_at(),
        });
        Ok(())
    }

    /// Counts the policy lag of one learner step's data (for the summary's mean).
    pub fn policy_lag(&mut self, lag: f64) {
        self.lags.sum += lag;
        self.lags.count += 1;
    }

    /// Logs periodic learner metrics.
    pub fn learner(
        &mut self,
        record: &LearnerRecord,
        rejected_messages: u64,
        actor_restarts: u64,
        messages_lost: u64,
    ) -> anyhow::Result<()> {
        let wall_s = self.wall_s().max(1e-9);
        let line = LearnerLine {
            record: *record,
            env_steps_per_s: record.env_steps as f64 / wall_s,
            learner_steps_per_s: record.learner_steps as f64 / wall_s,
            rejected_messages,
            actor_restarts,
            messages_lost,
            wall_s,
            across_hosts: self.across_hosts.get(false),
        };
        self.learner.write(&line)?;
        self.board(|b| b.learner(&line));
        Ok(())
    }

    /// Ends the run: the evaluation during training finishes; greedy evaluation of the final
    /// params, and of the best evaluated ones, on the final episodes; `snapshot.bin`,
    /// `summary.json`.
    pub fn finish(
        mut self,
        config: &ValidConfig,
        run_dir: &RunDir,
        end: Ending,
    ) -> anyhow::Result<Summary> {
        let wall_s = self.wall_s();
        let episodes = config.eval.final_episodes;
        let (evaluations, best, last) = self
            .evaluation
            .finish()
            .context("finishing the evaluation during training")?;
        if let Some(mut board) = self.tensorboard {
            for line in &last {
                if let Err(e) = board.evaluation(line) {
                    tracing::warn!("TensorBoard file not written further: {e:#}");
                    break;
                }
            }
        }
        let best_eval = best.map(|best| {
            let returns = Returns::of(&rl::eval::evaluate(config, &best.params, episodes));
            BestEval {
                chosen_by: best.line,
                final_return_mean: returns.mean,
                final_return_min: returns.min,
            }
        });
        let eval_mean = Returns::of(&rl::eval::evaluate(config, &end.params, episodes)).mean;
        snapshot::write(
            &run_dir.snapshot_path(),
            &Snapshot::of(config, end.learner_steps, end.params),
        )?;
        let summary = Summary {
            env: config.env.name().to_owned(),
            algo: config.algo.name().to_owned(),
            preset: config.preset.name().to_owned(),
            hidden: config.hidden,
            seed: config.seed,
            backend: end.backend.to_owned(),
            actors: config.actors,
            episodes: self.episode_count,
            env_steps: end.env_steps,
            learner_steps: end.learner_steps,
            wall_s,
            solved_episode: self.solve.solved_at(),
            solved_env_steps: self.solved_env_steps,
            solved_wall_s: self.solved_wall_s,
            eval_return_mean: eval_mean,
            eval_episodes: episodes,
            mean_return: if self.episode_count == 0 {
                0.0
            } else {
                self.return_sum / self.episode_count as f64
            },
            mean_policy_lag: self.lags.mean(),
            rejected_messages: end.rejected_messages,
            actor_restarts: end.actor_restarts,
            replay_server_restarts: end.replay_server_restarts,
            messages_lost: end.messages_lost,
            resumes: end.resumes,
            reproducible: Some(end.reproducible),
            stopped_early: end.stopped_early,
            config_hash: format!("{:016x}", config.config_hash()),
            episode_budget: self.budget,
            until_solved: self.ends_early.when_solved,
            stop_on_eval: self.ends_early.at_eval,
            evaluations,
            best_eval,
            setup_hash: format!("{:016x}", config.setup_hash()),
            across_hosts: self.across_hosts.get(true),
        };
        run_dir.write_summary(&summary)?;
        Ok(summary)
    }
}

/// The run's TensorBoard event file: every scalar against the run's env steps.
struct Board {
    writer: interop::tensorboard::EventWriter,
    value_based: bool,
}

impl Board {
    fn create(run_dir: &RunDir, config: &ValidConfig) -> anyhow::Result<Self> {
        let dir = run_dir.tensorboard_dir();
        let writer = interop::tensorboard::EventWriter::create(
            &dir,
            &format!("fulcrum.{}", std::process::id()),
        )
        .with_context(|| format!("cannot create an event file in {}", dir.display()))?;
        Ok(Self {
            writer,
            value_based: config.algo.is_value_based(),
        })
    }

    fn write(&mut self, step: u64, values: &[(&str, f32)]) -> anyhow::Result<()> {
        self.writer
            .scalars(step, values)
            .with_context(|| format!("cannot write {}", self.writer.path().display()))
    }

    fn episode(&mut self, record: &EpisodeRecord) -> anyhow::Result<()> {
        self.write(
            record.env_steps,
            &[
                (tags::EPISODE_RETURN, record.episode_return),
                (tags::EPISODE_LENGTH, record.length as f32),
            ],
        )
    }

    fn learner(&mut self, line: &LearnerLine) -> anyhow::Result<()> {
        let r = &line.record;
        let mut values = vec![
            (tags::LOSS, r.loss),
            (tags::POLICY_LAG, r.policy_lag as f32),
            (tags::ENV_STEPS_PER_S, line.env_steps_per_s as f32),
            (tags::LEARNER_STEPS_PER_S, line.learner_steps_per_s as f32),
        ];
        values.extend(r.policy_lag_max.map(|m| (tags::POLICY_LAG_MAX, m as f32)));
        if self.value_based {
            values.extend(r.epsilon.map(|e| (tags::EPSILON, e as f32)));
            values.extend(r.mean_q.map(|q| (tags::MEAN_Q, q)));
            values.extend(r.grad_norm.map(|g| (tags::GRAD_NORM, g)));
        } else {
            values.extend([(tags::VALUE_LOSS, r.value_loss), (tags::ENTROPY, r.entropy)]);
            // SAC's critics and temperature.
            values.extend(r.mean_q.map(|q| (tags::MEAN_Q, q)));
            values.extend(r.alpha.map(|a| (tags::ALPHA, a)));
        }
        self.write(r.env_steps, &values)
    }

    fn evaluation(&mut self, line: &runfiles::EvalLine) -> anyhow::Result<()> {
        self.write(
            line.env_steps,
            &[
                (tags::EVAL_MEAN, line.mean as f32),
                (tags::EVAL_MIN, line.min),
                (tags::EVAL_MAX, line.max),
            ],
        )
    }
}

/// The TensorBoard tags a run writes (each against env steps).
pub mod tags {
    /// An episode's return (`episodes.jsonl`'s `return`).
    pub const EPISODE_RETURN: &str = "episode/return";
    /// An episode's length.
    pub const EPISODE_LENGTH: &str = "episode/length";
    /// The last learner step's loss (the policy loss for the policy-gradient family).
    pub const LOSS: &str = "train/loss";
    /// The value loss (policy-gradient family).
    pub const VALUE_LOSS: &str = "train/value_loss";
    /// The policy's entropy (policy-gradient family).
    pub const ENTROPY: &str = "train/entropy";
    /// ε of actor 0 (DQN family).
    pub const EPSILON: &str = "train/epsilon";
    /// Mean Q of the last batch (DQN family).
    pub const MEAN_Q: &str = "train/mean_q";
    /// Gradient norm before clipping (DQN family).
    pub const GRAD_NORM: &str = "train/grad_norm";
    /// SAC's entropy temperature α.
    pub const ALPHA: &str = "train/alpha";
    /// Mean policy lag of the last step's data.
    pub const POLICY_LAG: &str = "train/policy_lag";
    /// The largest policy lag since the record before (A3C, IMPALA).
    pub const POLICY_LAG_MAX: &str = "train/policy_lag_max";
    /// Env steps per second since the start.
    pub const ENV_STEPS_PER_S: &str = "rate/env_steps_per_s";
    /// Learner steps per second since the start.
    pub const LEARNER_STEPS_PER_S: &str = "rate/learner_steps_per_s";
    /// An evaluation's mean greedy return (`eval.jsonl`'s `mean`).
    pub const EVAL_MEAN: &str = "eval/mean_return";
    /// Its lowest return.
    pub const EVAL_MIN: &str = "eval/min_return";
    /// Its highest return.
    pub const EVAL_MAX: &str = "eval/max_return";
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_progress_line_gives_the_rate_and_marks_the_solve() {
        let mut u = ProgressUpdate {
            episodes: 90,
            budget: 500,
            env_steps: 20_000,
            trailing_mean: 300.04,
            wall_s: 4.0,
            solved_at: None,
        };
        assert_eq!(u.describe(), "mean10 300.0  20000 env steps (5000/s)");
        u.solved_at = Some(87);
        assert_eq!(
            u.describe(),
            "mean10 300.0  20000 env steps (5000/s)  solved at episode 87"
        );
    }

    fn line(episode: u64) -> String {
        format!(
            "{{\"actor\":0,\"episode\":{episode},\"return\":20.0,\"length\":20,\"env_steps\":{},\"params_version\":3,\"wall_s\":0.5}}\n",
            (episode + 1) * 20
        )
    }

    #[test]
    fn a_cut_last_line_is_removed_and_bad_lines_are_named() {
        let dir = tempfile::tempdir().expect("tempdir");
        let path = dir.path().join("episodes.jsonl");
        let whole = format!("{}{}{}", line(0), line(1), line(2));
        let cut = &line(3)[..30];
        std::fs::write(&path, format!("{whole}{cut}")).expect("write");
        let episodes = read_episodes(&path).expect("read");
        assert_eq!(episodes.len(), 3);
        assert_eq!(episodes[2].record.env_steps, 60);
        assert_eq!(std::fs::read_to_string(&path).expect("read"), whole);
        assert_eq!(repair_jsonl_tail(&path).expect("repair"), 0, "nothing more");

        std::fs::write(&path, format!("{}{{not json}}\n{}", line(0), line(2))).expect("write");
        let e = format!("{:#}", read_episodes(&path).expect_err("bad line"));
        assert!(e.contains("line 2 is not an episode record"), "{e}");
        std::fs::write(&path, format!("{}{}", line(0), line(2))).expect("write");
        let e = format!("{:#}", read_episodes(&path).expect_err("gap"));
        assert!(e.contains("holds episode 2, expected 1"), "{e}");
        assert!(
            read_episodes(&dir.path().join("missing.jsonl"))
                .expect("a missing file is empty")
                .is_empty()
        );
    }
}
