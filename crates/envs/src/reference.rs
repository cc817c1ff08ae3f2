//! Parity with Gymnasium: replays recorded trajectories of any of this crate's envs (the one the
//! file's meta line names) and measures the deviation.
//!
//! A reference file is JSON Lines (format in `tests/data/cartpole_v1_trajectories.FORMAT.md` and
//! `tests/data/classic_control.FORMAT.md`): a meta line naming the env, then one line per episode
//! with its seed, its reset state and observation and every step's float64 state before and
//! after, float32 observations, action, reward and flags. Each episode is checked twice:
//!
//! 1. **from the recorded state**: every step is recomputed from the recorded float64 state `s`, so
//!    one deviation cannot hide or cause the next;
//! 2. **free-running**: the env reset with the episode's seed is stepped with the recorded
//!    actions; its reset state must equal the recorded one bit for bit, and its states, rewards,
//!    flags and episode end must follow the record.
//!
//! Deviations are measured in ULPs (float64 states, float32 observations). With glibc's `sin` and
//! `cos` (what `f64::sin`/`f64::cos` call on `x86_64-unknown-linux-gnu`) the expected deviation is 0;
//! another libm may differ by a few ULPs, which a caller can allow with a tolerance. A flag or reset
//! mismatch is never tolerated. The one exception by design: an env whose reset observation
//! numpy computes in float32 (Acrobot) may differ there by one float32 ULP (numpy's float32
//! `cos`/`sin` are not correctly rounded, this port's are); such components are counted apart
//! (`reset_obs_ulp1`), not as deviations, and anything more is a reset mismatch.

use std::fs;
use std::path::{Path, PathBuf};

use serde::Deserialize;

use crate::acrobot::AcrobotV1;
use crate::action::{EnvAction, Recorded};
use crate::cartpole::CartPoleV1;
use crate::mountain_car::MountainCarV0;
use crate::mountain_car_continuous::MountainCarContinuousV0;
use crate::pendulum::PendulumV1;
use crate::seeding::Pcg64;
use crate::{ActionSpace, Dynamics};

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
    /// Reset-observation components one float32 ULP from the record, where numpy computes that
    /// observation in float32 (Acrobot); not deviations (see the module's doc).
    pub reset_obs_ulp1: usize,
    /// The env the file records.
    pub env_id: String,
    /// A description of the first mismatch, for the user.
    pub first_mismatch: Option<String>,
}

impl ParityReport {
    /// No flag or reset mismatch, and no deviation above `ulp_tolerance`.
    pub fn passed(&self, ulp_tolerance: u64) -> bool {
        self.flag_mismatches == 0 && self.reset_mismatches == 0 && self.max_ulp <= ulp_tolerance
    }

    /// The one-line summary `parity: episodes=N steps=M max_ulp=K flag_mismatches=F
    /// reset_mismatches=R`, with `env=ID` first for an env other than CartPole-v1 and
    /// `reset_obs_ulp1=U` last where the env's reset observation is float32.
    pub fn summary_line(&self) -> String {
        let env = if self.env_id == CartPoleV1::ID {
            String::new()
        } else {
            format!("env={} ", self.env_id)
        };
        let ulp1 = if self.env_id == AcrobotV1::ID {
            format!(" reset_obs_ulp1={}", self.reset_obs_ulp1)
        } else {
            String::new()
        };
        format!(
            "parity: {env}episodes={} steps={} max_ulp={} flag_mismatches={} reset_mismatches={}{ulp1}",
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
    /// A `Box` action space's bounds (float32 written as float64).
    #[serde(default)]
    action_low: Option<Vec<f64>>,
    #[serde(default)]
    action_high: Option<Vec<f64>>,
}

/// A recorded action: a discrete one's integer, or a box one's float32 values.
#[derive(Debug, Deserialize)]
#[serde(untagged)]
enum RecordedAction {
    One(f64),
    Values(Vec<f64>),
}

impl RecordedAction {
    fn as_recorded(&self) -> Recorded<'_> {
        match self {
            RecordedAction::One(v) => Recorded::Number(*v),
            RecordedAction::Values(v) => Recorded::List(v),
        }
    }
}

#[derive(Debug, Deserialize)]
struct EpisodeRecord {
    /// CartPole's files number their episodes; the others are numbered by their order.
    #[serde(default)]
    episode_id: Option<u64>,
    seed: u64,
    reset_state64: Vec<f64>,
    reset_obs32: Vec<f64>,
    steps: Vec<StepRecord>,
    length: usize,
}

#[derive(Debug, Deserialize)]
struct StepRecord {
    t: usize,
    s: Vec<f64>,
    s32: Vec<f64>,
    a: RecordedAction,
    r: f64,
    s2: Vec<f64>,
    s2_32: Vec<f64>,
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

fn max_state_ulp(a: &[f64], b: &[f64]) -> u64 {
    a.iter()
        .zip(b)
        .map(|(&x, &y)| ulp_distance_f64(x, y))
        .max()
        .unwrap_or(0)
}

fn obs_ulps(obs: &[f32], recorded: &[f64]) -> impl Iterator<Item = u64> {
    obs.iter()
        .zip(recorded)
        .map(|(&x, &y)| ulp_distance_f32(x, y as f32))
}

fn max_obs_ulp(obs: &[f32], recorded: &[f64]) -> u64 {
    obs_ulps(obs, recorded).max().unwrap_or(0)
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

/// The envs a reference file may record.
const ENV_IDS: [&str; 5] = [
    CartPoleV1::ID,
    AcrobotV1::ID,
    MountainCarV0::ID,
    PendulumV1::ID,
    MountainCarContinuousV0::ID,
];

/// Checks reference records given as text; errors carry the 1-based line number.
fn check_text(text: &str) -> Result<ParityReport, (usize, String)> {
    let mut lines = text
        .lines()
        .enumerate()
        .filter(|(_, l)| !l.trim().is_empty());
    let Some((idx, first)) = lines.next() else {
        return Err((1, "no meta line: not a reference file".to_owned()));
    };
    let kind: KindOnly = parse(first).map_err(|m| (idx + 1, m))?;
    if kind.kind != "meta" {
        return Err((
            idx + 1,
            if kind.kind == "episode" {
                "episode before the meta line".to_owned()
            } else {
                format!(
                    "field `kind`: expected \"meta\" or \"episode\", found {:?}",
                    kind.kind
                )
            },
        ));
    }
    let meta: MetaRecord = parse(first).map_err(|m| (idx + 1, m))?;
    let rest: Vec<(usize, &str)> = lines.collect();
    match meta.env_id.as_str() {
        id if id == CartPoleV1::ID => check_episodes::<CartPoleV1>(&meta, idx + 1, &rest),
        id if id == AcrobotV1::ID => check_episodes::<AcrobotV1>(&meta, idx + 1, &rest),
        id if id == MountainCarV0::ID => check_episodes::<MountainCarV0>(&meta, idx + 1, &rest),
        id if id == PendulumV1::ID => check_episodes::<PendulumV1>(&meta, idx + 1, &rest),
        id if id == MountainCarContinuousV0::ID => {
            check_episodes::<MountainCarContinuousV0>(&meta, idx + 1, &rest)
        }
        other => Err((
            idx + 1,
            format!(
                "field `env_id`: {other:?} is not one of {}",
                ENV_IDS
                    .iter()
                    .map(|id| format!("{id:?}"))
                    .collect::<Vec<_>>()
                    .join(", ")
            ),
        )),
    }
}

fn check_episodes<D: Dynamics>(
    meta: &MetaRecord,
    meta_line: usize,
    lines: &[(usize, &str)],
) -> Result<ParityReport, (usize, String)> {
    if meta.max_episode_steps != D::MAX_EPISODE_STEPS {
        return Err((
            meta_line,
            format!(
                "field `max_episode_steps`: expected {} for {}, found {}",
                D::MAX_EPISODE_STEPS,
                D::ID,
                meta.max_episode_steps
            ),
        ));
    }
    let declared = match D::ACTIONS {
        ActionSpace::Discrete(_) => (None, None),
        ActionSpace::Box(space) => {
            let as_f64 = |v: &[f32]| v.iter().map(|&x| f64::from(x)).collect::<Vec<_>>();
            (Some(as_f64(space.low)), Some(as_f64(space.high)))
        }
    };
    if (&meta.action_low, &meta.action_high) != (&declared.0, &declared.1) {
        return Err((
            meta_line,
            format!(
                "fields `action_low`, `action_high`: expected {:?} and {:?} for {}, found {:?} and {:?}",
                declared.0,
                declared.1,
                D::ID,
                meta.action_low,
                meta.action_high
            ),
        ));
    }
    let mut report = ParityReport {
        env_id: D::ID.to_owned(),
        ..ParityReport::default()
    };
    if lines.is_empty() {
        return Err((meta_line, "the file holds no episode".to_owned()));
    }
    for (n, &(idx, line)) in lines.iter().enumerate() {
        let line_no = idx + 1;
        let kind: KindOnly = parse(line).map_err(|m| (line_no, m))?;
        match kind.kind.as_str() {
            "episode" => {
                let episode: EpisodeRecord = parse(line).map_err(|m| (line_no, m))?;
                let parsed = Parsed::<D>::of(&episode).map_err(|m| (line_no, m))?;
                let id = episode.episode_id.unwrap_or(n as u64);
                check_episode::<D>(id, &episode, &parsed, &mut report);
            }
            "meta" => return Err((line_no, "a second meta line".to_owned())),
            other => {
                return Err((
                    line_no,
                    format!("field `kind`: expected \"meta\" or \"episode\", found {other:?}"),
                ));
            }
        }
    }
    Ok(report)
}

/// An episode record's states, checked for internal consistency, so that a mismatch always
/// means the dynamics differ.
struct Parsed<D: Dynamics> {
    reset: D::State,
    /// Each step's `(s, s2)`.
    states: Vec<(D::State, D::State)>,
    /// Each step's action.
    actions: Vec<D::Action>,
}

impl<D: Dynamics> Parsed<D> {
    fn of(episode: &EpisodeRecord) -> Result<Self, String> {
        let state = |v: &[f64], field: &str| {
            D::state_from(v).ok_or_else(|| {
                format!("field `{field}`: {} values, not a {} state", v.len(), D::ID)
            })
        };
        let obs_len = |v: &[f64], field: &str| {
            if v.len() == D::OBS_DIM {
                Ok(())
            } else {
                Err(format!(
                    "field `{field}`: {} values, a {} observation has {}",
                    v.len(),
                    D::ID,
                    D::OBS_DIM
                ))
            }
        };
        let reset = state(&episode.reset_state64, "reset_state64")?;
        obs_len(&episode.reset_obs32, "reset_obs32")?;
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
        if episode.steps.len() > D::MAX_EPISODE_STEPS as usize {
            return Err(format!(
                "field `steps`: {} steps, more than the {}-step limit",
                episode.steps.len(),
                D::MAX_EPISODE_STEPS
            ));
        }
        let mut previous = reset;
        let mut states = Vec::with_capacity(episode.steps.len());
        let mut actions = Vec::with_capacity(episode.steps.len());
        for (t, step) in episode.steps.iter().enumerate() {
            if step.t != t {
                return Err(format!(
                    "field `steps[{t}].t`: expected {t}, found {}",
                    step.t
                ));
            }
            let action =
                D::Action::from_recorded(step.a.as_recorded(), &D::ACTIONS).ok_or_else(|| {
                    let expected = match D::ACTIONS {
                        ActionSpace::Discrete(n) => format!("an integer from 0 to {}", n - 1),
                        ActionSpace::Box(space) => {
                            format!("a list of {} float32 values", space.dim())
                        }
                    };
                    let found = match &step.a {
                        RecordedAction::One(v) => format!("{v}"),
                        RecordedAction::Values(v) => format!("{v:?}"),
                    };
                    format!("field `steps[{t}].a`: expected {expected}, found {found}")
                })?;
            let s = state(&step.s, &format!("steps[{t}].s"))?;
            let s2 = state(&step.s2, &format!("steps[{t}].s2"))?;
            obs_len(&step.s32, &format!("steps[{t}].s32"))?;
            obs_len(&step.s2_32, &format!("steps[{t}].s2_32"))?;
            if s != previous {
                return Err(format!(
                    "field `steps[{t}].s`: differs from the previous step's `s2` (or `reset_state64`)"
                ));
            }
            let finite = |v: &[f64]| v.iter().all(|x| x.is_finite());
            if !(finite(&step.s2) && finite(&step.s32) && finite(&step.s2_32) && step.r.is_finite())
            {
                return Err(format!("field `steps[{t}]`: non-finite number"));
            }
            states.push((s, s2));
            actions.push(action);
            previous = s2;
        }
        if episode.steps[0].s32 != episode.reset_obs32 {
            return Err("field `steps[0].s32`: differs from `reset_obs32`".to_owned());
        }
        Ok(Self {
            reset,
            states,
            actions,
        })
    }
}

fn check_episode<D: Dynamics>(
    id: u64,
    episode: &EpisodeRecord,
    parsed: &Parsed<D>,
    report: &mut ParityReport,
) {
    report.episodes += 1;
    report.steps += episode.steps.len();
    let max_steps = D::MAX_EPISODE_STEPS as usize;

    // The reset observation: bit-exact, or (float32-computed ones) one ULP counted apart.
    // This port's reset observation is its `observe` of the reset state (for Acrobot, whose
    // reset state holds float32 values, the float64 `cos`/`sin` rounded to float32).
    let reset_obs = D::observe(&parsed.reset);
    let mut reset_ok = true;
    for ulp in obs_ulps(reset_obs.as_ref(), &episode.reset_obs32) {
        match ulp {
            0 => {}
            1 if D::FLOAT32_RESET_OBSERVATION => report.reset_obs_ulp1 += 1,
            _ => reset_ok = false,
        }
    }

    // 1. Every step from the recorded float64 state.
    for ((step, (s, s2)), &action) in episode
        .steps
        .iter()
        .zip(&parsed.states)
        .zip(&parsed.actions)
    {
        let next = D::step(s, action);
        let before = if step.t == 0 {
            // The reset observation: checked above, with its float32 rule (the record's
            // first `s32` is `reset_obs32`, which its parsing checked).
            0
        } else {
            max_obs_ulp(D::observe(s).as_ref(), &step.s32)
        };
        report.max_ulp = report
            .max_ulp
            .max(max_state_ulp(next.as_ref(), s2.as_ref()))
            .max(before)
            .max(max_obs_ulp(D::observe(&next).as_ref(), &step.s2_32));
        let terminated = D::terminated(&next);
        let truncated = step.t + 1 >= max_steps;
        if terminated != step.term
            || truncated != step.trunc
            || D::reward(s, action, terminated).to_bits() != step.r.to_bits()
        {
            report.flag_mismatches += 1;
            report.note(|| {
                format!(
                    "episode {id} step {}: flags or reward differ from the record",
                    step.t
                )
            });
        }
    }

    // 2. Free-running from the seeded reset.
    let mut rng = Pcg64::from_seed(episode.seed);
    let mut state = D::reset_state(&mut rng);
    if state != parsed.reset || !reset_ok {
        report.reset_mismatches += 1;
        report.note(|| format!("episode {id} (seed {}): reset state differs", episode.seed));
    }
    state = parsed.reset;
    let last = episode.steps.len() - 1;
    for (t, (step, &action)) in episode.steps.iter().zip(&parsed.actions).enumerate() {
        let before = state;
        state = D::step(&before, action);
        report.max_ulp = report
            .max_ulp
            .max(max_state_ulp(state.as_ref(), &step.s2))
            .max(max_obs_ulp(D::observe(&state).as_ref(), &step.s2_32));
        let terminated = D::terminated(&state);
        // Gymnasium's TimeLimit: truncated at the limit whether or not the step also terminated.
        let truncated = t + 1 >= max_steps;
        let done = terminated || truncated;
        if terminated != step.term
            || truncated != step.trunc
            || D::reward(&before, action, terminated).to_bits() != step.r.to_bits()
            || (t < last && done)
            || (t == last && !done)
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

    fn classic(name: &str) -> PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("../../tests/data")
            .join(name)
    }

    #[test]
    fn the_other_classic_control_envs_are_reproduced_bit_exactly() {
        for (file, env, episodes, steps) in [
            ("acrobot_v1_trajectories.jsonl", "Acrobot-v1", 9, 3262),
            (
                "mountaincar_v0_trajectories.jsonl",
                "MountainCar-v0",
                9,
                1559,
            ),
            // The two Box-action envs: random actions beyond the bounds, controllers, edge
            // actions (tests/python/gen_box_reference.py).
            ("pendulum_v1_trajectories.jsonl", "Pendulum-v1", 10, 2000),
            (
                "mountaincarcontinuous_v0_trajectories.jsonl",
                "MountainCarContinuous-v0",
                7,
                4329,
            ),
        ] {
            let report = check_file(&classic(file)).expect("the reference file parses");
            assert_eq!(report.env_id, env);
            assert_eq!((report.episodes, report.steps), (episodes, steps), "{env}");
            assert_eq!(
                report.reset_mismatches, 0,
                "{env}: {:?}",
                report.first_mismatch
            );
            assert_eq!(
                report.flag_mismatches, 0,
                "{env}: {:?}",
                report.first_mismatch
            );
            assert_eq!(
                report.max_ulp, 0,
                "{env}: glibc libm reproduces Gymnasium exactly"
            );
            assert!(report.passed(0));
        }
    }

    #[test]
    fn a_one_ulp_float32_reset_observation_is_counted_apart_and_more_is_a_mismatch() {
        let text = fs::read_to_string(classic("acrobot_v1_trajectories.jsonl")).expect("file");
        let mut lines = text.lines();
        let meta = lines.next().expect("meta");
        let mut episode: serde_json::Value =
            serde_json::from_str(lines.next().expect("episode")).expect("json");
        let nudge = |episode: &mut serde_json::Value, ulps: u32| {
            let x = episode["reset_obs32"][0].as_f64().expect("f64") as f32;
            let mut y = x;
            for _ in 0..ulps {
                y = y.next_down();
            }
            episode["reset_obs32"][0] = f64::from(y).into();
            episode["steps"][0]["s32"][0] = f64::from(y).into();
        };
        nudge(&mut episode, 1);
        let report = check_text(&format!("{meta}\n{episode}")).expect("well-formed");
        assert_eq!((report.reset_obs_ulp1, report.reset_mismatches), (1, 0));
        assert!(report.passed(0), "numpy's float32 cos may differ there");
        assert!(
            report.summary_line().ends_with("reset_obs_ulp1=1"),
            "{}",
            report.summary_line()
        );
        nudge(&mut episode, 1);
        let report = check_text(&format!("{meta}\n{episode}")).expect("well-formed");
        assert_eq!(
            report.reset_mismatches, 1,
            "two ULPs is not numpy's rounding"
        );
        // CartPole's reset observation is the float64 state cast: no ULP is allowed there.
        let text = first_lines(2);
        let mut episode: serde_json::Value =
            serde_json::from_str(text.lines().nth(1).expect("episode line")).expect("json");
        nudge(&mut episode, 1);
        let report = check_text(&format!(
            "{}\n{episode}",
            text.lines().next().expect("meta")
        ))
        .expect("ok");
        assert_eq!((report.reset_obs_ulp1, report.reset_mismatches), (0, 1));
    }

    #[test]
    fn an_unknown_env_or_a_record_of_another_shape_is_named() {
        let meta = first_lines(1);
        let (line, message) =
            check_text(&meta.replace("CartPole-v1", "LunarLander-v3")).expect_err("unknown env");
        assert_eq!(line, 1);
        assert!(
            message.contains("LunarLander-v3") && message.contains("Pendulum-v1"),
            "{message}"
        );
        // A box env's meta line without its action bounds, or with others.
        let pendulum = fs::read_to_string(classic("pendulum_v1_trajectories.jsonl")).expect("file");
        let pendulum_meta = pendulum.lines().next().expect("meta");
        for (from, to) in [
            (r#","action_low":[-2.0]"#, ""),
            (r#""action_high":[2.0]"#, r#""action_high":[1.0]"#),
        ] {
            let (line, message) = check_text(&pendulum_meta.replace(from, to))
                .expect_err("bounds other than the env's");
            assert_eq!(line, 1);
            assert!(message.contains("action_low"), "{message}");
        }
        // A discrete action where a box action is recorded, and one that is not a float32.
        let episode = pendulum.lines().nth(1).expect("episode");
        let first_action = episode
            .split(r#""a":"#)
            .nth(1)
            .and_then(|rest| rest.split(']').next())
            .map(|a| format!(r#""a":{a}]"#))
            .expect("an action");
        for bad in [r#""a":1"#, r#""a":[0.1]"#] {
            let (line, message) = check_text(&format!(
                "{pendulum_meta}\n{}",
                episode.replacen(&first_action, bad, 1)
            ))
            .expect_err("not a box action");
            assert_eq!(line, 2);
            assert!(
                message.contains("steps[0].a") && message.contains("float32"),
                "{message}"
            );
        }
        // A CartPole episode under an Acrobot meta line: its states have 4 values, its
        // observations 4, not 6.
        let text = first_lines(2);
        let acrobot_meta = fs::read_to_string(classic("acrobot_v1_trajectories.jsonl"))
            .expect("file")
            .lines()
            .next()
            .expect("meta")
            .to_owned();
        let (line, message) = check_text(&format!(
            "{acrobot_meta}\n{}",
            text.lines().nth(1).expect("episode")
        ))
        .expect_err("another env's record");
        assert_eq!(line, 2);
        assert!(message.contains("reset_obs32"), "{message}");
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
