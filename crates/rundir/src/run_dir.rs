//! A run directory and the files in it.
//!
//! ```text
//! config.toml      the resolved configuration
//! episodes.jsonl   one line per finished episode
//! learner.jsonl    periodic learner metrics
//! summary.json     the run's outcome (solved, evaluation, totals)
//! snapshot.bin     final params (see `snapshot`)
//! checkpoint.bin   the learner's state, to resume (see `checkpoint`)
//! logs/            the roles' own logs (distributed backend)
//! ```
//!
//! A new run never overwrites an old one: creating a run in a directory that already holds a
//! `config.toml` or `episodes.jsonl` is an error. Whole-file writes are atomic (temp file, fsync,
//! rename), and JSON Lines are flushed line by line so a crash loses at most the line being written.

use std::fs::{self, File, OpenOptions};
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

use anyhow::{Context, bail};
use rl::{Config, ValidConfig};
use serde::Serialize;

use crate::config_file;

/// A run directory.
#[derive(Debug, Clone)]
pub struct RunDir {
    root: PathBuf,
}

impl RunDir {
    /// Creates `path` (and parents) for a new run; refuses a directory that already holds one.
    pub fn create_new(path: &Path) -> anyhow::Result<Self> {
        for existing in ["config.toml", runfiles::EPISODES] {
            if path.join(existing).exists() {
                bail!(
                    "run directory {} already holds a run ({existing} exists); choose another --run-dir",
                    path.display()
                );
            }
        }
        fs::create_dir_all(path)
            .with_context(|| format!("cannot create run directory {}", path.display()))?;
        Ok(Self {
            root: path.to_owned(),
        })
    }

    /// Opens the run directory at `path`, which must hold a `config.toml`.
    pub fn open_existing(path: &Path) -> anyhow::Result<Self> {
        if !path.is_dir() {
            bail!(
                "{} is not a run directory (no such directory)",
                path.display()
            );
        }
        if !path.join("config.toml").is_file() {
            bail!("{} is not a run directory (no config.toml)", path.display());
        }
        Ok(Self {
            root: path.to_owned(),
        })
    }

    /// The directory.
    pub fn path(&self) -> &Path {
        &self.root
    }

    /// `config.toml`.
    pub fn config_path(&self) -> PathBuf {
        self.root.join("config.toml")
    }

    /// `episodes.jsonl`.
    pub fn episodes_path(&self) -> PathBuf {
        self.root.join(runfiles::EPISODES)
    }

    /// `learner.jsonl`.
    pub fn learner_path(&self) -> PathBuf {
        self.root.join(runfiles::LEARNER)
    }

    /// `summary.json`.
    pub fn summary_path(&self) -> PathBuf {
        self.root.join(runfiles::SUMMARY)
    }

    /// `snapshot.bin`.
    pub fn snapshot_path(&self) -> PathBuf {
        self.root.join("snapshot.bin")
    }

    /// `snapshot_best.bin`: the params of the best evaluation during training.
    pub fn best_snapshot_path(&self) -> PathBuf {
        self.root.join("snapshot_best.bin")
    }

    /// `tb/`: the run's TensorBoard event files.
    pub fn tensorboard_dir(&self) -> PathBuf {
        self.root.join("tb")
    }

    /// `eval.jsonl`.
    pub fn eval_path(&self) -> PathBuf {
        self.root.join(runfiles::EVAL)
    }

    /// `checkpoint.bin`.
    pub fn checkpoint_path(&self) -> PathBuf {
        self.root.join("checkpoint.bin")
    }

    /// Writes the resolved configuration.
    pub fn write_config(&self, config: &Config) -> anyhow::Result<()> {
        write_atomic(
            &self.config_path(),
            config_file::to_toml(config)?.as_bytes(),
        )
    }

    /// Reads and validates the configuration.
    pub fn read_config(&self) -> anyhow::Result<ValidConfig> {
        let path = self.config_path();
        let text =
            fs::read_to_string(&path).with_context(|| format!("cannot read {}", path.display()))?;
        config_file::parse_complete(&text).with_context(|| format!("in {}", path.display()))
    }

    /// Reads `summary.json`.
    pub fn read_summary(&self) -> anyhow::Result<runfiles::Summary> {
        let path = self.summary_path();
        let text =
            fs::read_to_string(&path).with_context(|| format!("cannot read {}", path.display()))?;
        serde_json::from_str(&text)
            .with_context(|| format!("{} is not a run summary", path.display()))
    }

    /// Reads `learner.jsonl`, every line.
    pub fn read_learner_lines(&self) -> anyhow::Result<Vec<runfiles::LearnerLine>> {
        let path = self.learner_path();
        let text =
            fs::read_to_string(&path).with_context(|| format!("cannot read {}", path.display()))?;
        text.lines()
            .enumerate()
            .map(|(i, line)| {
                serde_json::from_str(line).with_context(|| {
                    format!(
                        "line {} of {} is not a learner record",
                        i + 1,
                        path.display()
                    )
                })
            })
            .collect()
    }

    /// The counters of the run's bridge to other hosts (`bridge.json`, the learner host's
    /// bridge writes it): none for a run on one host, or a file that does not parse (it is
    /// replaced atomically, so that is one of another program).
    pub fn read_host_links(&self) -> Option<runfiles::HostLinks> {
        let text = fs::read_to_string(self.root.join(runfiles::BRIDGE)).ok()?;
        serde_json::from_str(&text).ok()
    }

    /// `logs/`: the roles' own logs (distributed backend).
    pub fn logs_dir(&self) -> PathBuf {
        self.root.join("logs")
    }

    /// Writes `value` as pretty JSON to `summary.json`.
    pub fn write_summary(&self, value: &impl Serialize) -> anyhow::Result<()> {
        let mut text = serde_json::to_string_pretty(value).context("serialising the summary")?;
        text.push('\n');
        write_atomic(&self.summary_path(), text.as_bytes())
    }
}

/// Writes `bytes` to `path` atomically: a temp file beside it, fsync, rename.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> anyhow::Result<()> {
    let file_name = path
        .file_name()
        .with_context(|| format!("{} has no file name", path.display()))?;
    let tmp = path.with_file_name(format!(".{}.tmp", file_name.to_string_lossy()));
    let mut file =
        File::create(&tmp).with_context(|| format!("cannot create {}", tmp.display()))?;
    file.write_all(bytes)
        .and_then(|()| file.sync_all())
        .with_context(|| format!("cannot write {}", tmp.display()))?;
    fs::rename(&tmp, path)
        .with_context(|| format!("cannot rename {} to {}", tmp.display(), path.display()))?;
    // The rename is durable once the directory is synced too.
    let dir = match path.parent() {
        Some(p) if !p.as_os_str().is_empty() => p,
        _ => Path::new("."),
    };
    File::open(dir)
        .and_then(|d| d.sync_all())
        .with_context(|| format!("cannot sync directory {}", dir.display()))?;
    Ok(())
}

/// Appends JSON lines to a file, one flushed line per record.
#[derive(Debug)]
pub struct JsonlWriter {
    path: PathBuf,
    out: BufWriter<File>,
}

impl JsonlWriter {
    /// Opens `path` for appending (creating it).
    pub fn append(path: &Path) -> anyhow::Result<Self> {
        let file = OpenOptions::new()
            .create(true)
            .append(true)
            .open(path)
            .with_context(|| format!("cannot open {}", path.display()))?;
        Ok(Self {
            path: path.to_owned(),
            out: BufWriter::new(file),
        })
    }

    /// Writes one record as a line.
    pub fn write(&mut self, record: &impl Serialize) -> anyhow::Result<()> {
        serde_json::to_writer(&mut self.out, record)
            .map_err(anyhow::Error::from)
            .and_then(|()| self.out.write_all(b"\n").map_err(anyhow::Error::from))
            .and_then(|()| self.out.flush().map_err(anyhow::Error::from))
            .with_context(|| format!("cannot write {}", self.path.display()))
    }
}

/// Removes a last line without its newline from the JSON Lines file at `path` (what a process
/// killed while writing leaves); returns the bytes removed. A missing file is empty.
pub fn repair_jsonl_tail(path: &Path) -> anyhow::Result<u64> {
    let bytes = match fs::read(path) {
        Ok(b) => b,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(0),
        Err(e) => return Err(e).with_context(|| format!("cannot read {}", path.display())),
    };
    let keep = bytes.iter().rposition(|&b| b == b'\n').map_or(0, |i| i + 1);
    let cut = (bytes.len() - keep) as u64;
    if cut > 0 {
        let file = OpenOptions::new()
            .write(true)
            .open(path)
            .with_context(|| format!("cannot open {}", path.display()))?;
        file.set_len(keep as u64)
            .and_then(|()| file.sync_all())
            .with_context(|| format!("cannot truncate {}", path.display()))?;
        tracing::warn!(
            file = %path.display(),
            bytes = cut,
            "removed a line cut short when its writer died"
        );
    }
    Ok(cut)
}
