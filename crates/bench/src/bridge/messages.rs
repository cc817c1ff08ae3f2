//! `fulcrum bench bridge`'s message cases: rollouts of 32 and 256 records (transitions/s at the
//! learner), params to 1 and 4 readers (latency p50/p99), and the A3C gradient round trip, each
//! with its two sides ([`super::peers`]) on one host (shared memory: the baseline) and on two
//! hosts, across both bridges over QUIC with mutual TLS (the default) and over plain TCP
//! (`--insecure`). One case at a time, each on a run of its own.

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use anyhow::{Context, bail};
use report::metrics::quantile;
use rl::{Algo, Preset};
use rundir::run_dir::RunDir;

use super::peers::{Case, PARAMS_PERIOD};
use crate::hosts::{Host, Hosts};

/// Where a case's two sides are.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Placement {
    /// Both on the first host: shared memory only.
    OneHost,
    /// The learner's side on the first host, the actors' on the second, bridged over QUIC with
    /// mutual TLS.
    Quic,
    /// As `Quic`, over plain TCP (`--insecure`).
    Tcp,
}

impl Placement {
    const ALL: [Placement; 3] = [Placement::OneHost, Placement::Quic, Placement::Tcp];

    /// `placement=... link=...` in benchmark lines.
    fn fields(self) -> &'static str {
        match self {
            Placement::OneHost => "placement=one_host link=shared_memory",
            Placement::Quic => "placement=two_hosts link=quic_mtls",
            Placement::Tcp => "placement=two_hosts link=tcp_insecure",
        }
    }
}

/// One case: what it measures and the run it measures on.
struct Spec {
    case: Case,
    label: String,
    config: rl::Config,
}

fn specs() -> Vec<Spec> {
    let mut specs = Vec::new();
    for envs in [1usize, 8] {
        // A2C's rollouts: 32 steps of `envs` envs.
        let mut config = rl::presets::preset(Algo::A2c, Preset::Tuned, 32);
        (config.actors, config.envs_per_actor, config.pg.rollout_len) = (1, envs, 32);
        specs.push(Spec {
            case: Case::Rollouts,
            label: format!("records={}", 32 * envs),
            config,
        });
    }
    for readers in [1usize, 4] {
        let mut config = rl::presets::preset(Algo::A2c, Preset::Tuned, 64);
        config.actors = readers;
        specs.push(Spec {
            case: Case::Params,
            label: format!("hidden=64 readers={readers}"),
            config,
        });
    }
    let mut config = rl::presets::preset(Algo::A3c, Preset::Tuned, 64);
    config.actors = 1;
    specs.push(Spec {
        case: Case::Gradients,
        label: "hidden=64".to_owned(),
        config,
    });
    specs
}

/// The processes of one case.
struct CaseRun<'a> {
    hosts: &'a mut Hosts,
    exe: &'a Path,
    dir: PathBuf,
    stop_file: PathBuf,
    /// (host a?, process name, out file) of each side.
    sides: Vec<(bool, String, PathBuf)>,
}

/// What every side of a case is told: what to measure, on which run, for how long.
#[derive(Debug, Clone, Copy)]
struct SideTask<'a> {
    /// The case the side measures.
    case: Case,
    /// The id of the run it measures on.
    run_id: &'a str,
    /// Seconds it measures for.
    seconds: f64,
}

/// How long a side may take to write its figures beyond the measuring time.
const SIDE_LIMIT: Duration = Duration::from_secs(300);

impl CaseRun<'_> {
    fn host(&mut self, on_a: bool) -> &mut Host {
        if on_a {
            &mut self.hosts.a
        } else {
            &mut self.hosts.b
        }
    }

    /// Starts side `side` (`learner` or `actor`) number `index` of `task` on host a (`on_a`) or
    /// b, on the run in `dir`.
    fn spawn_side(
        &mut self,
        on_a: bool,
        dir: &Path,
        side: &str,
        index: usize,
        task: SideTask<'_>,
    ) -> anyhow::Result<()> {
        let SideTask {
            case,
            run_id,
            seconds,
        } = task;
        let name = format!("{side}-{index}");
        let out = self.dir.join(format!("{name}.out"));
        let (dir_text, out_text, stop_text) = (
            dir.to_string_lossy().into_owned(),
            out.to_string_lossy().into_owned(),
            self.stop_file.to_string_lossy().into_owned(),
        );
        let (index_text, seconds_text, pid) = (
            index.to_string(),
            seconds.to_string(),
            std::process::id().to_string(),
        );
        let exe = self.exe.to_owned();
        let args = [
            "bench-bridge-peer",
            side,
            "--run-dir",
            &dir_text,
            "--run-id",
            run_id,
            "--case",
            case.name(),
            "--index",
            &index_text,
            "--seconds",
            &seconds_text,
            "--stop-file",
            &stop_text,
            "--out",
            &out_text,
            "--driver-pid",
            &pid,
        ];
        self.host(on_a).spawn(&name, &exe, &args, "warn")?;
        self.sides.push((on_a, name, out));
        Ok(())
    }

    /// Waits for side `i`'s figures.
    fn figures(&mut self, i: usize, seconds: f64) -> anyhow::Result<Vec<String>> {
        let (on_a, name, out) = self.sides[i].clone();
        let limit = SIDE_LIMIT + Duration::from_secs_f64(seconds);
        let start = Instant::now();
        while !out.is_file() {
            // A side that ended early ends the case (its log says why), whichever it is.
            for (other_on_a, other, other_out) in self.sides.clone() {
                if let Some(status) = self.host(other_on_a).try_wait(&other)?
                    && !(status.success() && other_out.is_file())
                {
                    bail!(
                        "{other} ended ({status}) before its figures: {}",
                        self.host(other_on_a).log(&other)
                    );
                }
            }
            if start.elapsed() > limit {
                bail!(
                    "{name} wrote no figures in {limit:?}: {}",
                    self.host(on_a).log(&name)
                );
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        let text =
            std::fs::read_to_string(&out).with_context(|| format!("reading {}", out.display()))?;
        Ok(text.lines().map(str::to_owned).collect())
    }

    /// Ends the case: the stop file, then every side's exit.
    fn finish(&mut self) -> anyhow::Result<()> {
        std::fs::write(&self.stop_file, b"").context("writing the stop file")?;
        for (on_a, name, _) in self.sides.clone() {
            let status = self.host(on_a).wait(&name, SIDE_LIMIT)?;
            if !status.success() {
                bail!("{name} failed ({status}): {}", self.host(on_a).log(&name));
            }
        }
        Ok(())
    }
}

/// A run whose actors a case bridges to the second host.
#[derive(Debug, Clone, Copy)]
struct BridgedRun<'a> {
    /// Where the run is prepared, on the first host (the hub's).
    dir_a: &'a Path,
    /// Where its config is copied, for the second host (the spoke's).
    dir_b: &'a Path,
    /// The run's id.
    run_id: &'a str,
    /// Its actors, every one of them remote (on the second host).
    n_actors: usize,
}

/// Starts the two bridges of `run` (prepared in `run.dir_a`, its config copied to `run.dir_b`),
/// the hub listening on `port`; returns once it listens.
fn start_bridges(
    hosts: &mut Hosts,
    exe: &Path,
    run: BridgedRun<'_>,
    port: u16,
    insecure: bool,
) -> anyhow::Result<()> {
    let BridgedRun {
        dir_a,
        dir_b,
        run_id,
        n_actors,
    } = run;
    let hub = format!("{}:{port}", hosts.a.address);
    let remote: Vec<String> = (0..n_actors).map(|k| k.to_string()).collect();
    let (a_text, b_text) = (
        dir_a.to_string_lossy().into_owned(),
        dir_b.to_string_lossy().into_owned(),
    );
    let remote_text = remote.join(",");
    let mut args = vec![
        "role",
        "bridge",
        "--run-dir",
        &a_text,
        "--listen",
        &hub,
        "--remote-actors",
        &remote_text,
    ];
    if insecure {
        args.push("--insecure");
    }
    hosts.a.spawn("hub-bridge", exe, &args, "info")?;
    hosts
        .a
        .wait_for_log("hub-bridge", "bridge listening", SIDE_LIMIT)?;
    let bundle = super::bridge_bundle(dir_a);
    let bundle_text = bundle.to_string_lossy().into_owned();
    let mut args = vec![
        "role",
        "bridge",
        "--run-dir",
        &b_text,
        "--run-id",
        run_id,
        "--connect",
        &hub,
    ];
    if insecure {
        args.push("--insecure");
    } else {
        args.extend(["--bundle", &bundle_text]);
    }
    hosts.b.spawn("spoke-bridge", exe, &args, "info")?;
    Ok(())
}

/// Microseconds of quantile `q` of `ns` (none without samples).
fn us(ns: &[f64], q: f64) -> Option<f64> {
    quantile(ns, q).map(|v| v / 1000.0)
}

/// Microseconds as a benchmark field: one decimal, or `none`.
fn us_text(ns: &[f64], q: f64) -> String {
    super::fmt(us(ns, q), 1)
}

/// Runs one case at one placement and returns its line's figures (and the headline figure, for
/// the ratio to shared memory: none when nothing was measured).
fn run_case(
    hosts: &mut Hosts,
    exe: &Path,
    root: &Path,
    spec: &Spec,
    placement: Placement,
    port: u16,
    seconds: f64,
) -> anyhow::Result<(String, Option<f64>)> {
    let dir = root.join(format!("{}-{port}", spec.case.name()));
    let (dir_a, dir_b) = (dir.join("a"), dir.join("b"));
    RunDir::create_new(&dir_a)?.write_config(&spec.config)?;
    let ctx = roles::role::RunContext::open(&dir_a, None)?;
    let (run_id, n_params) = (ctx.run.as_str().to_owned(), ctx.expect.n_params);
    let n = spec.config.actors;
    let actors_dir = if placement == Placement::OneHost {
        dir_a.clone()
    } else {
        RunDir::create_new(&dir_b)?;
        std::fs::copy(dir_a.join("config.toml"), dir_b.join("config.toml"))?;
        let run = BridgedRun {
            dir_a: &dir_a,
            dir_b: &dir_b,
            run_id: &run_id,
            n_actors: n,
        };
        start_bridges(hosts, exe, run, port, placement == Placement::Tcp)?;
        dir_b.clone()
    };
    let mut case = CaseRun {
        hosts,
        exe,
        stop_file: dir.join("stop"),
        dir: dir.clone(),
        sides: Vec::new(),
    };
    let task = SideTask {
        case: spec.case,
        run_id: run_id.as_str(),
        seconds,
    };
    case.spawn_side(true, &dir_a, "learner", 0, task)?;
    for k in 0..n {
        case.spawn_side(
            placement == Placement::OneHost,
            &actors_dir,
            "actor",
            k,
            task,
        )?;
    }
    let result = match spec.case {
        Case::Rollouts => {
            let sender = case.figures(1, seconds)?;
            let (sent, sending_s): (u64, f64) = (sender[0].parse()?, sender[1].parse()?);
            // The learner's side counts what is still on its way before it ends.
            case.finish()?;
            let got = case.figures(0, seconds)?;
            let (records, messages, span): (u64, u64, f64) =
                (got[0].parse()?, got[1].parse()?, got[2].parse()?);
            // Over the longer of the sending and the receiving: a delivery that stopped early
            // must not look fast over its short span.
            let rate = records as f64 / span.max(sending_s).max(1e-9);
            let record_bytes = crate::ipc::bench_shape().bytes() as f64;
            (
                format!(
                    "transitions_per_s={rate:.0} bytes_per_s={:.0} messages_sent={sent} messages_received={messages} delivered={:.3} sending_s={sending_s:.2} receiving_s={span:.2}",
                    rate * record_bytes,
                    messages as f64 / sent.max(1) as f64
                ),
                Some(rate),
            )
        }
        Case::Params => {
            let published = case.figures(0, seconds)?;
            // The readers write what they saw when the case ends.
            std::thread::sleep(Duration::from_millis(500));
            case.finish()?;
            let mut readers = Vec::new();
            for k in 0..n {
                readers.push(case.figures(1 + k, seconds)?);
            }
            let sent: std::collections::HashMap<u64, u64> = published
                .iter()
                .map(|l| version_and_ns(l))
                .collect::<anyhow::Result<_>>()?;
            let mut latencies = Vec::new();
            for lines in &readers {
                for line in lines {
                    let (version, at) = version_and_ns(line)?;
                    if let Some(&t) = sent.get(&version) {
                        latencies.push(at.saturating_sub(t) as f64);
                    }
                }
            }
            latencies.sort_by(f64::total_cmp);
            let seen = latencies.len() as f64 / (sent.len() * n).max(1) as f64;
            (
                format!(
                    "n_params={} period_ms={} p50_us={} p99_us={} max_us={} samples={} versions_seen={seen:.3}",
                    n_params,
                    PARAMS_PERIOD.as_millis(),
                    us_text(&latencies, 0.5),
                    us_text(&latencies, 0.99),
                    us_text(&latencies, 1.0),
                    latencies.len()
                ),
                us(&latencies, 0.5),
            )
        }
        Case::Gradients => {
            let mut trips = case
                .figures(1, seconds)?
                .iter()
                .map(|l| Ok(l.parse::<f64>()?))
                .collect::<anyhow::Result<Vec<f64>>>()?;
            case.finish()?;
            trips.sort_by(f64::total_cmp);
            (
                format!(
                    "n_params={} rtt_p50_us={} rtt_p99_us={} max_us={} round_trips={}",
                    n_params,
                    us_text(&trips, 0.5),
                    us_text(&trips, 0.99),
                    us_text(&trips, 1.0),
                    trips.len()
                ),
                us(&trips, 0.5),
            )
        }
    };
    drop(case);
    let (mut fields, headline) = result;
    if placement != Placement::OneHost {
        // What the hub's bridge lost on the way (it writes its counters as they change).
        std::thread::sleep(3 * roles::role::POLL);
        let links = RunDir::open_existing(&dir_a)?
            .read_host_links()
            .context("the hub's bridge wrote no counters")?;
        fields.push_str(&format!(
            " hub_dropped={} hub_undelivered={} hub_rejected={}",
            links.dropped, links.undelivered, links.rejected
        ));
    }
    // The bridges (which wait for a run's end that never comes) and whatever a failed side left.
    hosts.a.kill_all();
    hosts.b.kill_all();
    for host in [&hosts.a, &hosts.b] {
        let _ = host
            .enter(exe)
            .args(["clean", "--run-id", &run_id])
            .output();
    }
    let _ = std::fs::remove_dir_all(&dir);
    Ok((fields, headline))
}

fn version_and_ns(line: &str) -> anyhow::Result<(u64, u64)> {
    let mut it = line.split_whitespace().map(str::parse::<u64>);
    match (it.next(), it.next()) {
        (Some(Ok(v)), Some(Ok(t))) => Ok((v, t)),
        _ => bail!("a side wrote {line:?}, not a version and a time"),
    }
}

/// Runs every case at every placement, printing a line each (with its ratio to shared memory).
pub fn run(hosts: &mut Hosts, exe: &Path, root: &Path, seconds: f64) -> anyhow::Result<()> {
    let mut port = 7600;
    for spec in specs() {
        let mut baseline = None;
        for placement in Placement::ALL {
            port += 1;
            let (fields, headline) = run_case(hosts, exe, root, &spec, placement, port, seconds)?;
            let base = *baseline.get_or_insert(headline);
            // This placement's headline figure over shared memory's: below 1 is slower for a
            // rate, above 1 is slower for a latency.
            let ratio = headline.zip(base).map(|(h, b)| h / b.max(1e-9));
            roles::say!(
                "bench bridge {} {} {} {fields} over_shared_memory={}",
                spec.case.name(),
                spec.label,
                placement.fields(),
                super::fmt(ratio, 2)
            );
        }
    }
    Ok(())
}
