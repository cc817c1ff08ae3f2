//! Faults and recovery with the real binaries: dead actors and a dead replay server restarted, a
//! killed learner resumed from the checkpoint by the launcher, a crashed run continued with
//! `train --resume`, and bad checkpoints refused by name. After each, nothing of the run is left
//! in shared memory.

use crate::distributed::{
    LOADED_MACHINE_LIMIT, RunningTrain, assert_no_files_left, episodes, interrupt, path, pids_with,
    start_endless_run, summary, wait_for, wait_for_episodes,
};
use crate::{fulcrum, text};
use std::fs;
use std::path::Path;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

fn sigkill(pid: i32) {
    // SAFETY: kill(2) on a process of this test's own run.
    unsafe {
        libc::kill(pid, libc::SIGKILL);
    }
}

/// SIGKILLs the processes of the run in `dir` whose command line has every one of `needles`;
/// returns how many.
fn kill_roles(dir: &Path, needles: &[&str]) -> usize {
    let mut all = needles.to_vec();
    all.push(path(dir));
    let pids = pids_with(&all);
    for &pid in &pids {
        sigkill(pid);
    }
    pids.len()
}

/// Waits for the run (ten minutes at most: a watchdog that only has to outlast a loaded CI).
fn wait_ok(mut run: RunningTrain, what: &str) {
    let mut child = run.0.take().expect("a running train");
    let start = Instant::now();
    loop {
        if let Some(status) = child.try_wait().expect("wait") {
            assert!(status.success(), "{what}: {status}");
            return;
        }
        if start.elapsed() > Duration::from_secs(600) {
            let _ = child.kill();
            panic!("{what}: did not finish in 600 s");
        }
        std::thread::sleep(Duration::from_millis(50));
    }
}

/// `fulcrum train --run-dir DIR EXTRA --stop-on-eval off` (these tests look at whole runs),
/// started.
fn train(dir: &Path, extra: &[&str]) -> RunningTrain {
    RunningTrain::new(
        Command::new(env!("CARGO_BIN_EXE_fulcrum"))
            .args(["train", "--run-dir", path(dir), "--stop-on-eval", "off"])
            .args(extra)
            .env("RUST_LOG", "warn")
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .expect("spawn"),
    )
}

/// Every line of `episodes.jsonl` as JSON, checked to be numbered 0, 1, 2... with no gap.
fn numbered_lines(dir: &Path) -> Vec<serde_json::Value> {
    let lines: Vec<serde_json::Value> = fs::read_to_string(dir.join("episodes.jsonl"))
        .expect("episodes.jsonl")
        .lines()
        .map(|l| serde_json::from_str(l).expect("a whole JSON line"))
        .collect();
    for (i, l) in lines.iter().enumerate() {
        assert_eq!(l["episode"].as_u64(), Some(i as u64), "line {i}: {l}");
    }
    lines
}

/// The learner steps each resumed learner started from, from the learner's log.
fn resumed_from(dir: &Path) -> Vec<u64> {
    fs::read_to_string(dir.join("logs/learner.log"))
        .expect("learner.log")
        .lines()
        .filter(|l| l.contains("resuming the run from its checkpoint"))
        .map(|l| {
            let at = l.find("learner_steps=").expect("learner_steps field") + 14;
            let digits: String = l[at..].chars().take_while(char::is_ascii_digit).collect();
            digits.parse().expect("a number")
        })
        .collect()
}

#[test]
fn killed_actors_are_restarted_and_the_run_goes_on() {
    let root = tempfile::tempdir().expect("tempdir");
    for algo in ["ddqn", "a2c", "a3c"] {
        let dir = root.path().join(algo);
        let child = start_endless_run(&dir, algo);
        wait_for_episodes(&dir, 20);
        let mut kills = 0;
        for _ in 0..2 {
            kills += kill_roles(&dir, &["role actor --actor-idx 1 "]);
            let before = episodes(&dir).len();
            // The run goes on: more episodes, from both actors again.
            wait_for_episodes(&dir, before + 30);
            // The next kill needs the replacement to be there.
            let what = format!("{algo}: a replacement for actor 1");
            wait_for(LOADED_MACHINE_LIMIT, &what, || {
                !pids_with(&["role actor --actor-idx 1 ", path(&dir)]).is_empty()
            });
        }
        assert!(kills >= 1, "{algo}: no actor process found to kill");
        interrupt(child);
        let s = summary(&dir);
        assert!(
            s["actor_restarts"].as_u64().expect("count") >= 1,
            "{algo}: {s}"
        );
        let eps = episodes(&dir);
        assert!(
            eps[eps.len() - 20..].iter().any(|e| e.0 == 1) || algo == "ddqn",
            "{algo}: actor 1 did not come back"
        );
        assert_no_files_left(&dir);
    }
}

#[test]
fn a_killed_learner_is_resumed_and_a_dead_replay_server_restarted_by_the_launcher() {
    let root = tempfile::tempdir().expect("tempdir");
    let dir = root.path().join("ddqn");
    let child = train(
        &dir,
        &[
            "--algo",
            "ddqn",
            "--episodes",
            "300",
            "--checkpoint-every",
            "100",
        ],
    );
    wait_for_episodes(&dir, 60);
    assert_eq!(kill_roles(&dir, &["role learner "]), 1, "one learner");
    let after_first = episodes(&dir).len();
    wait_for_episodes(&dir, after_first + 40);
    assert_eq!(kill_roles(&dir, &["role replay-server "]), 1, "one server");
    wait_ok(child, "the run with a killed learner and replay server");

    let s = summary(&dir);
    assert_eq!(s["episodes"], 300, "{s}");
    assert_eq!(s["resumes"], 1, "{s}");
    assert_eq!(s["replay_server_restarts"], 1, "{s}");
    assert_eq!(s["stopped_early"], false, "{s}");
    let lines = numbered_lines(&dir);
    assert_eq!(lines.len(), 300);
    // The resumed learner went on from a checkpoint past the start, and its params versions
    // went on from there.
    let from = resumed_from(&dir);
    assert_eq!(from.len(), 1, "{from:?}");
    assert!(from[0] > 0, "{from:?}");
    let last_version = lines.last().expect("lines")["params_version"]
        .as_u64()
        .expect("version");
    assert!(last_version > from[0], "{last_version} after {from:?}");
    assert!(s["learner_steps"].as_u64().expect("steps") > from[0]);
    assert_no_files_left(&dir);
}

/// SAC's learner holds more than params and one Adam: a killed one is resumed by the launcher
/// from a checkpoint with its critics, their targets, the temperature and every Adam, and the
/// run goes on to its budget (a checkpoint without them would be refused, and the run fail).
#[test]
fn a_killed_sac_learner_is_resumed_with_its_critics() {
    let root = tempfile::tempdir().expect("tempdir");
    let dir = root.path().join("sac");
    let child = train(
        &dir,
        &[
            "--env",
            "pendulum",
            "--algo",
            "sac",
            "--hidden",
            "16",
            "--episodes",
            "60",
            "--checkpoint-every",
            "500",
            "--no-tensorboard",
        ],
    );
    wait_for_episodes(&dir, 12);
    assert_eq!(kill_roles(&dir, &["role learner "]), 1, "one learner");
    wait_ok(child, "the SAC run with a killed learner");
    let s = summary(&dir);
    assert_eq!(
        (s["episodes"].as_u64(), s["resumes"].as_u64()),
        (Some(60), Some(1)),
        "{s}"
    );
    assert_eq!(numbered_lines(&dir).len(), 60);
    let from = resumed_from(&dir);
    assert_eq!(from.len(), 1, "{from:?}");
    assert!(from[0] >= 500, "{from:?}");
    assert!(s["learner_steps"].as_u64().expect("steps") > from[0], "{s}");
    assert!(
        s["eval_return_mean"].as_f64().is_some_and(f64::is_finite),
        "{s}"
    );
    assert_no_files_left(&dir);
}

/// A finished run trains on to a larger budget: `train --resume RUN --episodes N` goes on from
/// its checkpoint, its logs and evaluation history appended to; without a larger budget a
/// finished run is refused as complete, and a budget it has already logged is refused before
/// anything is written.
#[test]
fn a_finished_run_trains_on_to_a_larger_budget() {
    let root = tempfile::tempdir().expect("tempdir");
    let dir = root.path().join("a2c");
    let first = fulcrum(&[
        "train",
        "--algo",
        "a2c",
        "--episodes",
        "40",
        "--stop-on-eval",
        "off",
        "--no-tensorboard",
        "--run-dir",
        path(&dir),
    ]);
    assert!(first.status.success(), "{}", text(&first.stderr));
    let before = numbered_lines(&dir);
    let evaluations = fs::read_to_string(dir.join("eval.jsonl")).expect("eval.jsonl");
    let config = fs::read_to_string(dir.join("config.toml")).expect("config.toml");
    for (args, needle) in [
        (vec![], "is complete (40 episodes"),
        (vec!["--episodes", "40"], "has logged 40 episodes already"),
    ] {
        let mut argv = vec!["train", "--resume", path(&dir)];
        argv.extend(&args);
        let refused = fulcrum(&argv);
        assert!(!refused.status.success(), "{args:?}");
        assert!(
            text(&refused.stderr).contains(needle),
            "{args:?}: {}",
            text(&refused.stderr)
        );
        assert_eq!(
            fs::read_to_string(dir.join("config.toml")).expect("config"),
            config
        );
    }
    let more = fulcrum(&["train", "--resume", path(&dir), "--episodes", "80"]);
    assert!(more.status.success(), "{}", text(&more.stderr));
    let s = summary(&dir);
    assert_eq!(
        (
            s["episodes"].as_u64(),
            s["episode_budget"].as_u64(),
            s["resumes"].as_u64()
        ),
        (Some(80), Some(80), Some(1)),
        "{s}"
    );
    assert_eq!(s["stopped_early"], false);
    let lines = numbered_lines(&dir);
    assert_eq!(lines.len(), 80);
    assert_eq!(
        lines[..40],
        before[..],
        "the first 40 episodes stay as they were"
    );
    let version = |l: &serde_json::Value| l["params_version"].as_u64().expect("version");
    assert!(
        version(&lines[40]) >= version(&lines[39]),
        "the params go on"
    );
    let after = fs::read_to_string(dir.join("eval.jsonl")).expect("eval.jsonl");
    assert!(after.starts_with(&evaluations) && after.len() > evaluations.len());
    assert!(
        fs::read_to_string(dir.join("config.toml"))
            .expect("config")
            .contains("episodes = 80")
    );
    assert_no_files_left(&dir);
}

#[test]
fn a_crashed_run_resumes_from_its_checkpoint_and_solves() {
    let root = tempfile::tempdir().expect("tempdir");
    let dir = root.path().join("ddqn");
    // Tuned DDQN, hidden 32, 2 actors (the learner, the replay server and the actors all hold
    // state), then a crash of everything: launcher and every role SIGKILLed at once, as a
    // machine that loses power.
    let child = train(&dir, &["--algo", "ddqn"]);
    wait_for_episodes(&dir, 150);
    assert!(kill_roles(&dir, &[]) >= 4, "launcher and roles");
    drop(child);
    std::thread::sleep(Duration::from_millis(200));
    let run = roles::role::run_id_of(&dir).expect("run id");
    assert!(
        !roles::role::run_files(&run).expect("listing").is_empty(),
        "a crash leaves shared memory behind (the resume must clean it)"
    );
    let logged = episodes(&dir).len();

    // No --stop-on-eval: the resumed run keeps its own (off, from its checkpoint).
    let out = fulcrum(&["train", "--resume", path(&dir)]);
    let stdout = text(&out.stdout);
    assert!(out.status.success(), "{stdout}{}", text(&out.stderr));
    let at = stdout.find("learner step ").expect("the resume point") + 13;
    let resumed_at: u64 = stdout[at..]
        .chars()
        .take_while(char::is_ascii_digit)
        .collect::<String>()
        .parse()
        .expect("a number");
    assert!(resumed_at > 0, "{stdout}");

    let s = summary(&dir);
    assert_eq!(s["episodes"], 500, "{s}");
    assert!(
        s["stop_on_eval"].is_null(),
        "the run's own --stop-on-eval off: {s}"
    );
    assert_eq!(s["resumes"], 1, "{s}");
    assert!(s["solved_episode"].as_u64().is_some(), "not solved: {s}");
    assert!(s["learner_steps"].as_u64().expect("steps") > resumed_at);
    let lines = numbered_lines(&dir);
    assert_eq!(lines.len(), 500);
    assert!(lines.len() > logged);
    // The episodes of the resumed run were played with params at or past the checkpoint's.
    let first_after = lines[logged..]
        .iter()
        .map(|l| l["params_version"].as_u64().expect("version"))
        .min()
        .expect("episodes after the resume");
    assert!(first_after >= resumed_at, "{first_after} < {resumed_at}");
    assert_no_files_left(&dir);

    // A complete run is not resumed; nor with flags that would change its config, nor locally.
    let again = fulcrum(&["train", "--resume", path(&dir), "--stop-on-eval", "off"]);
    assert!(!again.status.success());
    assert!(
        text(&again.stderr).contains("is complete"),
        "{}",
        text(&again.stderr)
    );
    for (flags, needle) in [
        (&["--seed", "3"][..], "cannot be used with"),
        (
            &["--backend", "local"][..],
            "--resume only applies to the distributed backend",
        ),
    ] {
        let mut args = vec!["train", "--resume", path(&dir)];
        args.extend_from_slice(flags);
        let err = text(&fulcrum(&args).stderr);
        assert!(err.contains(needle), "{flags:?}: {err}");
    }

    // Damaged or foreign checkpoints are refused by name, and nothing is started.
    let damaged = root.path().join("damaged");
    fs::create_dir(&damaged).expect("dir");
    fs::copy(dir.join("config.toml"), damaged.join("config.toml")).expect("copy");
    let good = fs::read(dir.join("checkpoint.bin")).expect("checkpoint");
    let config = fs::read_to_string(dir.join("config.toml")).expect("config");
    let other_seed = config.replace("seed = 0", "seed = 7");
    assert_ne!(other_seed, config, "the config names its seed");
    let cases: [(&[u8], &str, &str); 4] = [
        (&[], &config, "no checkpoint.bin"),
        (b"garbage, not a checkpoint", &config, "wrong magic"),
        (&good[..good.len() / 2], &config, "truncated"),
        (&good, &other_seed, "another config"),
    ];
    for (bytes, config_text, needle) in cases {
        let _ = fs::remove_file(damaged.join("checkpoint.bin"));
        if !bytes.is_empty() {
            fs::write(damaged.join("checkpoint.bin"), bytes).expect("write");
        }
        fs::write(damaged.join("config.toml"), config_text).expect("write");
        let out = fulcrum(&["train", "--resume", path(&damaged)]);
        let err = text(&out.stderr);
        assert!(!out.status.success(), "{needle}");
        assert!(err.contains(needle), "{needle}: {err}");
        assert!(!damaged.join("summary.json").exists(), "nothing ran");
    }
}
