//! Parity with Gymnasium: replays recorded CartPole-v1 trajectories and measures the deviation.
//!
//! A reference file is JSON Lines (format in `tests/data/cartpole_v1_trajectories.FORMAT.md`): a
//! meta line, then one line per episode with its seed, its reset state and every step's float64
//! state before and after, float32 observations, action and flags. Each episode is checked twice:
//!
//! 1. **from the recorded state**: every step is recomputed from the recorded float64 state `s`, so
//!    one deviation cannot hide or cause the next;
//! 2. **free-running**: a `CartPole` reset with the episode's seed is stepped with the recorded
//!    actions; its reset state must equal the recorded one bit for bit, and its states, flags and
//!    episode end must follow the record.
//!
//! Deviations are measured in ULPs (float64 states, float32 observations). With glibc's `sin` and
//! `cos` (what `f64::sin`/`f64::cos` call on `x86_64-unknown-linux-gnu`) the expected deviation is 0;
//! another libm may differ by a few ULPs, which a caller can allow with a tolerance. A flag or reset
//! mismatch is never tolerated.

use std::fs;
use std::path::{Path, PathBuf};

use serde::Deserialize;

use crate::dynamics::{MAX_EPISODE_STEPS, State, is_terminal, observe, step_state};
use crate::env::CartPole;

/// Why a reference file could not be checked.
#[derive(Debug, thiserror::Error)]
pub enum ReferenceError {
    /// The file could not be read.
    #[error("cannot read reference file {path}")]
    Io {
        /// The file.
        path: PathBuf,
        /// What the OS said.
        #[source]
        source: std::io::Error,
    },
    /// A line is not a valid record.
    #[error("{path}: line {line}: {message}")]
    Malformed {
        /// The file.
        path: PathBuf,
        /// 1-based line number.
        line: usize,
        /// What is wrong, naming the field.
        message: String,
    },
}

/// The outcome of checking a reference file.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct ParityReport {
    /// Episodes checked.
    pub episodes: usize,
    /// Recorded steps checked (each checked from the record and free-running).
    pub steps: usize,
    /// Largest deviation seen in any state (f64 ULPs) or observation (f32 ULPs) component.
    pub max_ulp: u64,
    /// Steps whose `terminated`, `truncated` or reward differ, plus episodes that end at another step.
    pub flag_mismatches: usize,
    /// Episodes whose seeded reset state or observation differs from the record.
    pub reset_mismatches: usize,
    /// A description of the first mismatch, for the user.
    pub first_mismatch: Option<String>,
}

impl ParityReport {
    /// No flag or reset mismatch, and no deviation above `ulp_tolerance`.
    pub fn passed(&self, ulp_tolerance: u64) -> bool {
        self.flag_mismatches == 0 && self.reset_mismatches == 0 && self.max_ulp <= ulp_tolerance
    }

    /// The one-line summary `parity: episodes=N steps=M max_ulp=K flag_mismatches=F reset_mismatches=R`.
    pub fn summary_line(&self) -> String {
        format!(
            "parity: episodes={} steps={} max_ulp={} flag_mismatches={} reset_mismatches={}",
            self.episodes, self.steps, self.max_ulp, self.flag_mismatches, self.reset_mismatches
        )
    }

    fn note(&mut self, what: impl FnOnce() -> String) {
        if self.first_mismatch.is_none() {
            self.first_mismatch = Some(what());
        }
    }
}

#[derive(Debug, Deserialize)]
struct KindOnly {
    kind: String,
}

#[derive(Debug, Deserialize)]
struct MetaRecord {
    env_id: String,
    max_episode_steps: u32,
}

#[derive(Debug, Deserialize)]
struct EpisodeRecord {
    episode_id: u64,
    seed: u64,
    reset_state64: State,
    reset_obs32: [f64; 4],
    steps: Vec<StepRecord>,
    length: usize,
}

#[derive(Debug, Deserialize)]
struct StepRecord {
    t: usize,
    s: State,
    s32: [f64; 4],
    a: u8,
    r: f64,
    s2: State,
    s2_32: [f64; 4],
    term: bool,
    trunc: bool,
}

/// Distance in units in the last place between two f64 (0 when bit-identical, 1 for neighbours).
pub fn ulp_distance_f64(a: f64, b: f64) -> u64 {
    fn ordered(x: f64) -> i128 {
        let bits = x.to_bits() as i64;
        i128::from(if bits < 0 { i64::MIN - bits } else { bits })
    }
    (ordered(a) - ordered(b)).unsigned_abs() as u64
}

/// Distance in units in the last place between two f32.
pub fn ulp_distance_f32(a: f32, b: f32) -> u64 {
    fn ordered(x: f32) -> i64 {
        let bits = x.to_bits() as i32;
        i64::from(if bits < 0 { i32::MIN - bits } else { bits })
    }
    (ordered(a) - ordered(b)).unsigned_abs()
}

fn max_state_ulp(a: &State, b: &State) -> u64 {
    a.iter()
        .zip(b)
        .map(|(&x, &y)| ulp_distance_f64(x, y))
        .max()
        .unwrap_or(0)
}

fn max_obs_ulp(state: &State, recorded_obs: &[f64; 4]) -> u64 {
    observe(state)
        .iter()
        .zip(recorded_obs)
        .map(|(&x, &y)| ulp_distance_f32(x, y as f32))
        .max()
        .unwrap_or(0)
}

/// Checks every episode of the reference file at `path`.
pub fn check_file(path: &Path) -> Result<ParityReport, ReferenceError> {
    let text = fs::read_to_string(path).map_err(|source| ReferenceError::Io {
        path: path.to_owned(),
        source,
    })?;
    check_text(&text).map_err(|(line, message)| ReferenceError::Malformed {
        path: path.to_owned(),
        line,
        message,
    })
}

fn parse<'a, T: Deserialize<'a>>(line: &'a str) -> Result<T, String> {
    let mut de = serde_json::Deserializer::from_str(line);
    let value = serde_path_to_error::deserialize(&mut de).map_err(|err| {
        let field = err.path().to_string();
        if field.is_empty() || field == "." {
            format!("not a JSON record: {}", err.inner())
        } else {
            format!("field `{field}`: {}", err.inner())
        }
    })?;
    de.end()
        .map_err(|err| format!("trailing characters: {err}"))?;
    Ok(value)
}

/// Checks reference records given as text; errors carry the 1-based line number.
fn check_text(text: &str) -> Result<ParityReport, (usize, String)> {
    let mut report = ParityReport::default();
    let mut saw_meta = false;
    for (idx, line) in text.lines().enumerate() {
        let line_no = idx + 1;
        if line.trim().is_empty() {
            continue;
        }
        let kind: KindOnly = parse(line).map_err(|m| (line_no, m))?;
        match kind.kind.as_str() {
            "meta" => {
                let meta: MetaRecord = parse(line).map_err(|m| (line_no, m))?;
                if meta.env_id != "CartPole-v1" {
                    return Err((
                        line_no,
                        format!(
                            "field `env_id`: expected \"CartPole-v1\", found {:?}",
                            meta.env_id
                        ),
                    ));
                }
                if meta.max_episode_steps != MAX_EPISODE_STEPS {
                    return Err((
                        line_no,
                        format!(
                            "field `max_episode_steps`: expected {MAX_EPISODE_STEPS}, found {}",
                            meta.max_episode_steps
                        ),
                    ));
                }
                saw_meta = true;
            }
            "episode" => {
                if !saw_meta {
                    return Err((line_no, "episode before the meta line".to_owned()));
                }
                let episode: EpisodeRecord = parse(line).map_err(|m| (line_no, m))?;
                validate_episode(&episode).map_err(|m| (line_no, m))?;
                check_episode(&episode, &mut report);
            }
            other => {
                return Err((
                    line_no,
                    format!("field `kind`: expected \"meta\" or \"episode\", found {other:?}"),
                ));
            }
        }
    }
    if !saw_meta {
        return Err((1, "no meta line: not a CartPole reference file".to_owned()));
    }
    Ok(report)
}

/// Internal consistency of a record, so that a mismatch always means the dynamics differ.
fn validate_episode(episode: &EpisodeRecord) -> Result<(), String> {
    if episode.steps.is_empty() {
        return Err("field `steps`: an episode needs at least one step".to_owned());
    }
    if episode.length != episode.steps.len() {
        return Err(format!(
            "field `length`: {} but `steps` has {} entries",
            episode.length,
            episode.steps.len()
        ));
    }
    if episode.steps.len() > MAX_EPISODE_STEPS as usize {
        return Err(format!(
            "field `steps`: {} steps, more than the {MAX_EPISODE_STEPS}-step limit",
            episode.steps.len()
        ));
    }
    let mut previous = episode.reset_state64;
    for (t, step) in episode.steps.iter().enumerate() {
        if step.t != t {
            return Err(format!(
                "field `steps[{t}].t`: expected {t}, found {}",
                step.t
            ));
        }
        if step.a > 1 {
            return Err(format!(
                "field `steps[{t}].a`: expected 0 or 1, found {}",
                step.a
            ));
        }
        if step.s != previous {
            return Err(format!(
                "field `steps[{t}].s`: differs from the previous step's `s2` (or `reset_state64`)"
            ));
        }
        let finite = |v: &[f64; 4]| v.iter().all(|x| x.is_finite());
        if !(finite(&step.s2) && finite(&step.s32) && finite(&step.s2_32) && step.r.is_finite()) {
            return Err(format!("field `steps[{t}]`: non-finite number"));
        }
        previous = step.s2;
    }
    Ok(())
}

fn check_episode(episode: &EpisodeRecord, report: &mut ParityReport) {
    let id = episode.episode_id;
    report.episodes += 1;
    report.steps += episode.steps.len();

    // 1. Every step from the recorded float64 state.
    for step in &episode.steps {
        let next = step_state(&step.s, step.a);
        report.max_ulp = report
            .max_ulp
            .max(max_state_ulp(&next, &step.s2))
            .max(max_obs_ulp(&step.s, &step.s32))
            .max(max_obs_ulp(&next, &step.s2_32));
        let truncated = step.t + 1 >= MAX_EPISODE_STEPS as usize;
        if is_terminal(&next) != step.term || truncated != step.trunc || step.r != 1.0 {
            report.flag_mismatches += 1;
            report.note(|| format!("episode {id} step {}: flags differ from the record", step.t));
        }
    }

    // 2. Free-running from the seeded reset.
    let mut env = CartPole::new(episode.seed);
    if env.state() != &episode.reset_state64 || max_obs_ulp(env.state(), &episode.reset_obs32) > 0 {
        report.reset_mismatches += 1;
        report.note(|| format!("episode {id} (seed {}): reset state differs", episode.seed));
    }
    env.set_state(episode.reset_state64);
    let last = episode.steps.len() - 1;
    for (t, step) in episode.steps.iter().enumerate() {
        let ours = env.step(step.a);
        report.max_ulp = report
            .max_ulp
            .max(max_state_ulp(env.state(), &step.s2))
            .max(max_obs_ulp(env.state(), &step.s2_32));
        let ended_early = t < last && ours.done();
        let ended_late = t == last && !ours.done();
        if ours.terminated != step.term
            || ours.truncated != step.trunc
            || f64::from(ours.reward) != step.r
            || ended_early
            || ended_late
        {
            report.flag_mismatches += 1;
            report.note(|| {
                format!("episode {id} step {t}: free-running env differs from the record")
            });
            break;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const FILE: &str = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../tests/data/cartpole_v1_trajectories.jsonl"
    );

    #[test]
    fn gymnasium_reference_file_is_reproduced_bit_exactly() {
        let report = check_file(Path::new(FILE)).expect("the reference file parses");
        assert_eq!(report.episodes, 54);
        assert_eq!(report.steps, 2789);
        assert_eq!(report.reset_mismatches, 0, "{:?}", report.first_mismatch);
        assert_eq!(report.flag_mismatches, 0, "{:?}", report.first_mismatch);
        assert_eq!(
            report.max_ulp, 0,
            "glibc libm must reproduce Gymnasium exactly"
        );
        assert!(report.passed(0));
    }

    fn first_lines(n: usize) -> String {
        let text = fs::read_to_string(FILE).expect("reference file");
        text.lines().take(n).collect::<Vec<_>>().join("\n")
    }

    #[test]
    fn a_perturbed_state_is_measured_in_ulps() {
        let text = first_lines(2);
        let mut episode: serde_json::Value =
            serde_json::from_str(text.lines().nth(1).expect("episode line")).expect("json");
        // Nudge the recorded next state of step 3 by 2 ULPs; to keep the record consistent, the
        // next step's `s` moves too.
        let x = episode["steps"][3]["s2"][0].as_f64().expect("f64");
        let nudged = x.next_up().next_up();
        episode["steps"][3]["s2"][0] = nudged.into();
        episode["steps"][4]["s"][0] = nudged.into();
        let mutated = format!("{}\n{}", text.lines().next().expect("meta"), episode);
        let report = check_text(&mutated).expect("still well-formed");
        assert_eq!(report.max_ulp, 2);
        assert!(report.passed(2));
        assert!(!report.passed(1));
    }

    #[test]
    fn a_wrong_flag_and_a_wrong_reset_are_counted() {
        let text = first_lines(2);
        let mut episode: serde_json::Value =
            serde_json::from_str(text.lines().nth(1).expect("episode line")).expect("json");
        episode["steps"][0]["term"] = true.into();
        episode["seed"] = 12345.into();
        let mutated = format!("{}\n{}", text.lines().next().expect("meta"), episode);
        let report = check_text(&mutated).expect("still well-formed");
        assert_eq!(report.reset_mismatches, 1);
        assert!(report.flag_mismatches >= 1);
        assert!(!report.passed(u64::MAX));
    }

    #[test]
    fn malformed_lines_name_the_line_and_the_field() {
        let meta = first_lines(1);
        let cases = [
            (
                format!("{meta}\n{{\"kind\":\"episode\",\"episode_id\":0}}"),
                2,
                "seed",
            ),
            (
                meta.replace("\"max_episode_steps\":500", "\"max_episode_steps\":\"x\""),
                1,
                "max_episode_steps",
            ),
            ("{\"kind\":\"nonsense\"}".to_owned(), 1, "kind"),
            ("not json".to_owned(), 1, "expected"),
        ];
        for (text, line, needle) in cases {
            let (got_line, message) = check_text(&text).expect_err("must be rejected");
            assert_eq!(got_line, line, "{message}");
            assert!(
                message.contains(needle),
                "{message:?} should mention {needle}"
            );
        }
        let text = first_lines(2);
        let mut episode: serde_json::Value =
            serde_json::from_str(text.lines().nth(1).expect("episode line")).expect("json");
        episode["steps"][2]["s2"][1] = "fast".into();
        let (line, message) =
            check_text(&format!("{meta}\n{episode}")).expect_err("a string is not a float");
        assert_eq!(line, 2);
        assert!(message.contains("steps[2].s2[1]"), "{message}");
    }

    #[test]
    fn ulp_distance_crosses_zero() {
        assert_eq!(ulp_distance_f64(0.0, -0.0), 0);
        assert_eq!(ulp_distance_f64(1.0, 1.0f64.next_up()), 1);
        assert_eq!(ulp_distance_f64(f64::from_bits(1), -f64::from_bits(1)), 2);
        assert_eq!(ulp_distance_f32(1.0, 1.0f32.next_down()), 1);
    }
}
