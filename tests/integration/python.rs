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
    let wanted = std::fs::read_to_string(&requirements).map_err(|e| format!("{e}"))?;
    bench::venv::ready(&repo_root().join("target/pyenv"), &wanted, |_| {})
        .map_err(|e| format!("{e:#}"))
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
