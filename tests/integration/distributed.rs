//! The distributed backend with its real binaries: learner, replay server and 2 actors as
//! processes (or threads), learning, equal to the local backend where the algorithm is
//! synchronous, isolated from other runs, leaving nothing in shared memory, refusing bad input.

use crate::{fulcrum, text};
use std::fs;
use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::time::{Duration, Instant};

pub(crate) fn path(p: &Path) -> &str {
    p.to_str().expect("utf-8 path")
}

/// `(actor, return, length)` of every whole episode line, in order (a line being written while
/// the run goes on is left out).
pub(crate) fn episodes(dir: &Path) -> Vec<(u64, f64, u64)> {
    fs::read_to_string(dir.join("episodes.jsonl"))
        .expect("episodes.jsonl")
        .split_inclusive('\n')
        .filter(|l| l.ends_with('\n'))
        .map(|l| {
            let v: serde_json::Value = serde_json::from_str(l).expect("a JSON line");
            (
                v["actor"].as_u64().expect("actor"),
                v["return"].as_f64().expect("return"),
                v["length"].as_u64().expect("length"),
            )
        })
        .collect()
}

/// Every line of `episodes.jsonl` minus its wall time (two runs differ in their times only).
pub(crate) fn episode_lines_without_time(dir: &Path) -> Vec<serde_json::Value> {
    fs::read_to_string(dir.join("episodes.jsonl"))
        .expect("episodes.jsonl")
        .lines()
        .map(|l| {
            let mut v: serde_json::Value = serde_json::from_str(l).expect("a JSON line");
            v.as_object_mut().expect("an object").remove("wall_s");
            v
        })
        .collect()
}

fn per_actor(eps: &[(u64, f64, u64)], actor: u64) -> Vec<(f64, u64)> {
    eps.iter()
        .filter(|e| e.0 == actor)
        .map(|e| (e.1, e.2))
        .collect()
}

pub(crate) fn summary(dir: &Path) -> serde_json::Value {
    serde_json::from_str(&fs::read_to_string(dir.join("summary.json")).expect("summary.json"))
        .expect("summary JSON")
}

/// Asserts that nothing of the run in `dir` is left in shared memory or iceoryx2's directories.
pub(crate) fn assert_no_files_left(dir: &Path) {
    let run = roles::role::run_id_of(dir).expect("run id");
    let left = roles::role::run_files(&run).expect("listing");
    assert!(left.is_empty(), "run {} left {left:?}", run.as_str());
}

/// `fulcrum train --run-dir DIR EXTRA` to its budget (`--stop-on-eval off` unless `extra` says
/// otherwise: these tests look at whole runs).
fn train(dir: &Path, extra: &[&str]) -> Output {
    let mut args = vec!["train", "--run-dir", path(dir)];
    if !extra.contains(&"--stop-on-eval") {
        args.extend(["--stop-on-eval", "off"]);
    }
    args.extend_from_slice(extra);
    let out = fulcrum(&args);
    assert!(
        out.status.success(),
        "train {extra:?} failed:\n{}\n{}",
        text(&out.stdout),
        text(&out.stderr)
    );
    out
}

fn mean(values: &[f64]) -> f64 {
    values.iter().sum::<f64>() / values.len().max(1) as f64
}

#[test]
fn every_family_learns_with_two_actor_processes() {
    let root = tempfile::tempdir().expect("tempdir");
    for (algo, episodes_budget, floor) in [
        ("a3c", "300", 50.0),
        ("a2c", "300", 50.0),
        ("ppo", "300", 100.0),
        ("impala", "300", 50.0),
        ("ddqn", "150", 100.0),
        ("reinforce", "300", 50.0),
    ] {
        let dir = root.path().join(algo);
        let out = train(
            &dir,
            &[
                "--algo",
                algo,
                "--actors",
                "2",
                "--episodes",
                episodes_budget,
            ],
        );
        assert!(text(&out.stdout).contains("distributed backend"));
        let eps = episodes(&dir);
        let budget: usize = episodes_budget.parse().expect("number");
        assert_eq!(eps.len(), budget, "{algo}");
        for actor in 0..2 {
            assert!(
                !per_actor(&eps, actor).is_empty(),
                "{algo}: actor {actor} ran no episode"
            );
        }
        let fifth = budget / 5;
        let returns: Vec<f64> = eps.iter().map(|e| e.1).collect();
        let (first, last) = (mean(&returns[..fifth]), mean(&returns[budget - fifth..]));
        assert!(
            last >= 1.5 * first && last >= floor,
            "{algo} did not learn: first fifth {first:.1}, last fifth {last:.1}"
        );
        let s = summary(&dir);
        assert_eq!(s["backend"], "distributed");
        assert_eq!(s["rejected_messages"], 0);
        // The asynchronous families say that the seed does not decide their runs.
        let asynchronous = matches!(algo, "a3c" | "impala" | "ddqn");
        assert_eq!(s["reproducible"], !asynchronous, "{algo}");
        assert_eq!(
            text(&out.stdout).contains("not reproducible from its seed"),
            asynchronous,
            "{algo}: {}",
            text(&out.stdout)
        );
        assert!(dir.join("snapshot.bin").is_file());
        let learner_log = fs::read_to_string(dir.join("logs/learner.log")).expect("learner log");
        assert!(learner_log.contains("learner started"), "{learner_log}");
        if algo == "a3c" || algo == "impala" {
            // A3C and IMPALA are asynchronous: the learner log reports the policy lag.
            let lags: Vec<f64> = fs::read_to_string(dir.join("learner.jsonl"))
                .expect("learner.jsonl")
                .lines()
                .map(|l| {
                    let v: serde_json::Value = serde_json::from_str(l).expect("JSON");
                    v["policy_lag"].as_f64().expect("policy_lag")
                })
                .collect();
            assert!(!lags.is_empty());
            assert!(s["mean_policy_lag"].as_f64().is_some());
            // And the largest lag since the record before, which no step's mean exceeds.
            for line in fs::read_to_string(dir.join("learner.jsonl"))
                .expect("learner.jsonl")
                .lines()
            {
                let v: serde_json::Value = serde_json::from_str(line).expect("JSON");
                let max = v["policy_lag_max"].as_f64().expect("policy_lag_max");
                assert!(max >= v["policy_lag"].as_f64().expect("lag"), "{line}");
            }
        }
        assert_no_files_left(&dir);
    }
}

#[test]
fn every_family_equals_the_local_backend_in_process_and_thread_mode() {
    let root = tempfile::tempdir().expect("tempdir");
    // IMPALA's learner steps on three trajectories: batches that mix the two actors' and start
    // with either.
    let impala_config = root.path().join("impala-batches-of-3.toml");
    fs::write(&impala_config, "[impala]\nbatch_trajectories = 3\n").expect("config file");
    let impala_config = path(&impala_config);
    let cases: [(&str, &str, &[&str]); 9] = [
        ("a2c", "a2c", &["--episodes", "80"]),
        // Two actors at PPO's barrier, rounds of 2 × 8 envs × 8 steps: two batches of 64 a pass,
        // shuffled by the learner's stream.
        ("ppo", "ppo", &["--episodes", "60", "--envs-per-actor", "8"]),
        ("reinforce", "reinforce", &["--episodes", "80"]),
        // The DQN family and A3C in lock-step: DDQN with one actor as ARCHITECTURE §5 asks, prioritized
        // replay (priority updates cross to the replay server) with two, A3C with two.
        (
            "ddqn",
            "ddqn",
            &["--episodes", "40", "--actors", "1", "--lockstep"],
        ),
        ("per", "per", &["--episodes", "50", "--lockstep"]),
        ("a3c", "a3c", &["--episodes", "80", "--lockstep"]),
        (
            "impala",
            "impala",
            &["--episodes", "80", "--lockstep", "--config", impala_config],
        ),
        // The other envs' observation widths and action counts through every channel: rollouts
        // to the learner (Acrobot: 6 values, 3 actions), and through the replay server and its
        // sampled batches (MountainCar: 2 values).
        (
            "a2c-acrobot",
            "a2c",
            &["--env", "acrobot", "--episodes", "12"],
        ),
        (
            "ddqn-mountaincar",
            "ddqn",
            &[
                "--env",
                "mountaincar",
                "--episodes",
                "8",
                "--actors",
                "1",
                "--lockstep",
            ],
        ),
    ];
    for (label, algo, extra) in cases {
        let local = root.path().join(format!("{label}-local"));
        let mut args = vec!["--algo", algo, "--seed", "3", "--backend", "local"];
        // The local backend is always in lock-step (and refuses the flag).
        args.extend(extra.iter().filter(|a| **a != "--lockstep"));
        train(&local, &args);
        for mode in ["process", "thread"] {
            let dir = root.path().join(format!("{label}-{mode}"));
            let mut args = vec!["--algo", algo, "--seed", "3", "--mode", mode];
            args.extend_from_slice(extra);
            train(&dir, &args);
            let (a, b) = (episodes(&local), episodes(&dir));
            for actor in 0..2 {
                assert_eq!(
                    per_actor(&a, actor),
                    per_actor(&b, actor),
                    "{label} {mode}: actor {actor}'s returns and lengths differ from the local backend"
                );
            }
            // The whole log is the same, env steps and params versions included, where the
            // learner logs in actor order (the DQN family logs episodes as they arrive).
            if algo != "per" {
                assert_eq!(
                    episode_lines_without_time(&local),
                    episode_lines_without_time(&dir),
                    "{label} {mode}"
                );
            }
            assert_no_files_left(&dir);
        }
    }
}

#[test]
fn two_runs_at_once_do_not_interfere() {
    let root = tempfile::tempdir().expect("tempdir");
    let dirs: Vec<PathBuf> = (0..2)
        .map(|i| root.path().join(format!("run{i}")))
        .collect();
    let children: Vec<_> = dirs
        .iter()
        .enumerate()
        .map(|(i, dir)| {
            Command::new(env!("CARGO_BIN_EXE_fulcrum"))
                .args([
                    "train",
                    "--stop-on-eval",
                    "off",
                    "--algo",
                    "a2c",
                    "--episodes",
                    "150",
                ])
                .arg("--seed")
                .arg(i.to_string())
                .args(["--run-dir", path(dir)])
                .env("RUST_LOG", "warn")
                .stdout(Stdio::null())
                .stderr(Stdio::piped())
                .spawn()
                .expect("spawn")
        })
        .collect();
    for child in children {
        let out = child.wait_with_output().expect("wait");
        assert!(out.status.success(), "{}", text(&out.stderr));
    }
    // Each equals its own seed's local run: nothing crossed between them.
    for (i, dir) in dirs.iter().enumerate() {
        let local = root.path().join(format!("local{i}"));
        let seed = i.to_string();
        train(
            &local,
            &[
                "--algo",
                "a2c",
                "--episodes",
                "150",
                "--seed",
                &seed,
                "--backend",
                "local",
            ],
        );
        assert_eq!(
            episode_lines_without_time(dir),
            episode_lines_without_time(&local),
            "run {i}"
        );
        assert_no_files_left(dir);
    }
}

/// A `fulcrum train` the test started; if the test fails before [`interrupt`] ends it, dropping
/// it stops the run (Ctrl-C, then SIGKILL after 10 s), so a failed test leaves no run behind.
pub(crate) struct RunningTrain(pub(crate) Option<std::process::Child>);

impl RunningTrain {
    pub(crate) fn new(child: std::process::Child) -> Self {
        Self(Some(child))
    }
}

impl Drop for RunningTrain {
    fn drop(&mut self) {
        if let Some(mut child) = self.0.take() {
            // SAFETY: kill(2) on the child we spawned.
            unsafe {
                libc::kill(child.id() as libc::pid_t, libc::SIGINT);
            }
            let start = Instant::now();
            while child.try_wait().ok().flatten().is_none() {
                if start.elapsed() > Duration::from_secs(10) {
                    let _ = child.kill();
                    let _ = child.wait();
                    break;
                }
                std::thread::sleep(Duration::from_millis(20));
            }
        }
    }
}

/// `fulcrum train --algo ALGO` into `dir` with a budget it never reaches and no stop at an
/// evaluation (end it with [`interrupt`]).
pub(crate) fn start_endless_run(dir: &Path, algo: &str) -> RunningTrain {
    RunningTrain::new(
        Command::new(env!("CARGO_BIN_EXE_fulcrum"))
            .args([
                "train",
                "--stop-on-eval",
                "off",
                "--algo",
                algo,
                "--episodes",
                "1000000",
                "--run-dir",
                path(dir),
            ])
            .env("RUST_LOG", "warn")
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .expect("spawn"),
    )
}

/// Ctrl-C to a `fulcrum train`: it must end cleanly, with the exit code of an interrupted run.
pub(crate) fn interrupt(mut run: RunningTrain) {
    let mut child = run.0.take().expect("a running train");
    // SAFETY: kill(2) on the child we spawned: SIGINT, as Ctrl-C would.
    unsafe {
        libc::kill(child.id() as libc::pid_t, libc::SIGINT);
    }
    let status = child.wait().expect("wait");
    assert_eq!(
        status.code(),
        Some(130),
        "an interrupted run must end cleanly, saying it was interrupted: {status}"
    );
}

/// How long a test waits for a condition before it fails: generous, so that a loaded 2-core
/// machine (CI runs the tests in parallel) meets it; a condition that holds ends the wait at once.
pub(crate) const LOADED_MACHINE_LIMIT: Duration = Duration::from_secs(300);

/// Waits until `condition` holds, looking every 20 ms; fails naming `what` after `limit`.
pub(crate) fn wait_for(limit: Duration, what: &str, mut condition: impl FnMut() -> bool) {
    let start = Instant::now();
    while !condition() {
        assert!(
            start.elapsed() < limit,
            "waited {:.0} s for {what}",
            limit.as_secs_f64()
        );
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// Waits until the run in `dir` has logged `n` episodes.
pub(crate) fn wait_for_episodes(dir: &Path, n: usize) {
    let logged = || fs::read_to_string(dir.join("episodes.jsonl")).map_or(0, |t| t.lines().count());
    wait_for(LOADED_MACHINE_LIMIT, &format!("{n} episodes"), || {
        logged() >= n
    });
}

/// A run directory with a resolved config, as `fulcrum train` writes it (for the binaries
/// started by hand).
fn prepare_run(dir: &Path, algo: rl::Algo, episodes: u64) {
    let config = rundir::config_file::resolve(
        None,
        &rundir::config_file::Overrides {
            algo: Some(algo),
            episodes: Some(episodes),
            actors: Some(2),
            ..rundir::config_file::Overrides::default()
        },
    )
    .expect("config");
    let run_dir = rundir::run_dir::RunDir::create_new(dir).expect("run dir");
    run_dir.write_config(&config).expect("config.toml");
}

fn spawn(bin: &str, args: &[&str]) -> std::process::Child {
    Command::new(bin)
        .args(args)
        .env("RUST_LOG", "warn")
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .expect("spawn")
}

#[test]
fn roles_started_by_hand_run_a_ddqn_run_through_the_replay_server() {
    let root = tempfile::tempdir().expect("tempdir");
    let dir = root.path().join("by-hand");
    prepare_run(&dir, rl::Algo::Ddqn, 60);
    let d = path(&dir);
    // Actors first: they wait for the learner; the learner waits for the replay server.
    let actors: Vec<_> = (0..2)
        .map(|k| {
            spawn(
                env!("CARGO_BIN_EXE_actor"),
                &["--run-dir", d, "--actor-idx", &k.to_string()],
            )
        })
        .collect();
    let learner = spawn(env!("CARGO_BIN_EXE_learner"), &["--run-dir", d]);
    std::thread::sleep(Duration::from_millis(200));
    let server = spawn(env!("CARGO_BIN_EXE_replay-server"), &["--run-dir", d]);
    for (name, child) in [("learner", learner), ("replay-server", server)]
        .into_iter()
        .chain(actors.into_iter().map(|a| ("actor", a)))
    {
        let out = child.wait_with_output().expect("wait");
        assert!(out.status.success(), "{name}: {}", text(&out.stderr));
    }
    assert_eq!(episodes(&dir).len(), 60);
    assert_eq!(summary(&dir)["episodes"], 60);
    assert_no_files_left(&dir);
}

#[test]
fn an_actor_without_a_learner_gives_up_naming_the_run() {
    let root = tempfile::tempdir().expect("tempdir");
    let dir = root.path().join("lonely");
    prepare_run(&dir, rl::Algo::A2c, 10);
    let start = Instant::now();
    let out = Command::new(env!("CARGO_BIN_EXE_actor"))
        .args([
            "--run-dir",
            path(&dir),
            "--actor-idx",
            "0",
            "--connect-timeout",
            "1",
        ])
        .output()
        .expect("actor runs");
    let err = text(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    let run = roles::role::run_id_of(&dir).expect("id");
    assert!(
        err.contains("no learner of run") && err.contains(run.as_str()),
        "{err}"
    );
    // It gave up because its wait ran out, not before (a lower bound: no wall-clock maximum).
    assert!(start.elapsed() >= Duration::from_secs(1));
    assert_no_files_left(&dir);
    // An index beyond the run's actors, a missing and a corrupt run directory.
    let out = Command::new(env!("CARGO_BIN_EXE_actor"))
        .args(["--run-dir", path(&dir), "--actor-idx", "5"])
        .output()
        .expect("actor runs");
    assert!(
        text(&out.stderr).contains("actor index 5 is out of range"),
        "{}",
        text(&out.stderr)
    );
    let missing = root.path().join("missing");
    let out = Command::new(env!("CARGO_BIN_EXE_learner"))
        .args(["--run-dir", path(&missing)])
        .output()
        .expect("learner runs");
    assert_eq!(out.status.code(), Some(2));
    assert!(
        text(&out.stderr).contains("is not a run directory"),
        "{}",
        text(&out.stderr)
    );
    let corrupt = root.path().join("corrupt");
    fs::create_dir_all(&corrupt).expect("mkdir");
    fs::write(
        corrupt.join("config.toml"),
        "algo = \"a2c\"\n[optim]\nlr = \"fast\"\n",
    )
    .expect("write");
    let out = Command::new(env!("CARGO_BIN_EXE_replay-server"))
        .args(["--run-dir", path(&corrupt)])
        .output()
        .expect("replay-server runs");
    assert_eq!(out.status.code(), Some(2));
    assert!(
        text(&out.stderr).contains("config.toml"),
        "{}",
        text(&out.stderr)
    );
}

#[test]
fn a_learner_without_actors_says_what_it_waits_for_and_gives_up() {
    // It waited 11 minutes without a word.
    let root = tempfile::tempdir().expect("tempdir");
    let dir = root.path().join("no-actors");
    prepare_run(&dir, rl::Algo::A2c, 10);
    let start = Instant::now();
    let out = Command::new(env!("CARGO_BIN_EXE_learner"))
        .args(["--run-dir", path(&dir), "--connect-timeout", "2"])
        .env("RUST_LOG", "warn")
        .output()
        .expect("learner runs");
    let err = text(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(
        err.contains("learner: waiting for a message from any actor for"),
        "no word while it waited: {err}"
    );
    let run = roles::role::run_id_of(&dir).expect("id");
    assert!(
        err.contains("learner waited 2 s in run")
            && err.contains(run.as_str())
            && err.contains("for a message from any actor; giving up (--connect-timeout)"),
        "{err}"
    );
    assert!(start.elapsed() >= Duration::from_secs(2));
    assert_no_files_left(&dir);
}

#[test]
fn a_learner_that_only_rejects_what_comes_says_so_when_it_gives_up() {
    // Its error said that no message came, though every one had come and been rejected.
    use ipc::rollouts::{Layout, RolloutHeader, RolloutSender};
    let root = tempfile::tempdir().expect("tempdir");
    let dir = root.path().join("rejecting");
    prepare_run(&dir, rl::Algo::A2c, 10);
    let mut learner = Command::new(env!("CARGO_BIN_EXE_learner"))
        .args(["--run-dir", path(&dir), "--connect-timeout", "3"])
        .env("RUST_LOG", "warn")
        .stderr(Stdio::piped())
        .spawn()
        .expect("learner runs");
    // Its standard error, read as it comes.
    let stderr = learner.stderr.take().expect("piped");
    let log = std::sync::Arc::new(std::sync::Mutex::new(String::new()));
    let reader = {
        let log = log.clone();
        std::thread::spawn(move || {
            use std::io::BufRead;
            for line in std::io::BufReader::new(stderr)
                .lines()
                .map_while(Result::ok)
            {
                let mut log = log.lock().expect("the log");
                log.push_str(&line);
                log.push('\n');
            }
        })
    };
    let ctx = roles::role::RunContext::open(&dir, None).expect("run");
    let node = ipc::names::tool_node(&ctx.run).expect("node");
    let shape = ctx.record_shape();
    let sender = RolloutSender::new(
        &node,
        &ctx.run,
        2,
        8,
        &shape,
        ipc::names::InboxName::Learner,
    )
    .expect("sender");
    // Another config's rollouts until the learner says it rejected one (a reader attaches
    // lazily, and what a sender that is gone sent is lost); then the sender goes.
    let header = RolloutHeader {
        config_hash: ctx.expect.config_hash ^ 1,
        params_version: 0,
        seq: 0,
        incarnation: 1,
        actor_idx: 0,
        n_envs: 1,
        n_records: 0,
        layout: Layout::TimeMajor as u32,
    };
    wait_for(
        LOADED_MACHINE_LIMIT,
        "the learner to reject a rollout",
        || {
            sender.update_connections().expect("connect");
            sender.send(header, 1, |_, _| {}).expect("send");
            log.lock()
                .expect("the log")
                .contains("its config hash is not this run's")
        },
    );
    drop((sender, node));
    let status = learner.wait().expect("the learner ends");
    reader.join().expect("the reader");
    let err = log.lock().expect("the log").clone();
    assert_eq!(status.code(), Some(2), "{err}");
    assert!(
        err.contains("for a message from any actor; giving up (--connect-timeout); ")
            && (err.contains("1 message came and was rejected")
                || err.contains("messages came and were rejected")),
        "{err}"
    );
    assert_no_files_left(&dir);
}

#[test]
fn messages_with_another_config_or_non_finite_values_are_rejected() {
    use ipc::record::{ActionValue, Fields};
    use ipc::rollouts::{Layout, RolloutHeader, RolloutSender};
    let root = tempfile::tempdir().expect("tempdir");
    let dir = root.path().join("attacked");
    let child = start_endless_run(&dir, "a2c");
    wait_for_episodes(&dir, 5);
    let ctx = roles::role::RunContext::open(&dir, None).expect("run");
    let node = ipc::names::tool_node(&ctx.run).expect("node");
    let shape = ctx.record_shape();
    let sender = RolloutSender::new(
        &node,
        &ctx.run,
        2,
        8,
        &shape,
        ipc::names::InboxName::Learner,
    )
    .expect("sender");
    let record = |reward: f32| {
        let mut words = vec![0; shape.words()];
        shape.write(
            &Fields {
                obs: &[0.0; 4],
                next_obs: &[0.0; 4],
                reward,
                log_prob: 0.0,
                discount: 1.0,
                episode_end: false,
                action: ActionValue::Index(0),
            },
            &mut words,
        );
        words
    };
    let header = RolloutHeader {
        config_hash: ctx.expect.config_hash ^ 1,
        params_version: 0,
        seq: 0,
        incarnation: 1,
        actor_idx: 0,
        n_envs: 1,
        n_records: 0,
        layout: Layout::TimeMajor as u32,
    };
    sender.update_connections().expect("connect");
    let reached = sender
        .send(header, 1, |_, w| w.copy_from_slice(&record(1.0)))
        .expect("send");
    assert_eq!(reached, 1, "the learner's rollout reader");
    let nan = RolloutHeader {
        config_hash: ctx.expect.config_hash,
        ..header
    };
    sender
        .send(nan, 1, |_, w| w.copy_from_slice(&record(f32::NAN)))
        .expect("send");
    // The sender stays until the learner has read (its log says so): a reader attaches to a
    // sender lazily, and what a sender that is already gone sent is lost.
    let learner_log = dir.join("logs/learner.log");
    wait_for(
        LOADED_MACHINE_LIMIT,
        "the learner to reject both messages",
        || {
            let log = fs::read_to_string(&learner_log).unwrap_or_default();
            log.contains("its config hash is not this run's")
                && log.contains("it holds a NaN or an infinity")
        },
    );
    drop(sender);
    drop(node);
    interrupt(child);
    let s = summary(&dir);
    assert_eq!(s["stopped_early"], true);
    assert!(s["rejected_messages"].as_u64().expect("count") >= 2, "{s}");
    let log = fs::read_to_string(dir.join("logs/learner.log")).expect("learner log");
    assert!(log.contains("its config hash is not this run's"), "{log}");
    assert!(log.contains("it holds a NaN or an infinity"), "{log}");
    assert_no_files_left(&dir);
}

#[test]
fn deploy_configs_are_the_default_presets_resolved() {
    for algo in rl::Algo::ALL {
        let file = crate::repo_root().join(format!("deploy/configs/{}.toml", algo.name()));
        let text = fs::read_to_string(&file).expect("a deploy config per algorithm");
        let shipped = rundir::config_file::parse_complete(&text).expect("valid");
        let expected = rundir::config_file::resolve(
            None,
            &rundir::config_file::Overrides {
                algo: Some(algo),
                default_actors: Some(2),
                ..rundir::config_file::Overrides::default()
            },
        )
        .expect("preset");
        assert_eq!(
            shipped,
            expected,
            "{} drifted from the fast preset: regenerate it with `fulcrum train --algo {} --prepare --run-dir DIR` and copy DIR/config.toml",
            file.display(),
            algo.name()
        );
    }
    for algo in rl::Algo::ALL.into_iter().filter(|a| a.is_value_based()) {
        let overrides = rundir::config_file::Overrides {
            algo: Some(algo),
            default_actors: Some(2),
            ..rundir::config_file::Overrides::default()
        };
        let tuned = rundir::config_file::resolve(None, &overrides).expect("preset");
        // The README's figure for what a resumed run refills is the presets' own.
        let readme = fs::read_to_string(crate::repo_root().join("README.md")).expect("README");
        let readme = readme.split_whitespace().collect::<Vec<_>>().join(" ");
        let claim = format!(
            "`dqn.min_size`: {} transitions in the tuned presets",
            tuned.dqn.min_size
        );
        assert!(readme.contains(&claim), "the README does not say {claim:?}");
    }
}

#[test]
fn prepare_prints_the_commands_that_start_the_roles_with_their_paths() {
    let root = tempfile::tempdir().expect("tempdir");
    let dir = root.path().join("by-hand");
    let out = fulcrum(&[
        "train",
        "--algo",
        "ddqn",
        "--prepare",
        "--run-dir",
        path(&dir),
    ]);
    assert!(out.status.success(), "{}", text(&out.stderr));
    let stdout = text(&out.stdout);
    // The binaries beside this fulcrum, as deploy/README.md calls them.
    for (bin, rest) in [
        (env!("CARGO_BIN_EXE_replay-server"), String::new()),
        // `train`'s default goal, which a learner started by hand has only when told.
        (
            env!("CARGO_BIN_EXE_learner"),
            " --stop-on-eval 500".to_owned(),
        ),
        (env!("CARGO_BIN_EXE_actor"), " --actor-idx 1".to_owned()),
    ] {
        let line = format!("  {bin} --run-dir {}{rest}", path(&dir));
        assert!(stdout.lines().any(|l| l == line), "no {line:?} in {stdout}");
    }
}

/// The role commands of a text (the first word's file name and the rest of the line), comments
/// and blank lines left out.
fn role_commands(text: &str) -> Vec<String> {
    text.lines()
        .map(|l| l.split('#').next().unwrap_or_default().trim())
        .filter(|l| !l.is_empty())
        .map(|l| {
            let mut words = l.split_whitespace();
            let bin = words.next().unwrap_or_default();
            let name = Path::new(bin)
                .file_name()
                .map_or(bin.into(), |n| n.to_string_lossy());
            std::iter::once(name.into_owned())
                .chain(words.map(str::to_owned))
                .collect::<Vec<_>>()
                .join(" ")
        })
        .collect()
}

#[test]
fn the_deploy_guides_by_hand_commands_are_what_prepare_prints() {
    let root = tempfile::tempdir().expect("tempdir");
    let guide = fs::read_to_string(crate::repo_root().join("deploy/README.md")).expect("guide");
    let section = guide
        .split_once("## 2. Start the roles")
        .expect("the guide's section 2")
        .1;
    let block = section.split("```").nth(1).expect("its commands");
    let block = block.strip_prefix("sh").unwrap_or(block);
    // The guide prepares `deploy/configs/ddqn.toml` into runs/by-hand; here into a temporary
    // directory of that name.
    let dir = root.path().join("runs/by-hand");
    let config = crate::repo_root().join("deploy/configs/ddqn.toml");
    let out = fulcrum(&[
        "train",
        "--config",
        path(&config),
        "--run-dir",
        path(&dir),
        "--prepare",
    ]);
    assert!(out.status.success(), "{}", text(&out.stderr));
    let printed: Vec<String> =
        role_commands(&text(&out.stdout).replace(path(&dir), "runs/by-hand"))
            .into_iter()
            .filter(|l| {
                ["replay-server ", "learner ", "actor "]
                    .iter()
                    .any(|b| l.starts_with(b))
            })
            .collect();
    assert_eq!(
        role_commands(block),
        printed,
        "deploy/README.md §2 drifted from --prepare"
    );
}

#[test]
fn the_main_job_ends_with_a_verified_agent_and_says_where_its_run_is() {
    let root = tempfile::tempdir().expect("tempdir");
    let dir = root.path().join("main-job");
    // `fulcrum train` with nothing but a run directory: A2C (fast preset), hidden 32, 2 actor
    // processes and the learner, to an evaluation at 500.
    let out = train(&dir, &["--stop-on-eval", "500"]);
    let stdout = text(&out.stdout);
    assert!(stdout.contains("a2c (fast preset, hidden 32"), "{stdout}");
    assert!(
        stdout.contains(&format!("run directory: {}", dir.display())),
        "{stdout}"
    );
    readme_example_has_the_shape_of(&stdout);
    let s = summary(&dir);
    assert_eq!(
        (s["algo"].as_str(), s["actors"].as_u64()),
        (Some("a2c"), Some(2))
    );
    assert_eq!(
        (s["episode_budget"].as_u64(), s["stop_on_eval"].as_f64()),
        (Some(500), Some(500.0))
    );
    for log in ["learner", "actor-0", "actor-1"] {
        assert!(dir.join(format!("logs/{log}.log")).is_file(), "{log}");
    }
    // A2C's rounds are synchronous: seed 0's training is the same run however loaded the machine
    // is, and its evaluations reach 500 long before the budget (docs/results.md: every seed measured did,
    // and its best params held 500 over the 100 fresh episodes). Which evaluation sees it
    // depends on when the evaluation thread is free, so the figures are checked, not equated.
    let best = &s["best_eval"];
    assert_eq!(best["mean"].as_f64(), Some(500.0), "{s}");
    assert!(s["episodes"].as_u64().expect("episodes") < 500, "{s}");
    let verified = best["final_return_mean"]
        .as_f64()
        .expect("the best params' figure");
    assert!(
        verified >= 475.0,
        "the verified agent returned {verified}: {s}"
    );
    assert!(dir.join("snapshot_best.bin").is_file() && dir.join("eval.jsonl").is_file());
    assert_no_files_left(&dir);
}

/// A line with every number (digits, with any decimal point between them) masked.
fn shape(line: &str) -> String {
    let mut out = String::new();
    let mut chars = line.chars().peekable();
    while let Some(c) = chars.next() {
        if c.is_ascii_digit() {
            while chars
                .peek()
                .is_some_and(|n| n.is_ascii_digit() || *n == '.')
            {
                chars.next();
            }
            out.push('#');
        } else {
            out.push(c);
        }
    }
    out
}

/// Asserts that the README's example of what the main job prints is what it printed (`stdout`)
/// but for the numbers, which are the README's machine's and commit's.
fn readme_example_has_the_shape_of(stdout: &str) {
    let readme = fs::read_to_string(crate::repo_root().join("README.md")).expect("README");
    let after = readme
        .split_once("prints a summary\nand the run directory")
        .or_else(|| readme.split_once("prints a summary and the run directory"))
        .map(|(_, rest)| rest)
        .expect("the README's main-job example");
    let block = after.split("```").nth(1).expect("the example's code block");
    let example: Vec<&str> = block.lines().filter(|l| !l.is_empty()).collect();
    let printed: Vec<&str> = stdout.lines().collect();
    assert_eq!(example.len(), printed.len(), "{example:?}\n{printed:?}");
    for (e, p) in example.iter().zip(&printed) {
        if let (Some(e), Some(p)) = (
            e.strip_prefix("training returns: "),
            p.strip_prefix("training returns: "),
        ) {
            // Whether the training curve (not the greedy policy) got solved before the stop
            // varies from run to run: the mean's shape is compared, the rest is one of two.
            let (e_mean, _) = e.split_once(';').expect("the README's line");
            let (p_mean, p_rest) = p.split_once(';').expect("the printed line");
            assert_eq!(shape(e_mean), shape(p_mean));
            assert!(
                p_rest == " the 10-episode mean never reached 475"
                    || shape(p_rest)
                        == " solved (#-episode mean >= #) at episode #, # env steps, # s",
                "{p}"
            );
            continue;
        }
        if let (Some(e), Some(p)) = (
            e.strip_prefix("run directory: "),
            p.strip_prefix("run directory: "),
        ) {
            assert!(!e.is_empty() && !p.is_empty());
            continue;
        }
        assert_eq!(shape(e), shape(p), "README: {e}\nprinted: {p}");
    }
    // The example shows a run that stopped at its evaluation, as the main job does.
    assert!(
        example
            .iter()
            .any(|l| l.contains("the run stopped there (--stop-on-eval 500)")),
        "{example:?}"
    );
}

#[test]
fn until_solved_ends_the_run_when_it_is_solved() {
    let root = tempfile::tempdir().expect("tempdir");
    for backend in ["distributed", "local"] {
        let dir = root.path().join(backend);
        train(&dir, &["--until-solved", "--backend", backend]);
        let s = summary(&dir);
        assert_eq!(s["stopped_early"], false, "{backend}");
        let n = episodes(&dir).len() as u64;
        match s["solved_episode"].as_u64() {
            Some(at) => assert_eq!(n, at, "{backend}: the run goes on after it is solved"),
            None => assert_eq!(n, 500, "{backend}: unsolved runs still end at the budget"),
        }
        assert_no_files_left(&dir);
    }
}

#[test]
fn every_algorithm_and_preset_runs_distributed() {
    let root = tempfile::tempdir().expect("tempdir");
    for algo in rl::Algo::ALL {
        for preset in ["paper", "tuned"] {
            let dir = root.path().join(format!("{}-{preset}", algo.name()));
            train(
                &dir,
                &[
                    "--algo",
                    algo.name(),
                    "--preset",
                    preset,
                    "--episodes",
                    "6",
                    "--hidden",
                    "24",
                ],
            );
            assert_eq!(episodes(&dir).len(), 6, "{} {preset}", algo.name());
            assert_eq!(summary(&dir)["episodes"], 6);
            assert_no_files_left(&dir);
        }
    }
}

#[test]
fn clean_removes_what_a_killed_run_left() {
    let root = tempfile::tempdir().expect("tempdir");
    let dir = root.path().join("killed");
    prepare_run(&dir, rl::Algo::A2c, 1_000_000);
    let d = path(&dir);
    let mut learner = spawn(env!("CARGO_BIN_EXE_learner"), &["--run-dir", d]);
    let mut actors: Vec<_> = (0..2)
        .map(|k| {
            spawn(
                env!("CARGO_BIN_EXE_actor"),
                &["--run-dir", d, "--actor-idx", &k.to_string()],
            )
        })
        .collect();
    wait_for_episodes(&dir, 5);
    for child in actors.iter_mut().chain(std::iter::once(&mut learner)) {
        child.kill().expect("SIGKILL");
        child.wait().expect("reaped");
    }
    let run = roles::role::run_id_of(&dir).expect("id");
    let left = roles::role::run_file_count(&run).expect("counting");
    assert!(left > 1, "a killed run leaves files ({left})");
    let out = fulcrum(&["clean", "--run-id", run.as_str()]);
    assert!(out.status.success(), "{}", text(&out.stderr));
    assert!(
        text(&out.stdout).contains(&format!("removed {left} files")),
        "{left} files were left: {}",
        text(&out.stdout)
    );
    assert_no_files_left(&dir);
    // Nothing left to clean is not an error.
    let out = fulcrum(&["clean", "--run-id", run.as_str()]);
    assert!(out.status.success(), "{}", text(&out.stderr));
}

/// Pids of processes whose command line holds every one of `needles`.
pub(crate) fn pids_with(needles: &[&str]) -> Vec<i32> {
    let mut out = Vec::new();
    for entry in fs::read_dir("/proc").expect("/proc").flatten() {
        let Ok(pid) = entry.file_name().to_string_lossy().parse::<i32>() else {
            continue;
        };
        let Ok(raw) = fs::read(entry.path().join("cmdline")) else {
            continue;
        };
        let cmdline = String::from_utf8_lossy(&raw).replace('\0', " ");
        if needles.iter().all(|n| cmdline.contains(n)) {
            out.push(pid);
        }
    }
    out
}

#[test]
fn a_live_runs_files_are_owner_only() {
    use std::os::unix::fs::PermissionsExt as _;
    let root = tempfile::tempdir().expect("tempdir");
    let dir = root.path().join("ddqn");
    let child = start_endless_run(&dir, "ddqn");
    wait_for_episodes(&dir, 20);
    let run = roles::role::run_id_of(&dir).expect("run id");
    let prefix = format!("fulcrum_{}_", run.as_str());
    // Every file of the run under /dev/shm and /tmp/iceoryx2, and the directories holding them.
    let mut checked = Vec::new();
    let mut stack = vec![PathBuf::from("/dev/shm"), PathBuf::from("/tmp/iceoryx2")];
    while let Some(d) = stack.pop() {
        for entry in fs::read_dir(&d).into_iter().flatten().flatten() {
            let p = entry.path();
            if p.is_dir() {
                stack.push(p);
            } else if entry.file_name().to_string_lossy().starts_with(&prefix) {
                checked.push(p.clone());
                if d.parent() == Some(Path::new("/tmp/iceoryx2/nodes")) {
                    checked.push(d.clone());
                }
            }
        }
    }
    assert!(checked.len() > 20, "{checked:?}");
    for p in &checked {
        let mode = fs::metadata(p).expect("metadata").permissions().mode();
        assert_eq!(mode & 0o077, 0, "{} is {mode:o}", p.display());
    }
    interrupt(child);
    assert_no_files_left(&dir);
}
