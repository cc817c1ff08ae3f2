//! The two sides of `fulcrum bench bridge`'s message cases (`fulcrum bench-bridge-peer`), on a
//! prepared run's real channels: the learner's side opens the learner's node and ports, the
//! actors' side an actor's, so between two hosts every message goes through both bridges exactly
//! as a run's do (validated on arrival, wake-ups recreated), and on one host it goes through
//! shared memory alone — the baseline, with the same code.
//!
//! Nothing but the run's own channels crosses, so the sides do not coordinate over a control
//! channel as `bench ipc`'s peers do: the actors' side starts when the first params arrive, each
//! side writes what it measured to its `--out` file once it has it, and the driver ends the case
//! by creating the stop file (the simulated hosts share the file system). A side whose driver is
//! gone gives up.

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use anyhow::{Context, bail};
use ipc::gradients::{self, GradientHeader};
use ipc::names::{self, InboxName, Role};
use ipc::params::{ParamsPublisher, ParamsStamp, ParamsSubscriber};
use ipc::rollouts::{Layout, RolloutHeader, RolloutReceiver, RolloutSender};
use ipc::wake::Inbox;
use roles::role::RunContext;

use crate::ipc::{Driver, GradientPorts, bench_record, bench_shape, now_ns, round_trip};

/// What a case measures.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Case {
    /// Rollouts from one actor to the learner: records per second at the learner.
    Rollouts,
    /// Params from the learner to every actor: the latency of each version at each actor.
    Params,
    /// An A3C actor's gradient and the params that answer it: the round trip.
    Gradients,
}

impl Case {
    /// Every case.
    pub const ALL: [Case; 3] = [Case::Rollouts, Case::Params, Case::Gradients];

    /// The name on the command line and in benchmark lines.
    pub fn name(self) -> &'static str {
        match self {
            Case::Rollouts => "rollouts",
            Case::Params => "params",
            Case::Gradients => "gradients",
        }
    }

    /// The case called `name`.
    pub fn parse(name: &str) -> anyhow::Result<Case> {
        Case::ALL
            .into_iter()
            .find(|c| c.name() == name)
            .with_context(|| format!("unknown bridge benchmark case {name:?}"))
    }
}

/// How a side runs.
#[derive(Debug, Clone)]
pub struct PeerArgs {
    /// The run directory on this side's host.
    pub run_dir: PathBuf,
    /// The run id (the learner host's).
    pub run_id: String,
    /// The case.
    pub case: Case,
    /// The actors' side: this actor's index.
    pub index: usize,
    /// Seconds to measure for.
    pub seconds: f64,
    /// The case is over once this file exists.
    pub stop_file: PathBuf,
    /// Where this side writes what it measured (one number per line).
    pub out: PathBuf,
    /// The driving `fulcrum bench bridge`.
    pub driver: Driver,
}

/// The params publication period of the params case (readers idle between two, as in `bench
/// ipc`'s idle case).
pub const PARAMS_PERIOD: Duration = Duration::from_millis(1);
/// Params are published this long before the params case measures (every reader attached and
/// the link warm).
const WARM_UP: Duration = Duration::from_millis(500);
/// After the stop, the rollouts' reader ends once nothing came for this long (the messages on
/// their way when the sender stopped are counted).
const DRAINED: Duration = Duration::from_millis(500);
/// How long a side waits for its peer (its first message, every reader) before giving up.
const PEER_LIMIT: Duration = Duration::from_secs(120);

/// True once the driver has ended the case; an error when the driver is gone.
fn stopped(args: &PeerArgs) -> anyhow::Result<bool> {
    args.driver.check()?;
    Ok(args.stop_file.exists())
}

/// Writes `lines` to `path`, whole or not at all (the driver waits for the file).
fn write_out(path: &Path, lines: &[String]) -> anyhow::Result<()> {
    rundir::run_dir::write_atomic(path, lines.join("\n").as_bytes())
}

/// The learner's side: a go signal and then, by case, takes rollouts, publishes params, or
/// answers gradients, until the stop file.
pub fn learner(args: &PeerArgs) -> anyhow::Result<()> {
    let ctx = RunContext::open(&args.run_dir, Some(&args.run_id))?;
    let (run, n) = (&ctx.run, ctx.config.actors);
    let node = names::node(run, Role::Learner)?;
    let inbox = Inbox::new(&node, run, InboxName::Learner, n)?;
    let params_out = ParamsPublisher::new(&node, run, ctx.expect, n)?;
    let params = vec![1e-3f32; ctx.expect.n_params];
    let mut version = 1;
    params_out.publish(&params, ParamsStamp::at(version))?;
    match args.case {
        Case::Rollouts => {
            let mut rollouts =
                RolloutReceiver::new(&node, run, ctx.rollout_limits(ctx.rollout_records()))?;
            let (mut records, mut messages) = (0u64, 0u64);
            let mut checksum = 0.0f32;
            let (mut first, mut last) = (None, Instant::now());
            let mut published = Instant::now();
            loop {
                // Every record is read, as a learner reads it, not only counted.
                let got = rollouts.drain(|_, r, _| {
                    records += r.len() as u64;
                    checksum += r.iter().map(|t| t.reward() + t.obs()[0]).sum::<f32>();
                })?;
                if got > 0 {
                    messages += got as u64;
                    first.get_or_insert_with(Instant::now);
                    last = Instant::now();
                    continue;
                }
                // Once stopped, what is still on its way is counted: the side ends when
                // nothing more came for a while.
                if stopped(args)? && last.elapsed() > DRAINED {
                    break;
                }
                if first.is_none() && published.elapsed() > Duration::from_millis(100) {
                    // The go signal again, for an actor that attached after it.
                    params_out.publish(&params, ParamsStamp::at(version))?;
                    published = Instant::now();
                }
                if !inbox.wait(Duration::from_millis(20))? {
                    rollouts.update_connections()?;
                }
            }
            std::hint::black_box(checksum);
            let span = first.map_or(0.0, |f| last.duration_since(f).as_secs_f64());
            write_out(
                &args.out,
                &[records.to_string(), messages.to_string(), span.to_string()],
            )
        }
        Case::Params => {
            wait_for_actors(&ctx, args)?;
            // Publications before the measurement: every reader attached, the link warm.
            let warm = Instant::now();
            while warm.elapsed() < WARM_UP {
                version += 1;
                params_out.publish(&params, ParamsStamp::at(version))?;
                std::thread::sleep(PARAMS_PERIOD);
            }
            let mut sent = Vec::new();
            let start = Instant::now();
            while start.elapsed().as_secs_f64() < args.seconds {
                version += 1;
                sent.push(format!("{version} {}", now_ns()));
                params_out.publish(&params, ParamsStamp::at(version))?;
                std::thread::sleep(PARAMS_PERIOD);
            }
            write_out(&args.out, &sent)?;
            // Stay (with the last params) until the readers are done.
            while !stopped(args)? {
                std::thread::sleep(Duration::from_millis(20));
            }
            Ok(())
        }
        Case::Gradients => {
            let mut gradients_in = gradients::receiver(&node, run, ctx.expect, n)?;
            let mut answered = 0u64;
            let mut applied = params.clone();
            loop {
                let mut newest = None;
                gradients_in.drain(|h, g, ()| {
                    for (p, g) in applied.iter_mut().zip(g) {
                        *p -= 1e-3 * g;
                    }
                    newest = Some(h.seq);
                })?;
                if let Some(seq) = newest {
                    params_out.publish(&applied, ParamsStamp::at(seq + 1))?;
                    answered += 1;
                    continue;
                }
                if stopped(args)? {
                    break;
                }
                if !inbox.wait(Duration::from_millis(20))? {
                    gradients_in.update_connections()?;
                    params_out.update_connections()?;
                }
            }
            write_out(&args.out, &[answered.to_string()])
        }
    }
}

/// Waits until every actor of the run is alive on this host (itself, or the bridge's proxy of
/// a remote one).
fn wait_for_actors(ctx: &RunContext, args: &PeerArgs) -> anyhow::Result<()> {
    let start = Instant::now();
    loop {
        let alive = ipc::cleanup::nodes(&ctx.run)?
            .iter()
            .filter(|n| n.alive && matches!(n.role(), Some(Role::Actor(_))))
            .count();
        if alive >= ctx.config.actors {
            return Ok(());
        }
        if start.elapsed() > PEER_LIMIT || stopped(args)? {
            bail!("only {alive} of {} actors came", ctx.config.actors);
        }
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// The actors' side: waits for the first params, then by case sends rollouts, records the
/// versions it receives, or makes gradient round trips; stays until the stop file.
pub fn actor(args: &PeerArgs) -> anyhow::Result<()> {
    let ctx = RunContext::open(&args.run_dir, Some(&args.run_id))?;
    let (run, n, k) = (&ctx.run, ctx.config.actors, args.index);
    let node = names::node(run, Role::Actor(k))?;
    let inbox = Inbox::new(&node, run, InboxName::Actors, n)?;
    let mut params_in = ParamsSubscriber::new(&node, run, ctx.expect, n)?;
    let mut params = vec![0.0f32; ctx.expect.n_params];
    let start = Instant::now();
    let mut seen = loop {
        if let Some(stamp) = params_in.latest(&mut params)? {
            break stamp.params_version;
        }
        if start.elapsed() > PEER_LIMIT || stopped(args)? {
            bail!("no params came in {PEER_LIMIT:?}");
        }
        inbox.wait(Duration::from_millis(20))?;
    };
    let lines = match args.case {
        Case::Rollouts => {
            let size = ctx.rollout_records();
            // The benchmark's runs are CartPole's, whose records the benchmark record is.
            anyhow::ensure!(
                ctx.record_shape() == bench_shape(),
                "the bridge benchmark's run is not CartPole's"
            );
            let sender =
                RolloutSender::new(&node, run, n, size, &bench_shape(), ctx.rollout_inbox())?;
            let record = bench_record();
            let header = RolloutHeader {
                config_hash: ctx.expect.config_hash,
                params_version: seen,
                seq: 0,
                incarnation: 1,
                actor_idx: k as u32,
                n_envs: ctx.config.envs_per_actor as u32,
                n_records: 0,
                layout: Layout::TimeMajor as u32,
            };
            let mut sent = 0u64;
            let start = Instant::now();
            while start.elapsed().as_secs_f64() < args.seconds {
                let header = RolloutHeader {
                    seq: sent,
                    ..header
                };
                if sender.send(header, size, |_, w| w.copy_from_slice(&record))? == 1 {
                    sent += 1;
                } else {
                    // The reader (the learner, or this host's bridge) is full.
                    std::thread::yield_now();
                }
            }
            vec![sent.to_string(), start.elapsed().as_secs_f64().to_string()]
        }
        Case::Params => {
            let mut got = Vec::new();
            while !stopped(args)? {
                if let Some(stamp) = params_in.latest(&mut params)? {
                    if stamp.params_version != seen {
                        got.push(format!("{} {}", stamp.params_version, now_ns()));
                        seen = stamp.params_version;
                    }
                } else {
                    inbox.wait(Duration::from_millis(20))?;
                }
            }
            got
        }
        Case::Gradients => {
            let sender = gradients::sender(&node, run, &ctx.expect, n)?;
            let header = GradientHeader {
                config_hash: ctx.expect.config_hash,
                layout_hash: ctx.expect.layout_hash,
                n_params: params.len() as u64,
                actor_idx: k as u32,
                n_transitions: 16,
                ..GradientHeader::default()
            };
            let ports = GradientPorts {
                sender: &sender,
                params_in: &mut params_in,
                inbox: &inbox,
            };
            round_trips(args, ports, &mut params, header)?
        }
    };
    write_out(&args.out, &lines)?;
    while !stopped(args)? {
        std::thread::sleep(Duration::from_millis(20));
    }
    Ok(())
}

/// Gradient round trips through `ports` for `args.seconds` after a warm-up that ends at the
/// first answer; returns each in nanoseconds. `header` is every gradient's but for its sequence
/// number.
fn round_trips(
    args: &PeerArgs,
    mut ports: GradientPorts<'_>,
    params: &mut [f32],
    header: GradientHeader,
) -> anyhow::Result<Vec<String>> {
    let gradient: Vec<f32> = (0..params.len()).map(|i| (i % 7) as f32 * 1e-3).collect();
    let mut round = |seq: u64, patience: Duration| {
        round_trip(
            &mut ports,
            GradientHeader { seq, ..header },
            &gradient,
            &mut *params,
            patience,
        )
    };
    let mut seq = 1u64;
    let warm_up = Instant::now();
    while !round(seq, Duration::from_millis(200))? {
        if warm_up.elapsed() > PEER_LIMIT || stopped(args)? {
            bail!("no gradient was answered in {PEER_LIMIT:?}");
        }
        seq += 1;
    }
    let mut trips = Vec::new();
    let start = Instant::now();
    while start.elapsed().as_secs_f64() < args.seconds {
        seq += 1;
        let sent = Instant::now();
        if !round(seq, Duration::from_secs(5))? {
            bail!("gradient {seq} got no answer within 5 s");
        }
        trips.push(sent.elapsed().as_nanos().to_string());
    }
    Ok(trips)
}
