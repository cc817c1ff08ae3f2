//! The Python that the cross-checks run (TensorBoard's event reader, onnxruntime): a venv under
//! `target/` built once with the machine's `python3` from `tests/python/requirements.txt`
//! (pinned), so `cargo test` sets it up itself. `FULCRUM_TEST_PYTHON` names an interpreter that
//! has the packages instead. A machine without python3 or PyPI fails the cross-checks saying so;
//! they never pass without having run.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::OnceLock;

use crate::{repo_root, text};

/// The interpreter of the test venv, built on first use.
pub fn python() -> &'static Path {
    static PYTHON: OnceLock<Result<PathBuf, String>> = OnceLock::new();
    match PYTHON.get_or_init(build) {
        Ok(p) => p,
        Err(e) => panic!("the Python cross-checks cannot run: {e}"),
    }
}

fn build() -> Result<PathBuf, String> {
    if let Some(p) = std::env::var_os("FULCRUM_TEST_PYTHON") {
        return Ok(PathBuf::from(p));
    }
    let requirements = repo_root().join("tests/python/requirements.txt");
    let wanted = std::fs::read(&requirements).map_err(|e| format!("{e}"))?;
    let hash = {
        use std::hash::Hasher as _;
        let mut h = fnv::FnvHasher::default();
        h.write(&wanted);
        h.finish()
    };
    let dir = repo_root().join(format!("target/pyenv-{hash:016x}"));
    let python = dir.join("bin/python");
    let done = dir.join(".complete");
    if done.is_file() && python.is_file() {
        return Ok(python);
    }
    let _ = std::fs::remove_dir_all(&dir);
    run(Command::new("python3").args(["-m", "venv"]).arg(&dir))?;
    run(Command::new(&python)
        .args([
            "-m",
            "pip",
            "install",
            "--quiet",
            "--disable-pip-version-check",
            "-r",
        ])
        .arg(&requirements))?;
    std::fs::write(&done, b"").map_err(|e| format!("{e}"))?;
    Ok(python)
}

fn run(cmd: &mut Command) -> Result<(), String> {
    let out = cmd
        .output()
        .map_err(|e| format!("cannot run {cmd:?}: {e} (is python3 installed?)"))?;
    if out.status.success() {
        Ok(())
    } else {
        Err(format!(
            "{cmd:?} failed ({}): {}",
            out.status,
            text(&out.stderr)
        ))
    }
}

/// Runs the script `tests/python/<script>` with `args`; its standard output.
pub fn run_script(script: &str, args: &[&str]) -> String {
    let out = Command::new(python())
        .arg(repo_root().join("tests/python").join(script))
        .args(args)
        .output()
        .expect("python runs");
    assert!(
        out.status.success(),
        "{script} failed: {}",
        text(&out.stderr)
    );
    text(&out.stdout)
}
