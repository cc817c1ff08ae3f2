//! The two sides of `fulcrum bench ipc`, on the run's real channels (validation and wake-ups
//! included): rollout throughput from one sender to one reader, and params broadcast latency from
//! the learner's publisher to K readers. The driver (`super`) runs the peers as processes or
//! threads; this module only measures.
//!
//! Coordination uses the control channel: a peer says Ready once its ports exist, the driver
//! sends Stop when the time is up or it is interrupted ([`interrupt`]); a peer whose driver is
//! gone gives up. Clocks: throughput is records the reader received over the sender's window; a
//! latency is the reader's receive time minus the send time the publisher wrote into the header
//! of the benchmark's own params channel ([`super::timed`]; CLOCK_REALTIME, common to every
//! process of the machine).

use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

use anyhow::bail;
use ipc::control::{Control, ControlKind, ControlRole};
use ipc::gradients::{self, GradientHeader};
use ipc::names::{self, InboxName, Role, RunId};
use ipc::params::{Expect, ParamsPublisher, ParamsStamp, ParamsSubscriber};
use ipc::port::{Receiver, Sender};
use ipc::record::{ActionValue, ActionWords, Fields, RecordShape};
use ipc::rollouts::{Layout, RolloutHeader, RolloutLimits, RolloutReceiver, RolloutSender};
use ipc::wake::Inbox;

use super::timed::{TimedParamsChannel, TimedParamsHeader, TimedParamsLimits};

/// Set when the driver is asked to stop (Ctrl-C, SIGTERM).
static INTERRUPTED: AtomicBool = AtomicBool::new(false);

/// Asks every measuring loop of this process to end early: the case that is running then stops
/// its peers and returns as a finished one does, so its shared memory can be removed.
pub fn interrupt() {
    INTERRUPTED.store(true, Ordering::Relaxed);
}

/// True once [`interrupt`] was called.
pub fn interrupted() -> bool {
    INTERRUPTED.load(Ordering::Relaxed)
}

/// The process that drives a peer process (`None` for a peer thread, which dies with its driver).
/// A peer waits for the driver's Stop; a peer process whose driver died before saying it (killed,
/// or failed between its ports and its Stop) gives up instead of waiting for ever. An orphaned
/// process is adopted by another, so its parent is no longer the driver; the driver's pid comes
/// from the driver itself, so a driver that died before the peer started is noticed too.
#[derive(Debug, Clone, Copy)]
pub struct Driver(pub Option<u32>);

impl Driver {
    /// True when this is a peer process and its driver is no longer its parent.
    pub fn is_gone(self) -> bool {
        self.0
            .is_some_and(|pid| std::os::unix::process::parent_id() != pid)
    }

    /// An error once the driver is gone.
    pub(crate) fn check(self) -> anyhow::Result<()> {
        match self.0 {
            Some(pid) if self.is_gone() => bail!("the benchmark's driver (pid {pid}) is gone"),
            _ => Ok(()),
        }
    }
}

/// The config hash of a benchmark run.
const BENCH_HASH: u64 = 0x00be_0c4b_e0c4_be0c;

/// Now on CLOCK_REALTIME, which every process of the machine (and every network namespace) shares.
pub(crate) fn now_ns() -> u64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos() as u64)
}

fn control(
    node: &names::RoleNode,
    run: &RunId,
    n: usize,
    role: ControlRole,
    idx: u32,
) -> anyhow::Result<Control> {
    Ok(Control::new(node, run, BENCH_HASH, n, role, idx)?)
}

/// Waits until `n` peers said Ready (or `timeout` passes).
fn await_ready(
    control: &mut Control,
    inbox: &Inbox,
    n: usize,
    timeout: Duration,
) -> anyhow::Result<()> {
    let start = Instant::now();
    let mut ready = std::collections::HashSet::new();
    while ready.len() < n {
        for m in control.receive()? {
            if m.kind == ControlKind::Ready && m.role == ControlRole::Actor {
                ready.insert(m.index);
            }
        }
        if start.elapsed() > timeout {
            bail!("only {} of {n} benchmark peers became ready", ready.len());
        }
        if !inbox.wait(Duration::from_millis(10))? {
            control.update_connections()?;
        }
    }
    Ok(())
}

fn stopped(control: &mut Control) -> anyhow::Result<bool> {
    Ok(control
        .receive()?
        .iter()
        .any(|m| m.kind == ControlKind::Stop && m.role == ControlRole::Launcher))
}

/// What a peer with nothing to take found.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Idle {
    /// The driver said Stop.
    Stop,
    /// A wake-up came.
    Woken,
    /// Nothing came for a while: the driver is still there (else an error) and the peer's
    /// control ports are connected to any that appeared late.
    Quiet,
}

/// A peer's step when it has nothing to take: ends at the driver's Stop, else waits for a
/// wake-up.
fn idle(control: &mut Control, inbox: &Inbox, driver: Driver) -> anyhow::Result<Idle> {
    if stopped(control)? {
        return Ok(Idle::Stop);
    }
    if inbox.wait(Duration::from_millis(50))? {
        return Ok(Idle::Woken);
    }
    driver.check()?;
    control.update_connections()?;
    Ok(Idle::Quiet)
}

/// The reader side: takes rollouts until the driver says Stop; returns the records it received.
pub fn rollout_reader(run: &RunId, max_records: usize, driver: Driver) -> anyhow::Result<u64> {
    let node = names::node(run, Role::Actor(0))?;
    let inbox = Inbox::new(&node, run, InboxName::Learner, 1)?;
    let mut control = control(&node, run, 1, ControlRole::Actor, 0)?;
    let mut reader = rollouts_in(&node, run, 1, max_records)?;
    control.send(ControlKind::Ready, 0)?;
    let mut records = 0u64;
    let mut checksum = 0.0f32;
    loop {
        // Every record is read (as a learner reads it), not only counted.
        let got = reader.drain(|_, r, _| {
            records += r.len() as u64;
            checksum += r.iter().map(|t| t.reward() + t.obs()[0]).sum::<f32>();
        })?;
        if got == 0 && idle(&mut control, &inbox, driver)? == Idle::Stop {
            break;
        }
    }
    std::hint::black_box(checksum);
    Ok(records)
}

/// The records of every benchmark rollout: CartPole's.
pub(crate) fn bench_shape() -> RecordShape {
    RecordShape {
        obs_dim: 4,
        action: ActionWords::Index { n: 2 },
    }
}

/// The record every benchmark rollout is made of: a valid CartPole transition.
pub(crate) fn bench_record() -> Vec<u32> {
    let shape = bench_shape();
    let mut words = vec![0; shape.words()];
    shape.write(
        &Fields {
            obs: &[0.1, 0.2, 0.3, 0.4],
            next_obs: &[0.5, 0.6, 0.7, 0.8],
            reward: 1.0,
            log_prob: -0.7,
            discount: 1.0,
            episode_end: false,
            action: ActionValue::Index(1),
        },
        &mut words,
    );
    words
}

/// The sender side: once the reader is ready, sends rollouts of `size` records for `seconds`
/// (a rollout refused by a full reader is sent again), then says Stop and runs `until_done` (which
/// waits for the reader) while its ports still exist — a message whose sender is gone before the
/// reader attached is lost. Returns the seconds it sent for, and what `until_done` returned.
pub fn rollout_sender<T>(
    run: &RunId,
    size: usize,
    seconds: f64,
    until_done: impl FnOnce() -> anyhow::Result<T>,
) -> anyhow::Result<(f64, T)> {
    let node = names::tool_node(run)?;
    let inbox = Inbox::new(&node, run, InboxName::ReplayServer, 1)?;
    let mut control = control(&node, run, 1, ControlRole::Launcher, 0)?;
    let sender = RolloutSender::new(&node, run, 1, size, &bench_shape(), InboxName::Learner)?;
    await_ready(&mut control, &inbox, 1, Duration::from_secs(20))?;
    let record = bench_record();
    let header = RolloutHeader {
        config_hash: BENCH_HASH,
        params_version: 0,
        seq: 0,
        incarnation: 1,
        actor_idx: 0,
        n_envs: 1,
        n_records: 0,
        layout: Layout::TimeMajor as u32,
    };
    sender.update_connections()?;
    let start = Instant::now();
    let mut sent = 0u64;
    while start.elapsed().as_secs_f64() < seconds && !interrupted() {
        if sender.send(
            RolloutHeader {
                seq: sent,
                ..header
            },
            size,
            |_, words| words.copy_from_slice(&record),
        )? == 1
        {
            sent += 1;
        } else {
            std::thread::yield_now();
        }
    }
    // The whole sending window: a lower bound of the rate (the reader may still be draining).
    let elapsed = start.elapsed().as_secs_f64();
    // Let the reader drain what is queued before it is told to stop.
    std::thread::sleep(Duration::from_millis(50));
    control.send(ControlKind::Stop, sent)?;
    let done = until_done()?;
    drop(sender);
    Ok((elapsed, done))
}

/// Latencies one params reader saw, in nanoseconds, sorted.
pub type Latencies = Vec<u64>;

/// How the params publisher paces its publications.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Pacing {
    /// One every period: the readers are idle (blocked) when params come.
    Period(Duration),
    /// The next as soon as every reader has reported the last (an empty rollout stamped with
    /// its version, as A2C actors send theirs): the readers wait at a barrier when params come.
    Barrier,
}

/// A params reader: records the latency of every publication until Stop; at a barrier it reports
/// every version it takes.
pub fn params_reader(
    run: &RunId,
    index: u32,
    readers: usize,
    n_params: usize,
    pacing: Pacing,
    driver: Driver,
) -> anyhow::Result<Latencies> {
    let node = names::node(run, Role::Actor(index as usize))?;
    let inbox = Inbox::new(&node, run, InboxName::Actors, readers)?;
    let mut control = control(&node, run, readers, ControlRole::Actor, index)?;
    let limits = TimedParamsLimits {
        config_hash: BENCH_HASH,
        n_params,
    };
    let mut sub = Receiver::<TimedParamsChannel>::open(&node, run, readers, limits)?;
    // At a barrier: where this reader reports the versions it takes.
    let reports = (pacing == Pacing::Barrier)
        .then(|| RolloutSender::new(&node, run, readers, 1, &bench_shape(), InboxName::Learner))
        .transpose()?;
    let mut out = vec![0.0f32; n_params];
    let mut lat = Vec::new();
    control.send(ControlKind::Ready, 0)?;
    loop {
        // The newest publication waiting, copied out as an actor takes its params.
        let mut newest = None;
        sub.drain(|h, params, ()| {
            out.copy_from_slice(params);
            newest = Some(*h);
        })?;
        if let Some(r) = newest {
            lat.push(now_ns().saturating_sub(r.sent_ns));
            if let Some(reports) = &reports {
                let header = RolloutHeader {
                    config_hash: BENCH_HASH,
                    params_version: r.version,
                    seq: r.version,
                    incarnation: 1,
                    actor_idx: index,
                    n_envs: 1,
                    n_records: 0,
                    layout: Layout::Transitions as u32,
                };
                reports.send(header, 0, |_, _| unreachable!("an empty rollout"))?;
            }
        } else if idle(&mut control, &inbox, driver)? == Idle::Stop {
            break;
        }
    }
    lat.sort_unstable();
    Ok(lat)
}

/// The publisher: once `readers` readers are ready, publishes params of `n_params` floats paced
/// by `pacing` for `seconds` (the send time in the header), then says Stop and runs `until_done`
/// (which waits for the readers) while its ports still exist.
pub fn params_publisher<T>(
    run: &RunId,
    readers: usize,
    n_params: usize,
    pacing: Pacing,
    seconds: f64,
    until_done: impl FnOnce() -> anyhow::Result<T>,
) -> anyhow::Result<(u64, T)> {
    let node = names::node(run, Role::Learner)?;
    let inbox = Inbox::new(&node, run, InboxName::Learner, readers)?;
    let mut control = control(&node, run, readers, ControlRole::Launcher, 0)?;
    let publisher =
        Sender::<TimedParamsChannel>::open(&node, run, readers, n_params, Some(InboxName::Actors))?;
    // At a barrier: the readers' reports of the versions they took.
    let mut reports = (pacing == Pacing::Barrier)
        .then(|| rollouts_in(&node, run, readers, 1))
        .transpose()?;
    await_ready(&mut control, &inbox, readers, Duration::from_secs(20))?;
    publisher.update_connections()?;
    std::thread::sleep(Duration::from_millis(20));
    let params: Vec<f32> = (0..n_params).map(|i| i as f32 * 1e-3).collect();
    let mut reported = vec![false; readers];
    let start = Instant::now();
    let mut sent = 0u64;
    while start.elapsed().as_secs_f64() < seconds && !interrupted() {
        let header = TimedParamsHeader {
            config_hash: BENCH_HASH,
            version: sent,
            sent_ns: now_ns(),
            n_params: n_params as u64,
        };
        publisher.send_slice(header, &params)?;
        if let Some(reports) = &mut reports {
            reported.fill(false);
            let asked = Instant::now();
            loop {
                reports.drain(|h, _, _| {
                    if h.params_version == sent {
                        reported[h.actor_idx as usize] = true;
                    }
                })?;
                if reported.iter().all(|r| *r) {
                    break;
                }
                if !inbox.wait(Duration::from_millis(50))? {
                    if asked.elapsed() > Duration::from_secs(1) {
                        bail!("a params reader did not report version {sent} within 1 s");
                    }
                    // A reader that attached late has not seen this version: it is in
                    // history, handed over now.
                    publisher.update_connections()?;
                }
            }
        } else if let Pacing::Period(period) = pacing {
            std::thread::sleep(period);
        }
        sent += 1;
    }
    control.send(ControlKind::Stop, sent)?;
    let done = until_done()?;
    drop(publisher);
    Ok((sent, done))
}

/// The learner side of the gradient round trip: reads every gradient (applying it to its params,
/// as a learner reads one) and answers each with params of the same size whose version is the
/// gradient's sequence number + 1, until Stop. Returns the gradients answered.
pub fn gradient_echo(run: &RunId, n_params: usize, driver: Driver) -> anyhow::Result<u64> {
    let node = names::node(run, Role::Learner)?;
    let inbox = Inbox::new(&node, run, InboxName::Learner, 1)?;
    let mut control = control(&node, run, 1, ControlRole::Actor, 0)?;
    let expect = bench_expect(n_params);
    let mut gradients_in = gradients::receiver(&node, run, expect, 1)?;
    let params_out = ParamsPublisher::new(&node, run, expect, 1)?;
    let mut params = vec![0.0f32; n_params];
    let mut answered = 0u64;
    control.send(ControlKind::Ready, 0)?;
    loop {
        let mut newest = None;
        gradients_in.drain(|h, g, ()| {
            for (p, g) in params.iter_mut().zip(g) {
                *p -= 1e-3 * g;
            }
            newest = Some(h.seq);
        })?;
        if let Some(seq) = newest {
            params_out.publish(&params, ParamsStamp::at(seq + 1))?;
            answered += 1;
        } else {
            match idle(&mut control, &inbox, driver)? {
                Idle::Stop => break,
                Idle::Woken => {}
                Idle::Quiet => params_out.update_connections()?,
            }
        }
    }
    Ok(answered)
}

/// The actor side of the gradient round trip: once the echo is ready, sends a gradient of
/// `n_params` floats and waits for the params that answer it, again and again for `seconds`
/// (after a warm-up that lasts until the first answer: both ends attach lazily). Then says Stop
/// and runs `until_done` while its ports still exist. Returns every round trip in nanoseconds,
/// sorted, and what `until_done` returned.
pub fn gradient_round_trips<T>(
    run: &RunId,
    n_params: usize,
    seconds: f64,
    until_done: impl FnOnce() -> anyhow::Result<T>,
) -> anyhow::Result<(Latencies, T)> {
    let node = names::node(run, Role::Actor(0))?;
    let inbox = Inbox::new(&node, run, InboxName::Actors, 1)?;
    let mut control = control(&node, run, 1, ControlRole::Launcher, 0)?;
    let expect = bench_expect(n_params);
    let sender = gradients::sender(&node, run, &expect, 1)?;
    let mut params_in = ParamsSubscriber::new(&node, run, expect, 1)?;
    await_ready(&mut control, &inbox, 1, Duration::from_secs(20))?;
    sender.update_connections()?;
    let gradient: Vec<f32> = (0..n_params).map(|i| (i % 7) as f32 * 1e-3).collect();
    let mut params = vec![0.0f32; n_params];
    let header = |seq| GradientHeader {
        config_hash: expect.config_hash,
        layout_hash: expect.layout_hash,
        seq,
        n_params: n_params as u64,
        n_transitions: 16,
        ..GradientHeader::default()
    };
    let mut ports = GradientPorts {
        sender: &sender,
        params_in: &mut params_in,
        inbox: &inbox,
    };
    let mut round = |seq: u64, patience: Duration| {
        round_trip(&mut ports, header(seq), &gradient, &mut params, patience)
    };
    let mut seq = 0u64;
    let warm_up = Instant::now();
    while !round(seq, Duration::from_millis(20))? {
        if warm_up.elapsed() > Duration::from_secs(20) {
            bail!("the gradient echo never answered");
        }
        seq += 1;
    }
    let mut trips = Vec::new();
    let start = Instant::now();
    while start.elapsed().as_secs_f64() < seconds && !interrupted() {
        seq += 1;
        let sent = Instant::now();
        if !round(seq, Duration::from_secs(1))? {
            bail!("gradient {seq} got no answer within 1 s");
        }
        trips.push(sent.elapsed().as_nanos() as u64);
    }
    control.send(ControlKind::Stop, seq)?;
    let done = until_done()?;
    drop(sender);
    trips.sort_unstable();
    Ok((trips, done))
}

/// An A3C actor's ports: where it sends its gradients, where the params that answer them come,
/// and the inbox that wakes it when they do.
#[derive(Debug)]
pub(crate) struct GradientPorts<'a> {
    /// The gradient sender, to the learner.
    pub(crate) sender: &'a gradients::GradientSender,
    /// The params subscriber, from the learner.
    pub(crate) params_in: &'a mut ParamsSubscriber,
    /// The actor's inbox, woken when params arrive.
    pub(crate) inbox: &'a Inbox,
}

/// Sends `gradient` with `header` through `ports` and waits up to `patience` for the params that
/// answer it (version `header.seq + 1`, copied into `params`); false when none came.
pub(crate) fn round_trip(
    ports: &mut GradientPorts<'_>,
    header: GradientHeader,
    gradient: &[f32],
    params: &mut [f32],
    patience: Duration,
) -> anyhow::Result<bool> {
    ports.sender.send_slice(header, gradient)?;
    let start = Instant::now();
    loop {
        if let Some(stamp) = ports.params_in.latest(params)?
            && stamp.params_version == header.seq + 1
        {
            return Ok(true);
        }
        let spent = start.elapsed();
        if spent >= patience {
            return Ok(false);
        }
        ports.inbox.wait(patience - spent)?;
    }
}

/// A rollout reader of a benchmark run with `n_actors` one-env senders.
fn rollouts_in(
    node: &names::RoleNode,
    run: &RunId,
    n_actors: usize,
    max_records: usize,
) -> anyhow::Result<RolloutReceiver> {
    Ok(RolloutReceiver::new(
        node,
        run,
        RolloutLimits {
            config_hash: BENCH_HASH,
            n_actors: n_actors as u32,
            n_envs: 1,
            shape: bench_shape(),
            max_records,
        },
    )?)
}

fn bench_expect(n_params: usize) -> Expect {
    Expect {
        config_hash: BENCH_HASH,
        layout_hash: 1,
        n_params,
    }
}
