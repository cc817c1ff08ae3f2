//! `fulcrum bench ipc`: the driver of the IPC measurements, and the `fulcrum bench-peer`
//! entry point of its peer processes. The peers' measuring loops are in [`peers`].

mod peers;
mod timed;

use std::hint::black_box;
use std::time::Instant;

use anyhow::Context as _;
use ipc::names::RunId;

use crate::kernels::q_network;
pub use peers::{Driver, Pacing};
pub(crate) use peers::{GradientPorts, bench_record, bench_shape, now_ns, round_trip};
use report::metrics::quantile;

/// How a benchmark peer runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum PeerMode {
    Process,
    Thread,
}

impl PeerMode {
    fn name(self) -> &'static str {
        match self {
            PeerMode::Process => "process",
            PeerMode::Thread => "thread",
        }
    }
}

fn bench_run(tag: &str) -> anyhow::Result<RunId> {
    Ok(RunId::new(&format!("bench-{}-{tag}", std::process::id()))?)
}

/// Params readers idle between publications: one every millisecond.
const IDLE_READERS: Pacing = Pacing::Period(std::time::Duration::from_millis(1));

fn pacing_name(pacing: Pacing) -> &'static str {
    match pacing {
        Pacing::Period(_) => "idle",
        Pacing::Barrier => "at_barrier",
    }
}

/// The params cases: hidden size, readers, pacing, mode. Idle readers at every size and count;
/// readers at a barrier (where a role waits for params, as A2C's actors do) at hidden 64.
fn params_cases() -> Vec<(usize, usize, Pacing, PeerMode)> {
    let mut cases = Vec::new();
    for hidden in [24usize, 32, 64] {
        for readers in [1usize, 4, 8] {
            for pacing in [IDLE_READERS, Pacing::Barrier] {
                if pacing == Pacing::Barrier && hidden != 64 {
                    continue;
                }
                for mode in [PeerMode::Process, PeerMode::Thread] {
                    cases.push((hidden, readers, pacing, mode));
                }
            }
        }
    }
    cases
}

/// A peer process: `fulcrum bench-peer <args>`, its stdout as text.
fn spawn_peer(args: &[String]) -> anyhow::Result<std::process::Child> {
    let exe = std::env::current_exe()?;
    Ok(std::process::Command::new(exe)
        .arg("bench-peer")
        .args(args)
        .args(["--driver-pid".to_string(), std::process::id().to_string()])
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::inherit())
        .spawn()?)
}

fn peer_output(child: std::process::Child) -> anyhow::Result<String> {
    let out = child.wait_with_output()?;
    anyhow::ensure!(
        out.status.success(),
        "a benchmark peer failed ({})",
        out.status
    );
    Ok(String::from_utf8_lossy(&out.stdout).into_owned())
}

/// Messages of `bytes` bytes per second a plain memcpy moves (the physical limit of moving the
/// same bytes). Source and destination walk through 64 MiB rings, so the copy meets memory as a
/// stream of messages does, not a cache-hot buffer. The rate is that of the median chunk of about
/// 1 MiB of copies (~0.1 ms): a chunk is preempted only when a time slice ends inside it, so the
/// median stays the machine's own rate even while the tests or benches beside it take the cores.
/// A rate over whole rounds did not: under a parallel test run it once came out 28x slow, slower
/// than the IPC round trip it bounds.
fn memcpy_messages_per_s(bytes: usize, seconds: f64) -> f64 {
    const RING: usize = 64 << 20;
    const CHUNK: usize = 1 << 20;
    let slots = (RING / bytes).max(1);
    let per_chunk = (CHUNK / bytes).max(1);
    let src = vec![7u8; slots * bytes];
    // Written once so the copies below do not also pay for first-touch page faults.
    let mut dst = vec![1u8; slots * bytes];
    let mut slot = 0;
    let mut chunk_ns = Vec::new();
    let start = Instant::now();
    while chunk_ns.len() < 3 || start.elapsed().as_secs_f64() < seconds {
        let chunk = Instant::now();
        for _ in 0..per_chunk {
            let at = slot * bytes;
            dst[at..at + bytes].copy_from_slice(black_box(&src[at..at + bytes]));
            black_box(&mut dst[at]);
            slot = (slot + 1) % slots;
        }
        chunk_ns.push(chunk.elapsed().as_nanos().max(1) as u64);
    }
    chunk_ns.sort_unstable();
    per_chunk as f64 * 1e9 / chunk_ns[chunk_ns.len() / 2] as f64
}

/// `fulcrum bench ipc`: rollout throughput between two processes (and two threads) for rollouts
/// of 1, 32 and 256 records against memcpy of the same bytes; params broadcast latency to 1, 4
/// and 8 readers at hidden 24, 32, 64; the gradient round trip (an A3C actor's gradient to the
/// learner and the params that answer it) at hidden 24, 32, 64 against memcpy of the same bytes.
/// Throughput is records the reader received (and read) over the sender's sending window.
///
/// Ctrl-C or SIGTERM ends the case that is running early (its peers stopped as at its end), prints
/// no figure for it, removes every case's shared memory and fails naming the case.
pub fn ipc(seconds: f64) -> anyhow::Result<()> {
    ctrlc::set_handler(peers::interrupt).context("installing the Ctrl-C/SIGTERM handler")?;
    let mut runs = Vec::new();
    let mut result = ipc_cases(seconds, &mut runs);
    // A case ends early when interrupted (`stop_if_interrupted`), or fails because the signal
    // interrupted one of its system calls (iceoryx2 then fails with `Interrupt`): either way the
    // interruption is what is reported.
    if let (Err(e), true, Some(run)) = (&result, peers::interrupted(), runs.last()) {
        tracing::debug!("the interrupted case ended with: {e:#}");
        result = Err(anyhow::anyhow!(
            "interrupted during case {}: its figure is not printed; the shared memory of every case is removed",
            run.as_str()
        ));
    }
    // A last sweep: a node torn down on another thread can leave its run's 16-byte management
    // file after the per-case cleanup (seen once in a while in thread mode).
    for run in &runs {
        let _ = ipc::cleanup::remove_run_files(run);
    }
    result
}

fn ipc_cases(seconds: f64, runs: &mut Vec<RunId>) -> anyhow::Result<()> {
    // Bytes of a benchmark record as rollouts carry it: what the memcpy reference copies and
    // `bytes_per_s` counts.
    let record_bytes = bench_shape().bytes();
    for size in [1usize, 32, 256] {
        let memcpy = memcpy_messages_per_s(size * record_bytes, seconds.min(1.0)) * size as f64;
        for mode in [PeerMode::Process, PeerMode::Thread] {
            let run = bench_run(&format!("r{size}{}", mode.name()))?;
            runs.push(run.clone());
            let (records, secs) = match mode {
                PeerMode::Process => {
                    let child = spawn_peer(&[
                        "rollout-reader".into(),
                        "--run-id".into(),
                        run.as_str().into(),
                        "--max-records".into(),
                        size.to_string(),
                    ])?;
                    let (secs, text) =
                        peers::rollout_sender(&run, size, seconds, || peer_output(child))?;
                    // The reader says what it received; the rate is over the sender's window
                    // in both modes (the reader's own span can be shorter than the sending).
                    let records: u64 = text.split_whitespace().next().unwrap_or("0").parse()?;
                    (records, secs)
                }
                PeerMode::Thread => {
                    let reader_run = run.clone();
                    let reader = std::thread::spawn(move || {
                        peers::rollout_reader(&reader_run, size, Driver(None))
                    });
                    let (secs, got) = peers::rollout_sender(&run, size, seconds, || {
                        reader
                            .join()
                            .map_err(|_| anyhow::anyhow!("the reader thread panicked"))?
                    })?;
                    (got, secs)
                }
            };
            stop_if_interrupted()?;
            let rate = records as f64 / secs.max(1e-9);
            roles::say!(
                "bench ipc rollout size={size} mode={} transitions_per_s={rate:.0} bytes_per_s={:.0} memcpy_transitions_per_s={memcpy:.0} memcpy_ratio={:.2}",
                mode.name(),
                rate * record_bytes as f64,
                memcpy / rate.max(1e-9)
            );
            ipc::cleanup::remove_run_files(&run)?;
        }
    }
    for (hidden, readers, pacing, mode) in params_cases() {
        let n_params = q_network(hidden)?.n_params();
        let run = bench_run(&format!(
            "p{hidden}x{readers}{}{}",
            &pacing_name(pacing)[..1],
            mode.name()
        ))?;
        runs.push(run.clone());
        let mut latencies: Vec<u64> = Vec::new();
        match mode {
            PeerMode::Process => {
                let children = (0..readers)
                    .map(|k| {
                        spawn_peer(
                            &[
                                "params-reader".into(),
                                "--run-id".into(),
                                run.as_str().into(),
                                "--index".into(),
                                k.to_string(),
                                "--readers".into(),
                                readers.to_string(),
                                "--n-params".into(),
                                n_params.to_string(),
                            ]
                            .into_iter()
                            .chain((pacing == Pacing::Barrier).then(|| "--barrier".into()))
                            .collect::<Vec<String>>(),
                        )
                    })
                    .collect::<anyhow::Result<Vec<_>>>()?;
                let (_, outputs) =
                    peers::params_publisher(&run, readers, n_params, pacing, seconds, || {
                        children
                            .into_iter()
                            .map(peer_output)
                            .collect::<anyhow::Result<Vec<_>>>()
                    })?;
                for text in outputs {
                    for v in text.split_whitespace() {
                        latencies.push(v.parse()?);
                    }
                }
            }
            PeerMode::Thread => {
                let threads: Vec<_> = (0..readers)
                    .map(|k| {
                        let run = run.clone();
                        std::thread::spawn(move || {
                            peers::params_reader(
                                &run,
                                k as u32,
                                readers,
                                n_params,
                                pacing,
                                Driver(None),
                            )
                        })
                    })
                    .collect();
                let (_, all) =
                    peers::params_publisher(&run, readers, n_params, pacing, seconds, || {
                        threads
                            .into_iter()
                            .map(|t| {
                                t.join()
                                    .map_err(|_| anyhow::anyhow!("a reader thread panicked"))?
                            })
                            .collect::<anyhow::Result<Vec<_>>>()
                    })?;
                latencies.extend(all.into_iter().flatten());
            }
        }
        stop_if_interrupted()?;
        let latencies_ns: Vec<f64> = latencies.iter().map(|&ns| ns as f64).collect();
        let q = |p| quantile(&latencies_ns, p).unwrap_or(0.0) / 1000.0;
        roles::say!(
            "bench ipc params hidden={hidden} n_params={n_params} readers={readers} readers_are={} mode={} p50_us={:.1} p99_us={:.1} max_us={:.1} samples={}",
            pacing_name(pacing),
            mode.name(),
            q(0.5),
            q(0.99),
            q(1.0),
            latencies.len()
        );
        ipc::cleanup::remove_run_files(&run)?;
    }
    for hidden in [24usize, 32, 64] {
        let n_params = q_network(hidden)?.n_params();
        // A round trip moves a gradient one way and params of the same size back.
        let memcpy_rtt_ns = 2e9 / memcpy_messages_per_s(n_params * 4, seconds.min(1.0));
        for mode in [PeerMode::Process, PeerMode::Thread] {
            let run = bench_run(&format!("g{hidden}{}", mode.name()))?;
            runs.push(run.clone());
            let (trips, answered) = match mode {
                PeerMode::Process => {
                    let child = spawn_peer(&[
                        "gradient-echo".into(),
                        "--run-id".into(),
                        run.as_str().into(),
                        "--n-params".into(),
                        n_params.to_string(),
                    ])?;
                    let (trips, text) =
                        peers::gradient_round_trips(&run, n_params, seconds, || {
                            peer_output(child)
                        })?;
                    (trips, text.trim().parse::<u64>()?)
                }
                PeerMode::Thread => {
                    let echo_run = run.clone();
                    let echo = std::thread::spawn(move || {
                        peers::gradient_echo(&echo_run, n_params, Driver(None))
                    });
                    peers::gradient_round_trips(&run, n_params, seconds, || {
                        echo.join()
                            .map_err(|_| anyhow::anyhow!("the echo thread panicked"))?
                    })?
                }
            };
            stop_if_interrupted()?;
            let trips_ns: Vec<f64> = trips.iter().map(|&ns| ns as f64).collect();
            let q = |p| quantile(&trips_ns, p).unwrap_or(0.0) / 1000.0;
            roles::say!(
                "bench ipc gradient hidden={hidden} n_params={n_params} mode={} rtt_p50_us={:.1} rtt_p99_us={:.1} max_us={:.1} round_trips={} answered={answered} memcpy_rtt_us={:.2}",
                mode.name(),
                q(0.5),
                q(0.99),
                q(1.0),
                trips.len(),
                memcpy_rtt_ns / 1000.0,
            );
            ipc::cleanup::remove_run_files(&run)?;
        }
    }
    Ok(())
}

/// Ends the case when Ctrl-C or SIGTERM arrived during it: its figure would cover only part of
/// its time, so it is not printed (`ipc` names the case in the error).
fn stop_if_interrupted() -> anyhow::Result<()> {
    if peers::interrupted() {
        anyhow::bail!("interrupted");
    }
    Ok(())
}

/// What a `fulcrum bench-peer` process measures.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PeerKind {
    /// Reads rollouts and counts their records.
    RolloutReader,
    /// Reads params and reports each version's latency.
    ParamsReader,
    /// Answers each gradient with params (the A3C round trip).
    GradientEcho,
}

impl PeerKind {
    /// Every kind.
    pub const ALL: [PeerKind; 3] = [
        PeerKind::RolloutReader,
        PeerKind::ParamsReader,
        PeerKind::GradientEcho,
    ];

    /// The name on the command line.
    pub fn name(self) -> &'static str {
        match self {
            PeerKind::RolloutReader => "rollout-reader",
            PeerKind::ParamsReader => "params-reader",
            PeerKind::GradientEcho => "gradient-echo",
        }
    }
}

/// `fulcrum bench-peer ...`: the far side of a process benchmark; prints what it measured.
pub fn peer(kind: PeerKind, run_id: &str, args: &PeerArgs) -> anyhow::Result<()> {
    // A Ctrl-C at the terminal reaches the whole process group: the driver stops its peers in
    // order (or they give up when it is gone), so a peer ignores it. Ignored, not caught: a caught
    // signal would interrupt the system call under way, and iceoryx2 fails on that (`Interrupt`).
    for signal in [libc::SIGINT, libc::SIGTERM] {
        // SAFETY: signal(2) setting a disposition of SIG_IGN; no handler runs.
        if unsafe { libc::signal(signal, libc::SIG_IGN) } == libc::SIG_ERR {
            anyhow::bail!("could not ignore signal {signal}");
        }
    }
    let run = RunId::new(run_id)?;
    let driver = Driver(Some(args.driver_pid));
    let measured = peer_measure(kind, &run, args, driver);
    // A driver that is gone cannot remove the run's files; the last of its peers does (while
    // another is alive the removal is refused, and that one tries in turn).
    if driver.is_gone() {
        let _ = ipc::cleanup::remove_run_files(&run);
    }
    measured
}

fn peer_measure(
    kind: PeerKind,
    run: &RunId,
    args: &PeerArgs,
    driver: Driver,
) -> anyhow::Result<()> {
    match kind {
        PeerKind::RolloutReader => {
            let got = peers::rollout_reader(run, args.max_records, driver)?;
            roles::say!("{got}");
        }
        PeerKind::ParamsReader => {
            let pacing = if args.barrier {
                Pacing::Barrier
            } else {
                IDLE_READERS
            };
            let lat =
                peers::params_reader(run, args.index, args.readers, args.n_params, pacing, driver)?;
            let text: Vec<String> = lat.iter().map(u64::to_string).collect();
            roles::say!("{}", text.join(" "));
        }
        PeerKind::GradientEcho => {
            let answered = peers::gradient_echo(run, args.n_params, driver)?;
            roles::say!("{answered}");
        }
    }
    Ok(())
}

/// Settings of a benchmark peer.
#[derive(Debug, Clone, Copy, Default)]
pub struct PeerArgs {
    /// Largest rollout.
    pub max_records: usize,
    /// Reader index.
    pub index: u32,
    /// Readers in all.
    pub readers: usize,
    /// Params length.
    pub n_params: usize,
    /// Params readers report every version (the publisher's barrier).
    pub barrier: bool,
    /// The driver's pid: the peer gives up when it is no longer its parent.
    pub driver_pid: u32,
}
