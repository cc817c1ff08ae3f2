//! Snapshots: the params of a network with what is needed to use them, for evaluation.
//!
//! The file is [`Snapshot`] framed by [`crate::binfile`] (magic, format version, length, checksum),
//! so a wrong, truncated, damaged or future file is refused with a clear error rather than misread.

use std::fs;
use std::path::Path;

use anyhow::{Context, bail};
use nn::{HeadSpec, Init, NetSpec, Network};
use serde::{Deserialize, Serialize};

use crate::binfile;
use crate::run_dir::write_atomic;

/// The first bytes of every snapshot file.
pub const MAGIC: &[u8; 8] = b"FULCRUMS";
/// Version of the snapshot format written by this build.
/// (2: framed with length and checksum; 3: the network's shape has its input map. Version 2 is
/// still read: its networks have none.)
pub const FORMAT_VERSION: u32 = 3;

/// Params of a network and its layout.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Snapshot {
    /// The algorithm that trained it.
    pub algo: rl::Algo,
    /// The network's shape.
    pub net_spec: NetSpec,
    /// `Network::layout_hash` of `net_spec`, checked on load.
    pub layout_hash: u64,
    /// `Config::config_hash` of the run.
    pub config_hash: u64,
    /// Params version (learner steps) of these params.
    pub params_version: u64,
    /// The params.
    pub params: Vec<f32>,
}

impl Snapshot {
    /// The snapshot of `params` at `params_version`, trained by `config`.
    pub fn of(config: &rl::ValidConfig, params_version: u64, params: Vec<f32>) -> Self {
        Self {
            algo: config.algo,
            net_spec: config.network().spec().clone(),
            layout_hash: config.network().layout_hash(),
            config_hash: config.config_hash(),
            params_version,
            params,
        }
    }
}

/// A trained policy as a command finds it: a snapshot and the config of its run.
#[derive(Debug, Clone)]
pub struct Policy {
    /// The run's config.
    pub config: rl::ValidConfig,
    /// The snapshot.
    pub snapshot: Snapshot,
    /// Where the snapshot was read from.
    pub path: std::path::PathBuf,
}

impl Policy {
    /// The policy at `target`: a run directory (its best params, `snapshot_best.bin`, unless
    /// `final_params` or the run has none; else `snapshot.bin`) or a snapshot file in a run
    /// directory. Refused: a target that is neither, a damaged snapshot, or one made by another
    /// config or network than the run's.
    pub fn load(target: &Path, final_params: bool) -> anyhow::Result<Self> {
        use crate::run_dir::RunDir;
        if !target.exists() {
            bail!(
                "{} does not exist (give a run directory or a snapshot file in one)",
                target.display()
            );
        }
        let (run_dir, path) = if target.is_dir() {
            let run_dir = RunDir::open_existing(target)?;
            let best = run_dir.best_snapshot_path();
            let path = if final_params || !best.exists() {
                run_dir.snapshot_path()
            } else {
                best
            };
            (run_dir, path)
        } else {
            let parent = target
                .parent()
                .filter(|p| !p.as_os_str().is_empty())
                .unwrap_or_else(|| Path::new("."));
            (
                RunDir::open_existing(parent)
                    .context("a snapshot is read with its run's config.toml beside it")?,
                target.to_owned(),
            )
        };
        let config = run_dir.read_config()?;
        let snapshot = read(&path)?;
        let (inputs, env) = (snapshot.net_spec.n_inputs, config.env);
        if inputs != env.obs_dim() {
            bail!(
                "snapshot {} holds a network of {inputs} inputs, and {} is a run of {}, whose observations have {} values: the snapshot is of another env's run",
                path.display(),
                run_dir.config_path().display(),
                env.gym_id(),
                env.obs_dim()
            );
        }
        if snapshot.config_hash != config.config_hash() {
            bail!(
                "snapshot {} was made by another config than {}",
                path.display(),
                run_dir.config_path().display()
            );
        }
        if snapshot.net_spec != *config.network().spec() {
            bail!(
                "snapshot {} holds another network than {} describes",
                path.display(),
                run_dir.config_path().display()
            );
        }
        Ok(Self {
            config,
            snapshot,
            path,
        })
    }

    /// The snapshot's file name (`snapshot_best.bin`, `snapshot.bin`, ...).
    pub fn file_name(&self) -> String {
        self.path
            .file_name()
            .map_or_else(String::new, |n| n.to_string_lossy().into_owned())
    }
}

/// Writes `snapshot` to `path` atomically.
pub fn write(path: &Path, snapshot: &Snapshot) -> anyhow::Result<()> {
    write_atomic(path, &binfile::encode(MAGIC, FORMAT_VERSION, snapshot)?)
}

/// Reads and checks the snapshot at `path`.
pub fn read(path: &Path) -> anyhow::Result<Snapshot> {
    let bytes =
        fs::read(path).with_context(|| format!("cannot read snapshot {}", path.display()))?;
    decode(&bytes).with_context(|| format!("snapshot {} is not usable", path.display()))
}

/// A version-2 snapshot's body: its network's shape had no input map.
#[derive(Debug, Serialize, Deserialize)]
struct SnapshotV2 {
    algo: rl::Algo,
    net_spec: NetSpecV2,
    layout_hash: u64,
    config_hash: u64,
    params_version: u64,
    params: Vec<f32>,
}

#[derive(Debug, Serialize, Deserialize)]
struct NetSpecV2 {
    n_inputs: usize,
    trunk: Vec<usize>,
    trunk_init: Init,
    heads: Vec<HeadSpec>,
}

impl From<SnapshotV2> for Snapshot {
    fn from(v2: SnapshotV2) -> Self {
        let s = v2.net_spec;
        Self {
            algo: v2.algo,
            net_spec: NetSpec {
                n_inputs: s.n_inputs,
                trunk: s.trunk,
                trunk_init: s.trunk_init,
                heads: s.heads,
                input_norm: None,
            },
            layout_hash: v2.layout_hash,
            config_hash: v2.config_hash,
            params_version: v2.params_version,
            params: v2.params,
        }
    }
}

/// Decodes and checks a snapshot's bytes (this build's format, or version 2).
pub fn decode(bytes: &[u8]) -> anyhow::Result<Snapshot> {
    let snapshot: Snapshot = if binfile::format_version(bytes, MAGIC) == Some(2) {
        binfile::decode::<SnapshotV2>(bytes, MAGIC, 2, "snapshot")?.into()
    } else {
        binfile::decode(bytes, MAGIC, FORMAT_VERSION, "snapshot")?
    };
    let net =
        Network::new(snapshot.net_spec.clone()).context("snapshot holds an invalid network")?;
    if net.layout_hash() != snapshot.layout_hash {
        bail!("snapshot layout hash does not match its network");
    }
    if net.n_params() != snapshot.params.len() {
        bail!(
            "snapshot has {} params, its network needs {}",
            snapshot.params.len(),
            net.n_params()
        );
    }
    if let Some(i) = snapshot.params.iter().position(|p| !p.is_finite()) {
        bail!("snapshot param {i} is not finite");
    }
    Ok(snapshot)
}

#[cfg(test)]
mod tests {
    use super::*;
    use rl::{Algo, Preset};

    fn sample() -> Snapshot {
        let config = rl::ValidConfig::new(rl::presets::preset(Algo::Ddqn, Preset::Tuned, 24))
            .expect("a tuned preset is valid");
        Snapshot::of(&config, 3, rl::init::initial_params(&config))
    }

    #[test]
    fn round_trip_and_every_kind_of_damage_is_refused() {
        let dir = tempfile::tempdir().expect("tempdir");
        let path = dir.path().join("snapshot.bin");
        let snap = sample();
        write(&path, &snap).expect("write");
        assert_eq!(read(&path).expect("read"), snap);

        let good = fs::read(&path).expect("bytes");
        let mut cases: Vec<(Vec<u8>, &str)> = vec![
            (good[..good.len() / 2].to_vec(), "truncated"),
            (b"not a snapshot at all".to_vec(), "magic"),
            (
                [&good[..8], &7u32.to_le_bytes()[..], &good[12..]].concat(),
                "version 7",
            ),
            ([&good[..], b"xx"].concat(), "announces"),
        ];
        let mut nan = snap.clone();
        nan.params[5] = f32::NAN;
        write(&path, &nan).expect("write");
        cases.push((fs::read(&path).expect("bytes"), "not finite"));
        // Found by the fuzz target: a layout too large to compute was a panic.
        let mut huge = snap.clone();
        huge.net_spec.n_inputs = usize::MAX / 3;
        write(&path, &huge).expect("write");
        cases.push((fs::read(&path).expect("bytes"), "more than"));
        let mut short = snap;
        short.params.pop();
        write(&path, &short).expect("write");
        cases.push((fs::read(&path).expect("bytes"), "params"));
        for (bytes, needle) in cases {
            fs::write(&path, &bytes).expect("write");
            let message = format!("{:#}", read(&path).expect_err(needle));
            assert!(message.contains(needle), "{needle}: {message}");
        }
    }

    #[test]
    fn a_snapshot_written_by_a_format_2_build_still_reads() {
        // Written by d5ad0dc (format 2): `fulcrum train --algo a2c --episodes 3 --backend local`.
        let bytes = include_bytes!("../testdata/snapshot_format2_a2c.bin");
        assert_eq!(
            binfile::format_version(bytes, MAGIC),
            Some(2),
            "a format-2 file"
        );
        let snap = decode(bytes).expect("format 2 is read");
        assert_eq!(snap.algo, Algo::A2c);
        let config = rl::presets::preset(Algo::A2c, Preset::Fast, 32);
        assert_eq!(snap.net_spec, config.net_spec());
        let net = Network::new(config.net_spec()).expect("net");
        assert_eq!(
            snap.layout_hash,
            net.layout_hash(),
            "a map-less layout hashes as before"
        );
        assert_eq!(snap.params.len(), net.n_params());
    }

    #[test]
    fn a_version_2_snapshot_reads_as_a_network_without_an_input_map() {
        let snap = sample();
        let s = snap.net_spec.clone();
        let v2 = SnapshotV2 {
            algo: snap.algo,
            net_spec: NetSpecV2 {
                n_inputs: s.n_inputs,
                trunk: s.trunk,
                trunk_init: s.trunk_init,
                heads: s.heads,
            },
            layout_hash: snap.layout_hash,
            config_hash: snap.config_hash,
            params_version: snap.params_version,
            params: snap.params.clone(),
        };
        let bytes = binfile::encode(MAGIC, 2, &v2).expect("encode");
        assert_eq!(decode(&bytes).expect("version 2 is read"), snap);
        // And a network with an input map round-trips in this build's format.
        let mut config =
            rl::presets::preset_for(envs::EnvKind::MountainCar, Algo::Ppo, Preset::Tuned, 16);
        config.network.obs_norm = rl::config::ObsNorm::Bounds;
        let config = rl::ValidConfig::new(config).expect("valid");
        let mapped = Snapshot::of(&config, 1, rl::init::initial_params(&config));
        assert!(mapped.net_spec.input_norm.is_some());
        let bytes = binfile::encode(MAGIC, FORMAT_VERSION, &mapped).expect("encode");
        assert_eq!(decode(&bytes).expect("decodes"), mapped);
    }

    #[test]
    fn a_snapshot_of_another_envs_run_is_refused_naming_both() {
        let dir = tempfile::tempdir().expect("tempdir");
        let run_dir = crate::run_dir::RunDir::create_new(&dir.path().join("run")).expect("run dir");
        let acrobot =
            rl::presets::preset_for(envs::EnvKind::Acrobot, Algo::Ddqn, Preset::Tuned, 24);
        run_dir.write_config(&acrobot).expect("config");
        let path = run_dir.path().join("snapshot.bin");
        write(&path, &sample()).expect("a CartPole snapshot");
        let message = format!("{:#}", Policy::load(&path, false).expect_err("another env"));
        assert!(
            message.contains("4 inputs")
                && message.contains("Acrobot-v1")
                && message.contains("6 values"),
            "{message}"
        );
    }
}
