//! `fulcrum bench bridge`: what crossing to another host costs, across two simulated hosts
//! ([`crate::hosts`]: network namespaces joined by a veth pair, so the "hosts" share this
//! machine's cores — what this shows is the bridge's cost, not the capacity another machine
//! would add). Needs root.
//!
//! - [`messages`]: single messages — rollouts, params, the gradient round trip — through both
//!   bridges against shared memory, with their two sides in [`peers`];
//! - whole runs (here): each is `fulcrum train --until-solved` on the first host, with `--listen
//!   ... --remote-actors` and a `fulcrum join` on the second for the two-host case, against all
//!   actors on one; runs go one after another.

pub mod messages;
pub mod peers;

use std::path::Path;
use std::time::{Duration, Instant};

use anyhow::{Context, bail};
use report::metrics::quantile;
use rundir::run_dir::RunDir;

use crate::hosts::Hosts;

/// What to run.
#[derive(Debug, Clone)]
pub struct BridgeBench {
    /// The message cases, each measured for this many seconds (`None`: not run).
    pub messages: Option<f64>,
    /// The whole runs.
    pub runs: bool,
    /// Algorithms (tuned presets).
    pub algos: Vec<rl::Algo>,
    /// Actors in each run (half of them, rounded down, on the second host).
    pub actors: usize,
    /// Seeds per case.
    pub seeds: u64,
}

/// A run's figures.
#[derive(Debug, Clone, Copy)]
struct Figures {
    solve_s: Option<f64>,
    env_steps_per_s: f64,
    policy_lag: f64,
}

/// How long one run may take (a budget of 500 episodes on two busy cores).
const RUN_LIMIT: Duration = Duration::from_secs(900);

/// One whole run: what `fulcrum train` runs, and where its actors are.
#[derive(Debug, Clone, Copy)]
struct WholeRun {
    /// The algorithm (its tuned preset).
    algo: rl::Algo,
    /// The run's seed.
    seed: u64,
    /// Actors in all.
    actors: usize,
    /// Of them, those on the second host (joined with `fulcrum join`; 0: all on the first).
    remote: usize,
}

fn run_one(
    hosts: &mut Hosts,
    exe: &Path,
    root: &Path,
    run: WholeRun,
    port: u16,
) -> anyhow::Result<Figures> {
    let WholeRun {
        algo,
        seed,
        actors,
        remote,
    } = run;
    let name = format!("{}-s{seed}-r{remote}", algo.name());
    let (dir_a, dir_b) = (root.join(&name), root.join(format!("{name}-join")));
    let (actors_text, seed_text, remote_text) =
        (actors.to_string(), seed.to_string(), remote.to_string());
    let hub = format!("{}:{port}", hosts.a.address);
    let mut args = vec![
        "train",
        "--algo",
        algo.name(),
        "--actors",
        &actors_text,
        "--seed",
        &seed_text,
        "--until-solved",
        "--stop-on-eval",
        "off",
        "--no-tensorboard",
        "--run-dir",
    ];
    let dir_a_text = dir_a.to_string_lossy().into_owned();
    args.push(&dir_a_text);
    if remote > 0 {
        args.extend(["--listen", &hub, "--remote-actors", &remote_text]);
    }
    let train = format!("train-{name}");
    hosts.a.spawn(&train, exe, &args, "warn")?;
    if remote > 0 {
        let bundle = bridge_bundle(&dir_a);
        let start = Instant::now();
        while !bundle.is_file() {
            if start.elapsed() > Duration::from_secs(120) || hosts.a.log(&train).contains("error") {
                bail!("the hub wrote no join bundle: {}", hosts.a.log(&train));
            }
            std::thread::sleep(Duration::from_millis(50));
        }
        let bundle_text = bundle.to_string_lossy().into_owned();
        let dir_b_text = dir_b.to_string_lossy().into_owned();
        hosts.b.spawn(
            &format!("join-{name}"),
            exe,
            &["join", "--bundle", &bundle_text, "--run-dir", &dir_b_text],
            "warn",
        )?;
    }
    let status = hosts.a.wait(&train, RUN_LIMIT)?;
    if !status.success() {
        bail!("{train} failed ({status}): {}", hosts.a.log(&train));
    }
    if remote > 0 {
        let join = format!("join-{name}");
        let status = hosts.b.wait(&join, RUN_LIMIT)?;
        if !status.success() {
            bail!("{join} failed ({status}): {}", hosts.b.log(&join));
        }
    }
    let s = RunDir::open_existing(&dir_a)?.read_summary()?;
    let _ = std::fs::remove_dir_all(&dir_a);
    let _ = std::fs::remove_dir_all(&dir_b);
    Ok(Figures {
        solve_s: s.solved_wall_s,
        env_steps_per_s: s.env_steps as f64 / s.wall_s.max(1e-9),
        policy_lag: s.mean_policy_lag,
    })
}

/// The hub's join bundle in a run directory (`bridge::bundle_path`, which this crate does not
/// depend on).
fn bridge_bundle(dir: &Path) -> std::path::PathBuf {
    dir.join("tls").join("join.bundle")
}

fn fmt(v: Option<f64>, digits: usize) -> String {
    v.map_or("none".to_owned(), |v| format!("{v:.digits$}"))
}

/// Runs the bench: the message cases, then the whole runs (a line per run, per case and per
/// ratio).
pub fn run(bench: &BridgeBench) -> anyhow::Result<()> {
    let exe = std::env::current_exe().context("finding this binary")?;
    let root = std::env::temp_dir().join(format!("fulcrum-bench-bridge-{}", std::process::id()));
    std::fs::create_dir_all(&root)?;
    let mut hosts = Hosts::new(250, &root.join("logs"))?;
    let result = (|| {
        if let Some(seconds) = bench.messages {
            messages::run(&mut hosts, &exe, &root, seconds)?;
        }
        if bench.runs {
            whole_runs(bench, &mut hosts, &exe, &root)?;
        }
        Ok(())
    })();
    // Whatever happened: the hosts' processes and namespaces go, then the runs' directories.
    drop(hosts);
    let _ = std::fs::remove_dir_all(&root);
    result
}

fn whole_runs(
    bench: &BridgeBench,
    hosts: &mut Hosts,
    exe: &Path,
    root: &Path,
) -> anyhow::Result<()> {
    let remote = bench.actors / 2;
    let mut port = 7447;
    for &algo in &bench.algos {
        let mut medians = Vec::new();
        for (placement, remote) in [("one_host", 0), ("two_hosts", remote)] {
            let mut runs = Vec::new();
            for seed in 0..bench.seeds {
                port += 1;
                let run = WholeRun {
                    algo,
                    seed,
                    actors: bench.actors,
                    remote,
                };
                let f = run_one(hosts, exe, root, run, port)?;
                roles::say!(
                    "bench bridge run algo={} placement={placement} actors={} remote_actors={remote} seed={seed} solve_s={} env_steps_per_s={:.0} policy_lag={:.2}",
                    algo.name(),
                    bench.actors,
                    fmt(f.solve_s, 3),
                    f.env_steps_per_s,
                    f.policy_lag
                );
                runs.push(f);
            }
            let solve: Vec<f64> = runs.iter().filter_map(|f| f.solve_s).collect();
            let rate: Vec<f64> = runs.iter().map(|f| f.env_steps_per_s).collect();
            let lag: Vec<f64> = runs.iter().map(|f| f.policy_lag).collect();
            let (med_solve, med_rate) = (quantile(&solve, 0.5), quantile(&rate, 0.5));
            roles::say!(
                "bench bridge case algo={} placement={placement} seeds={} solved={} median_solve_s={} median_env_steps_per_s={} median_policy_lag={}",
                algo.name(),
                bench.seeds,
                solve.len(),
                fmt(med_solve, 3),
                fmt(med_rate, 0),
                fmt(quantile(&lag, 0.5), 2)
            );
            medians.push((med_solve, med_rate));
        }
        if let [(Some(s1), Some(r1)), (Some(s2), Some(r2))] = medians.as_slice() {
            roles::say!(
                "bench bridge ratio algo={} two_hosts_over_one_host solve_s={:.2} env_steps_per_s={:.2}",
                algo.name(),
                s2 / s1,
                r2 / r1
            );
        }
    }
    Ok(())
}
