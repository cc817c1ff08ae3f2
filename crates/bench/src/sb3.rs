//! The anchor of `bench solve --against sb3`: Stable-Baselines3 at RL Zoo's tuned settings (PPO
//! on CartPole-v1, SAC and TD3 on Pendulum-v1), run by `python/sb3_solve.py` in a venv built from
//! `python/requirements-sb3.txt` (both compiled into this binary, so the bench works from any
//! directory), one seed per Python process, beside fulcrum's runs of the same seed.
//!
//! The venv ([`crate::venv`]) is built once, in `~/.cache/fulcrum/` (or `$XDG_CACHE_HOME/fulcrum/`,
//! or the directory the user names).

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::Instant;

use anyhow::{Context, bail};

use crate::measure::Outcome;

const SCRIPT: &str = include_str!("../python/sb3_solve.py");
const REQUIREMENTS: &str = include_str!("../python/requirements-sb3.txt");

/// One SB3 run's outcome, as `sb3_solve.py` prints it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sb3Outcome {
    /// What every run of `bench solve` has (`command_s`: the whole Python process).
    pub run: Outcome,
    /// The threads torch used.
    pub torch_threads: u64,
}

/// A ready venv and the script in it.
#[derive(Debug)]
pub struct Sb3 {
    python: PathBuf,
    script: PathBuf,
}

/// The default home of the venv: `$XDG_CACHE_HOME/fulcrum` or `~/.cache/fulcrum`.
fn default_parent() -> anyhow::Result<PathBuf> {
    if let Some(dir) = std::env::var_os("XDG_CACHE_HOME").filter(|d| !d.is_empty()) {
        return Ok(PathBuf::from(dir).join("fulcrum"));
    }
    match std::env::var_os("HOME").filter(|d| !d.is_empty()) {
        Some(home) => Ok(PathBuf::from(home).join(".cache/fulcrum")),
        None => bail!(
            "neither XDG_CACHE_HOME nor HOME is set: name the venv's directory with --sb3-venv"
        ),
    }
}

impl Sb3 {
    /// Finds or builds the venv in `parent` (default: the cache directory) and writes the script
    /// beside its interpreter.
    pub fn prepare(parent: Option<&Path>) -> anyhow::Result<Self> {
        let parent = match parent {
            Some(p) => p.to_path_buf(),
            None => default_parent()?,
        };
        let python = crate::venv::ready(&parent.join("sb3-venv"), REQUIREMENTS, |dir| {
            roles::say!(
                "solve sb3: building a venv in {} with python3 from PyPI (Stable-Baselines3 2.9.2, torch 2.16.0 with the CUDA libraries PyPI's wheel needs: about 3.5 GB to download, 5.7 GB on disk; once)",
                dir.display()
            )
        })?;
        let script = python.with_file_name("sb3_solve.py");
        std::fs::write(&script, SCRIPT)
            .with_context(|| format!("cannot write {}", script.display()))?;
        Ok(Self { python, script })
    }

    /// The venv's interpreter (it has torch: `bench nn --against torch` runs PyTorch in it).
    pub fn python(&self) -> &Path {
        &self.python
    }

    /// Runs one seed of SB3's `algo` (`ppo`: CartPole-v1; `sac`, `td3`: Pendulum-v1) and
    /// returns its outcome.
    pub fn run_seed(&self, algo: &str, seed: u64) -> anyhow::Result<Sb3Outcome> {
        let start = Instant::now();
        let output = Command::new(&self.python)
            .arg(&self.script)
            .args([
                "--algo",
                algo,
                "--seeds",
                "1",
                "--seed-base",
                &seed.to_string(),
            ])
            .stdin(Stdio::null())
            .stderr(Stdio::inherit())
            .output()
            .with_context(|| format!("running {}", self.script.display()))?;
        let command_s = start.elapsed().as_secs_f64();
        if !output.status.success() {
            bail!(
                "sb3_solve.py --algo {algo} --seed-base {seed} failed ({})",
                output.status
            );
        }
        let stdout = String::from_utf8_lossy(&output.stdout);
        let line = stdout
            .lines()
            .find(|l| l.starts_with("sb3 "))
            .with_context(|| format!("sb3_solve.py printed no result line: {stdout:?}"))?;
        let mut outcome = parse_line(line)?;
        outcome.run.command_s = command_s;
        Ok(outcome)
    }
}

/// Parses `sb3 algo=A seed=S solved=... solve_s=... env_steps=... episodes=...
/// torch_threads=T total_s=F [final_mean=F|none]` (`command_s` is left 0: the caller times the
/// process).
pub fn parse_line(line: &str) -> anyhow::Result<Sb3Outcome> {
    let field = |key: &str| -> anyhow::Result<&str> {
        line.split_whitespace()
            .find_map(|kv| kv.strip_prefix(key)?.strip_prefix('='))
            .with_context(|| format!("SB3 result line has no {key}=: {line:?}"))
    };
    fn optional<T: std::str::FromStr>(key: &str, text: &str) -> anyhow::Result<Option<T>> {
        if text == "none" {
            return Ok(None);
        }
        text.parse()
            .map(Some)
            .map_err(|_| anyhow::anyhow!("SB3 result line: {key}={text:?} is not a number"))
    }
    let solved = match field("solved")? {
        "true" => true,
        "false" => false,
        other => bail!("SB3 result line: solved={other:?} is neither true nor false"),
    };
    let run = Outcome {
        solve_s: optional("solve_s", field("solve_s")?)?,
        env_steps: optional("env_steps", field("env_steps")?)?,
        episodes: optional("episodes", field("episodes")?)?,
        command_s: 0.0,
        // Pendulum's lines only.
        final_mean: match field("final_mean") {
            Ok(text) => optional("final_mean", text)?,
            Err(_) => None,
        },
    };
    let outcome = Sb3Outcome {
        run,
        torch_threads: optional("torch_threads", field("torch_threads")?)?
            .context("SB3 result line: torch_threads=none")?,
    };
    let complete = [
        run.solve_s.is_some(),
        run.env_steps.is_some(),
        run.episodes.is_some(),
    ];
    if complete.iter().any(|&c| c != solved) {
        bail!(
            "SB3 result line: solved={solved} but solve_s, env_steps and episodes disagree: {line:?}"
        );
    }
    Ok(outcome)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_result_line_is_read_and_a_bad_one_is_refused_naming_the_field() {
        let o = parse_line("sb3 algo=ppo seed=3 solved=true solve_s=7.250 env_steps=26624 episodes=181 torch_threads=2 total_s=7.25").expect("valid");
        assert_eq!(
            (
                o.run.solve_s,
                o.run.env_steps,
                o.run.episodes,
                o.torch_threads
            ),
            (Some(7.25), Some(26624), Some(181), 2)
        );
        assert_eq!(o.run.final_mean, None);
        let o = parse_line("sb3 algo=sac seed=4 solved=true solve_s=61.500 env_steps=6000 episodes=30 torch_threads=2 total_s=63.1 final_mean=-151.2").expect("valid");
        assert_eq!(
            (o.run.env_steps, o.run.final_mean),
            (Some(6000), Some(-151.2))
        );
        let o = parse_line("sb3 algo=ppo seed=3 solved=false solve_s=none env_steps=none episodes=none torch_threads=1 total_s=30.1").expect("valid");
        assert_eq!(
            (o.run.solve_s, o.run.env_steps, o.run.episodes),
            (None, None, None)
        );
        for (line, names) in [
            (
                "sb3 algo=ppo seed=3 solved=true solve_s=7.2 episodes=181 torch_threads=2",
                "env_steps",
            ),
            (
                "sb3 solved=maybe solve_s=1 env_steps=1 episodes=1 torch_threads=1",
                "solved",
            ),
            (
                "sb3 solved=true solve_s=fast env_steps=1 episodes=1 torch_threads=1",
                "solve_s",
            ),
            (
                "sb3 solved=true solve_s=none env_steps=1 episodes=1 torch_threads=1",
                "disagree",
            ),
            (
                "sb3 solved=false solve_s=none env_steps=none episodes=none torch_threads=none",
                "torch_threads",
            ),
        ] {
            let err = parse_line(line).expect_err(line).to_string();
            assert!(err.contains(names), "{line}: {err}");
        }
    }

    #[test]
    fn every_requirement_is_pinned_and_the_script_prints_what_is_parsed() {
        for line in REQUIREMENTS
            .lines()
            .filter(|l| !l.trim().is_empty() && !l.starts_with('#'))
        {
            let (name, version) = line
                .split_once("==")
                .unwrap_or_else(|| panic!("{line}: not pinned"));
            assert!(
                !name.is_empty() && !version.is_empty() && !version.contains(' '),
                "{line}"
            );
        }
        for name in ["stable_baselines3==", "torch==", "gymnasium=="] {
            assert!(REQUIREMENTS.contains(name), "{name} missing");
        }
        // The script's format string names every field parse_line reads.
        for key in [
            "solved=",
            "solve_s=",
            "env_steps=",
            "episodes=",
            "torch_threads=",
        ] {
            assert!(SCRIPT.contains(key), "{key} missing from sb3_solve.py");
        }
    }
}
