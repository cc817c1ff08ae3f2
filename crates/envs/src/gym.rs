//! Any Gymnasium env, stepped by a Python worker: `--env gym:ID` (`gym:CartPole-v1`, or a user's
//! own through Gymnasium's `module:EnvId` form).
//!
//! A batch of M envs is one worker process (`python/gym_worker.py`, run as `python -c SOURCE ID
//! M`), started by the batch and ended with it; the actor and the worker exchange one frame per
//! batch step over the worker's stdin and stdout — the M actions, then the M observations,
//! rewards, flags and true final observations — so Python runs in every actor process at once,
//! with no GIL between them. The worker makes its envs with `gymnasium.make(ID)`, resets env `i`
//! with `seed + i` once and then lets each env's own stream go on, as fulcrum's own envs do: so
//! `gym:CartPole-v1` steps exactly as `cartpole`.
//!
//! The interpreter is `$FULCRUM_PYTHON`, or `python3`. Before a run, [`register`] probes it (the
//! import, `make`, the spaces) and registers the env in this process's registry; every role
//! process probes again when it reads the run's config. Building fulcrum never needs Python.

use std::io::{BufRead, BufReader, Read, Write};
use std::process::{Child, ChildStdin, ChildStdout, Command, Stdio};

use crate::batch::FinishedEpisode;
use crate::dynamic::{DynBatch, DynEnv};
use crate::env::Step;
use crate::observation::{MAX_OBS_DIM, Observation};
use crate::{Action, ActionSpace};

/// The worker's source, run with `python -c`.
const WORKER: &str = include_str!("../python/gym_worker.py");

/// A Gymnasium env failed in its Python worker mid-run (its step raised, the worker died): what
/// the batch unwinds with, for the role or the local trainer to end with as an error
/// (`roles::role::catching_env_failures`) — the env's interface has no error path, and the env is
/// the user's code.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct EnvFailure(pub String);

impl std::fmt::Display for EnvFailure {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.0)
    }
}

/// Ends the batch's caller with `message` (see [`EnvFailure`]).
fn fail(message: String) -> ! {
    std::panic::panic_any(EnvFailure(message))
}

/// The prefix of a Gymnasium env's name in config files and flags.
pub const PREFIX: &str = "gym:";

/// The interpreter that runs the workers: `$FULCRUM_PYTHON`, or `python3`.
pub fn python() -> std::ffi::OsString {
    std::env::var_os("FULCRUM_PYTHON")
        .filter(|p| !p.is_empty())
        .unwrap_or_else(|| "python3".into())
}

/// What the worker says of the env it made.
#[derive(Debug, Clone, PartialEq, serde::Deserialize)]
pub(crate) struct GymSpec {
    /// Gymnasium's id of the env made (its registration's).
    pub id: Option<String>,
    pub obs_dim: usize,
    /// Per component; `None`: unbounded (JSON has no infinity).
    pub obs_low: Vec<Option<f64>>,
    pub obs_high: Vec<Option<f64>>,
    /// A `Discrete(n)` space's n.
    #[serde(default)]
    pub n_actions: Option<usize>,
    /// A `Box` space's bounds per component (`None`: unbounded, which fulcrum refuses).
    #[serde(default)]
    pub action_low: Option<Vec<Option<f64>>>,
    #[serde(default)]
    pub action_high: Option<Vec<Option<f64>>>,
    pub max_episode_steps: Option<u32>,
    pub reward_threshold: Option<f64>,
}

/// The worker's first line: the env's spec, or what is missing.
#[derive(Debug, serde::Deserialize)]
#[serde(untagged)]
enum Hello {
    Failed { error: String },
    Made(GymSpec),
}

impl GymSpec {
    /// The env's action space, a box's bounds leaked (one per env a process names).
    pub(crate) fn action_space(&self) -> ActionSpace {
        match (&self.action_low, &self.action_high) {
            (Some(low), Some(high)) => {
                let leak = |v: &[Option<f64>], unbounded: f32| -> &'static [f32] {
                    let values: Vec<f32> = v
                        .iter()
                        .map(|x| x.map_or(unbounded, |x| x as f32))
                        .collect();
                    Box::leak(values.into_boxed_slice())
                };
                ActionSpace::Box(crate::BoxSpace {
                    low: leak(low, f32::NEG_INFINITY),
                    high: leak(high, f32::INFINITY),
                })
            }
            _ => ActionSpace::Discrete(self.n_actions.unwrap_or(0)),
        }
    }
}

/// A running worker of `n` envs.
#[derive(Debug)]
struct Worker {
    id: String,
    child: Child,
    stdin: ChildStdin,
    stdout: BufReader<ChildStdout>,
    n: usize,
    obs_dim: usize,
    /// The frame buffers.
    command: Vec<u8>,
    answer: Vec<u8>,
}

/// Starts the worker of `n` envs of `id` (`n = 0`: a probe, which exits once it has described
/// the env) and reads what it made.
fn start(id: &str, n: usize) -> Result<(Worker, GymSpec), String> {
    let python = python();
    let mut child = Command::new(&python)
        .arg("-c")
        .arg(WORKER)
        .arg(id)
        .arg(n.to_string())
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::inherit())
        .spawn()
        .map_err(|e| {
            format!(
                "cannot start the Python interpreter {} ({e}): name one with --python or FULCRUM_PYTHON",
                python.to_string_lossy()
            )
        })?;
    let (Some(stdin), Some(stdout)) = (child.stdin.take(), child.stdout.take()) else {
        return Err("the Python worker has no pipes".into());
    };
    let mut stdout = BufReader::new(stdout);
    let mut line = String::new();
    let read = stdout.read_line(&mut line);
    let hello = match read {
        Ok(0) | Err(_) => {
            let status = child.wait().map(|s| s.to_string()).unwrap_or_default();
            return Err(format!(
                "the Python worker for {id} ended before describing the env ({status}; its traceback is above)"
            ));
        }
        Ok(_) => serde_json::from_str::<Hello>(&line)
            .map_err(|e| format!("the Python worker for {id} said {line:?}: {e}"))?,
    };
    let spec = match hello {
        Hello::Failed { error } => {
            let _ = child.wait();
            return Err(format!(
                "{id}: {error} (in {}; --python or FULCRUM_PYTHON names another interpreter)",
                python.to_string_lossy()
            ));
        }
        Hello::Made(spec) => spec,
    };
    let worker = Worker {
        id: id.to_owned(),
        child,
        stdin,
        stdout,
        n,
        obs_dim: spec.obs_dim,
        command: Vec::with_capacity(1 + 8 * n),
        answer: Vec::new(),
    };
    Ok((worker, spec))
}

/// Probes `id` (the part after `gym:`): the interpreter, the import, `make`, the spaces.
pub(crate) fn probe(id: &str) -> Result<GymSpec, String> {
    let (mut worker, spec) = start(id, 0)?;
    let _ = worker.child.wait();
    if spec.obs_dim == 0 || spec.obs_dim > MAX_OBS_DIM {
        return Err(format!(
            "{id}: an observation of {} values (fulcrum takes 1 to {MAX_OBS_DIM} for now)",
            spec.obs_dim
        ));
    }
    if spec.obs_low.len() != spec.obs_dim || spec.obs_high.len() != spec.obs_dim {
        return Err(format!(
            "{id}: its observation bounds do not match its shape"
        ));
    }
    match spec.action_space() {
        ActionSpace::Discrete(n) if (2..=255).contains(&n) => {}
        ActionSpace::Discrete(n) => {
            return Err(format!(
                "{id}: Discrete({n}) (fulcrum takes 2 to 255 actions)"
            ));
        }
        ActionSpace::Box(b) => {
            b.check().map_err(|e| format!("{id}: {e}"))?;
        }
    }
    if spec.max_episode_steps.is_none_or(|m| m == 0) {
        return Err(format!(
            "{id}: no time limit (register it with max_episode_steps, or wrap it in TimeLimit)"
        ));
    }
    Ok(spec)
}

impl Worker {
    /// Sends command `code` with `values` (little-endian words) and reads `answer_len` bytes
    /// back.
    fn exchange<const W: usize>(
        &mut self,
        code: u8,
        values: impl Iterator<Item = [u8; W]>,
        answer_len: usize,
    ) {
        self.command.clear();
        self.command.push(code);
        for v in values {
            self.command.extend_from_slice(&v);
        }
        self.answer.resize(answer_len, 0);
        let sent = self
            .stdin
            .write_all(&self.command)
            .and_then(|()| self.stdin.flush());
        let received = sent.and_then(|()| self.stdout.read_exact(&mut self.answer));
        if let Err(e) = received {
            let status = self.child.wait().map(|s| s.to_string()).unwrap_or_default();
            // The env is the user's code: its failure ends the role, its traceback in the log.
            fail(format!(
                "the Gymnasium env {} failed in its Python worker ({e}; the worker {status}; its traceback is above)",
                self.id
            ));
        }
    }

    /// Resets env `i` with `seeds[i]` (`None`: its own stream goes on) into `obs`.
    fn reset(&mut self, seeds: &[Option<u64>], obs: &mut [f32]) {
        let len = 4 * self.n * self.obs_dim;
        self.exchange(
            b'R',
            seeds.iter().map(|s| {
                s.map_or(-1i64, |s| (s & i64::MAX as u64) as i64)
                    .to_le_bytes()
            }),
            len,
        );
        read_f32s(&self.answer, obs);
    }

    /// Steps env `i` with its action of `actions` (a discrete env's index, a box env's
    /// components): the observations after any reset into `obs`, and the rest into the step's
    /// buffers.
    fn step(&mut self, actions: crate::Actions<'_>, out: &mut StepBuffers<'_>) {
        let (n, d) = (self.n, self.obs_dim);
        let answer = 4 * n * d + 8 * n + 2 * n + 4 * n * d;
        match actions {
            crate::Actions::Discrete(a) => {
                self.exchange(b'S', a.iter().map(|&a| i64::from(a).to_le_bytes()), answer)
            }
            crate::Actions::Continuous(a) => {
                self.exchange(b'C', a.iter().map(|v| v.to_le_bytes()), answer)
            }
        }
        let (obs, rest) = self.answer.split_at(4 * n * d);
        let (rewards, rest) = rest.split_at(8 * n);
        let (terminated, rest) = rest.split_at(n);
        let (truncated, final_obs) = rest.split_at(n);
        read_f32s(obs, out.obs);
        read_f32s(final_obs, out.final_obs);
        for (r, bytes) in out.rewards.iter_mut().zip(rewards.chunks_exact(8)) {
            let mut b = [0u8; 8];
            b.copy_from_slice(bytes);
            *r = f64::from_le_bytes(b);
        }
        for (t, &b) in out.terminated.iter_mut().zip(terminated) {
            *t = b != 0;
        }
        for (t, &b) in out.truncated.iter_mut().zip(truncated) {
            *t = b != 0;
        }
    }
}

impl Drop for Worker {
    fn drop(&mut self) {
        // End of its input ends the worker.
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// Where a step's answer goes.
struct StepBuffers<'a> {
    obs: &'a mut [f32],
    final_obs: &'a mut [f32],
    rewards: &'a mut [f64],
    terminated: &'a mut [bool],
    truncated: &'a mut [bool],
}

fn read_f32s(bytes: &[u8], out: &mut [f32]) {
    for (v, b) in out.iter_mut().zip(bytes.chunks_exact(4)) {
        *v = f32::from_le_bytes([b[0], b[1], b[2], b[3]]);
    }
}

/// A batch of a Gymnasium env: [`crate::Batch`]'s contract over a worker.
#[derive(Debug)]
pub(crate) struct GymBatch {
    worker: Worker,
    obs: Vec<f32>,
    final_obs: Vec<f32>,
    rewards: Vec<f32>,
    rewards_f64: Vec<f64>,
    terminated: Vec<bool>,
    truncated: Vec<bool>,
    running_return: Vec<f32>,
    lengths: Vec<u32>,
    finished: Vec<FinishedEpisode>,
    seed: u64,
}

impl GymBatch {
    /// `n_envs` envs of `id`, env `i` reset with `seed + i`.
    pub(crate) fn new(id: &str, n_envs: usize, seed: u64) -> Self {
        let (worker, spec) = start(id, n_envs).unwrap_or_else(|e| {
            // The probe before the run made the same env: what changed is the user's.
            fail(format!("the Gymnasium env {id} cannot be made again: {e}"))
        });
        let d = spec.obs_dim;
        let mut batch = Self {
            worker,
            obs: vec![0.0; n_envs * d],
            final_obs: vec![0.0; n_envs * d],
            rewards: vec![0.0; n_envs],
            rewards_f64: vec![0.0; n_envs],
            terminated: vec![false; n_envs],
            truncated: vec![false; n_envs],
            running_return: vec![0.0; n_envs],
            lengths: vec![0; n_envs],
            finished: Vec::with_capacity(n_envs),
            seed,
        };
        let seeds: Vec<Option<u64>> = (0..n_envs)
            .map(|i| Some(seed.wrapping_add(i as u64)))
            .collect();
        batch.worker.reset(&seeds, &mut batch.obs);
        batch.final_obs.copy_from_slice(&batch.obs);
        batch
    }
}

impl DynBatch for GymBatch {
    fn len(&self) -> usize {
        self.worker.n
    }

    fn step(&mut self, actions: crate::Actions<'_>) {
        self.finished.clear();
        self.worker.step(
            actions,
            &mut StepBuffers {
                obs: &mut self.obs,
                final_obs: &mut self.final_obs,
                rewards: &mut self.rewards_f64,
                terminated: &mut self.terminated,
                truncated: &mut self.truncated,
            },
        );
        for env_idx in 0..self.worker.n {
            // As fulcrum's own envs: a float32 reward, summed in float32.
            let reward = self.rewards_f64[env_idx] as f32;
            self.rewards[env_idx] = reward;
            self.running_return[env_idx] += reward;
            self.lengths[env_idx] += 1;
            if self.terminated[env_idx] || self.truncated[env_idx] {
                self.finished.push(FinishedEpisode {
                    env_idx,
                    episode_return: self.running_return[env_idx],
                    length: self.lengths[env_idx],
                    terminated: self.terminated[env_idx],
                });
                self.running_return[env_idx] = 0.0;
                self.lengths[env_idx] = 0;
            }
        }
    }

    fn obs(&self) -> &[f32] {
        &self.obs
    }

    fn final_obs(&self) -> &[f32] {
        &self.final_obs
    }

    fn rewards(&self) -> &[f32] {
        &self.rewards
    }

    fn terminated(&self) -> &[bool] {
        &self.terminated
    }

    fn truncated(&self) -> &[bool] {
        &self.truncated
    }

    fn finished(&self) -> &[FinishedEpisode] {
        &self.finished
    }

    /// A new worker's batch from the same seeds: a Python env's state cannot be copied across
    /// processes, so the copy starts where the original started, not where it is.
    fn clone_box(&self) -> Box<dyn DynBatch> {
        Box::new(GymBatch::new(&self.worker.id, self.worker.n, self.seed))
    }
}

/// One Gymnasium env for evaluation and pictures: a worker of one env. The worker resets an env
/// as its episode ends; this env keeps that observation until its caller resets it, so one
/// reset is drawn per episode, as with fulcrum's own envs.
#[derive(Debug)]
pub(crate) struct GymEnv {
    worker: Worker,
    /// The observation after the last step (the final one where the episode ended).
    obs: Vec<f32>,
    /// The observation the worker's reset gave, once an episode ended.
    reset_obs: Vec<f32>,
    /// The episode ended: `reset_unseeded` takes `reset_obs`.
    ended: bool,
    rewards: [f64; 1],
    terminated: [bool; 1],
    truncated: [bool; 1],
    seed: u64,
    space: ActionSpace,
}

impl GymEnv {
    /// One env of `id`, reset with `seed`.
    pub(crate) fn new(id: &str, seed: u64) -> Self {
        let (worker, spec) = start(id, 1)
            .unwrap_or_else(|e| fail(format!("the Gymnasium env {id} cannot be made again: {e}")));
        let mut env = Self {
            worker,
            obs: vec![0.0; spec.obs_dim],
            reset_obs: vec![0.0; spec.obs_dim],
            ended: false,
            rewards: [0.0],
            terminated: [false],
            truncated: [false],
            seed,
            space: spec.action_space(),
        };
        env.worker.reset(&[Some(seed)], &mut env.obs);
        env
    }
}

impl DynEnv for GymEnv {
    fn reset(&mut self, seed: u64) -> Observation {
        self.ended = false;
        self.seed = seed;
        self.worker.reset(&[Some(seed)], &mut self.obs);
        Observation::new(&self.obs)
    }

    fn reset_unseeded(&mut self) -> Observation {
        if self.ended {
            self.ended = false;
            self.obs.copy_from_slice(&self.reset_obs);
        } else {
            self.worker.reset(&[None], &mut self.obs);
        }
        Observation::new(&self.obs)
    }

    fn step(&mut self, action: Action) -> Step<Observation> {
        let index;
        let actions = match (&action, self.space) {
            (Action::Discrete(a), ActionSpace::Discrete(n)) if usize::from(*a) < n => {
                index = [*a];
                crate::Actions::Discrete(&index)
            }
            (Action::Continuous(c), ActionSpace::Box(b)) if c.len() == b.dim() => {
                crate::Actions::Continuous(c)
            }
            (other, space) => panic!(
                "{} takes {} actions, not {other:?}",
                self.worker.id,
                space.describe()
            ),
        };
        self.worker.step(
            actions,
            &mut StepBuffers {
                obs: &mut self.reset_obs,
                final_obs: &mut self.obs,
                rewards: &mut self.rewards,
                terminated: &mut self.terminated,
                truncated: &mut self.truncated,
            },
        );
        self.ended = self.terminated[0] || self.truncated[0];
        Step {
            obs: Observation::new(&self.obs),
            reward: self.rewards[0] as f32,
            terminated: self.terminated[0],
            truncated: self.truncated[0],
        }
    }

    fn obs(&self) -> Observation {
        Observation::new(&self.obs)
    }

    /// A Python env's state is its own: none is shown.
    fn state(&self) -> &[f64] {
        &[]
    }

    /// A new worker's env from the same seed (a Python env's state cannot be copied across
    /// processes).
    fn clone_box(&self) -> Box<dyn DynEnv> {
        Box::new(GymEnv::new(&self.worker.id, self.seed))
    }
}
