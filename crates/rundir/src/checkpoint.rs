//! Checkpoints: everything the learner needs to go on with a run after it stopped or died.
//!
//! `checkpoint.bin` in the run directory, written atomically (temp file, fsync, rename, fsync of
//! the directory) when the learner starts, every `--checkpoint-every` learner steps (by a writer
//! thread, so the learner never waits on the disk), and when it stops. The file is framed by
//! [`crate::binfile`]; [`read_for`] also checks it against the run's config and network and
//! refuses a checkpoint of another run, a damaged one, or one with non-finite numbers.
//!
//! What is not in it, by design: the actors' envs and the replay table. A resumed run starts
//! fresh episodes (each actor's streams are derived anew, see `rl::seeds::actor_stream`) and
//! refills the table to its minimum size before learning goes on.

use std::path::Path;
use std::sync::mpsc::{self, SyncSender, TrySendError};
use std::thread::JoinHandle;

use anyhow::{Context, bail};
use rand_pcg::Pcg64Mcg;
use serde::{Deserialize, Serialize};

use crate::binfile;
use crate::run_dir::write_atomic;

/// The first bytes of every checkpoint file.
pub const MAGIC: &[u8; 8] = b"FULCRUMC";
/// Version of the checkpoint format written by this build.
/// (2: the run's early end, `--until-solved` and `--stop-on-eval`, which a resume keeps; 3: the
/// actors' messages lost on their way; 4: SAC's and TD3's critics, targets and temperature,
/// after the rest, and the config hash without the budget — a version 3 file is read too, as a
/// run without them, its hash the whole config's.)
pub const FORMAT_VERSION: u32 = 4;

/// The version before SAC's and TD3's state: the same body without it.
const FORMAT_VERSION_3: u32 = 3;

/// The learner's state at one learner step.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Checkpoint {
    /// The algorithm of the run.
    pub algo: rl::Algo,
    /// `Config::budget_free_hash` of the run (a version 3 file: `Config::config_hash`): a new
    /// budget keeps the checkpoint.
    pub config_hash: u64,
    /// `Network::layout_hash` of its network.
    pub layout_hash: u64,
    /// Learner steps taken (the params version).
    pub learner_steps: u64,
    /// Env steps of the run the learner had counted.
    pub env_steps: u64,
    /// Episodes logged.
    pub episodes: u64,
    /// Seconds of the run so far.
    pub wall_s: f64,
    /// Times the run has been resumed before (0 for its first learner).
    pub resumes: u64,
    /// Messages rejected so far.
    pub rejected_messages: u64,
    /// Actor processes that replaced a dead one so far.
    pub actor_restarts: u64,
    /// Replay servers that replaced a dead one so far.
    pub replay_server_restarts: u64,
    /// Actors' messages lost on their way so far (counted as consumed).
    pub messages_lost: u64,
    /// The policy lags of the learner steps so far (the summary's mean). Encoded as the pair
    /// (sum, count) it was before it had a name: the same bytes.
    pub policy_lag: crate::run_log::LagTotals,
    /// ε of the run's schedule at this point (DQN family; informative).
    pub epsilon: Option<f64>,
    /// Online params.
    pub params: Vec<f32>,
    /// Target params (DQN family).
    pub target: Option<Vec<f32>>,
    /// Adam's first moments.
    pub adam_first_moment: Vec<f32>,
    /// Adam's second moments.
    pub adam_second_moment: Vec<f32>,
    /// Adam's step count.
    pub adam_t: u64,
    /// The learner's own RNG (A2C and REINFORCE shuffle with it; SAC samples, TD3 draws its
    /// target noise).
    pub rng: Option<Pcg64Mcg>,
    /// When the run ends before its budget: a resume keeps it unless told otherwise.
    pub ends_early: crate::run_log::EndsEarly,
    /// SAC's and TD3's critics, targets and temperature (the actor is `params` and `adam_*`).
    /// Encoded after the other fields (version 4), so that a version 3 body is the rest.
    #[serde(skip)]
    pub off_policy: Option<rl::off_policy_state::OffPolicyState>,
}

/// Encodes a checkpoint (what [`write`] puts in the file).
pub fn encode(checkpoint: &Checkpoint) -> anyhow::Result<Vec<u8>> {
    binfile::encode(MAGIC, FORMAT_VERSION, &(checkpoint, &checkpoint.off_policy))
}

/// Decodes and checks a checkpoint's bytes for the run of `config` (used by [`read_for`], and by
/// the fuzz target).
pub fn decode_for(bytes: &[u8], config: &rl::ValidConfig) -> anyhow::Result<Checkpoint> {
    let version_3 = binfile::format_version(bytes, MAGIC) == Some(FORMAT_VERSION_3);
    let cp: Checkpoint = if version_3 {
        binfile::decode(bytes, MAGIC, FORMAT_VERSION_3, "checkpoint")?
    } else {
        let (mut cp, off_policy): (Checkpoint, _) =
            binfile::decode(bytes, MAGIC, FORMAT_VERSION, "checkpoint")?;
        cp.off_policy = off_policy;
        cp
    };
    let hash = if version_3 {
        config.config_hash()
    } else {
        config.budget_free_hash()
    };
    if cp.config_hash != hash {
        bail!(
            "the checkpoint belongs to another config (hash {:016x}; this run's config.toml has {hash:016x})",
            cp.config_hash
        );
    }
    if cp.algo != config.algo {
        bail!(
            "the checkpoint is of {}, the run trains {}",
            cp.algo.name(),
            config.algo.name()
        );
    }
    let net = config.network();
    if cp.layout_hash != net.layout_hash() {
        bail!("the checkpoint's network layout is not the run's");
    }
    let n = net.n_params();
    let arrays = [
        ("params", Some(&cp.params)),
        ("target params", cp.target.as_ref()),
        ("Adam first moments", Some(&cp.adam_first_moment)),
        ("Adam second moments", Some(&cp.adam_second_moment)),
    ];
    for (name, values) in arrays {
        let Some(values) = values else { continue };
        if values.len() != n {
            bail!(
                "the checkpoint has {} {name}, the network needs {n}",
                values.len()
            );
        }
        if let Some(i) = values.iter().position(|v| !v.is_finite()) {
            bail!("the checkpoint's {name} number {i} is not finite");
        }
    }
    if cp.adam_second_moment.iter().any(|&v| v < 0.0) {
        bail!("the checkpoint's Adam second moments are negative");
    }
    if config.algo.is_value_based() != cp.target.is_some() {
        bail!("the checkpoint's target params do not fit its algorithm");
    }
    let off_policy = rl::Algo::CONTINUOUS.contains(&config.algo);
    match &cp.off_policy {
        Some(_) if !off_policy => {
            bail!(
                "the checkpoint holds critics, which {} has not",
                config.algo.name()
            )
        }
        None if off_policy => bail!(
            "the checkpoint of this {} run has no critics (a version 3 file: start the run again)",
            config.algo.name()
        ),
        Some(state) => {
            state
                .check(config)
                .map_err(|e| anyhow::anyhow!("the checkpoint does not fit the run: {e}"))?;
            if cp.rng.is_none() {
                bail!(
                    "the checkpoint of this {} run has no learner random stream",
                    config.algo.name()
                );
            }
        }
        None => {}
    }
    if !(cp.wall_s.is_finite() && cp.wall_s >= 0.0 && cp.policy_lag.sum.is_finite()) {
        bail!("the checkpoint's clock or policy lag is not a finite number");
    }
    Ok(cp)
}

/// Reads `path` and checks it for the run of `config`.
pub fn read_for(path: &Path, config: &rl::ValidConfig) -> anyhow::Result<Checkpoint> {
    let bytes = std::fs::read(path).with_context(|| format!("cannot read {}", path.display()))?;
    decode_for(&bytes, config)
        .with_context(|| format!("checkpoint {} is not usable", path.display()))
}

/// Writes `checkpoint` to `path` atomically.
pub fn write(path: &Path, checkpoint: &Checkpoint) -> anyhow::Result<()> {
    write_atomic(path, &encode(checkpoint)?)
}

/// Writes checkpoints on a thread of its own. The learner hands one over and goes on; if the
/// previous one is still being written, the new one waits in a slot of one (a newer one replaces
/// nothing: the slot is full, it is dropped and the next period brings another).
#[derive(Debug)]
pub struct Writer {
    slot: Option<SyncSender<Checkpoint>>,
    thread: Option<JoinHandle<anyhow::Result<u64>>>,
}

impl Writer {
    /// A writer of `path`.
    pub fn new(path: &Path) -> anyhow::Result<Self> {
        let (tx, rx) = mpsc::sync_channel::<Checkpoint>(1);
        let path = path.to_owned();
        let thread = std::thread::Builder::new()
            .name("checkpoint".into())
            .spawn(move || -> anyhow::Result<u64> {
                let mut written = 0;
                for cp in rx {
                    write(&path, &cp)?;
                    written += 1;
                }
                Ok(written)
            })
            .context("starting the checkpoint writer")?;
        Ok(Self {
            slot: Some(tx),
            thread: Some(thread),
        })
    }

    /// Hands `checkpoint` to the writer; false if it was dropped (one is still queued).
    pub fn offer(&self, checkpoint: Checkpoint) -> anyhow::Result<bool> {
        let Some(slot) = &self.slot else {
            bail!("the checkpoint writer is closed");
        };
        match slot.try_send(checkpoint) {
            Ok(()) => Ok(true),
            Err(TrySendError::Full(_)) => Ok(false),
            // The thread ended: it failed; `finish` reports why.
            Err(TrySendError::Disconnected(_)) => Ok(false),
        }
    }

    /// Writes `last` after everything queued and waits until it is on disk; returns how many
    /// checkpoints were written, or the first write error.
    pub fn finish(mut self, last: Checkpoint) -> anyhow::Result<u64> {
        if let Some(slot) = self.slot.take() {
            // Blocks while the slot is full: the last checkpoint is never dropped.
            let _ = slot.send(last);
        }
        match self.thread.take() {
            Some(t) => t
                .join()
                .unwrap_or_else(|_| Err(anyhow::anyhow!("the checkpoint writer panicked"))),
            None => Ok(0),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rl::{Algo, Preset};

    fn sample(algo: Algo) -> (rl::ValidConfig, Checkpoint) {
        let continuous = Algo::CONTINUOUS.contains(&algo);
        let env = if continuous {
            envs::EnvKind::Pendulum
        } else {
            envs::EnvKind::CartPole
        };
        let config = rl::ValidConfig::new(rl::presets::preset_for(env, algo, Preset::Tuned, 24))
            .expect("a tuned preset is valid");
        let net = config.network();
        let params = rl::init::initial_params(&config);
        let n = params.len();
        let cp = Checkpoint {
            algo,
            config_hash: config.budget_free_hash(),
            layout_hash: net.layout_hash(),
            learner_steps: 1234,
            env_steps: 56_789,
            episodes: 321,
            wall_s: 4.5,
            resumes: 1,
            rejected_messages: 2,
            actor_restarts: 3,
            replay_server_restarts: 1,
            messages_lost: 5,
            policy_lag: crate::run_log::LagTotals {
                sum: 10.0,
                count: 4,
            },
            epsilon: algo.is_value_based().then_some(0.05),
            target: algo.is_value_based().then(|| params.clone()),
            params,
            adam_first_moment: vec![0.01; n],
            adam_second_moment: vec![0.001; n],
            adam_t: 1234,
            rng: (!algo.is_value_based()).then(|| rl::seeds::rng(0, rl::seeds::Stream::Learner, 0)),
            ends_early: crate::run_log::EndsEarly {
                when_solved: false,
                at_eval: Some(500.0),
            },
            off_policy: continuous.then(|| {
                rl::off_policy::OffPolicyLearner::new(&config, rl::init::initial_params(&config))
                    .state()
            }),
        };
        (config, cp)
    }

    fn refused(bytes: &[u8], config: &rl::ValidConfig) -> String {
        format!(
            "{:#}",
            decode_for(bytes, config).expect_err("must be refused")
        )
    }

    #[test]
    fn the_named_policy_lag_is_encoded_as_the_pair_it_was() {
        let config = bincode::config::standard();
        let named = crate::run_log::LagTotals {
            sum: 10.5,
            count: 4,
        };
        assert_eq!(
            bincode::serde::encode_to_vec(named, config).expect("named"),
            bincode::serde::encode_to_vec((10.5f64, 4u64), config).expect("pair")
        );
    }

    #[test]
    fn round_trip_for_every_family() {
        let dir = tempfile::tempdir().expect("tempdir");
        for algo in [Algo::Ddqn, Algo::A3c, Algo::Reinforce, Algo::Sac, Algo::Td3] {
            let (config, cp) = sample(algo);
            let path = dir.path().join("checkpoint.bin");
            write(&path, &cp).expect("write");
            assert_eq!(read_for(&path, &config).expect("read"), cp);
        }
    }

    /// A checkpoint an older build wrote (version 3: no critics) resumes a run of an algorithm
    /// that has none; SAC's is refused naming why.
    #[test]
    fn a_version_3_checkpoint_is_read_as_one_without_critics() {
        // Version 3 checkpoints belong to the whole config's hash.
        let (config, mut cp) = sample(Algo::Ddqn);
        cp.config_hash = config.config_hash();
        let v3 = binfile::encode(MAGIC, 3, &cp).expect("encode");
        assert_eq!(decode_for(&v3, &config).expect("read"), cp);
        let (config, mut cp) = sample(Algo::Sac);
        cp.config_hash = config.config_hash();
        let v3 = binfile::encode(MAGIC, 3, &cp).expect("encode");
        assert!(refused(&v3, &config).contains("has no critics"));
    }

    /// A run given a new episode budget (`train --resume --episodes N`) keeps its checkpoint;
    /// any other change of the config does not.
    #[test]
    fn a_checkpoint_belongs_to_its_config_whatever_the_budget() {
        let (config, cp) = sample(Algo::Ddqn);
        let bytes = encode(&cp).expect("encode");
        let mut longer = config.config().clone();
        longer.episodes *= 3;
        let longer = rl::ValidConfig::new(longer).expect("valid");
        assert_eq!(decode_for(&bytes, &longer).expect("read"), cp);
        let mut other = config.config().clone();
        other.gamma *= 0.5;
        let other = rl::ValidConfig::new(other).expect("valid");
        assert!(refused(&bytes, &other).contains("another config"));
    }

    #[test]
    fn a_sac_or_td3_checkpoint_whose_critics_do_not_fit_is_refused_by_name() {
        type Damage = Box<dyn Fn(&mut Checkpoint)>;
        let cases: Vec<(Algo, Damage, &str)> = vec![
            (
                Algo::Sac,
                Box::new(|c| {
                    c.off_policy.as_mut().map(|s| s.critics.pop());
                }),
                "critics, the network needs",
            ),
            (
                Algo::Td3,
                Box::new(|c| {
                    if let Some(s) = &mut c.off_policy {
                        s.critics_adam.second_moment[0] = -1.0;
                    }
                }),
                "second moments are negative",
            ),
            (
                Algo::Td3,
                Box::new(|c| {
                    if let Some(s) = &mut c.off_policy {
                        s.actor_target = None;
                    }
                }),
                "not those of td3",
            ),
            (Algo::Sac, Box::new(|c| c.rng = None), "random stream"),
            (
                Algo::Sac,
                Box::new(|c| c.off_policy = None),
                "has no critics",
            ),
        ];
        for (algo, damage, needle) in cases {
            let (config, mut bad) = sample(algo);
            damage(&mut bad);
            let message = refused(&encode(&bad).expect("encode"), &config);
            assert!(message.contains(needle), "{needle}: {message}");
        }
        // Critics in a run that has none.
        let (config, mut cp) = sample(Algo::A3c);
        cp.off_policy = sample(Algo::Sac).1.off_policy;
        assert!(refused(&encode(&cp).expect("encode"), &config).contains("holds critics"));
    }

    #[test]
    fn a_checkpoint_of_another_run_or_a_damaged_one_is_refused_by_name() {
        let (config, cp) = sample(Algo::Ddqn);
        let good = encode(&cp).expect("encode");
        let mut other = config.config().clone();
        other.seed += 1;
        let other = rl::ValidConfig::new(other).expect("valid");
        assert!(refused(&good, &other).contains("another config"));
        assert!(refused(&good[..good.len() - 3], &config).contains("truncated"));
        let mut flipped = good.clone();
        flipped[40] ^= 1;
        assert!(refused(&flipped, &config).contains("checksum"));
        type Damage = Box<dyn Fn(&mut Checkpoint)>;
        let cases: Vec<(Damage, &str)> = vec![
            (Box::new(|c| c.params[3] = f32::NAN), "params number 3"),
            (
                Box::new(|c| {
                    c.adam_second_moment.pop();
                }),
                "Adam second moments",
            ),
            (Box::new(|c| c.target = None), "target params"),
            (Box::new(|c| c.layout_hash ^= 1), "layout"),
            (Box::new(|c| c.wall_s = f64::INFINITY), "clock"),
        ];
        for (damage, needle) in cases {
            let mut bad = cp.clone();
            damage(&mut bad);
            let message = refused(&encode(&bad).expect("encode"), &config);
            assert!(message.contains(needle), "{needle}: {message}");
        }
    }

    #[test]
    fn the_writer_writes_the_last_checkpoint_whatever_is_queued() {
        let dir = tempfile::tempdir().expect("tempdir");
        let path = dir.path().join("checkpoint.bin");
        let (config, cp) = sample(Algo::A3c);
        let writer = Writer::new(&path).expect("writer");
        for steps in 0..20 {
            let mut c = cp.clone();
            c.learner_steps = steps;
            writer.offer(c).expect("offer");
        }
        let mut last = cp;
        last.learner_steps = 99;
        let written = writer.finish(last).expect("finish");
        assert!(written >= 2, "{written}");
        assert_eq!(read_for(&path, &config).expect("read").learner_steps, 99);
    }
}
