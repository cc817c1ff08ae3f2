//! The `fulcrum` command line, run as a user runs it.

use crate::{fulcrum, text};
use std::fs;

#[test]
fn parity_reproduces_gymnasium_bit_exactly() {
    let file = super::reference_file();
    let out = fulcrum(&["parity", file.to_str().expect("utf-8 path")]);
    assert!(out.status.success(), "{}", text(&out.stderr));
    assert_eq!(
        text(&out.stdout).trim(),
        "parity: episodes=54 steps=2789 max_ulp=0 flag_mismatches=0 reset_mismatches=0"
    );
}

#[test]
fn parity_reads_the_env_from_the_file_and_reproduces_acrobot_and_mountain_car() {
    for (file, line) in [
        (
            "acrobot_v1_trajectories.jsonl",
            "parity: env=Acrobot-v1 episodes=9 steps=3262 max_ulp=0 flag_mismatches=0 reset_mismatches=0 reset_obs_ulp1=0",
        ),
        (
            "mountaincar_v0_trajectories.jsonl",
            "parity: env=MountainCar-v0 episodes=9 steps=1559 max_ulp=0 flag_mismatches=0 reset_mismatches=0",
        ),
        (
            "pendulum_v1_trajectories.jsonl",
            "parity: env=Pendulum-v1 episodes=10 steps=2000 max_ulp=0 flag_mismatches=0 reset_mismatches=0",
        ),
        (
            "mountaincarcontinuous_v0_trajectories.jsonl",
            "parity: env=MountainCarContinuous-v0 episodes=7 steps=4329 max_ulp=0 flag_mismatches=0 reset_mismatches=0",
        ),
    ] {
        let path = crate::repo_root().join("tests/data").join(file);
        let out = fulcrum(&["parity", path.to_str().expect("utf-8 path")]);
        assert!(out.status.success(), "{file}: {}", text(&out.stderr));
        assert_eq!(text(&out.stdout).trim(), line);
    }
}

#[test]
fn parity_fails_on_a_wrong_record_and_names_malformed_fields() {
    let dir = tempfile::tempdir().expect("temp dir");
    let original = fs::read_to_string(super::reference_file()).expect("reference file");
    let mut lines: Vec<String> = original.lines().map(str::to_owned).collect();

    // A record whose action was flipped at step 0 no longer matches the dynamics.
    let mut episode: serde_json::Value = serde_json::from_str(&lines[1]).expect("json");
    let a = episode["steps"][0]["a"].as_u64().expect("action");
    episode["steps"][0]["a"] = (1 - a).into();
    let wrong = dir.path().join("wrong.jsonl");
    fs::write(&wrong, format!("{}\n{}\n", lines[0], episode)).expect("write");
    let out = fulcrum(&["parity", wrong.to_str().expect("utf-8")]);
    assert_eq!(out.status.code(), Some(1), "{}", text(&out.stderr));
    assert!(text(&out.stdout).starts_with("parity: episodes=1 "));
    assert!(
        text(&out.stderr).contains("first mismatch"),
        "{}",
        text(&out.stderr)
    );

    // A malformed field is an error naming the line and the field.
    lines[3] = lines[3].replacen("\"seed\":", "\"seed\":\"three\",\"was\":", 1);
    let malformed = dir.path().join("malformed.jsonl");
    fs::write(&malformed, lines[..5].join("\n")).expect("write");
    let out = fulcrum(&["parity", malformed.to_str().expect("utf-8")]);
    assert_eq!(out.status.code(), Some(2));
    let stderr = text(&out.stderr);
    assert!(
        stderr.contains("line 4") && stderr.contains("seed"),
        "{stderr}"
    );

    let out = fulcrum(&["parity", "/nonexistent/reference.jsonl"]);
    assert_eq!(out.status.code(), Some(2));
    assert!(text(&out.stderr).contains("cannot read reference file"));
}

#[test]
fn bench_prints_machine_readable_lines() {
    let out = fulcrum(&["bench", "env", "--seconds", "0.03"]);
    assert!(out.status.success(), "{}", text(&out.stderr));
    let stdout = text(&out.stdout);
    for case in ["bench env single ", "bench env batch64 "] {
        let line = stdout
            .lines()
            .find(|l| l.starts_with(case))
            .unwrap_or_else(|| panic!("no {case:?} line in {stdout}"));
        let rate: f64 = line
            .split_whitespace()
            .find_map(|kv| kv.strip_prefix("steps_per_s="))
            .expect("steps_per_s field")
            .parse()
            .expect("a number");
        assert!(rate > 0.0);
    }
    let out = fulcrum(&["bench", "env", "--seconds", "-1"]);
    assert_eq!(out.status.code(), Some(2));
    assert!(text(&out.stderr).contains("--seconds"));
}

/// The number after `key` (which ends in `=`) in a machine-readable bench line.
fn field(line: &str, key: &str) -> f64 {
    line.split_whitespace()
        .find_map(|kv| kv.strip_prefix(key))
        .unwrap_or_else(|| panic!("no {key} in {line}"))
        .parse()
        .expect("a number")
}

#[test]
fn bench_scaling_prints_costs_runs_and_the_model() {
    let out = fulcrum(&[
        "bench",
        "scaling",
        "--algos",
        "a2c",
        "--actors",
        "1",
        "--modes",
        "thread",
        "--envs-per-actor",
        "16",
        "--seconds",
        "0.03",
    ]);
    assert!(out.status.success(), "{}", text(&out.stderr));
    let stdout = text(&out.stdout);
    let value = |prefix: &str, key: &str| -> f64 {
        let line = stdout
            .lines()
            .find(|l| l.starts_with(prefix) && l.contains(key))
            .unwrap_or_else(|| panic!("no {prefix:?} line with {key} in {stdout}"));
        field(line, key)
    };
    assert!(value("bench scaling cost algo=a2c", "actor_env_steps_per_s=") > 0.0);
    assert!(value("bench scaling cost algo=a2c", "learner_steps_per_s=") > 0.0);
    let run = "bench scaling run algo=a2c hidden=32 mode=thread actors=1 envs_per_actor=16";
    assert!(value(run, "env_steps_per_s=") > 0.0);
    let cpu = value(run, "cpu_util=");
    assert!(cpu > 0.0 && cpu <= 1.05, "{cpu}");
    assert!(
        value(
            "bench scaling model algo=a2c hidden=32 envs_per_actor=16 cores=64",
            "predicted_env_steps_per_s="
        ) > 0.0
    );
    for (args, needle) in [
        (&["--algos", "reinforce"][..], "not REINFORCE"),
        (&["--actors", "0"][..], "--actors"),
        (&["--modes", "fiber"][..], "--modes"),
    ] {
        let mut all = vec!["bench", "scaling"];
        all.extend_from_slice(args);
        let out = fulcrum(&all);
        assert_eq!(out.status.code(), Some(2), "{args:?}");
        assert!(
            text(&out.stderr).contains(needle),
            "{args:?}: {}",
            text(&out.stderr)
        );
    }
}

/// Files in /dev/shm whose names start with `prefix`.
fn shm_files_starting_with(prefix: &str) -> Vec<String> {
    fs::read_dir("/dev/shm")
        .expect("/dev/shm")
        .flatten()
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .filter(|n| n.starts_with(prefix))
        .collect()
}

/// Processes whose command line mentions `needle` (peers of a benchmark name their run in it).
fn processes_mentioning(needle: &str) -> Vec<String> {
    fs::read_dir("/proc")
        .expect("/proc")
        .flatten()
        .filter_map(|e| fs::read(e.path().join("cmdline")).ok())
        .map(|c| String::from_utf8_lossy(&c).replace('\0', " "))
        .filter(|c| c.contains(needle))
        .collect()
}

#[test]
fn a_bench_peer_whose_driver_is_gone_gives_up_and_removes_the_runs_files() {
    // No process has this pid, so the peer's parent (this test) is not its driver.
    let run = format!("bench-{}-lone", std::process::id());
    let mut child = std::process::Command::new(env!("CARGO_BIN_EXE_fulcrum"))
        .args(["bench-peer", "rollout-reader", "--run-id", &run])
        .args(["--driver-pid", "4294967295"])
        .env("RUST_LOG", "warn")
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .expect("spawn");
    let started = std::time::Instant::now();
    while child.try_wait().expect("try_wait").is_none() {
        // A watchdog: the peer gives up within ~50 ms; the limit only has to outlast a loaded CI.
        if started.elapsed() > std::time::Duration::from_secs(120) {
            let _ = child.kill();
            panic!("the peer still waits for a driver that is gone, after 120 s");
        }
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
    let out = child.wait_with_output().expect("wait");
    assert_eq!(out.status.code(), Some(2), "{}", text(&out.stderr));
    assert!(
        text(&out.stderr).contains("the benchmark's driver (pid 4294967295) is gone"),
        "{}",
        text(&out.stderr)
    );
    let left = shm_files_starting_with(&format!("fulcrum_{run}_"));
    assert!(left.is_empty(), "{left:?}");
}

#[test]
fn an_interrupted_bench_ipc_stops_its_peers_names_the_case_and_cleans_up() {
    use std::io::BufRead;
    use std::os::unix::process::CommandExt;
    // In its own process group, so that SIGINT to the group reaches the driver and its peers as
    // a Ctrl-C at a terminal does.
    let mut child = std::process::Command::new(env!("CARGO_BIN_EXE_fulcrum"))
        .args(["bench", "ipc", "--seconds", "0.3"])
        .env("RUST_LOG", "warn")
        .process_group(0)
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .expect("spawn");
    let pid = child.id();
    let prefix = format!("bench-{pid}-");
    let stdout = child.stdout.take().expect("stdout");
    let (tx, lines) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        for line in std::io::BufReader::new(stdout)
            .lines()
            .map_while(Result::ok)
        {
            let _ = tx.send(line);
        }
    });
    // Two figures printed: the third case (rollouts of 32 between processes) is under way.
    for _ in 0..2 {
        lines
            .recv_timeout(std::time::Duration::from_secs(300))
            .expect("a figure within five minutes");
    }
    // Interrupted while a peer process of its is running (the case starts with its memcpy
    // baseline, then spawns the peer).
    let looking = std::time::Instant::now();
    while processes_mentioning(&prefix).is_empty() {
        assert!(
            looking.elapsed() < std::time::Duration::from_secs(120),
            "no peer of the bench found to interrupt"
        );
        std::thread::sleep(std::time::Duration::from_millis(10));
    }
    // SAFETY: kill(2) on the process group of the child we spawned.
    unsafe {
        libc::kill(-(pid as libc::pid_t), libc::SIGINT);
    }
    let out = child.wait_with_output().expect("wait");
    assert_eq!(out.status.code(), Some(2), "{}", text(&out.stderr));
    assert!(
        text(&out.stderr).contains(&format!("interrupted during case {prefix}")),
        "{}",
        text(&out.stderr)
    );
    // The peers were stopped by the driver, not killed by the signal, and nothing is left.
    assert!(
        !text(&out.stderr).contains("peer failed"),
        "{}",
        text(&out.stderr)
    );
    assert_eq!(processes_mentioning(&prefix), Vec::<String>::new());
    let left = shm_files_starting_with(&format!("fulcrum_{prefix}"));
    assert!(left.is_empty(), "{left:?}");
}

#[test]
fn bench_ipc_measures_processes_threads_and_memcpy_and_cleans_up() {
    let child = std::process::Command::new(env!("CARGO_BIN_EXE_fulcrum"))
        .args(["bench", "ipc", "--seconds", "0.05"])
        .env("RUST_LOG", "warn")
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .expect("spawn");
    let prefix = format!("fulcrum_bench-{}-", child.id());
    let out = child.wait_with_output().expect("wait");
    assert!(out.status.success(), "{}", text(&out.stderr));
    let stdout = text(&out.stdout);
    for size in [1, 32, 256] {
        for mode in ["process", "thread"] {
            let case = format!("bench ipc rollout size={size} mode={mode} ");
            let line = stdout
                .lines()
                .find(|l| l.starts_with(&case))
                .unwrap_or_else(|| panic!("no {case:?} line in {stdout}"));
            assert!(field(line, "transitions_per_s=") > 0.0, "{line}");
            assert!(field(line, "memcpy_transitions_per_s=") > 0.0, "{line}");
        }
    }
    let params: Vec<&str> = stdout
        .lines()
        .filter(|l| l.starts_with("bench ipc params "))
        .collect();
    // Idle readers at 3 sizes, readers at a barrier at hidden 64; 1, 4, 8 readers; 2 modes.
    assert_eq!(params.len(), (3 + 1) * 3 * 2, "{stdout}");
    for line in &params {
        assert!(field(line, "samples=") > 0.0, "{line}");
        assert!(field(line, "p99_us=") >= field(line, "p50_us="), "{line}");
    }
    assert_eq!(
        params
            .iter()
            .filter(|l| l.contains(" readers_are=at_barrier "))
            .count(),
        3 * 2,
        "{stdout}"
    );
    let gradients: Vec<&str> = stdout
        .lines()
        .filter(|l| l.starts_with("bench ipc gradient "))
        .collect();
    assert_eq!(gradients.len(), 3 * 2, "{stdout}");
    for line in gradients {
        // The echo answered the warm-up's gradient too; a round trip moves (at least) the
        // bytes memcpy_rtt copies, so it cannot beat it.
        assert!(field(line, "round_trips=") > 0.0, "{line}");
        assert!(
            field(line, "answered=") > field(line, "round_trips="),
            "{line}"
        );
        assert!(
            field(line, "rtt_p50_us=") > field(line, "memcpy_rtt_us="),
            "{line}"
        );
        assert!(
            field(line, "rtt_p99_us=") >= field(line, "rtt_p50_us="),
            "{line}"
        );
    }
    // Its runs (named after its pid) leave nothing in shared memory.
    let left = shm_files_starting_with(&prefix);
    assert!(left.is_empty(), "{left:?}");
}

#[test]
fn reproduce_reuses_its_own_finished_runs_and_refuses_another_configs() {
    let dir = tempfile::tempdir().expect("tempdir");
    let out = dir.path().join("repro");
    let out_text = out.to_string_lossy().into_owned();
    let grid = [
        "reproduce",
        "--algos",
        "reinforce",
        "--hidden",
        "24",
        "--seeds",
        "2",
        "--episodes",
        "5",
        "--out",
        &out_text,
    ];
    let first = fulcrum(&grid);
    assert!(first.status.success(), "{}", text(&first.stderr));
    let summary = out.join("runs/reinforce-paper-h24-s1/summary.json");
    let written = fs::read(&summary).expect("a finished run");
    // The same grid again: the finished runs are reused as they are.
    let again = fulcrum(&grid);
    assert!(again.status.success(), "{}", text(&again.stderr));
    assert_eq!(fs::read(&summary).expect("still there"), written);
    // Another config over the same directory: refused before any run, nothing overwritten.
    let config = dir.path().join("lr.toml");
    fs::write(&config, "[optim]\nlr = 0.05\n").expect("write");
    let config_text = config.to_string_lossy().into_owned();
    let mut other = grid.to_vec();
    other.extend(["--config", &config_text]);
    let refused = fulcrum(&other);
    assert_eq!(refused.status.code(), Some(2), "{}", text(&refused.stderr));
    assert!(
        text(&refused.stderr).contains("holds a finished run of another config"),
        "{}",
        text(&refused.stderr)
    );
    assert_eq!(fs::read(&summary).expect("still there"), written);
    // Another set of seeds beside them: --seed-base 7 with --seeds 2 runs seeds 7 and 8.
    let mut held_out = grid.to_vec();
    held_out.extend(["--seed-base", "7"]);
    let third = fulcrum(&held_out);
    assert!(third.status.success(), "{}", text(&third.stderr));
    for seed in [7, 8] {
        let dir = out.join(format!("runs/reinforce-paper-h24-s{seed}"));
        let s: serde_json::Value =
            serde_json::from_str(&fs::read_to_string(dir.join("summary.json")).expect("run"))
                .expect("json");
        assert_eq!(s["seed"], seed);
    }
}

#[test]
fn a_sweep_runs_each_point_on_its_seeds_reuses_finished_runs_and_refuses_bad_files() {
    let dir = tempfile::tempdir().expect("tempdir");
    let (file, out) = (dir.path().join("grid.toml"), dir.path().join("sweep"));
    let (file_text, out_text) = (
        file.to_string_lossy().into_owned(),
        out.to_string_lossy().into_owned(),
    );
    let grid = "[base]\nalgo = \"reinforce\"\nhidden = 24\nepisodes = 5\n[axes]\n\"optim.lr\" = [0.001, 0.002]\n";
    fs::write(&file, grid).expect("write");
    let sweep = |extra: &[&str]| {
        let mut args = vec!["sweep", &file_text, "--seeds", "2", "--out", &out_text];
        args.extend(extra);
        fulcrum(&args)
    };
    let first = sweep(&[]);
    assert!(first.status.success(), "{}", text(&first.stderr));
    let table = text(&first.stdout);
    assert!(table.contains("2 points, seeds 0–1"), "{table}");
    for label in ["| 1 | optim.lr=0.001 | ", "| 2 | optim.lr=0.002 | "] {
        assert!(table.contains(label), "{table}");
    }
    assert!(table.contains("sweep: 4 runs (0 reused)"), "{table}");
    let csv = fs::read_to_string(out.join("sweep.csv")).expect("sweep.csv");
    assert_eq!(csv.lines().count(), 3, "{csv}");
    let md = fs::read_to_string(out.join("sweep.md")).expect("sweep.md");
    assert!(table.starts_with(&md), "{md}\n---\n{table}");
    // Each point's runs are its seeds, of its config.
    let summary = out.join("runs/optim.lr=0.002-s1/summary.json");
    let written = fs::read(&summary).expect("a finished run");
    let s: serde_json::Value = serde_json::from_slice(&written).expect("json");
    assert_eq!(
        (s["seed"].as_u64(), s["algo"].as_str()),
        (Some(1), Some("reinforce"))
    );
    let config =
        fs::read_to_string(out.join("runs/optim.lr=0.002-s1/config.toml")).expect("config");
    assert!(config.contains("lr = 0.002"), "{config}");
    // The point's config file is one `train --config` takes.
    let point = out.join("configs/optim.lr=0.002.toml");
    let run = dir.path().join("run");
    let trained = fulcrum(&[
        "train",
        "--backend",
        "local",
        "--seed",
        "1",
        "--no-tensorboard",
        "--stop-on-eval",
        "off",
        "--config",
        &point.to_string_lossy(),
        "--run-dir",
        &run.to_string_lossy(),
    ]);
    assert!(trained.status.success(), "{}", text(&trained.stderr));
    assert_eq!(
        fs::read_to_string(run.join("episodes.jsonl"))
            .expect("episodes")
            .lines()
            .map(|l| l.split("\"wall_s\"").next().unwrap_or("").to_owned())
            .collect::<Vec<_>>(),
        fs::read_to_string(out.join("runs/optim.lr=0.002-s1/episodes.jsonl"))
            .expect("episodes")
            .lines()
            .map(|l| l.split("\"wall_s\"").next().unwrap_or("").to_owned())
            .collect::<Vec<_>>(),
        "the same config and seed give the same episodes"
    );
    // Again, with one more value on the axis: only the new point runs.
    fs::write(&file, grid.replace("0.002]", "0.002, 0.004]")).expect("write");
    let grown = sweep(&["--rank-by", "final"]);
    assert!(grown.status.success(), "{}", text(&grown.stderr));
    assert!(
        text(&grown.stdout).contains("sweep: 6 runs (4 reused)"),
        "{}",
        text(&grown.stdout)
    );
    assert_eq!(fs::read(&summary).expect("still there"), written);
    // Chosen points on other seeds: point 3 on seeds 7 and 8.
    let chosen = sweep(&["--points", "3", "--seed-base", "7"]);
    assert!(chosen.status.success(), "{}", text(&chosen.stderr));
    assert!(
        text(&chosen.stdout).contains("1 points, seeds 7–8"),
        "{}",
        text(&chosen.stdout)
    );
    assert!(out.join("runs/optim.lr=0.004-s8/summary.json").is_file());
    assert!(!out.join("runs/optim.lr=0.001-s8").exists());
    // Refused before any run, naming the problem.
    let bad = |grid: &str, extra: &[&str], needle: &str| {
        fs::write(&file, grid).expect("write");
        let refused = sweep(extra);
        assert_eq!(
            refused.status.code(),
            Some(2),
            "{grid}: {}",
            text(&refused.stderr)
        );
        assert!(
            text(&refused.stderr).contains(needle),
            "{grid}: {}",
            text(&refused.stderr)
        );
    };
    bad("[axes]\n\"optim.lr\" = 0.1\n", &[], "not a list of values");
    bad(
        "[axes]\n\"optim.lr\" = [-0.1]\n",
        &[],
        "sweep point 1 (optim.lr=-0.1)",
    );
    bad("[axes]\n\"dqn.batch\" = [3]\n", &[], "batch");
    bad(
        "[base]\nalgo = \"a2c\"\n[[variants]]\nname = \"a\"\n[[variants]]\nname = \"b\"\nalgo = \"a2c\"\n",
        &[],
        "sweep points 1 (a) and 2 (b) are the same config",
    );
    bad(grid, &["--points", "3"], "--points 3: ");
    bad(
        grid,
        &["--until-solved", "--rank-by", "mean"],
        "--rank-by mean needs every run to its budget",
    );
    // A finished run of another config where a point's run would go: refused, kept.
    bad(
        &grid.replace("episodes = 5", "episodes = 6"),
        &[],
        "holds a finished run of another config",
    );
    assert_eq!(fs::read(&summary).expect("still there"), written);
}

#[test]
fn bench_solve_refuses_a_bad_config_file_by_name_before_any_run() {
    let dir = tempfile::tempdir().expect("tempdir");
    let bad = dir.path().join("bad.toml");
    fs::write(&bad, "[dqn]\nbatch_size = \"x\"\n").expect("write");
    let missing = dir.path().join("missing.toml");
    for (file, needle) in [
        (&bad, "dqn.batch_size"),
        (&missing, "cannot read config file"),
    ] {
        let path = file.to_string_lossy().into_owned();
        let out = fulcrum(&[
            "bench", "solve", "--algos", "dqn", "--seeds", "1", "--config", &path,
        ]);
        assert_eq!(out.status.code(), Some(2), "{}", text(&out.stderr));
        let stderr = text(&out.stderr);
        assert!(
            stderr.contains(needle) && stderr.contains(&path),
            "{stderr}"
        );
        // Refused up front: no run was started, so nothing was printed.
        assert!(text(&out.stdout).is_empty(), "{}", text(&out.stdout));
    }
}

#[test]
fn bench_solve_runs_train_and_prints_a_line_per_run_and_a_summary() {
    // One short case end to end: the bench's own arguments to `train` must be ones it accepts.
    let out = fulcrum(&[
        "bench",
        "solve",
        "--algos",
        "a2c",
        "--seeds",
        "1",
        "--backends",
        "local",
    ]);
    let stdout = text(&out.stdout);
    assert!(out.status.success(), "{}\n{stdout}", text(&out.stderr));
    assert!(
        stdout.contains("solve env=cartpole algo=a2c backend=local hidden=32 seed=0 solved=")
            && stdout.contains("solve env=cartpole algo=a2c backend=local hidden=32 seeds=1 "),
        "{stdout}"
    );
}

/// Runs `fulcrum args` with its standard output a pipe whose reader is already gone (`| head`
/// that has had its lines).
fn with_stdout_closed(args: &[&str]) -> std::process::Output {
    use std::process::{Command, Stdio};
    let mut child = Command::new(env!("CARGO_BIN_EXE_fulcrum"))
        .args(args)
        .env("RUST_LOG", "warn")
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("fulcrum runs");
    drop(child.stdout.take());
    child.wait_with_output().expect("wait")
}

#[test]
fn a_closed_standard_output_is_not_an_error() {
    // It panicked (exit 101) on the first line it could not write.
    let file = super::reference_file();
    let out = with_stdout_closed(&["parity", file.to_str().expect("utf-8 path")]);
    assert_eq!(out.status.code(), Some(0), "{}", text(&out.stderr));
    assert!(
        !text(&out.stderr).contains("panicked"),
        "{}",
        text(&out.stderr)
    );
    // A run goes on to its end and writes its files.
    let dir = tempfile::tempdir().expect("tempdir");
    let run = dir.path().join("run");
    let run_arg = run.to_str().expect("utf-8 path");
    let out = with_stdout_closed(&[
        "train",
        "--backend",
        "local",
        "--algo",
        "a2c",
        "--episodes",
        "5",
        "--run-dir",
        run_arg,
    ]);
    assert_eq!(out.status.code(), Some(0), "{}", text(&out.stderr));
    assert!(run.join("summary.json").is_file());
    let out = with_stdout_closed(&["report", run_arg, "--out", run_arg]);
    assert_eq!(out.status.code(), Some(0), "{}", text(&out.stderr));
    assert!(run.join("table.md").is_file());
    // A second report into the same directory is refused, the first one left as it was.
    let table = fs::read(run.join("table.md")).expect("the table");
    let again = fulcrum(&["report", run_arg, "--out", run_arg]);
    assert_eq!(again.status.code(), Some(2), "{}", text(&again.stderr));
    assert!(
        text(&again.stderr).contains("holds a report already")
            && text(&again.stderr).contains("nothing is overwritten"),
        "{}",
        text(&again.stderr)
    );
    assert_eq!(fs::read(run.join("table.md")).expect("the table"), table);
}

#[test]
fn each_role_binary_describes_itself_and_shows_only_the_flags_it_reads() {
    let help = |bin: &str| {
        let out = std::process::Command::new(bin)
            .arg("--help")
            .output()
            .expect("runs");
        assert!(out.status.success(), "{bin}: {}", text(&out.stderr));
        text(&out.stdout)
    };
    // (binary, its description's start, flags it reads, flags it does not)
    let cases = [
        (
            env!("CARGO_BIN_EXE_actor"),
            "One actor of a run",
            &[
                "--actor-idx",
                "--lockstep",
                "--connect-timeout",
                "--restart",
            ][..],
            &["--checkpoint-every", "--until-solved"][..],
        ),
        (
            env!("CARGO_BIN_EXE_learner"),
            "The learner of a run",
            &["--checkpoint-every", "--until-solved", "--lockstep"][..],
            &["--restart"][..],
        ),
        (
            env!("CARGO_BIN_EXE_replay-server"),
            "The replay server of a run",
            &["--connect-timeout"][..],
            &[
                "--lockstep",
                "--checkpoint-every",
                "--until-solved",
                "--restart",
            ][..],
        ),
    ];
    for (bin, about, shown, hidden) in cases {
        let text = help(bin);
        assert!(text.starts_with(about), "{bin}: {text}");
        for flag in shown {
            assert!(text.contains(flag), "{bin} --help lacks {flag}: {text}");
        }
        for flag in hidden {
            assert!(!text.contains(flag), "{bin} --help shows {flag}: {text}");
        }
    }
    let fulcrum_help = help(env!("CARGO_BIN_EXE_fulcrum"));
    assert!(fulcrum_help.contains("learner, actor and replay-server"));
    assert!(fulcrum_help.contains("130"));
}

#[test]
fn config_prints_the_reference_and_an_explained_config_that_parses_back() {
    let out = fulcrum(&["config", "--reference"]);
    assert!(out.status.success(), "{}", text(&out.stderr));
    let reference = fs::read_to_string(crate::repo_root().join("docs/config.md")).expect("docs");
    assert_eq!(text(&out.stdout), reference);
    let out = fulcrum(&["config", "--algo", "ppo", "--env", "acrobot"]);
    assert!(out.status.success(), "{}", text(&out.stderr));
    let explained = text(&out.stdout);
    let config = rundir::config_file::parse_complete(&explained).expect("an explained config");
    assert_eq!(
        (config.algo, config.env),
        (rl::Algo::Ppo, envs::EnvKind::Acrobot)
    );
    assert!(explained.contains("# Discount factor γ.\n"), "{explained}");
    let out = fulcrum(&["config", "--config", "/nonexistent/c.toml"]);
    assert_eq!(out.status.code(), Some(2));
    assert!(text(&out.stderr).contains("cannot read config file"));
}
