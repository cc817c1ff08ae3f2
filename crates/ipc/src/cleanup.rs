//! A run's nodes, dead-node cleanup, and the files a run leaves behind.
//!
//! iceoryx2 notices a killed process by its released file lock and reports its node as dead; any
//! role (or `fulcrum clean`) can then remove that node's stale resources. Even a clean exit leaves
//! one 16-byte `/dev/shm/<prefix>…global_mgmt` file per run prefix; [`remove_run_files`] removes it
//! and anything else with the run's prefix once no process of the run is alive.

use std::path::{Path, PathBuf};

use iceoryx2::node::NodeView;
use iceoryx2::prelude::*;

use crate::error::PortError;
use crate::names::{self, Role, RunId};

/// A node of a run as iceoryx2 sees it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct NodeInfo {
    /// Its name (e.g. `actor-1`), if its details were readable.
    pub name: Option<String>,
    /// Its process id, if known.
    pub pid: Option<i32>,
    /// The process still holds the node's lock.
    pub alive: bool,
}

/// Every node of `run`.
pub fn nodes(run: &RunId) -> Result<Vec<NodeInfo>, PortError> {
    let config = names::config(run)?;
    let mut out = Vec::new();
    Node::<ipc::Service>::list(&config, |state| {
        let (details, alive) = match &state {
            NodeState::Alive(v) => (v.details().clone(), true),
            NodeState::Dead(v) => (v.details().clone(), false),
            NodeState::Inaccessible(_) | NodeState::Undefined(_) => (None, false),
        };
        out.push(NodeInfo {
            name: details.as_ref().map(|d| d.name().to_string()),
            pid: details.as_ref().map(|d| d.process_id().value()),
            alive,
        });
        CallbackProgression::Continue
    })
    .map_err(|e| PortError::new("listing the run's nodes", e))?;
    Ok(out)
}

impl NodeInfo {
    /// The role whose node this is, if its name is a role's.
    pub fn role(&self) -> Option<Role> {
        self.name.as_deref().and_then(Role::from_name)
    }
}

/// True when the node of `role` in `run` is alive.
pub fn is_alive(run: &RunId, role: Role) -> Result<bool, PortError> {
    Ok(nodes(run)?
        .iter()
        .any(|n| n.alive && n.role() == Some(role)))
}

/// The process id of the live node of `role` in `run` (`Some(0)` if alive with no pid known),
/// `None` if there is none.
pub fn live_pid(run: &RunId, role: Role) -> Result<Option<i32>, PortError> {
    Ok(nodes(run)?
        .iter()
        .find(|n| n.alive && n.role() == Some(role))
        .map(|n| n.pid.unwrap_or(0)))
}

/// Removes the stale resources of every dead node of `run`; returns how many were removed.
pub fn cleanup_dead_nodes(run: &RunId) -> Result<usize, PortError> {
    let config = names::config(run)?;
    let mut removed = 0;
    Node::<ipc::Service>::list(&config, |state| {
        // A dead node whose details cannot be read (torn down half-way) would be cleaned with
        // iceoryx2's global config, which looks up config files and names another prefix (so it
        // cannot find this run's services, and warns). It is skipped: the prefix sweep of
        // `remove_run_files` removes its files.
        if let NodeState::Dead(view) = state
            && view.details().is_some()
            && view.try_remove_stale_resources().is_ok()
        {
            removed += 1;
        }
        CallbackProgression::Continue
    })
    .map_err(|e| PortError::new("listing the run's nodes", e))?;
    Ok(removed)
}

/// The directories iceoryx2 keeps a run's files in: shared memory and its root directory.
fn file_dirs(run: &RunId) -> Result<Vec<PathBuf>, PortError> {
    let config = names::config(run)?;
    let root = PathBuf::from(config.global.root_path().as_str());
    Ok(vec![
        PathBuf::from("/dev/shm"),
        root.clone(),
        root.join(config.global.service_dir().as_str()),
        root.join(config.global.node_dir().as_str()),
    ])
}

/// Paths of every file (or node directory) whose name starts with the run's prefix.
pub fn run_files(run: &RunId) -> Result<Vec<PathBuf>, PortError> {
    let prefix = names::prefix(run);
    let mut out = Vec::new();
    for dir in file_dirs(run)? {
        let Ok(entries) = std::fs::read_dir(&dir) else {
            continue;
        };
        for entry in entries.flatten() {
            if entry.file_name().to_string_lossy().starts_with(&prefix) {
                out.push(entry.path());
            }
        }
    }
    out.sort();
    out.dedup();
    Ok(out)
}

/// How many files `run` has: every file with its prefix, and each file inside a directory with its
/// prefix (a node directory holds several), counted on disk.
pub fn run_file_count(run: &RunId) -> Result<usize, PortError> {
    fn count(path: &Path) -> usize {
        match std::fs::read_dir(path) {
            Ok(entries) => entries.flatten().map(|e| count(&e.path())).sum(),
            Err(_) => usize::from(path.exists()),
        }
    }
    Ok(run_files(run)?.iter().map(|p| count(p)).sum())
}

/// Takes group and other permissions off every file of `run` and off the node directories that
/// hold its node files, so that only the owning user can open them. iceoryx2 creates them
/// owner-only already, except its 16-byte `…global_mgmt` file (`rw-rw-rw-`) and the node
/// directories (`rwxr-x---`). Each role calls this once its ports are open (the files it
/// created are then there). Files of another user are left alone. Returns how many changed.
pub fn restrict_run_files(run: &RunId) -> Result<usize, PortError> {
    use std::os::unix::fs::{MetadataExt as _, PermissionsExt as _};
    let prefix = names::prefix(run);
    let uid = std::fs::metadata("/proc/self").map(|m| m.uid()).ok();
    let mut paths = run_files(run)?;
    let config = names::config(run)?;
    let node_root =
        PathBuf::from(config.global.root_path().as_str()).join(config.global.node_dir().as_str());
    for node_dir in std::fs::read_dir(&node_root)
        .into_iter()
        .flatten()
        .flatten()
    {
        let Ok(files) = std::fs::read_dir(node_dir.path()) else {
            continue;
        };
        let mine: Vec<PathBuf> = files
            .flatten()
            .filter(|f| f.file_name().to_string_lossy().starts_with(&prefix))
            .map(|f| f.path())
            .collect();
        if !mine.is_empty() {
            paths.push(node_dir.path());
            paths.extend(mine);
        }
    }
    let mut changed = 0;
    for path in paths {
        let Ok(meta) = std::fs::symlink_metadata(&path) else {
            continue;
        };
        let mode = meta.permissions().mode();
        if mode & 0o077 == 0 || uid.is_some_and(|u| u != meta.uid()) || meta.is_symlink() {
            continue;
        }
        if std::fs::set_permissions(&path, std::fs::Permissions::from_mode(mode & 0o700)).is_ok() {
            changed += 1;
        }
    }
    Ok(changed)
}

/// Why a run's files were not removed.
#[derive(Debug, thiserror::Error)]
pub enum CleanError {
    /// A process of the run is still alive.
    #[error("run {run} still has live processes: {names}")]
    Alive {
        /// The run.
        run: String,
        /// Their node names.
        names: String,
    },
    /// iceoryx2 failed.
    #[error(transparent)]
    Port(#[from] PortError),
    /// A file could not be removed.
    #[error("cannot remove {path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// Why.
        source: std::io::Error,
    },
}

/// Cleans dead nodes, then removes every file with the run's prefix; refuses while a node of the
/// run is alive. Returns the number of files removed (by either way, those inside removed
/// directories included).
pub fn remove_run_files(run: &RunId) -> Result<usize, CleanError> {
    let before = run_file_count(run)?;
    cleanup_dead_nodes(run)?;
    let alive: Vec<String> = nodes(run)?
        .into_iter()
        .filter(|n| n.alive)
        .map(|n| n.name.unwrap_or_else(|| "?".into()))
        .collect();
    if !alive.is_empty() {
        return Err(CleanError::Alive {
            run: run.as_str().to_owned(),
            names: alive.join(", "),
        });
    }
    for path in run_files(run)? {
        let result = if path.is_dir() {
            std::fs::remove_dir_all(&path)
        } else {
            std::fs::remove_file(&path)
        };
        match result {
            Ok(()) => {}
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
            Err(source) => return Err(CleanError::Io { path, source }),
        }
    }
    // Counted as files on disk before and after, whichever way they went: iceoryx2's dead-node
    // cleanup removes most of them, and a node directory is one path but several files.
    Ok(before.saturating_sub(run_file_count(run)?))
}

/// Run ids that have files in shared memory (for `fulcrum clean` without `--run-id`).
pub fn runs_with_files() -> Vec<String> {
    let mut ids: Vec<String> = std::fs::read_dir(Path::new("/dev/shm"))
        .into_iter()
        .flatten()
        .flatten()
        .filter_map(|e| {
            let name = e.file_name().to_string_lossy().into_owned();
            // The prefix is `fulcrum_<run-id>_` and run ids hold no '_'.
            let rest = name.strip_prefix("fulcrum_")?;
            let id = &rest[..rest.find('_')?];
            RunId::new(id).is_ok().then(|| id.to_owned())
        })
        .collect();
    ids.sort();
    ids.dedup();
    ids
}

/// Removes a test run's files when dropped (declare it before the run's nodes, so it drops
/// after them).
#[cfg(test)]
#[derive(Debug)]
pub(crate) struct CleanOnDrop(pub RunId);

#[cfg(test)]
impl Drop for CleanOnDrop {
    fn drop(&mut self) {
        let removed = remove_run_files(&self.0);
        if !std::thread::panicking() {
            removed.expect("the test run's files are removable");
            assert_eq!(run_files(&self.0).expect("listing"), Vec::<PathBuf>::new());
        }
    }
}
