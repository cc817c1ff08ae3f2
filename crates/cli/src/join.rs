//! `fulcrum join`: an actor host joins a run whose learner is on another host.
//!
//! It asks the hub (through the bundle's certificates) for the run's resolved config and which
//! actors run on other hosts, checks the config against the bundle's hash, writes a local run
//! directory for its logs, and then supervises a bridge and this host's actors as `fulcrum train`
//! supervises a run's roles: a dead actor or bridge is started again with the same index. It ends
//! when the run does (the learner's host stops it), or on Ctrl-C.

use std::path::{Path, PathBuf};
use std::time::Duration;

use anyhow::{Context, bail};
use bridge::session::Endpoint;
use bridge::tls::Bundle;
use roles::role::{RoleOptions, RunContext, StopFlag};
use rundir::config_file;

/// What `fulcrum join` was told.
#[derive(Debug, Clone)]
pub struct Join {
    /// The hub [default: the bundle's].
    pub hub: Option<Endpoint>,
    /// The join bundle.
    pub bundle: PathBuf,
    /// This host's actors [default: every remote actor of the run].
    pub actors: Option<Vec<usize>>,
    /// The local run directory [default: `runs/join-<run-id>`].
    pub run_dir: Option<PathBuf>,
    /// The hub speaks plain TCP.
    pub insecure: bool,
    /// How long to wait for the hub, and for the learner.
    pub connect_timeout: Duration,
}

/// Joins the run, runs this host's part of it to its end.
pub fn join(join: &Join, stop: &StopFlag) -> anyhow::Result<()> {
    let bundle = Bundle::read(&join.bundle)?;
    let config_hash = bundle.config_hash()?;
    let run = roles::role::RunId::new(&bundle.run_id)?;
    let hub = match &join.hub {
        Some(hub) => hub.clone(),
        None => bundle
            .hub
            .parse::<Endpoint>()
            .map_err(|e| anyhow::anyhow!("the bundle's hub: {e}"))?,
    };
    let dir = join
        .run_dir
        .clone()
        .unwrap_or_else(|| PathBuf::from("runs").join(format!("join-{}", run.as_str())));
    let existed = dir.exists();
    let result = join_in(join, &bundle, &hub, &dir, config_hash, stop);
    if result.is_err() && !existed && !dir.join("logs").exists() {
        // Nothing of a run was written: leave no half-made directory behind.
        let _ = std::fs::remove_dir_all(&dir);
    }
    result
}

fn join_in(
    join: &Join,
    bundle: &Bundle,
    hub: &Endpoint,
    dir: &Path,
    config_hash: u64,
    stop: &StopFlag,
) -> anyhow::Result<()> {
    let run = roles::role::RunId::new(&bundle.run_id)?;
    if dir.join("config.toml").exists() {
        // Joining again (this host's earlier join of the same run): its config must be the
        // bundle's.
        let ctx = RunContext::open(dir, Some(run.as_str()))?;
        if ctx.expect.config_hash != config_hash {
            bail!(
                "{} holds a config of hash {:016x}, and {} is for {config_hash:016x}: join with another --run-dir",
                dir.display(),
                ctx.expect.config_hash,
                join.bundle.display()
            );
        }
    }
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    let security = bridge::session::security(
        Some((bundle, &join.bundle)),
        join.insecure,
        &dir.join("tls"),
    )?;
    let answer = bridge::join::ask(hub, &security, &run, config_hash, join.connect_timeout)?;
    let config = config_file::parse_complete(&answer.config)
        .context("the config the hub sent does not parse")?;
    if config.config_hash() != config_hash {
        bail!(
            "the hub at {hub} sent a config of hash {:016x}, and {} names {config_hash:016x}: refused",
            config.config_hash(),
            join.bundle.display()
        );
    }
    rundir::run_dir::write_atomic(&dir.join("config.toml"), answer.config.as_bytes())?;
    let ctx = RunContext::open(dir, Some(run.as_str()))?;
    if let Some(k) = answer
        .remote_actors
        .iter()
        .find(|&&k| k >= ctx.config.actors)
    {
        bail!(
            "the hub at {hub} names remote actor {k}, and the run has {} actors",
            ctx.config.actors
        );
    }
    let actors = match &join.actors {
        None => answer.remote_actors.clone(),
        Some(wanted) => {
            let mut seen = std::collections::BTreeSet::new();
            if let Some(k) = wanted.iter().find(|&&k| !seen.insert(k)) {
                bail!("--actors names actor {k} twice");
            }
            if let Some(k) = wanted.iter().find(|k| !answer.remote_actors.contains(k)) {
                bail!(
                    "actor {k} is not one of the run's remote actors ({}): the learner's host runs the others",
                    list(&answer.remote_actors)
                );
            }
            wanted.clone()
        }
    };
    if actors.is_empty() {
        bail!("the run at {hub} expects no actors from other hosts");
    }
    let bridge_args = bridge::BridgeArgs {
        run_dir: dir.to_owned(),
        run_id: Some(run.as_str().to_owned()),
        listen: None,
        connect: Some(hub.clone()),
        bundle: Some(
            join.bundle
                .canonicalize()
                .with_context(|| format!("resolving {}", join.bundle.display()))?,
        ),
        insecure: join.insecure,
        connect_timeout: join.connect_timeout.as_secs_f64(),
        remote_actors: Vec::new(),
        lockstep: false,
    };
    roles::say!(
        "joined run {} at {hub}: actors {} run here{} (logs in {})",
        run.as_str(),
        list(&actors),
        if answer.lockstep {
            ", in lock-step"
        } else {
            ""
        },
        ctx.run_dir.logs_dir().display()
    );
    let options = RoleOptions {
        lockstep: answer.lockstep,
        connect_timeout: join.connect_timeout,
        stop: stop.clone(),
        ..RoleOptions::default()
    };
    let exe = std::env::current_exe().context("finding this binary to start the roles")?;
    let launched = launch::run(
        &launch::Launch {
            ctx,
            mode: launch::Mode::Process,
            options,
            exe,
            resume: dir.join("logs").exists(),
            site: launch::Site::ActorHost {
                bridge: bridge_args.to_args(),
                actors: actors.clone(),
            },
        },
        &mut rundir::run_log::NoProgress,
    )?;
    debug_assert!(matches!(launched, launch::Launched::ActorHost));
    roles::say!(
        "run {} is over for this host (actors {})",
        run.as_str(),
        list(&actors)
    );
    Ok(())
}

fn list(actors: &[usize]) -> String {
    actors
        .iter()
        .map(usize::to_string)
        .collect::<Vec<_>>()
        .join(",")
}
