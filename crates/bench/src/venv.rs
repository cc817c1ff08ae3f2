//! A Python venv built once from pinned requirements with the machine's `python3` and PyPI: the
//! SB3 anchor's (`bench solve --against sb3`) and the tests' cross-checks (TensorBoard's reader,
//! onnxruntime). The venv's directory is named after a hash of the requirements, so changed
//! pins build a new one; a marker file written last tells a finished venv from one whose build
//! was interrupted, which is built again rather than used.

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};

use anyhow::{Context, bail};

/// Written into the venv once its packages are installed.
const MARKER: &str = ".complete";

/// The directory of the venv of `requirements` under `prefix`: `<prefix>-<hash>` (FNV-1a).
pub fn dir_of(prefix: &Path, requirements: &str) -> PathBuf {
    let mut name = prefix.as_os_str().to_owned();
    name.push(format!(
        "-{:016x}",
        rundir::binfile::fnv1a(requirements.as_bytes())
    ));
    PathBuf::from(name)
}

fn run(what: &str, command: &mut Command) -> anyhow::Result<()> {
    let out = command
        .stdin(Stdio::null())
        .output()
        .with_context(|| format!("{what}: cannot start it (is python3 installed?)"))?;
    if !out.status.success() {
        let stderr = String::from_utf8_lossy(&out.stderr);
        let lines: Vec<&str> = stderr.lines().collect();
        let tail = &lines[lines.len().saturating_sub(12)..];
        bail!("{what} failed ({}):\n{}", out.status, tail.join("\n"));
    }
    Ok(())
}

/// The interpreter of the venv of `requirements` under `prefix`, built first if it is not there
/// (`announce` is called with its directory before a build: it can take minutes).
pub fn ready(
    prefix: &Path,
    requirements: &str,
    announce: impl FnOnce(&Path),
) -> anyhow::Result<PathBuf> {
    let dir = dir_of(prefix, requirements);
    let python = dir.join("bin/python");
    if dir.join(MARKER).is_file() && python.is_file() {
        return Ok(python);
    }
    announce(&dir);
    if dir.exists() {
        std::fs::remove_dir_all(&dir)
            .with_context(|| format!("removing the unfinished venv {}", dir.display()))?;
    }
    if let Some(parent) = dir.parent() {
        std::fs::create_dir_all(parent)
            .with_context(|| format!("cannot create {}", parent.display()))?;
    }
    run(
        "python3 -m venv",
        Command::new("python3").arg("-m").arg("venv").arg(&dir),
    )?;
    let file = dir.join("requirements.txt");
    std::fs::write(&file, requirements)
        .with_context(|| format!("cannot write {}", file.display()))?;
    run(
        "pip install -r requirements.txt (PyPI must be reachable)",
        Command::new(&python)
            .args([
                "-m",
                "pip",
                "install",
                "--quiet",
                "--disable-pip-version-check",
                "-r",
            ])
            .arg(&file),
    )?;
    std::fs::write(dir.join(MARKER), b"")
        .with_context(|| format!("cannot write the marker in {}", dir.display()))?;
    Ok(python)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_directory_is_named_after_the_pins() {
        // The tests' venv kept its name when it moved here: FNV-1a of the requirements.
        assert_eq!(
            dir_of(Path::new("/t/pyenv"), "foobar"),
            PathBuf::from("/t/pyenv-85944171f73967e8")
        );
        let a = dir_of(Path::new("/cache/sb3-venv"), "torch==2.16.0\n");
        let b = dir_of(Path::new("/cache/sb3-venv"), "torch==2.17.0\n");
        assert!(a.to_string_lossy().starts_with("/cache/sb3-venv-"), "{a:?}");
        assert_ne!(a, b);
    }

    #[test]
    fn a_finished_venv_is_used_as_it_is() {
        let root = std::env::temp_dir().join(format!("fulcrum-venv-test-{}", std::process::id()));
        let prefix = root.join("venv");
        let dir = dir_of(&prefix, "x==1\n");
        std::fs::create_dir_all(dir.join("bin")).expect("mkdir");
        std::fs::write(dir.join("bin/python"), b"").expect("write");
        std::fs::write(dir.join(MARKER), b"").expect("write");
        let python = ready(&prefix, "x==1\n", |d| panic!("would build {d:?} again"));
        assert_eq!(python.expect("ready"), dir.join("bin/python"));
        let _ = std::fs::remove_dir_all(&root);
    }
}
