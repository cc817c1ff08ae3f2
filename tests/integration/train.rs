//! `fulcrum train --backend local` and `fulcrum eval`, run as a user runs them.

use crate::{fulcrum, text};
use std::fs;
use std::path::Path;
use std::process::Command;

fn episodes(dir: &Path) -> Vec<serde_json::Value> {
    fs::read_to_string(dir.join("episodes.jsonl"))
        .expect("episodes.jsonl")
        .lines()
        .map(|l| serde_json::from_str(l).expect("a JSON line"))
        .collect()
}

#[test]
fn every_algorithm_runs_a_few_episodes_and_writes_its_run_directory() {
    let root = tempfile::tempdir().expect("tempdir");
    for algo in ["dqn", "per", "ddqn", "d3qn", "reinforce", "a2c", "a3c"] {
        for preset in ["paper", "tuned", "fast"] {
            let dir = root.path().join(format!("{algo}-{preset}"));
            let out = fulcrum(&[
                "train",
                "--backend",
                "local",
                "--algo",
                algo,
                "--preset",
                preset,
                "--episodes",
                "4",
                "--hidden",
                "24",
                "--run-dir",
                dir.to_str().expect("utf-8"),
            ]);
            assert!(
                out.status.success(),
                "{algo} {preset}: {}",
                text(&out.stderr)
            );
            assert!(
                text(&out.stdout).contains("run directory:"),
                "{}",
                text(&out.stdout)
            );
            let lines = episodes(&dir);
            assert_eq!(lines.len(), 4, "{algo} {preset}");
            for (i, line) in lines.iter().enumerate() {
                assert_eq!(line["episode"], i as u64);
                for field in [
                    "actor",
                    "return",
                    "length",
                    "env_steps",
                    "params_version",
                    "wall_s",
                ] {
                    assert!(!line[field].is_null(), "{algo}: no {field} in {line}");
                }
                assert_eq!(
                    line["return"].as_f64(),
                    line["length"].as_f64(),
                    "CartPole returns equal lengths"
                );
            }
            let summary: serde_json::Value = serde_json::from_str(
                &fs::read_to_string(dir.join("summary.json")).expect("summary"),
            )
            .expect("json");
            for field in [
                "algo",
                "preset",
                "hidden",
                "seed",
                "episodes",
                "env_steps",
                "wall_s",
                "eval_return_mean",
            ] {
                assert!(!summary[field].is_null(), "{algo}: no {field} in summary");
            }
            assert_eq!(summary["algo"], algo);
            for field in ["solved_episode", "solved_env_steps", "solved_wall_s"] {
                assert!(
                    summary.get(field).is_some(),
                    "{field} present (null when unsolved)"
                );
            }
            let config = fs::read_to_string(dir.join("config.toml")).expect("config.toml");
            assert!(config.contains(&format!("algo = \"{algo}\"")));
            let out = fulcrum(&["eval", dir.to_str().expect("utf-8"), "--episodes", "3"]);
            assert!(out.status.success(), "eval {algo}: {}", text(&out.stderr));
            // Too short a run for an evaluation during training: the final params.
            assert!(
                text(&out.stdout).starts_with("eval snapshot.bin: episodes=3 "),
                "{}",
                text(&out.stdout)
            );
        }
    }
}

#[test]
fn same_seed_same_episodes() {
    let root = tempfile::tempdir().expect("tempdir");
    let run = |name: &str, seed: &str| {
        let dir = root.path().join(name);
        let out = fulcrum(&[
            "train",
            "--backend",
            "local",
            "--algo",
            "a2c",
            "--episodes",
            "30",
            "--seed",
            seed,
            "--run-dir",
            dir.to_str().expect("utf-8"),
        ]);
        assert!(out.status.success(), "{}", text(&out.stderr));
        episodes(&dir)
            .iter()
            .map(|l| {
                (
                    l["actor"].as_u64(),
                    l["return"].as_f64(),
                    l["env_steps"].as_u64(),
                )
            })
            .collect::<Vec<_>>()
    };
    assert_eq!(run("a", "5"), run("b", "5"));
    assert_ne!(run("c", "5"), run("d", "6"));
}

/// A fixed-seed learning test with a generous margin: the chapter's A2C at hidden 24 goes from a
/// random policy's ~20 steps to well above 100 within 400 episodes.
#[test]
fn a2c_paper_preset_learns_with_a_fixed_seed() {
    let root = tempfile::tempdir().expect("tempdir");
    let dir = root.path().join("a2c");
    let out = fulcrum(&[
        "train",
        "--backend",
        "local",
        "--algo",
        "a2c",
        "--preset",
        "paper",
        "--hidden",
        "24",
        "--episodes",
        "400",
        "--seed",
        "0",
        "--run-dir",
        dir.to_str().expect("utf-8"),
    ]);
    assert!(out.status.success(), "{}", text(&out.stderr));
    let returns: Vec<f64> = episodes(&dir)
        .iter()
        .map(|l| l["return"].as_f64().expect("return"))
        .collect();
    let first: f64 = returns[..20].iter().sum::<f64>() / 20.0;
    let last: f64 = returns[returns.len() - 50..].iter().sum::<f64>() / 50.0;
    assert!(first < 60.0, "starts near random: {first}");
    assert!(last > 100.0, "learned: last-50 mean {last}");
}

#[test]
fn bad_train_input_gets_clear_errors_and_keeps_existing_runs() {
    let root = tempfile::tempdir().expect("tempdir");
    let dir = root.path().join("run");
    let out = fulcrum(&[
        "train",
        "--backend",
        "local",
        "--episodes",
        "2",
        "--run-dir",
        dir.to_str().expect("utf-8"),
    ]);
    assert!(out.status.success(), "{}", text(&out.stderr));
    let before = fs::read_to_string(dir.join("episodes.jsonl")).expect("episodes");
    // A second run into the same directory is refused and the first run is untouched.
    let out = fulcrum(&[
        "train",
        "--backend",
        "local",
        "--episodes",
        "2",
        "--run-dir",
        dir.to_str().expect("utf-8"),
    ]);
    assert_eq!(out.status.code(), Some(2));
    assert!(
        text(&out.stderr).contains("already holds a run"),
        "{}",
        text(&out.stderr)
    );
    assert_eq!(
        fs::read_to_string(dir.join("episodes.jsonl")).expect("episodes"),
        before
    );

    let config = root.path().join("bad.toml");
    fs::write(&config, "[optim]\nlr = -1.0\n").expect("write");
    let out = fulcrum(&[
        "train",
        "--config",
        config.to_str().expect("utf-8"),
        "--run-dir",
        root.path().join("x").to_str().expect("utf-8"),
    ]);
    assert_eq!(out.status.code(), Some(2));
    assert!(
        text(&out.stderr).contains("learning rate"),
        "{}",
        text(&out.stderr)
    );

    let out = fulcrum(&["train", "--hidden", "0"]);
    assert_eq!(out.status.code(), Some(2));
    let out = fulcrum(&["eval", root.path().join("nowhere").to_str().expect("utf-8")]);
    assert_eq!(out.status.code(), Some(2));
    assert!(
        text(&out.stderr).contains("nowhere does not exist"),
        "{}",
        text(&out.stderr)
    );
    // The distributed backend's flags would do nothing with the local one: refused by name.
    for (flag, value) in [
        ("--mode", Some("thread")),
        ("--lockstep", None),
        ("--connect-timeout", Some("5")),
        ("--checkpoint-every", Some("10")),
        ("--prepare", None),
    ] {
        let run_dir = root.path().join("ignored");
        let mut args = vec!["train", "--backend", "local", "--episodes", "2", flag];
        args.extend(value);
        args.extend(["--run-dir", run_dir.to_str().expect("utf-8")]);
        let out = fulcrum(&args);
        assert_eq!(out.status.code(), Some(2), "{flag}");
        assert!(
            text(&out.stderr).contains(&format!("{flag} only applies to the distributed backend")),
            "{flag}: {}",
            text(&out.stderr)
        );
        assert!(!run_dir.exists(), "{flag}: nothing written");
    }
    // A local run keeps no checkpoint: resuming it says so (it said its learner never started).
    let out = fulcrum(&["train", "--resume", dir.to_str().expect("utf-8")]);
    assert_eq!(out.status.code(), Some(2));
    assert!(
        text(&out.stderr).contains("trained with the local backend"),
        "{}",
        text(&out.stderr)
    );
    fs::write(dir.join("snapshot.bin"), b"garbage").expect("write");
    let out = fulcrum(&["eval", dir.to_str().expect("utf-8")]);
    assert_eq!(out.status.code(), Some(2));
    assert!(
        text(&out.stderr).contains("snapshot"),
        "{}",
        text(&out.stderr)
    );
}

/// SIGINT (Ctrl-C) or SIGTERM in the middle of a run: it stops cleanly, writes its summary and
/// snapshot, and keeps every episode already logged.
#[test]
fn an_interrupted_run_stops_cleanly_and_keeps_its_logs() {
    use std::time::{Duration, Instant};
    for signal in ["-INT", "-TERM"] {
        let root = tempfile::tempdir().expect("tempdir");
        let dir = root.path().join("run");
        let child = Command::new(env!("CARGO_BIN_EXE_fulcrum"))
            .args([
                "train",
                "--backend",
                "local",
                "--algo",
                "dqn",
                "--episodes",
                "1000000",
                "--stop-on-eval",
                "off",
                "--run-dir",
            ])
            .arg(&dir)
            .env("RUST_LOG", "warn")
            .stdout(std::process::Stdio::piped())
            .spawn()
            .expect("spawn");
        // Watchdog, not a synchronisation sleep: wait (bounded) until episodes are being written.
        let deadline = Instant::now() + Duration::from_secs(300);
        while fs::read_to_string(dir.join("episodes.jsonl")).map_or(0, |t| t.lines().count()) < 5 {
            assert!(Instant::now() < deadline, "the run never started logging");
            std::thread::sleep(Duration::from_millis(20));
        }
        let status = Command::new("kill")
            .arg(signal)
            .arg(child.id().to_string())
            .status()
            .expect("kill");
        assert!(status.success());
        let out = child.wait_with_output().expect("wait");
        // Not 0: a script can tell an interrupted run from a finished one.
        assert_eq!(
            out.status.code(),
            Some(130),
            "{signal}: the exit code of an interrupted run, got {:?}",
            out.status
        );
        assert!(
            text(&out.stdout).contains("interrupted"),
            "{}",
            text(&out.stdout)
        );
        let summary: serde_json::Value =
            serde_json::from_str(&fs::read_to_string(dir.join("summary.json")).expect("summary"))
                .expect("json");
        assert_eq!(summary["stopped_early"], true);
        let logged = episodes(&dir).len() as u64;
        assert_eq!(
            summary["episodes"].as_u64(),
            Some(logged),
            "every counted episode is in the log"
        );
        assert!(dir.join("snapshot.bin").is_file());
    }
}
