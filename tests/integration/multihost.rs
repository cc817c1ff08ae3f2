//! Runs across hosts: two network namespaces joined by a veth pair stand for two machines, each
//! with a private `/dev/shm` and iceoryx2 root (MULTIHOST-NOTES.md §4), and the roles and their
//! bridges run inside them. Only addresses inside the namespaces are used (10.99.N.0/24). Needs
//! root (CI runs as root); without it the tests fail saying why — they never pass silently.
//! Everything a test made is removed however it ends (the guard kills its processes and deletes
//! its namespaces).

use std::fs;
use std::path::{Path, PathBuf};
use std::process::{Command, ExitStatus};
use std::time::{Duration, Instant};

use bench::hosts::{Host, Hosts};

use crate::distributed::{episode_lines_without_time, path, summary};
use crate::{fulcrum, text};

/// Generous limits for two busy cores: conditions are waited for, never timed.
const RUN_LIMIT: Duration = Duration::from_secs(600);
const JOIN_LIMIT: Duration = Duration::from_secs(120);

/// Runs `cmd`, failing the test with its output if it does not succeed.
fn sh(cmd: &mut Command) {
    let out = cmd.output().expect("the command runs");
    assert!(
        out.status.success(),
        "{cmd:?} failed: {}{}",
        text(&out.stdout),
        text(&out.stderr)
    );
}

/// The two hosts of test `n`: failing (with why) where namespaces cannot be made, never passing.
fn hosts(n: u8, logs: &Path) -> Hosts {
    Hosts::new(n, logs).unwrap_or_else(|e| {
        panic!(
            "the multi-host tests need two simulated hosts (run them as root, as CI does): {e:#}"
        )
    })
}

/// Starts `fulcrum args` on `host` as `name`.
fn spawn(host: &mut Host, name: &str, args: &[&str]) {
    host.spawn(name, Path::new(env!("CARGO_BIN_EXE_fulcrum")), args, "info")
        .expect("the process starts");
}

fn wait(host: &mut Host, name: &str, limit: Duration) -> ExitStatus {
    host.wait(name, limit).unwrap_or_else(|e| panic!("{e:#}"))
}

fn wait_for_log(host: &Host, name: &str, what: &str, limit: Duration) {
    host.wait_for_log(name, what, limit)
        .unwrap_or_else(|e| panic!("{e:#}"));
}

fn no_files_left(host: &Host) {
    assert_eq!(
        host.shared_memory_files().expect("ls"),
        "",
        "left in {}'s shared memory",
        host.netns
    );
}

/// Prepares run directory `dir` of `args` (`fulcrum train --prepare`) and a copy of its config
/// for an actor host in `remote`; returns the run id.
fn prepare(dir: &Path, remote: &Path, args: &[&str]) -> String {
    let mut all = vec!["train", "--prepare", "--run-dir", path(dir)];
    all.extend_from_slice(args);
    let out = fulcrum(&all);
    assert!(out.status.success(), "{}", text(&out.stderr));
    fs::create_dir_all(remote).expect("remote dir");
    fs::copy(dir.join("config.toml"), remote.join("config.toml")).expect("config copy");
    roles::role::run_id_of(dir)
        .expect("run id")
        .as_str()
        .to_owned()
}

/// Starts the hub's bridge on `a` and waits for its join bundle.
fn start_hub(hosts: &mut Hosts, dir: &Path, port: u16) -> String {
    let endpoint = format!("{}:{port}", hosts.a.address);
    spawn(
        &mut hosts.a,
        "bridge",
        &[
            "role",
            "bridge",
            "--run-dir",
            path(dir),
            "--listen",
            &endpoint,
        ],
    );
    wait_for_log(&hosts.a, "bridge", "bridge listening", JOIN_LIMIT);
    assert!(bridge::bundle_path(dir).is_file());
    endpoint
}

fn start_spoke(hosts: &mut Hosts, dir: &Path, run_id: &str, hub: &str, bundle: &Path) {
    spawn(
        &mut hosts.b,
        "bridge",
        &[
            "role",
            "bridge",
            "--run-dir",
            path(dir),
            "--run-id",
            run_id,
            "--connect",
            hub,
            "--bundle",
            path(bundle),
        ],
    );
}

fn expect_success(host: &mut Host, name: &str) {
    let status = wait(host, name, RUN_LIMIT);
    assert!(
        status.success(),
        "{name} on {} ended with {status}; its log:\n{}",
        host.netns,
        host.log(name)
    );
}

/// An A2C run of `episodes` with actor 0 on host a (with the learner) and actor 1 on host b,
/// started by hand: the bridges, the remote actor, then (once it has joined) the learner.
struct SplitRun {
    root: tempfile::TempDir,
    hosts: Hosts,
    dir_a: PathBuf,
    args: Vec<String>,
}

fn split_a2c(n: u8, episodes: &str) -> SplitRun {
    let root = tempfile::tempdir().expect("tempdir");
    let (dir_a, dir_b) = (root.path().join("a"), root.path().join("b"));
    let args: Vec<String> = [
        "--algo",
        "a2c",
        "--actors",
        "2",
        "--episodes",
        episodes,
        "--stop-on-eval",
        "off",
    ]
    .map(str::to_owned)
    .to_vec();
    let arg_refs: Vec<&str> = args.iter().map(String::as_str).collect();
    let run_id = prepare(&dir_a, &dir_b, &arg_refs);
    let mut hosts = hosts(n, &root.path().join("logs"));
    let hub = start_hub(&mut hosts, &dir_a, 7447);
    start_spoke(
        &mut hosts,
        &dir_b,
        &run_id,
        &hub,
        &bridge::bundle_path(&dir_a),
    );
    spawn(
        &mut hosts.b,
        "actor-1",
        &[
            "role",
            "actor",
            "--run-dir",
            path(&dir_b),
            "--run-id",
            &run_id,
            "--actor-idx",
            "1",
        ],
    );
    // The remote actor is there before the first round, as a local one would be.
    wait_for_log(&hosts.a, "bridge", "remote actor 1 joined", JOIN_LIMIT);
    spawn(
        &mut hosts.a,
        "learner",
        &[
            "role",
            "learner",
            "--run-dir",
            path(&dir_a),
            "--stop-on-eval",
            "off",
        ],
    );
    spawn(
        &mut hosts.a,
        "actor-0",
        &[
            "role",
            "actor",
            "--run-dir",
            path(&dir_a),
            "--actor-idx",
            "0",
        ],
    );
    SplitRun {
        root,
        hosts,
        dir_a,
        args,
    }
}

/// Runs `train --backend local ARGS` in `root/local` (ARGS with `--stop-on-eval off`, as the run
/// across hosts had; a lock-step flag dropped: the local backend always is) and asserts that the run across hosts in `dir` logged
/// the same episodes, with actor `remote` (on the other host) among them; returns them.
fn assert_equals_the_local_backend(
    root: &Path,
    dir: &Path,
    args: &[&str],
    remote: usize,
) -> Vec<serde_json::Value> {
    let local = root.join("local");
    let mut all = vec!["train", "--backend", "local", "--run-dir", path(&local)];
    all.extend(args.iter().filter(|a| **a != "--lockstep"));
    let out = fulcrum(&all);
    assert!(out.status.success(), "{}", text(&out.stderr));
    let (across, alone) = (
        episode_lines_without_time(dir),
        episode_lines_without_time(&local),
    );
    assert!(
        across.iter().any(|l| l["actor"] == remote),
        "{args:?}: the remote actor ran episodes"
    );
    assert_eq!(
        across, alone,
        "{args:?}: across hosts = the local backend, episode for episode"
    );
    across
}

/// Waits until the run in `dir` has logged `n` episodes.
fn wait_for_episodes(dir: &Path, n: usize) {
    let start = Instant::now();
    loop {
        let lines = fs::read_to_string(dir.join("episodes.jsonl"))
            .map(|t| t.lines().count())
            .unwrap_or(0);
        if lines >= n {
            return;
        }
        assert!(start.elapsed() < RUN_LIMIT, "only {lines} of {n} episodes");
        std::thread::sleep(Duration::from_millis(20));
    }
}

#[test]
fn a2c_with_one_actor_on_each_host_equals_the_local_backend() {
    let SplitRun {
        root,
        mut hosts,
        dir_a,
        args,
    } = split_a2c(1, "120");
    for name in ["learner", "actor-0", "bridge"] {
        expect_success(&mut hosts.a, name);
    }
    for name in ["actor-1", "bridge"] {
        expect_success(&mut hosts.b, name);
    }
    let hub_log = hosts.a.log("bridge");
    assert!(hub_log.contains("rejected 0"), "{hub_log}");
    assert!(hosts.b.log("bridge").contains("(QUIC with mutual TLS)"));
    let s = summary(&dir_a);
    assert_eq!(s["rejected_messages"], 0);
    assert_eq!(s["episodes"], 120);
    let links = &s["across_hosts"];
    assert_eq!(links["remote_actors_joined"], 1, "{s}");
    assert_eq!(links["remote_actors_lost"], 0, "{s}");
    assert_eq!(links["link_losses"], 0, "{s}");
    assert_eq!(links["rejected"], 0, "{s}");
    assert_eq!(links["dropped"], 0, "{s}");
    assert_eq!(links["bridge_starts"], 1, "{s}");
    let learner_lines = fs::read_to_string(dir_a.join("learner.jsonl")).expect("learner.jsonl");
    let last: serde_json::Value =
        serde_json::from_str(learner_lines.lines().last().expect("a line")).expect("JSON");
    // Read at most once a second while the run goes on: there, but possibly a second old.
    assert!(last["across_hosts"]["bridge_starts"] == 1, "{last}");

    let args: Vec<&str> = args.iter().map(String::as_str).collect();
    let across = assert_equals_the_local_backend(root.path(), &dir_a, &args, 1);
    assert_eq!(across.len(), 120);
    no_files_left(&hosts.a);
    no_files_left(&hosts.b);
}

#[test]
fn a_link_cut_for_three_seconds_mid_run_is_ridden_out() {
    let SplitRun {
        root: _root,
        mut hosts,
        dir_a,
        ..
    } = split_a2c(5, "400");
    wait_for_episodes(&dir_a, 40);
    let cut = Instant::now();
    let dev_a = hosts.a.device.clone();
    sh(Command::new("ip").args(["-n", &hosts.a.netns, "link", "set", &dev_a, "down"]));
    std::thread::sleep(Duration::from_secs(3));
    assert!(
        !dir_a.join("summary.json").exists(),
        "the run ended during the cut: cut earlier or give it a larger budget"
    );
    sh(Command::new("ip").args(["-n", &hosts.a.netns, "link", "set", &dev_a, "up"]));
    let healed = cut.elapsed();
    for name in ["learner", "actor-0", "bridge"] {
        expect_success(&mut hosts.a, name);
    }
    for name in ["actor-1", "bridge"] {
        expect_success(&mut hosts.b, name);
    }
    let s = summary(&dir_a);
    assert_eq!(s["episodes"], 400, "the run went on to its budget");
    assert_eq!(s["rejected_messages"], 0);
    // Shorter than the lease: nobody was declared gone.
    assert_eq!(s["across_hosts"]["link_losses"], 0, "{s}");
    assert_eq!(s["across_hosts"]["remote_actors_lost"], 0, "{s}");
    let eps = crate::distributed::episodes(&dir_a);
    assert!(eps.iter().any(|e| e.0 == 1), "the remote actor took part");
    let walls: Vec<f64> = fs::read_to_string(dir_a.join("episodes.jsonl"))
        .expect("episodes")
        .lines()
        .map(|l| {
            serde_json::from_str::<serde_json::Value>(l).expect("JSON")["wall_s"]
                .as_f64()
                .expect("wall_s")
        })
        .collect();
    let gap = walls.windows(2).map(|w| w[1] - w[0]).fold(0.0, f64::max);
    eprintln!(
        "link cut for {:.1} s; longest pause between two episodes {gap:.2} s; hub bridge: {}; actor host bridge: {}",
        healed.as_secs_f64(),
        hosts.a.log("bridge").lines().last().unwrap_or_default(),
        hosts.b.log("bridge").lines().last().unwrap_or_default()
    );
}

#[test]
fn when_the_actor_host_dies_the_run_completes_on_the_learners_host() {
    let SplitRun {
        root: _root,
        mut hosts,
        dir_a,
        ..
    } = split_a2c(6, "300");
    wait_for_episodes(&dir_a, 30);
    hosts.b.kill_all();
    for name in ["learner", "actor-0", "bridge"] {
        expect_success(&mut hosts.a, name);
    }
    let s = summary(&dir_a);
    assert_eq!(s["episodes"], 300, "the run went on with the actor left");
    assert_eq!(s["across_hosts"]["remote_actors_lost"], 1, "{s}");
    assert_eq!(s["across_hosts"]["link_losses"], 1, "{s}");
    let hub_log = hosts.a.log("bridge");
    assert!(hub_log.contains("remote actor 1 left"), "{hub_log}");
    let learner_log = hosts.a.log("learner");
    assert!(
        learner_log.contains("the barrier goes on without it"),
        "{learner_log}"
    );
    no_files_left(&hosts.a);
}

/// A run as a user starts it: `fulcrum train ARGS --listen ... --remote-actors R` on host a
/// (test `n`'s hosts), then, with a copy of its join bundle, `fulcrum join` on host b. With
/// `lose_every`, the hub's bridge drops every so many rollouts or gradients that come up
/// (`bridge::hub::LOSE_EVERY_VAR`), as a link torn down with messages in flight would.
struct UserRun {
    root: tempfile::TempDir,
    hosts: Hosts,
    dir_a: PathBuf,
    dir_b: PathBuf,
}

fn user_run(n: u8, args: &[&str], remote_actors: &str, lose_every: Option<&str>) -> UserRun {
    let root = tempfile::tempdir().expect("tempdir");
    let (dir_a, dir_b) = (root.path().join("a"), root.path().join("b"));
    let mut hosts = hosts(n, &root.path().join("logs"));
    if let Some(every) = lose_every {
        hosts.a.set_env(bridge::hub::LOSE_EVERY_VAR, every);
    }
    let hub = format!("{}:7447", hosts.a.address);
    let mut all = vec!["train", "--stop-on-eval", "off", "--run-dir", path(&dir_a)];
    all.extend_from_slice(args);
    all.extend(["--listen", &hub, "--remote-actors", remote_actors]);
    spawn(&mut hosts.a, "train", &all);
    let start = Instant::now();
    while !bridge::bundle_path(&dir_a).is_file() {
        assert!(
            start.elapsed() < JOIN_LIMIT,
            "no join bundle: {}",
            hosts.a.log("train")
        );
        std::thread::sleep(Duration::from_millis(50));
    }
    let bundle = root.path().join("join.bundle");
    fs::copy(bridge::bundle_path(&dir_a), &bundle).expect("the bundle travels");
    spawn(
        &mut hosts.b,
        "join",
        &["join", "--bundle", path(&bundle), "--run-dir", path(&dir_b)],
    );
    UserRun {
        root,
        hosts,
        dir_a,
        dir_b,
    }
}

#[test]
fn ddqn_with_its_actors_on_another_host_solves_as_a_user_starts_it_though_rollouts_are_lost() {
    // The learner's host: the replay server, the learner and a listening bridge; both actors
    // are expected from the other host, which has only the bundle. Its bridge drops every 25th
    // rollout: the replay server counts the gaps as consumed (more than the actors' slack is
    // lost), and an actor whose ack stalls sends its last rollout again. The budget is four times
    // the chapter's 500 episodes: asynchronous DDQN with rollouts dropped and a policy lag of ~50
    // learner steps solves within 500 on most runs, not all (one CI run ended at a trailing mean
    // of 174, greedy 257; one, 2026-12-24, at its then budget of 1 000 with the best params'
    // greedy 416); `--until-solved` ends the usual run long before.
    let UserRun {
        root: _root,
        mut hosts,
        dir_a,
        dir_b,
    } = user_run(
        2,
        &[
            "--algo",
            "ddqn",
            "--actors",
            "2",
            "--episodes",
            "2000",
            "--until-solved",
        ],
        "2",
        Some("25"),
    );
    wait_for_log(&hosts.a, "train", "fulcrum join", JOIN_LIMIT);
    expect_success(&mut hosts.a, "train");
    expect_success(&mut hosts.b, "join");
    let train_log = hosts.a.log("train");
    assert!(
        train_log.contains("every remote actor joined"),
        "{train_log}"
    );
    let join_log = hosts.b.log("join");
    assert!(join_log.contains("actors 0,1 run here"), "{join_log}");
    let s = summary(&dir_a);
    assert!(
        s["solved_episode"].as_u64().is_some(),
        "DDQN across hosts did not solve: {s}"
    );
    assert_eq!(s["rejected_messages"], 0);
    let (dropped, lost) = (
        s["across_hosts"]["dropped"].as_u64().expect("dropped"),
        s["messages_lost"].as_u64().expect("messages_lost"),
    );
    // More were lost than the two actors' slack (64 one-step rollouts each,
    // `rl::pacing::dqn_slack_rollouts`): without the gaps counted the run would have stalled.
    assert!(
        dropped > 2 * 64 && (1..=dropped).contains(&lost),
        "{dropped} rollouts dropped at the hub, {lost} counted as lost: {s}"
    );
    // The actor host's run directory: the hub's config, byte for byte, and its own logs.
    assert_eq!(
        fs::read(dir_b.join("config.toml")).expect("config"),
        fs::read(dir_a.join("config.toml")).expect("config")
    );
    for log in ["bridge.log", "actor-0.log", "actor-1.log"] {
        assert!(dir_b.join("logs").join(log).is_file(), "{log}");
    }
    no_files_left(&hosts.a);
    no_files_left(&hosts.b);
}

#[test]
fn with_messages_lost_reinforce_and_lockstep_runs_across_hosts_equal_the_local_backend() {
    // REINFORCE at its barrier; A3C, IMPALA (trajectories with their behaviour log-probabilities)
    // and DDQN (through the replay server beside the learner) in lock-step, whose actors on the
    // other host learn it from the hub with the config. The hub's bridge drops every few messages
    // that come up: each is sent again by its actor, whose wait stalls (in lock-step only the
    // last message is ever in flight), and the run stays equal.
    let cases: [(u8, &str, &[&str]); 4] = [
        (
            8,
            "4",
            &["--algo", "reinforce", "--actors", "2", "--episodes", "60"],
        ),
        (
            9,
            "15",
            &[
                "--algo",
                "a3c",
                "--actors",
                "2",
                "--episodes",
                "60",
                "--lockstep",
            ],
        ),
        (
            11,
            "30",
            &[
                "--algo",
                "impala",
                "--actors",
                "2",
                "--episodes",
                "60",
                "--lockstep",
            ],
        ),
        (
            10,
            "100",
            &[
                "--algo",
                "ddqn",
                "--actors",
                "1",
                "--episodes",
                "30",
                "--lockstep",
            ],
        ),
    ];
    for (n, lose_every, args) in cases {
        let mut all = vec!["--seed", "3"];
        all.extend_from_slice(args);
        let UserRun {
            root,
            mut hosts,
            dir_a,
            ..
        } = user_run(n, &all, "1", Some(lose_every));
        expect_success(&mut hosts.a, "train");
        expect_success(&mut hosts.b, "join");
        let s = summary(&dir_a);
        assert!(
            s["across_hosts"]["dropped"].as_u64() >= Some(1),
            "{args:?}: nothing was dropped: {s}"
        );
        assert_eq!(
            s["messages_lost"], 0,
            "{args:?}: every loss was made up for by a copy: {s}"
        );
        if args.contains(&"--lockstep") {
            let join_log = hosts.b.log("join");
            assert!(join_log.contains("in lock-step"), "{join_log}");
        }
        let at = args
            .iter()
            .position(|a| *a == "--actors")
            .expect("--actors");
        let remote: usize = args[at + 1].parse::<usize>().expect("a count") - 1;
        // `user_run` ended the run across hosts at its budget too.
        all.extend(["--stop-on-eval", "off"]);
        assert_equals_the_local_backend(root.path(), &dir_a, &all, remote);
        no_files_left(&hosts.a);
        no_files_left(&hosts.b);
    }
}

#[test]
fn a_peer_without_this_runs_certificate_is_refused() {
    let root = tempfile::tempdir().expect("tempdir");
    let (dir_a, dir_b) = (root.path().join("a"), root.path().join("b"));
    let run_id = prepare(&dir_a, &dir_b, &["--algo", "a2c", "--actors", "2"]);
    // Another run's hub, never started: its bundle holds another authority's certificates.
    let (other, other_b) = (root.path().join("other"), root.path().join("other-b"));
    prepare(&other, &other_b, &["--algo", "a2c", "--actors", "2"]);
    let mut hosts = hosts(3, &root.path().join("logs"));
    let hub = start_hub(&mut hosts, &dir_a, 7447);
    let foreign = root.path().join("foreign.bundle");
    {
        // This run's id and config, another authority: as a stolen or stale bundle would be.
        let dir = other.join("tls");
        bridge::tls::hub_identity(&dir, &run_id, &hosts.a.address).expect("identity");
        let mut bundle = bridge::tls::Bundle::read(&bridge::bundle_path(&dir_a)).expect("bundle");
        let theirs = bridge::tls::Bundle::of_hub(Some(&dir), &run_id, 0, &hub).expect("theirs");
        bundle.tls = theirs.tls;
        bundle.write(&foreign).expect("write");
    }
    for (name, extra) in [
        ("foreign-ca", vec!["--bundle", path(&foreign)]),
        ("plain-tcp", vec!["--insecure"]),
    ] {
        let mut args = vec![
            "role",
            "bridge",
            "--run-dir",
            path(&dir_b),
            "--run-id",
            &run_id,
            "--connect",
            &hub,
            "--connect-timeout",
            "3",
        ];
        args.extend(extra);
        spawn(&mut hosts.b, name, &args);
        let status = wait(&mut hosts.b, name, RUN_LIMIT);
        let log = hosts.b.log(name);
        assert_eq!(status.code(), Some(2), "{name}: {log}");
        assert!(
            log.contains(&format!("cannot reach the hub at {hub}")),
            "{name}: {log}"
        );
    }
    // `fulcrum join` with the foreign bundle: refused, and no run directory left behind.
    let joined = root.path().join("joined");
    spawn(
        &mut hosts.b,
        "join",
        &[
            "join",
            "--bundle",
            path(&foreign),
            "--run-dir",
            path(&joined),
            "--connect-timeout",
            "3",
        ],
    );
    let status = wait(&mut hosts.b, "join", RUN_LIMIT);
    let log = hosts.b.log("join");
    assert_eq!(status.code(), Some(2), "{log}");
    assert!(
        log.contains(&format!("cannot reach the hub at {hub}")),
        "{log}"
    );
    assert!(!joined.exists(), "a refused join leaves no run directory");
    // An unreachable hub: given up after the connect timeout, naming it.
    let nowhere = format!("{}:7448", hosts.a.address);
    spawn(
        &mut hosts.b,
        "nowhere",
        &[
            "join",
            &nowhere,
            "--bundle",
            path(&bridge::bundle_path(&dir_a)),
            "--run-dir",
            path(&joined),
            "--connect-timeout",
            "2",
        ],
    );
    let status = wait(&mut hosts.b, "nowhere", RUN_LIMIT);
    let log = hosts.b.log("nowhere");
    assert_eq!(status.code(), Some(2), "{log}");
    assert!(
        log.contains(&format!("cannot reach the hub at {nowhere} within 2 s")),
        "{log}"
    );
    let hub_log = hosts.a.log("bridge");
    assert!(!hub_log.contains("bridge joined"), "{hub_log}");
    // A bundle of another run is refused before anything is sent.
    let out = fulcrum(&[
        "role",
        "bridge",
        "--run-dir",
        path(&other_b),
        "--connect",
        &hub,
        "--bundle",
        path(&bridge::bundle_path(&dir_a)),
    ]);
    assert_eq!(out.status.code(), Some(2));
    assert!(
        text(&out.stderr).contains(&format!("join bundle of run {run_id}")),
        "{}",
        text(&out.stderr)
    );
}

#[test]
fn a_bridge_of_another_run_is_ignored() {
    let root = tempfile::tempdir().expect("tempdir");
    let (ours, ours_b) = (root.path().join("ours"), root.path().join("ours-b"));
    let (theirs, theirs_b) = (root.path().join("theirs"), root.path().join("theirs-b"));
    prepare(&ours, &ours_b, &["--algo", "a2c", "--actors", "2"]);
    let their_id = prepare(&theirs, &theirs_b, &["--algo", "a2c", "--actors", "2"]);
    let mut hosts = hosts(4, &root.path().join("logs"));
    // Plain TCP on both sides, so the link itself is up: only the run's keys keep them apart.
    let hub = format!("{}:7447", hosts.a.address);
    spawn(
        &mut hosts.a,
        "bridge",
        &[
            "role",
            "bridge",
            "--run-dir",
            path(&ours),
            "--listen",
            &hub,
            "--insecure",
        ],
    );
    wait_for_log(&hosts.a, "bridge", "bridge listening", JOIN_LIMIT);
    spawn(
        &mut hosts.b,
        "bridge",
        &[
            "role",
            "bridge",
            "--run-dir",
            path(&theirs_b),
            "--run-id",
            &their_id,
            "--connect",
            &hub,
            "--insecure",
        ],
    );
    spawn(
        &mut hosts.b,
        "actor-1",
        &[
            "role",
            "actor",
            "--run-dir",
            path(&theirs_b),
            "--run-id",
            &their_id,
            "--actor-idx",
            "1",
        ],
    );
    wait_for_log(&hosts.b, "bridge", "connected to the hub", JOIN_LIMIT);
    wait_for_log(&hosts.b, "bridge", "actor 1 is alive here", JOIN_LIMIT);
    // Its token and its bridge's are declared; give them time to arrive if they were going to.
    std::thread::sleep(Duration::from_secs(2));
    let hub_log = hosts.a.log("bridge");
    assert!(hub_log.contains("(plain TCP, --insecure)"), "{hub_log}");
    assert!(
        !hub_log.contains("joined"),
        "another run's bridge met this one: {hub_log}"
    );
}

#[test]
fn a_killed_bridge_is_restarted_by_its_supervisor_and_the_run_completes() {
    let UserRun {
        root: _root,
        mut hosts,
        dir_a,
        dir_b,
    } = user_run(
        7,
        &["--algo", "a2c", "--actors", "2", "--episodes", "400"],
        "1",
        None,
    );
    wait_for_episodes(&dir_a, 40);
    // SIGKILL the actor host's bridge (the join's child), as a crash would.
    let killed = Command::new("pkill")
        .args([
            "-KILL",
            "-f",
            &format!("role bridge --run-dir {}", path(&dir_b)),
        ])
        .status()
        .expect("pkill runs");
    assert!(killed.success(), "no bridge process to kill");
    expect_success(&mut hosts.a, "train");
    expect_success(&mut hosts.b, "join");
    let s = summary(&dir_a);
    assert_eq!(s["episodes"], 400, "the run went on to its budget");
    let hub_log = fs::read_to_string(dir_a.join("logs/bridge.log")).expect("hub log");
    let spoke_log = fs::read_to_string(dir_b.join("logs/bridge.log")).expect("bridge log");
    let actor_log = fs::read_to_string(dir_b.join("logs/actor-1.log")).expect("actor log");
    // Over QUIC a killed peer is noticed at the lease's end, maybe after its restarted bridge
    // announced the actor again: the actor's proxy then stays, and only the link is lost.
    assert_eq!(
        s["across_hosts"]["link_losses"], 1,
        "{s}\n{hub_log}\n{spoke_log}\n{actor_log}"
    );
    let join_log = hosts.b.log("join");
    let bridge_log = fs::read_to_string(dir_b.join("logs/bridge.log")).expect("bridge log");
    assert!(
        join_log.contains("starting it again")
            || bridge_log.matches("connected to the hub").count() >= 2,
        "the bridge was not restarted: {join_log}\n{bridge_log}"
    );
    assert_eq!(
        bridge_log.matches("connected to the hub").count(),
        2,
        "{bridge_log}"
    );
    let eps = crate::distributed::episodes(&dir_a);
    let last_quarter = &eps[300..];
    assert!(
        last_quarter.iter().any(|e| e.0 == 1),
        "the remote actor came back after its bridge's restart"
    );
}

#[test]
fn bench_bridge_measures_every_message_case_on_one_host_and_across_two() {
    let out = fulcrum(&["bench", "bridge", "--parts", "messages", "--seconds", "0.2"]);
    assert!(out.status.success(), "{}", text(&out.stderr));
    let stdout = text(&out.stdout);
    let lines: Vec<&str> = stdout
        .lines()
        .filter(|l| l.starts_with("bench bridge "))
        .collect();
    // Five cases (rollouts of 32 and 256 records, params to 1 and 4 readers, the gradient round
    // trip), each on shared memory, over QUIC and over TCP.
    assert_eq!(lines.len(), 15, "{stdout}");
    let field = |line: &str, key: &str| -> f64 {
        line.split_whitespace()
            .find_map(|kv| kv.strip_prefix(&format!("{key}=")))
            .unwrap_or_else(|| panic!("no {key} in {line}"))
            .parse()
            .unwrap_or_else(|e| panic!("{key} in {line}: {e}"))
    };
    for line in &lines {
        let across = !line.contains("link=shared_memory");
        if line.contains(" rollouts ") {
            assert!(field(line, "messages_sent") > 0.0, "{line}");
            if !across {
                // On one host no message is lost. (Across hosts a flood can overflow the
                // learner's buffer, and has once stopped delivering part-way: docs/across-hosts.md;
                // the line says how much arrived.)
                assert_eq!(field(line, "delivered"), 1.0, "{line}");
            }
        } else if line.contains(" params ") {
            assert!(field(line, "samples") > 0.0, "{line}");
            assert!(field(line, "p50_us") > 0.0, "{line}");
        } else {
            assert!(field(line, "round_trips") > 0.0, "{line}");
        }
        if across {
            // Every message through the bridges passed the hub's checks.
            assert_eq!(field(line, "hub_rejected"), 0.0, "{line}");
        }
    }
}

#[test]
fn a_hub_whose_remote_actors_never_join_gives_up_at_the_connect_timeout_naming_them() {
    // It once waited 604 s ("0 of 1 joined") with --connect-timeout 10.
    let root = tempfile::tempdir().expect("tempdir");
    let mut hosts = hosts(12, &root.path().join("logs"));
    let dir = root.path().join("a");
    let hub = format!("{}:7447", hosts.a.address);
    let start = Instant::now();
    spawn(
        &mut hosts.a,
        "train",
        &[
            "train",
            "--run-dir",
            path(&dir),
            "--listen",
            &hub,
            "--remote-actors",
            "1",
            "--connect-timeout",
            "3",
        ],
    );
    let status = wait(&mut hosts.a, "train", JOIN_LIMIT);
    let log = hosts.a.log("train");
    assert_eq!(status.code(), Some(2), "{log}");
    assert!(
        log.contains("0 of 1 remote actors of")
            && log.contains("joined in 3 s (--connect-timeout); never came: actor 1"),
        "{log}"
    );
    // The wait ended at the timeout, not minutes later (generous for a loaded machine).
    assert!(
        start.elapsed() < Duration::from_secs(60),
        "{:?}",
        start.elapsed()
    );
    no_files_left(&hosts.a);

    // Ctrl-C while it waits: an interrupt (130), saying what happened; it once exited 2 with
    // "the learner ended without writing its summary".
    let dir = root.path().join("b");
    spawn(
        &mut hosts.a,
        "waiting",
        &[
            "train",
            "--run-dir",
            path(&dir),
            "--listen",
            &hub,
            "--remote-actors",
            "1",
        ],
    );
    wait_for_log(&hosts.a, "waiting", "fulcrum join", JOIN_LIMIT);
    hosts.a.interrupt("waiting").expect("SIGINT");
    let status = wait(&mut hosts.a, "waiting", JOIN_LIMIT);
    let log = hosts.a.log("waiting");
    assert_eq!(status.code(), Some(130), "{log}");
    assert!(
        log.contains("interrupted while waiting for the remote actors")
            && log.contains("0 of 1 joined")
            && !log.contains("without writing its summary"),
        "{log}"
    );
    no_files_left(&hosts.a);
}
