//! Reading a run directory as a report sees it (through `runfiles`).

use std::fs;
use std::path::{Path, PathBuf};

use anyhow::Context;

/// One run as a report sees it.
#[derive(Debug, Clone, PartialEq)]
pub struct LoadedRun {
    /// Where it was read from.
    pub dir: PathBuf,
    /// The env it trained on.
    pub env: envs::EnvKind,
    /// Algorithm name.
    pub algo: String,
    /// Preset name.
    pub preset: String,
    /// Hidden width.
    pub hidden: usize,
    /// Seed.
    pub seed: u64,
    /// Episode returns in order.
    pub returns: Vec<f64>,
    /// Env steps of the whole run.
    pub env_steps: u64,
    /// Episodes to solve (None: never).
    pub solved_episode: Option<f64>,
    /// Env steps to solve.
    pub solved_env_steps: Option<f64>,
    /// Seconds to solve.
    pub solved_wall_s: Option<f64>,
    /// Mean greedy evaluation return of the final params.
    pub eval_return_mean: Option<f64>,
    /// Mean greedy evaluation return of the best evaluated params, on the same episodes (none:
    /// no evaluation during training).
    pub best_eval_return_mean: Option<f64>,
    /// The run was to end at an evaluation reaching this (`--stop-on-eval`).
    pub stop_on_eval: Option<f32>,
    /// Its evaluations during training (`eval.jsonl`): episodes logged when the params were
    /// taken, and the mean greedy return.
    pub evaluations: Vec<(u64, f64)>,
    /// The run was interrupted before its budget.
    pub stopped_early: bool,
    /// The run was to end as soon as it was solved.
    pub until_solved: bool,
    /// Hash of its config without the seed (empty when its summary predates it).
    pub setup_hash: String,
    /// `local` or `distributed`.
    pub backend: String,
}

impl LoadedRun {
    /// True when the run follows the chapter's protocol: CartPole, 500 episodes, no early stop.
    pub fn follows_the_chapter(&self) -> bool {
        self.env == envs::EnvKind::CartPole
            && self.returns.len() == CHAPTER_EPISODES
            && !self.stopped_early
            && !self.until_solved
            && self.stop_on_eval.is_none()
    }

    /// Its length, and why it has it when that is not its budget.
    pub fn describe_length(&self) -> String {
        let why = if self.stopped_early {
            ", interrupted"
        } else if self.until_solved {
            ", stopped when solved (--until-solved)"
        } else if self.stop_on_eval.is_some() {
            ", to stop at an evaluation (--stop-on-eval)"
        } else {
            ""
        };
        format!("{} episodes{why}", self.returns.len())
    }
}

/// Episodes per run in the chapter's protocol (and no early stop).
pub const CHAPTER_EPISODES: usize = 500;

/// Reads a run directory through the run files' schema (`runfiles`).
pub fn load_run(dir: &Path) -> anyhow::Result<LoadedRun> {
    let summary_path = dir.join(runfiles::SUMMARY);
    let text = fs::read_to_string(&summary_path).with_context(|| {
        format!(
            "{} is not a finished run (cannot read {})",
            dir.display(),
            runfiles::SUMMARY
        )
    })?;
    let summary: runfiles::Summary = serde_json::from_str(&text)
        .with_context(|| format!("{} is not a run's summary", summary_path.display()))?;
    let episodes_path = dir.join(runfiles::EPISODES);
    let text = fs::read_to_string(&episodes_path)
        .with_context(|| format!("cannot read {}", episodes_path.display()))?;
    let episodes = runfiles::parse_episodes(&text)
        .with_context(|| format!("reading {}", episodes_path.display()))?;
    let eval_path = dir.join(runfiles::EVAL);
    let evaluations = match fs::read_to_string(&eval_path) {
        Ok(text) => runfiles::parse_evaluations(&text)
            .with_context(|| format!("reading {}", eval_path.display()))?
            .iter()
            .map(|l| (l.episodes, l.mean))
            .collect(),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Vec::new(),
        Err(e) => return Err(e).with_context(|| format!("cannot read {}", eval_path.display())),
    };
    let env = envs::EnvKind::parse(&summary.env)
        .with_context(|| format!("{} names an env this build has not", summary_path.display()))?;
    Ok(LoadedRun {
        evaluations,
        dir: dir.to_owned(),
        env,
        algo: summary.algo,
        preset: summary.preset,
        hidden: summary.hidden,
        seed: summary.seed,
        returns: episodes
            .iter()
            .map(|e| f64::from(e.record.episode_return))
            .collect(),
        env_steps: summary.env_steps,
        solved_episode: summary.solved_episode.map(|v| v as f64),
        solved_env_steps: summary.solved_env_steps.map(|v| v as f64),
        solved_wall_s: summary.solved_wall_s,
        eval_return_mean: Some(summary.eval_return_mean),
        best_eval_return_mean: summary.best_eval.map(|b| b.final_return_mean),
        stop_on_eval: summary.stop_on_eval,
        stopped_early: summary.stopped_early,
        until_solved: summary.until_solved,
        setup_hash: summary.setup_hash,
        backend: summary.backend,
    })
}
