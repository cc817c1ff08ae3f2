//! The bridge role: a run's channels across hosts, over Zenoh.
//!
//! One bridge per host, in a star: the learner's host listens (the hub), each actor host connects
//! to it (a spoke). Every role keeps talking iceoryx2 on its own host; the bridge mirrors only the
//! channels that must cross — rollouts, gradients, episodes and the actors' control up; params
//! and the learner's, replay server's and launcher's control down — and the liveness of the roles
//! on the other side, as proxy nodes, so the learner's barrier and stop, the actors' "learner
//! gone" check and `fulcrum clean` work across hosts with no change to the roles. The replay
//! server stays beside the learner.
//!
//! - [`keys`]: the Zenoh keys of a run (run id, config hash, wire version in every one);
//! - [`wire`]: a message as bytes (its iceoryx2 bytes, checked again on arrival);
//! - [`tls`]: the run's certificate authority, the hub's and the actor hosts' certificates, the
//!   join bundle;
//! - [`endpoint`]: `HOST:PORT`, checked;
//! - [`session`]: the Zenoh session, safe by default (mutual TLS, no scouting, one listening
//!   address, an access-control list, a message size limit);
//! - [`link`]: what both sides share (the queue from Zenoh's threads, QoS, tokens, counters);
//! - [`ingest`]: messages from the other host, checked and published on this one;
//! - [`join`]: the run's config and remote actors, asked of the hub by `fulcrum join`;
//! - [`hub`] and [`spoke`]: the two sides' threads.

pub mod endpoint;
pub mod hub;
pub mod ingest;
pub mod join;
pub mod keys;
pub mod link;
pub mod session;
pub mod spoke;
pub mod tls;
pub mod wire;

use std::path::PathBuf;
use std::sync::Arc;
use std::time::Duration;

use anyhow::{Context, bail};
use roles::role::{RunContext, StopFlag};
use zenoh::Wait as _;

use crate::keys::Keys;
use crate::link::Shared;
use crate::session::{Endpoint, Security, Side, Tuning};

/// The flags of a bridge (`fulcrum role bridge`, the `bridge` binary).
#[derive(Debug, Clone, PartialEq, clap::Args)]
pub struct BridgeArgs {
    /// The run directory (its config.toml is the run's resolved config; on an actor host, a copy
    /// of the hub's).
    #[arg(long)]
    pub run_dir: PathBuf,
    /// The run id [default: derived from the run directory]; every host of a run uses the
    /// learner host's.
    #[arg(long)]
    pub run_id: Option<String>,
    /// The learner's host: listen on HOST:PORT for the actor hosts (writes the run's certificates
    /// and its join bundle to RUN_DIR/tls/ unless --insecure).
    #[arg(
        long,
        value_name = "HOST:PORT",
        conflicts_with = "connect",
        required_unless_present = "connect"
    )]
    pub listen: Option<Endpoint>,
    /// An actor host: connect to the hub at HOST:PORT.
    #[arg(long, value_name = "HOST:PORT")]
    pub connect: Option<Endpoint>,
    /// An actor host: the join bundle (the hub's RUN_DIR/tls/join.bundle, copied here).
    #[arg(long, value_name = "FILE", conflicts_with = "listen")]
    pub bundle: Option<PathBuf>,
    /// Plain TCP: no authentication and no encryption. Only on a network you trust entirely.
    #[arg(long)]
    pub insecure: bool,
    /// Seconds to wait for the hub (an actor host), or for the learner, before giving up; and
    /// how long an actor host keeps a learner that went silent.
    #[arg(long, default_value_t = 30.0, value_parser = roles::role_flags::seconds, allow_negative_numbers = true)]
    pub connect_timeout: f64,
    /// The hub: the indices of the actors that run on other hosts (comma-separated), what
    /// `fulcrum join` is told; tokens of other indices are ignored.
    #[arg(long, value_delimiter = ',', conflicts_with = "connect")]
    pub remote_actors: Vec<usize>,
    /// The hub: the run's actors run in lock-step (`--lockstep`), what `fulcrum join` is told
    /// (its actors then wait for the learner as the local ones do).
    #[arg(long, conflicts_with = "connect")]
    pub lockstep: bool,
}

impl BridgeArgs {
    /// The command line that parses back into `self` (the launcher's side).
    pub fn to_args(&self) -> Vec<std::ffi::OsString> {
        let mut args: Vec<std::ffi::OsString> =
            vec!["--run-dir".into(), self.run_dir.clone().into()];
        if let Some(id) = &self.run_id {
            args.extend(["--run-id".into(), id.into()]);
        }
        if let Some(at) = &self.listen {
            args.extend(["--listen".into(), at.to_string().into()]);
        }
        if let Some(hub) = &self.connect {
            args.extend(["--connect".into(), hub.to_string().into()]);
        }
        if let Some(bundle) = &self.bundle {
            args.extend(["--bundle".into(), bundle.clone().into()]);
        }
        if self.insecure {
            args.push("--insecure".into());
        }
        args.extend([
            "--connect-timeout".into(),
            self.connect_timeout.to_string().into(),
        ]);
        if !self.remote_actors.is_empty() {
            let list: Vec<String> = self.remote_actors.iter().map(usize::to_string).collect();
            args.extend(["--remote-actors".into(), list.join(",").into()]);
        }
        if self.lockstep {
            args.push("--lockstep".into());
        }
        args
    }
}

/// Runs a bridge process to its end; Ctrl-C or SIGTERM ends it cleanly. The last process of a
/// run on this host to leave removes the run's shared-memory files. The run directory is opened
/// once.
pub fn run_role(args: &BridgeArgs) -> anyhow::Result<()> {
    let stop = StopFlag::new();
    let flag = stop.clone();
    ctrlc::set_handler(move || flag.set()).context("installing the Ctrl-C/SIGTERM handler")?;
    let ctx = RunContext::open(&args.run_dir, args.run_id.as_deref())?;
    let result = run(&ctx, args, stop);
    if let Err(e) = roles::role::clean_run(&ctx.run) {
        tracing::debug!("run files left to the other roles: {e:#}");
    }
    result
}

/// The join bundle of a run directory.
pub fn bundle_path(run_dir: &std::path::Path) -> PathBuf {
    run_dir.join("tls").join("join.bundle")
}

/// Checks that `bundle` (read from `path`) is of the run `ctx`.
pub fn check_bundle(
    bundle: &tls::Bundle,
    path: &std::path::Path,
    ctx: &RunContext,
) -> anyhow::Result<()> {
    if bundle.run_id != ctx.run.as_str() {
        bail!(
            "{} is the join bundle of run {}, and this is {}",
            path.display(),
            bundle.run_id,
            ctx.describe()
        );
    }
    if bundle.config_hash()? != ctx.expect.config_hash {
        bail!(
            "{} is for config {}, and {} has config {:016x}: copy the hub's config.toml",
            path.display(),
            bundle.config_hash,
            ctx.run_dir.config_path().display(),
            ctx.expect.config_hash
        );
    }
    Ok(())
}

/// How long a silent peer is given before its tokens are withdrawn.
const LEASE: Duration = Duration::from_secs(5);

/// Runs the bridge of the run `ctx` to its end: the run's stop (or `stop`) on the hub, the run's
/// stop and this host's actors gone on an actor host.
fn run(ctx: &RunContext, args: &BridgeArgs, stop: StopFlag) -> anyhow::Result<()> {
    let keys = Keys::new(&ctx.run, ctx.expect.config_hash);
    let tls_dir = args.run_dir.join("tls");
    let connect_timeout = Duration::from_secs_f64(args.connect_timeout);
    let losses = hub::Losses::from_env()?;
    let (side, security) = match (&args.listen, &args.connect) {
        (Some(at), None) => {
            if at.is_unspecified() {
                bail!(
                    "--listen {at}: listen on an address of this host that the actor hosts reach (the hub's certificate names it), not on every address"
                );
            }
            let identity = (!args.insecure)
                .then(|| tls::hub_identity(&tls_dir, ctx.run.as_str(), &at.host))
                .transpose()?;
            let bundle = tls::Bundle::of_hub(
                identity.as_ref().map(|_| tls_dir.as_path()),
                ctx.run.as_str(),
                ctx.expect.config_hash,
                &at.to_string(),
            )?;
            let path = bundle_path(&args.run_dir);
            if identity.is_none() {
                std::fs::create_dir_all(&tls_dir)
                    .with_context(|| format!("creating {}", tls_dir.display()))?;
            }
            bundle.write(&path)?;
            tracing::info!(bundle = %path.display(), "the join bundle for the actor hosts");
            let security = identity.map_or(Security::Insecure, Security::Tls);
            (Side::Hub(at.clone()), security)
        }
        (None, Some(hub)) => {
            let bundle = args.bundle.as_deref().map(tls::Bundle::read).transpose()?;
            if let Some(bundle) = &bundle {
                check_bundle(bundle, args.bundle.as_deref().unwrap_or(&tls_dir), ctx)?;
            }
            let security = session::security(
                bundle.as_ref().zip(args.bundle.as_deref()),
                args.insecure,
                &tls_dir,
            )?;
            (Side::Spoke(hub.clone()), security)
        }
        _ => bail!(
            "a bridge either listens (--listen, the learner's host) or connects (--connect, an actor host)"
        ),
    };
    let tuning = Tuning {
        max_message_size: 2 * hub::largest_message(ctx) + 65536,
        lease: LEASE,
        connect_timeout,
    };
    let session = session::open(&side, &security, &keys, tuning)?;
    tracing::info!(
        run = ctx.run.as_str(),
        zid = %session.zid(),
        "bridge {} {}",
        match &side {
            Side::Hub(at) => format!("listening on {at}"),
            Side::Spoke(hub) => format!("connected to the hub at {hub}"),
        },
        match &security {
            Security::Tls(_) => "(QUIC with mutual TLS)",
            Security::Insecure => "(plain TCP, --insecure)",
        }
    );
    let _answer = match side {
        Side::Hub(_) => {
            let config = std::fs::read_to_string(ctx.run_dir.config_path())
                .with_context(|| format!("reading {}", ctx.run_dir.config_path().display()))?;
            Some(join::answer(
                &session,
                &keys,
                &join::RunAnswer {
                    config,
                    remote_actors: args.remote_actors.clone(),
                    lockstep: args.lockstep,
                },
            )?)
        }
        Side::Spoke(_) => None,
    };
    let shared = Arc::new(Shared::default());
    let (tx, rx) = link::queue();
    // What the other side sends: the hub hears what goes up, an actor host what comes down.
    let incoming = match &side {
        Side::Hub(_) => keys.all_up(),
        Side::Spoke(_) => keys.all_down(),
    };
    let subscriber = link::subscribe(&session, &keys, incoming, tx.clone(), shared.clone())?;
    let tokens = link::follow_tokens(&session, &keys, tx, shared.clone())?;
    // The hub's counters for the learner (`bridge.json`), on top of an earlier bridge's.
    let links_path = args.run_dir.join(runfiles::BRIDGE);
    let base = matches!(side, Side::Hub(_)).then(|| {
        let mut base = ctx.run_dir.read_host_links().unwrap_or_default();
        base.bridge_starts += 1;
        base
    });
    let write_links = {
        let shared = shared.clone();
        let path = links_path.clone();
        let mut written: Option<runfiles::HostLinks> = None;
        move || {
            if let Some(base) = &base {
                let links = shared.counters.links(base);
                if written != Some(links) {
                    match serde_json::to_vec(&links)
                        .map_err(anyhow::Error::from)
                        .and_then(|bytes| rundir::run_dir::write_atomic(&path, &bytes))
                    {
                        Ok(()) => written = Some(links),
                        Err(e) => tracing::warn!("could not write {}: {e:#}", path.display()),
                    }
                }
            }
        }
    };
    // The stop flag (Ctrl-C, SIGTERM) ends the bridge like the run's end; the counters are
    // written as they change.
    let watcher = {
        let shared = shared.clone();
        let stop = stop.clone();
        let mut write_links = write_links;
        std::thread::spawn(move || {
            loop {
                write_links();
                if shared.ending() {
                    break;
                }
                if stop.is_set() {
                    shared.finish();
                }
                std::thread::sleep(roles::role::POLL);
            }
        })
    };
    let side = &side;
    let result = std::thread::scope(|s| {
        let inbound = {
            let shared = shared.clone();
            let ctx = &ctx;
            s.spawn(move || {
                let r = match side {
                    Side::Hub(_) => hub::up(ctx, rx, shared.clone(), &args.remote_actors, losses),
                    Side::Spoke(_) => spoke::down(ctx, rx, shared.clone(), connect_timeout),
                };
                shared.finish();
                r
            })
        };
        let outbound = match side {
            Side::Hub(_) => hub::down(ctx, &session, &keys, &shared, connect_timeout),
            Side::Spoke(hub) => spoke::up(ctx, &session, &keys, &shared, hub, connect_timeout),
        };
        shared.finish();
        let inbound = inbound
            .join()
            .map_err(|_| anyhow::anyhow!("the bridge's inbound thread panicked"))?;
        outbound.and(inbound)
    });
    let _ = watcher.join();
    drop(subscriber);
    drop(tokens);
    tracing::info!("bridge finished: {}", shared.counters.describe());
    session
        .close()
        .wait()
        .map_err(|e| anyhow::anyhow!("closing the Zenoh session: {}", session::zenoh_message(&e)))
        .context("ending the bridge")?;
    result
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::Parser as _;

    #[derive(Debug, clap::Parser)]
    struct Line {
        #[command(flatten)]
        args: BridgeArgs,
    }

    #[test]
    fn a_bridges_flags_parse_back_from_the_command_line_the_launcher_writes() {
        let hub = BridgeArgs {
            run_dir: PathBuf::from("runs/a"),
            run_id: Some("r0123".into()),
            listen: Some("10.99.0.1:7447".parse().expect("endpoint")),
            connect: None,
            bundle: None,
            insecure: true,
            connect_timeout: 2.5,
            remote_actors: vec![2, 3],
            lockstep: true,
        };
        let spoke = BridgeArgs {
            run_dir: PathBuf::from("runs/b"),
            listen: None,
            connect: Some("10.99.0.1:7447".parse().expect("endpoint")),
            bundle: Some(PathBuf::from("join.bundle")),
            insecure: false,
            remote_actors: Vec::new(),
            lockstep: false,
            ..hub.clone()
        };
        for args in [hub, spoke] {
            let mut line = vec![std::ffi::OsString::from("bridge")];
            line.extend(args.to_args());
            let parsed = Line::try_parse_from(&line).unwrap_or_else(|e| panic!("{line:?}: {e}"));
            assert_eq!(parsed.args, args);
        }
    }
}
