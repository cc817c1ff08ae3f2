//! `fulcrum bench env|nn`: throughput of the kernels everything else stands on.
//!
//! Every figure runs single-threaded for a time budget split into three rounds and reports the best
//! round (the machine is shared; the best round is the one least disturbed). Output lines are
//! `bench <group> <case> key=value ...`, meant for scripts.

use std::hint::black_box;
use std::time::Instant;

use anyhow::Context as _;
use cartpole::{CartPole, CartPoleBatch, N_ACTIONS, OBS_DIM};
use nn::loss::{self, QLoss, QTargets};
use nn::{Adam, AdamConfig, HeadKind, HeadSpec, Init, NetSpec, Network};
use rand::SeedableRng;
use roles::bench_ipc::{Driver, Pacing};

/// A cheap action source, so the benchmark measures the env and not the RNG.
struct XorShift(u64);

impl XorShift {
    fn next_bit(&mut self) -> u8 {
        self.0 ^= self.0 << 13;
        self.0 ^= self.0 >> 7;
        self.0 ^= self.0 << 17;
        (self.0 >> 40) as u8 & 1
    }
}

/// Runs `fulcrum train ARGS --run-dir DIR` (this binary) quietly and waits for it: the runs of
/// `bench solve` and `bench scaling`.
pub(crate) fn quiet_train(
    exe: &std::path::Path,
    args: &[&str],
    dir: &std::path::Path,
) -> anyhow::Result<std::process::ExitStatus> {
    use std::process::{Command, Stdio};
    Command::new(exe)
        .arg("train")
        .args(args)
        .arg("--run-dir")
        .arg(dir)
        .env("RUST_LOG", "error")
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .status()
        .context("running fulcrum train")
}

/// Runs `chunk` (which does some work and returns how many units it did) repeatedly for three
/// rounds of `seconds / 3` each; returns the best rate in units per second.
pub(crate) fn best_rate(seconds: f64, mut chunk: impl FnMut() -> u64) -> f64 {
    let round = seconds / 3.0;
    let mut best = 0.0f64;
    for _ in 0..3 {
        let start = Instant::now();
        let mut units = 0u64;
        while start.elapsed().as_secs_f64() < round {
            units += chunk();
        }
        best = best.max(units as f64 / start.elapsed().as_secs_f64());
    }
    best
}

pub fn env(seconds: f64) {
    let mut env = CartPole::new(0);
    let mut actions = XorShift(0x9e37_79b9_7f4a_7c15);
    let single = best_rate(seconds, || {
        const STEPS: u64 = 100_000;
        for _ in 0..STEPS {
            let step = env.step(actions.next_bit());
            if step.terminated || step.truncated {
                env.reset_unseeded();
            }
            black_box(&step);
        }
        STEPS
    });
    println!(
        "bench env single steps_per_s={single:.0} ns_per_step={:.2}",
        1e9 / single
    );

    const N_ENVS: usize = 64;
    let mut batch = CartPoleBatch::new(N_ENVS, 0);
    let mut batch_actions = [0u8; N_ENVS];
    let batched = best_rate(seconds, || {
        const STEPS: u64 = 2_000;
        for _ in 0..STEPS {
            for a in &mut batch_actions {
                *a = actions.next_bit();
            }
            batch.step(&batch_actions);
            black_box(batch.obs());
        }
        STEPS * N_ENVS as u64
    });
    println!(
        "bench env batch64 steps_per_s={batched:.0} ns_per_step={:.2}",
        1e9 / batched
    );
}

fn q_network(hidden: usize) -> anyhow::Result<Network> {
    Ok(Network::new(NetSpec {
        n_inputs: OBS_DIM,
        trunk: vec![hidden, hidden],
        trunk_init: Init::HeUniform,
        heads: vec![HeadSpec {
            kind: HeadKind::Q {
                n_actions: N_ACTIONS,
            },
            hidden: vec![],
            init: Init::HeUniform,
        }],
    })?)
}

/// Observations of real cart-pole states, `n` of them, so activations look like training's.
fn observations(n: usize, seed: u64) -> Vec<f32> {
    let mut batch = CartPoleBatch::new(n, seed);
    let mut actions = XorShift(seed | 1);
    let mut acts = vec![0u8; n];
    for _ in 0..20 {
        for a in &mut acts {
            *a = actions.next_bit();
        }
        batch.step(&acts);
    }
    batch.obs().to_vec()
}

pub fn nn(seconds: f64) -> anyhow::Result<()> {
    const BATCH: usize = 64;
    const GAMMA: f32 = 0.99;
    for hidden in [24, 32, 64] {
        let net = q_network(hidden)?;
        let mut rng = rand_pcg::Pcg64Mcg::seed_from_u64(hidden as u64);
        let mut params = net.init_params(&mut rng);
        let target_params = params.clone();
        let mut adam = Adam::new(net.n_params(), AdamConfig::default())?;
        let mut grads = vec![0.0; net.n_params()];
        let mut ws = net.workspace(BATCH);
        let mut ws_target = net.workspace(BATCH);
        let obs = observations(BATCH, 1);
        let next_obs = observations(BATCH, 2);
        let actions: Vec<u32> = (0..BATCH as u32).map(|i| i % 2).collect();
        let rewards = vec![1.0f32; BATCH];
        let discounts: Vec<f32> = (0..BATCH)
            .map(|i| if i % 10 == 0 { 0.0 } else { 1.0 })
            .collect();
        let mut targets = vec![0.0f32; BATCH];
        let mut td_errors = vec![0.0f32; BATCH];

        // One DQN-style update: target forward, online forward, loss, backward, Adam step.
        let updates = best_rate(seconds, || {
            const UPDATES: u64 = 200;
            for _ in 0..UPDATES {
                net.forward(&target_params, &next_obs, BATCH, &mut ws_target);
                for (i, q_next) in ws_target.output(0).chunks_exact(N_ACTIONS).enumerate() {
                    let best = q_next.iter().copied().fold(f32::NEG_INFINITY, f32::max);
                    targets[i] = rewards[i] + GAMMA * discounts[i] * best;
                }
                net.forward(&params, &obs, BATCH, &mut ws);
                let (q, d_q) = ws.output_and_grad_mut(0);
                let l = loss::q_regression(
                    q,
                    N_ACTIONS,
                    QTargets {
                        actions: &actions,
                        targets: &targets,
                        weights: None,
                    },
                    QLoss::Squared,
                    d_q,
                    &mut td_errors,
                );
                black_box(l);
                net.backward(&params, &mut ws, &mut grads);
                adam.step(&mut params, &grads);
            }
            UPDATES
        });
        println!(
            "bench nn update batch={BATCH} hidden={hidden} params={} updates_per_s={updates:.0} us_per_update={:.2}",
            net.n_params(),
            1e6 / updates
        );

        // Acting: one observation in, greedy action out.
        let mut ws_one = net.workspace(1);
        let one = observations(1, 3);
        let infer = best_rate(seconds, || {
            const CALLS: u64 = 10_000;
            for _ in 0..CALLS {
                net.forward(&params, black_box(&one), 1, &mut ws_one);
                let q = ws_one.output(0);
                black_box(u8::from(q[1] > q[0]));
            }
            CALLS
        });
        println!(
            "bench nn infer batch=1 hidden={hidden} latency_ns={:.0}",
            1e9 / infer
        );

        // Batched acting, as an actor stepping 64 envs does.
        let mut ws_many = net.workspace(BATCH);
        let batched = best_rate(seconds, || {
            const CALLS: u64 = 500;
            for _ in 0..CALLS {
                net.forward(&params, black_box(&obs), BATCH, &mut ws_many);
                black_box(ws_many.output(0));
            }
            CALLS * BATCH as u64
        });
        println!(
            "bench nn infer batch={BATCH} hidden={hidden} samples_per_s={batched:.0} ns_per_sample={:.1}",
            1e9 / batched
        );
    }
    Ok(())
}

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

fn bench_run(tag: &str) -> anyhow::Result<roles::role::RunId> {
    Ok(roles::role::RunId::new(&format!(
        "bench-{}-{tag}",
        std::process::id()
    ))?)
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
    ctrlc::set_handler(roles::bench_ipc::interrupt)
        .context("installing the Ctrl-C/SIGTERM handler")?;
    let mut runs = Vec::new();
    let mut result = ipc_cases(seconds, &mut runs);
    // A case ends early when interrupted (`stop_if_interrupted`), or fails because the signal
    // interrupted one of its system calls (iceoryx2 then fails with `Interrupt`): either way the
    // interruption is what is reported.
    if let (Err(e), true, Some(run)) = (&result, roles::bench_ipc::interrupted(), runs.last()) {
        tracing::debug!("the interrupted case ended with: {e:#}");
        result = Err(anyhow::anyhow!(
            "interrupted during case {}: its figure is not printed; the shared memory of every case is removed",
            run.as_str()
        ));
    }
    // A last sweep: a node torn down on another thread can leave its run's 16-byte management
    // file after the per-case cleanup (seen once in a while in thread mode).
    for run in &runs {
        let _ = roles::role::clean_run(run);
    }
    result
}

fn ipc_cases(seconds: f64, runs: &mut Vec<roles::role::RunId>) -> anyhow::Result<()> {
    for size in [1usize, 32, 256] {
        let memcpy = memcpy_messages_per_s(size * 48, seconds.min(1.0)) * size as f64;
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
                        roles::bench_ipc::rollout_sender(&run, size, seconds, || {
                            peer_output(child)
                        })?;
                    // The reader says what it received; the rate is over the sender's window
                    // in both modes (the reader's own span can be shorter than the sending).
                    let records: u64 = text.split_whitespace().next().unwrap_or("0").parse()?;
                    (records, secs)
                }
                PeerMode::Thread => {
                    let reader_run = run.clone();
                    let reader = std::thread::spawn(move || {
                        roles::bench_ipc::rollout_reader(&reader_run, size, Driver(None))
                    });
                    let (secs, got) =
                        roles::bench_ipc::rollout_sender(&run, size, seconds, || {
                            reader
                                .join()
                                .map_err(|_| anyhow::anyhow!("the reader thread panicked"))?
                        })?;
                    (got, secs)
                }
            };
            stop_if_interrupted()?;
            let rate = records as f64 / secs.max(1e-9);
            println!(
                "bench ipc rollout size={size} mode={} transitions_per_s={rate:.0} bytes_per_s={:.0} memcpy_transitions_per_s={memcpy:.0} memcpy_ratio={:.2}",
                mode.name(),
                rate * 48.0,
                memcpy / rate.max(1e-9)
            );
            roles::role::clean_run(&run)?;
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
                let (_, outputs) = roles::bench_ipc::params_publisher(
                    &run,
                    readers,
                    n_params,
                    (pacing, seconds),
                    || {
                        children
                            .into_iter()
                            .map(peer_output)
                            .collect::<anyhow::Result<Vec<_>>>()
                    },
                )?;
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
                            roles::bench_ipc::params_reader(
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
                let (_, all) = roles::bench_ipc::params_publisher(
                    &run,
                    readers,
                    n_params,
                    (pacing, seconds),
                    || {
                        threads
                            .into_iter()
                            .map(|t| {
                                t.join()
                                    .map_err(|_| anyhow::anyhow!("a reader thread panicked"))?
                            })
                            .collect::<anyhow::Result<Vec<_>>>()
                    },
                )?;
                latencies.extend(all.into_iter().flatten());
            }
        }
        stop_if_interrupted()?;
        latencies.sort_unstable();
        let q = |p| roles::bench_ipc::quantile(&latencies, p) as f64 / 1000.0;
        println!(
            "bench ipc params hidden={hidden} n_params={n_params} readers={readers} readers_are={} mode={} p50_us={:.1} p99_us={:.1} max_us={:.1} samples={}",
            pacing_name(pacing),
            mode.name(),
            q(0.5),
            q(0.99),
            q(1.0),
            latencies.len()
        );
        roles::role::clean_run(&run)?;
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
                        roles::bench_ipc::gradient_round_trips(&run, n_params, seconds, || {
                            peer_output(child)
                        })?;
                    (trips, text.trim().parse::<u64>()?)
                }
                PeerMode::Thread => {
                    let echo_run = run.clone();
                    let echo = std::thread::spawn(move || {
                        roles::bench_ipc::gradient_echo(&echo_run, n_params, Driver(None))
                    });
                    roles::bench_ipc::gradient_round_trips(&run, n_params, seconds, || {
                        echo.join()
                            .map_err(|_| anyhow::anyhow!("the echo thread panicked"))?
                    })?
                }
            };
            stop_if_interrupted()?;
            let q = |p| roles::bench_ipc::quantile(&trips, p) as f64 / 1000.0;
            println!(
                "bench ipc gradient hidden={hidden} n_params={n_params} mode={} rtt_p50_us={:.1} rtt_p99_us={:.1} max_us={:.1} round_trips={} answered={answered} memcpy_rtt_us={:.2}",
                mode.name(),
                q(0.5),
                q(0.99),
                q(1.0),
                trips.len(),
                memcpy_rtt_ns / 1000.0,
            );
            roles::role::clean_run(&run)?;
        }
    }
    Ok(())
}

/// Ends the case when Ctrl-C or SIGTERM arrived during it: its figure would cover only part of
/// its time, so it is not printed (`ipc` names the case in the error).
fn stop_if_interrupted() -> anyhow::Result<()> {
    if roles::bench_ipc::interrupted() {
        anyhow::bail!("interrupted");
    }
    Ok(())
}

/// `fulcrum bench-peer ...`: the far side of a process benchmark; prints what it measured.
pub fn peer(kind: &str, run_id: &str, args: &PeerArgs) -> anyhow::Result<()> {
    // A Ctrl-C at the terminal reaches the whole process group: the driver stops its peers in
    // order (or they give up when it is gone), so a peer ignores it. Ignored, not caught: a caught
    // signal would interrupt the system call under way, and iceoryx2 fails on that (`Interrupt`).
    for signal in [libc::SIGINT, libc::SIGTERM] {
        // SAFETY: signal(2) setting a disposition of SIG_IGN; no handler runs.
        if unsafe { libc::signal(signal, libc::SIG_IGN) } == libc::SIG_ERR {
            anyhow::bail!("could not ignore signal {signal}");
        }
    }
    let run = roles::role::RunId::new(run_id)?;
    let driver = Driver(Some(args.driver_pid));
    let measured = peer_measure(kind, &run, args, driver);
    // A driver that is gone cannot remove the run's files; the last of its peers does (while
    // another is alive the removal is refused, and that one tries in turn).
    if driver.is_gone() {
        let _ = roles::role::clean_run(&run);
    }
    measured
}

fn peer_measure(
    kind: &str,
    run: &roles::role::RunId,
    args: &PeerArgs,
    driver: Driver,
) -> anyhow::Result<()> {
    match kind {
        "rollout-reader" => {
            let got = roles::bench_ipc::rollout_reader(run, args.max_records, driver)?;
            println!("{got}");
        }
        "params-reader" => {
            let pacing = if args.barrier {
                Pacing::Barrier
            } else {
                IDLE_READERS
            };
            let lat = roles::bench_ipc::params_reader(
                run,
                args.index,
                args.readers,
                args.n_params,
                pacing,
                driver,
            )?;
            let text: Vec<String> = lat.iter().map(u64::to_string).collect();
            println!("{}", text.join(" "));
        }
        "gradient-echo" => {
            let answered = roles::bench_ipc::gradient_echo(run, args.n_params, driver)?;
            println!("{answered}");
        }
        other => anyhow::bail!("unknown benchmark peer {other:?}"),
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
