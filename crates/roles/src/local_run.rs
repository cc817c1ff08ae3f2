//! The local backend: `rl::local` in this process, writing a run directory.
//!
//! The trainer itself has no clock and no files; this observer stamps wall times, writes
//! `episodes.jsonl` and `learner.jsonl` as records arrive, tracks when the run is solved, and
//! reports progress. At the end it evaluates the final policy greedily and writes `summary.json`
//! and `snapshot.bin`.

use std::time::Instant;

use anyhow::Context;
use nn::Network;
use rl::Config;
use rl::local::{self, EpisodeRecord, LearnerRecord, Observer};
use rl::metrics::SolveTracker;
use serde::Serialize;

use crate::run_dir::{JsonlWriter, RunDir};
use crate::snapshot::{self, Snapshot};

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
}

/// Shows progress (a bar on a terminal, log lines otherwise); implemented by the binary.
pub trait Progress {
    /// Called after every episode.
    fn update(&mut self, update: &ProgressUpdate);
    /// True when the user asked to stop (Ctrl-C).
    fn interrupted(&mut self) -> bool {
        false
    }
}

/// One line of `episodes.jsonl`.
#[derive(Debug, Clone, Serialize)]
pub struct EpisodeLine {
    /// Actor index.
    pub actor: usize,
    /// Episode index in the run.
    pub episode: u64,
    /// The env's return.
    #[serde(rename = "return")]
    pub episode_return: f32,
    /// Steps.
    pub length: u32,
    /// Env steps of the run so far.
    pub env_steps: u64,
    /// Params version the actor held.
    pub params_version: u64,
    /// Seconds since the start of the run.
    pub wall_s: f64,
}

/// One line of `learner.jsonl`.
#[derive(Debug, Clone, Serialize)]
pub struct LearnerLine {
    /// Learner steps (params version).
    pub learner_steps: u64,
    /// Env steps.
    pub env_steps: u64,
    /// Episodes.
    pub episodes: u64,
    /// Loss of the last step.
    pub loss: f32,
    /// Value loss of the last step.
    pub value_loss: f32,
    /// Policy entropy of the last step.
    pub entropy: f32,
    /// ε of actor 0 (DQN family).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub epsilon: Option<f64>,
    /// Mean Q(s, a) of the last batch (DQN family).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub mean_q: Option<f32>,
    /// Gradient norm of the last step (DQN family).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub grad_norm: Option<f32>,
    /// Policy lag of the last step's data.
    pub policy_lag: f64,
    /// Env steps per second since the start.
    pub env_steps_per_s: f64,
    /// Learner steps per second since the start.
    pub learner_steps_per_s: f64,
    /// Seconds since the start.
    pub wall_s: f64,
}

/// `summary.json`.
#[derive(Debug, Clone, Serialize)]
pub struct Summary {
    /// Algorithm.
    pub algo: &'static str,
    /// Preset.
    pub preset: &'static str,
    /// Hidden width.
    pub hidden: usize,
    /// Seed.
    pub seed: u64,
    /// `local` or `distributed`.
    pub backend: &'static str,
    /// Actors.
    pub actors: usize,
    /// Episodes run.
    pub episodes: u64,
    /// Env steps taken.
    pub env_steps: u64,
    /// Learner steps taken.
    pub learner_steps: u64,
    /// Seconds of training (evaluation excluded).
    pub wall_s: f64,
    /// Episodes run when the trailing 10-episode mean first reached 475 (null if never).
    pub solved_episode: Option<u64>,
    /// Env steps at that episode.
    pub solved_env_steps: Option<u64>,
    /// Seconds at that episode.
    pub solved_wall_s: Option<f64>,
    /// Mean return of the greedy evaluation of the final params.
    pub eval_return_mean: f64,
    /// Episodes of that evaluation.
    pub eval_episodes: u32,
    /// Mean return over all training episodes.
    pub mean_return: f64,
    /// The run ended early (interrupted).
    pub stopped_early: bool,
    /// Hash of the resolved config.
    pub config_hash: String,
}

struct FileObserver<'a> {
    episodes: JsonlWriter,
    learner: JsonlWriter,
    progress: &'a mut dyn Progress,
    start: Instant,
    budget: u64,
    solve: SolveTracker,
    solved_env_steps: Option<u64>,
    solved_wall_s: Option<f64>,
    return_sum: f64,
    episode_count: u64,
    error: Option<anyhow::Error>,
}

impl Observer for FileObserver<'_> {
    fn episode(&mut self, record: &EpisodeRecord) {
        let wall_s = self.start.elapsed().as_secs_f64();
        if self.solve.push(record.episode_return) {
            self.solved_env_steps = Some(record.env_steps);
            self.solved_wall_s = Some(wall_s);
        }
        self.return_sum += f64::from(record.episode_return);
        self.episode_count += 1;
        let line = EpisodeLine {
            actor: record.actor,
            episode: record.episode,
            episode_return: record.episode_return,
            length: record.length,
            env_steps: record.env_steps,
            params_version: record.params_version,
            wall_s,
        };
        if let Err(e) = self.episodes.write(&line)
            && self.error.is_none()
        {
            self.error = Some(e);
        }
        self.progress.update(&ProgressUpdate {
            episodes: record.episode + 1,
            budget: self.budget,
            env_steps: record.env_steps,
            trailing_mean: self.solve.trailing_mean(),
            wall_s,
        });
    }

    fn learner(&mut self, record: &LearnerRecord) {
        let wall_s = self.start.elapsed().as_secs_f64().max(1e-9);
        let line = LearnerLine {
            learner_steps: record.learner_steps,
            env_steps: record.env_steps,
            episodes: record.episodes,
            loss: record.loss,
            value_loss: record.value_loss,
            entropy: record.entropy,
            epsilon: record.epsilon,
            mean_q: record.mean_q,
            grad_norm: record.grad_norm,
            policy_lag: record.policy_lag,
            env_steps_per_s: record.env_steps as f64 / wall_s,
            learner_steps_per_s: record.learner_steps as f64 / wall_s,
            wall_s,
        };
        if let Err(e) = self.learner.write(&line)
            && self.error.is_none()
        {
            self.error = Some(e);
        }
    }

    fn stop_requested(&mut self) -> bool {
        self.error.is_some() || self.progress.interrupted()
    }
}

/// Trains `config` with the local backend into a new run directory.
pub fn run(
    config: &Config,
    run_dir: &RunDir,
    progress: &mut dyn Progress,
) -> anyhow::Result<Summary> {
    run_dir.write_config(config)?;
    let mut observer = FileObserver {
        episodes: JsonlWriter::append(&run_dir.episodes_path())?,
        learner: JsonlWriter::append(&run_dir.learner_path())?,
        progress,
        start: Instant::now(),
        budget: config.episodes,
        solve: SolveTracker::new(),
        solved_env_steps: None,
        solved_wall_s: None,
        return_sum: 0.0,
        episode_count: 0,
        error: None,
    };
    tracing::info!(
        algo = config.algo.name(),
        preset = config.preset.name(),
        hidden = config.hidden,
        seed = config.seed,
        "training (local backend)"
    );
    let outcome = local::train(config, &mut observer);
    let wall_s = observer.start.elapsed().as_secs_f64();
    if let Some(e) = observer.error.take() {
        return Err(e.context("writing the run's logs"));
    }
    let eval = local::evaluate(config, &outcome.params, config.eval_episodes);
    let eval_mean = if eval.is_empty() {
        0.0
    } else {
        eval.iter().map(|&r| f64::from(r)).sum::<f64>() / eval.len() as f64
    };
    let net = Network::new(config.net_spec()).context("building the network")?;
    snapshot::write(
        &run_dir.snapshot_path(),
        &Snapshot {
            algo: config.algo,
            net_spec: config.net_spec(),
            layout_hash: net.layout_hash(),
            config_hash: config.config_hash(),
            params_version: outcome.learner_steps,
            params: outcome.params.clone(),
        },
    )?;
    let summary = Summary {
        algo: config.algo.name(),
        preset: config.preset.name(),
        hidden: config.hidden,
        seed: config.seed,
        backend: "local",
        actors: config.actors,
        episodes: outcome.episodes,
        env_steps: outcome.env_steps,
        learner_steps: outcome.learner_steps,
        wall_s,
        solved_episode: observer.solve.solved_at(),
        solved_env_steps: observer.solved_env_steps,
        solved_wall_s: observer.solved_wall_s,
        eval_return_mean: eval_mean,
        eval_episodes: config.eval_episodes,
        mean_return: if observer.episode_count == 0 {
            0.0
        } else {
            observer.return_sum / observer.episode_count as f64
        },
        stopped_early: outcome.stopped_early,
        config_hash: format!("{:016x}", config.config_hash()),
    };
    run_dir.write_summary(&summary)?;
    Ok(summary)
}

/// Greedy evaluation of a snapshot with the config of its run.
pub fn evaluate_snapshot(
    config: &Config,
    snap: &Snapshot,
    episodes: u32,
) -> anyhow::Result<Vec<f32>> {
    if snap.net_spec != config.net_spec() {
        anyhow::bail!("the snapshot's network does not match its run's config");
    }
    Ok(local::evaluate(config, &snap.params, episodes))
}
