//! The schema of a run directory's files, shared by what writes them (the local backend and the
//! distributed learner), what follows them while the run goes on (the launcher's progress
//! display) and what reads them afterwards (`fulcrum report`, resuming a run). One type per file
//! format; a change to a format is a change here, seen by every side at once.
//!
//! ```text
//! episodes.jsonl   one EpisodeLine (an EpisodeRecord and its time) per finished episode,
//!                  numbered from 0 in order
//! learner.jsonl    one LearnerLine (a LearnerRecord, rates, counters, time) every few learner
//!                  steps
//! eval.jsonl       one EvalLine per evaluation of the learner's params during training
//! summary.json     the Summary, written once when the run ends
//! bridge.json      HostLinks, rewritten by the learner host's bridge of a run across hosts
//! ```

use serde::{Deserialize, Serialize};

/// `episodes.jsonl`, in a run directory.
pub const EPISODES: &str = "episodes.jsonl";
/// `learner.jsonl`, in a run directory.
pub const LEARNER: &str = "learner.jsonl";
/// `eval.jsonl`, in a run directory.
pub const EVAL: &str = "eval.jsonl";
/// `summary.json`, in a run directory.
pub const SUMMARY: &str = "summary.json";
/// `bridge.json`, in the run directory of a run across hosts: the hub's bridge's [`HostLinks`].
pub const BRIDGE: &str = "bridge.json";

/// What the learner host's bridge counted of a run across hosts (written by the bridge, read by
/// the learner into `learner.jsonl` and the summary).
#[derive(Debug, Clone, Copy, Default, Serialize, Deserialize, PartialEq, Eq)]
#[serde(deny_unknown_fields)]
pub struct HostLinks {
    /// Times a remote actor joined (its host announced it).
    pub remote_actors_joined: u64,
    /// Times a remote actor left before the run's end (its process or its host died, or the
    /// link broke for longer than the lease).
    pub remote_actors_lost: u64,
    /// Times an actor host's bridge went away during the run.
    pub link_losses: u64,
    /// Messages from other hosts the bridge refused (another run's key, a failed check).
    pub rejected: u64,
    /// Messages from other hosts dropped because the bridge's queue was full.
    pub dropped: u64,
    /// Messages published here that reached no reader.
    pub undelivered: u64,
    /// Times the bridge started (1, plus its restarts).
    pub bridge_starts: u64,
}

/// One finished episode, as a trainer reports it (the local trainer and the distributed learner
/// alike).
#[derive(Debug, Clone, Copy, Serialize, Deserialize, PartialEq)]
pub struct EpisodeRecord {
    /// Actor that ran it.
    pub actor: usize,
    /// Index among all episodes of the run, in order of completion.
    pub episode: u64,
    /// The env's return.
    #[serde(rename = "return")]
    pub episode_return: f32,
    /// Steps.
    pub length: u32,
    /// Env steps of the whole run when it ended.
    pub env_steps: u64,
    /// Params version the actor held.
    pub params_version: u64,
}

/// One line of `episodes.jsonl`: the record and when it was written.
#[derive(Debug, Clone, Copy, Serialize, Deserialize, PartialEq)]
pub struct EpisodeLine {
    /// The episode.
    #[serde(flatten)]
    pub record: EpisodeRecord,
    /// Seconds since the start of the run.
    pub wall_s: f64,
}

/// Periodic learner metrics, as a trainer reports them.
#[derive(Debug, Clone, Copy, Serialize, Deserialize, PartialEq, Default)]
pub struct LearnerRecord {
    /// Learner steps so far (the params version).
    pub learner_steps: u64,
    /// Env steps so far.
    pub env_steps: u64,
    /// Episodes so far.
    pub episodes: u64,
    /// Loss of the last learner step (policy loss for the policy-gradient family).
    pub loss: f32,
    /// Value loss of the last step (actor-critic, baseline), else 0.
    pub value_loss: f32,
    /// Mean policy entropy of the last step (policy-gradient family), else 0.
    pub entropy: f32,
    /// ε of actor 0 (DQN family).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub epsilon: Option<f64>,
    /// Mean Q(s, a) of the last batch (DQN family).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub mean_q: Option<f32>,
    /// Gradient norm of the last step, before clipping (DQN family).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub grad_norm: Option<f32>,
    /// The entropy temperature α after the last step (SAC).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub alpha: Option<f32>,
    /// Mean policy lag of the data in the last learner step (0 in the local trainer's
    /// synchronous families).
    pub policy_lag: f64,
    /// The largest policy lag of any message the learner took since the record before
    /// (asynchronous families: A3C, IMPALA).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub policy_lag_max: Option<f64>,
}

/// One line of `learner.jsonl`: the record, the run's rates and counters, and when it was
/// written.
#[derive(Debug, Clone, Copy, Serialize, Deserialize, PartialEq)]
pub struct LearnerLine {
    /// The metrics.
    #[serde(flatten)]
    pub record: LearnerRecord,
    /// Env steps per second since the start.
    pub env_steps_per_s: f64,
    /// Learner steps per second since the start.
    pub learner_steps_per_s: f64,
    /// Messages rejected so far (distributed backend).
    pub rejected_messages: u64,
    /// Actor processes that replaced a dead one so far (distributed backend).
    pub actor_restarts: u64,
    /// Actors' messages lost on their way so far (distributed backend; see the summary's).
    #[serde(default)]
    pub messages_lost: u64,
    /// Seconds since the start.
    pub wall_s: f64,
    /// A run across hosts: what the bridge counted so far.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub across_hosts: Option<HostLinks>,
}

/// One line of `eval.jsonl`: a greedy evaluation of the learner's params during training, on the
/// run's validation episodes.
#[derive(Debug, Clone, Copy, Serialize, Deserialize, PartialEq)]
pub struct EvalLine {
    /// The params version evaluated.
    pub params_version: u64,
    /// Env steps of the run when the params were taken.
    pub env_steps: u64,
    /// Episodes logged when the params were taken.
    pub episodes: u64,
    /// Seconds since the start of the run when the params were taken.
    pub wall_s: f64,
    /// Mean return over the validation episodes.
    pub mean: f64,
    /// Lowest return.
    pub min: f32,
    /// Highest return.
    pub max: f32,
    /// The best evaluation of the run so far (its params are `snapshot_best.bin`).
    pub best: bool,
}

/// The best evaluation of a run, and the evaluation of its params on the final episodes.
#[derive(Debug, Clone, Copy, Serialize, Deserialize, PartialEq)]
pub struct BestEval {
    /// The evaluation during training that chose them.
    #[serde(flatten)]
    pub chosen_by: EvalLine,
    /// Mean return of those params over the final episodes (`eval_episodes` of them).
    pub final_return_mean: f64,
    /// Lowest return over the final episodes.
    pub final_return_min: f32,
}

/// The env of a summary that names none.
fn cartpole() -> String {
    "cartpole".to_owned()
}

/// `summary.json`.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct Summary {
    /// The env's name (`cartpole`, `acrobot`, `mountaincar`); a summary written before there
    /// were other envs is a CartPole run's.
    #[serde(default = "cartpole")]
    pub env: String,
    /// Algorithm.
    pub algo: String,
    /// Preset.
    pub preset: String,
    /// Hidden width.
    pub hidden: usize,
    /// Seed.
    pub seed: u64,
    /// `local` or `distributed`.
    pub backend: String,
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
    /// Episodes run when the trailing 10-episode mean first reached the env's threshold
    /// (CartPole 475; null if never).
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
    /// Mean policy lag of the learner's data (0 where the algorithm is synchronous).
    pub mean_policy_lag: f64,
    /// Messages the learner rejected (distributed backend).
    pub rejected_messages: u64,
    /// Actor processes that replaced a dead one (distributed backend).
    #[serde(default)]
    pub actor_restarts: u64,
    /// Replay servers that replaced a dead one (distributed backend, DQN family).
    #[serde(default)]
    pub replay_server_restarts: u64,
    /// Actors' messages that never reached the learner or the replay server (a bridge to
    /// another host that died with them, a reader's full buffer), counted as consumed so no
    /// actor waited for them (distributed backend, DQN family and A3C; a lost A2C or REINFORCE
    /// message is sent again instead).
    #[serde(default)]
    pub messages_lost: u64,
    /// Times the run was resumed from its checkpoint (`--resume`, or the launcher after its
    /// learner was killed).
    #[serde(default)]
    pub resumes: u64,
    /// The run's episodes follow from its seed alone (the local backend, a synchronous family,
    /// or `--lockstep`); false: asynchronous actors, whose timing decides which params acted on
    /// which step, so the same seed gives another run; none in a summary written before it was
    /// recorded.
    #[serde(default)]
    pub reproducible: Option<bool>,
    /// The run ended early (interrupted).
    pub stopped_early: bool,
    /// Hash of the resolved config.
    pub config_hash: String,
    /// The run's episode budget (0 in a summary written before it was recorded).
    #[serde(default)]
    pub episode_budget: u64,
    /// The run was to end as soon as it was solved (`--until-solved`).
    #[serde(default)]
    pub until_solved: bool,
    /// The run was to end as soon as an evaluation's mean return reached this (`--stop-on-eval`).
    #[serde(default)]
    pub stop_on_eval: Option<f32>,
    /// Evaluations during training.
    #[serde(default)]
    pub evaluations: u64,
    /// The best of them and its params' final evaluation (none: no evaluation during training).
    #[serde(default)]
    pub best_eval: Option<BestEval>,
    /// Hash of the resolved config with the seed left out: runs with the same one differ only in
    /// their seed (empty in a summary written before it was recorded).
    #[serde(default)]
    pub setup_hash: String,
    /// A run across hosts: what the learner host's bridge counted.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub across_hosts: Option<HostLinks>,
}

/// Why the text of an `episodes.jsonl` is not one.
#[derive(Debug, thiserror::Error)]
pub enum EpisodesError {
    /// A line that is not an episode record.
    #[error("line {line} is not an episode record: {source}")]
    NotARecord {
        /// 1-based.
        line: usize,
        /// What the JSON parser said.
        source: serde_json::Error,
    },
    /// A record out of order.
    #[error("line {line} holds episode {found}, expected {expected}")]
    OutOfOrder {
        /// 1-based.
        line: usize,
        /// The episode number it holds.
        found: u64,
        /// The one that belongs there.
        expected: u64,
    },
}

/// A line of an `eval.jsonl` that is not an evaluation.
#[derive(Debug, thiserror::Error)]
#[error("line {line} is not an evaluation: {source}")]
pub struct EvalsError {
    /// 1-based.
    pub line: usize,
    /// What the JSON parser said.
    pub source: serde_json::Error,
}

/// Parses the text of an `eval.jsonl`: every line an evaluation.
pub fn parse_evaluations(text: &str) -> Result<Vec<EvalLine>, EvalsError> {
    text.lines()
        .enumerate()
        .map(|(i, line)| {
            serde_json::from_str(line).map_err(|source| EvalsError {
                line: i + 1,
                source,
            })
        })
        .collect()
}

/// Parses the text of an `episodes.jsonl`: every line an episode record, numbered from 0 in
/// order.
pub fn parse_episodes(text: &str) -> Result<Vec<EpisodeLine>, EpisodesError> {
    text.lines()
        .enumerate()
        .map(|(i, line)| {
            let e: EpisodeLine =
                serde_json::from_str(line).map_err(|source| EpisodesError::NotARecord {
                    line: i + 1,
                    source,
                })?;
            if e.record.episode != i as u64 {
                return Err(EpisodesError::OutOfOrder {
                    line: i + 1,
                    found: e.record.episode,
                    expected: i as u64,
                });
            }
            Ok(e)
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn line(episode: u64) -> String {
        serde_json::to_string(&EpisodeLine {
            record: EpisodeRecord {
                actor: 1,
                episode,
                episode_return: 17.0,
                length: 17,
                env_steps: 17 * (episode + 1),
                params_version: 3,
            },
            wall_s: 0.25,
        })
        .expect("serialises")
    }

    #[test]
    fn evaluations_parse_and_a_bad_line_is_named() {
        let line = EvalLine {
            params_version: 7,
            env_steps: 140,
            episodes: 5,
            wall_s: 0.5,
            mean: 20.5,
            min: 9.0,
            max: 31.0,
            best: true,
        };
        let text = format!("{}\n", serde_json::to_string(&line).expect("serialises"));
        assert_eq!(parse_evaluations(&text).expect("parses"), [line]);
        let err = parse_evaluations(&format!("{text}{{\"mean\":1}}\n")).expect_err("bad");
        assert_eq!(err.line, 2, "{err}");
    }

    #[test]
    fn episodes_round_trip_and_bad_lines_are_named() {
        let text = format!("{}\n{}\n", line(0), line(1));
        assert!(
            text.contains("\"return\":17.0"),
            "the file's field name: {text}"
        );
        let episodes = parse_episodes(&text).expect("parses");
        assert_eq!(episodes.len(), 2);
        assert_eq!(episodes[1].record.env_steps, 34);
        let gap = format!("{}\n{}\n", line(0), line(2));
        assert!(matches!(
            parse_episodes(&gap),
            Err(EpisodesError::OutOfOrder {
                line: 2,
                found: 2,
                expected: 1
            })
        ));
        let cut = format!("{}\n{}", line(0), &line(1)[..20]);
        let err = parse_episodes(&cut).expect_err("a cut line");
        assert!(
            err.to_string()
                .starts_with("line 2 is not an episode record"),
            "{err}"
        );
    }

    #[test]
    fn a_summary_of_an_older_run_reads_with_its_missing_counters_at_zero() {
        let old = r#"{"algo":"ddqn","preset":"tuned","hidden":32,"seed":0,"backend":"local",
            "actors":2,"episodes":500,"env_steps":1000,"learner_steps":900,"wall_s":1.5,
            "solved_episode":null,"solved_env_steps":null,"solved_wall_s":null,
            "eval_return_mean":500.0,"eval_episodes":100,"mean_return":250.0,
            "mean_policy_lag":0.0,"rejected_messages":0,"stopped_early":false,
            "config_hash":"00ff"}"#;
        let s: Summary = serde_json::from_str(old).expect("reads");
        assert_eq!((s.actor_restarts, s.resumes), (0, 0));
    }
}
