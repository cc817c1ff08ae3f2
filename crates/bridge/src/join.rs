//! What an actor host asks the hub before it starts: the run's resolved config, which actors
//! run on other hosts, and whether they run in lock-step. The hub answers on its queryable
//! `config`; the answer is checked against the config hash of the join bundle, so an actor host
//! only ever runs the config the bundle names.

use std::time::Duration;

use anyhow::{Context, bail};
use ipc::names::RunId;
use serde::{Deserialize, Serialize};
use zenoh::Wait as _;
use zenoh::sample::Locality;

use crate::keys::Keys;
use crate::session::{self, Endpoint, Security, Side, Tuning, zenoh_message};

/// The hub's answer.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RunAnswer {
    /// The run's `config.toml`, as the hub holds it.
    pub config: String,
    /// The actors of other hosts.
    pub remote_actors: Vec<usize>,
    /// The run's actors wait for the learner after every message (`--lockstep`); absent from
    /// an earlier hub's answer, which had no lock-step to tell.
    #[serde(default)]
    pub lockstep: bool,
}

/// The largest answer accepted (a config file is a few kilobytes).
const MAX_ANSWER: usize = 1 << 20;

/// Answers the actor hosts' question on `session` (the hub's) until the returned queryable is
/// dropped.
pub fn answer(
    session: &zenoh::Session,
    keys: &Keys,
    answer: &RunAnswer,
) -> anyhow::Result<zenoh::query::Queryable<()>> {
    let key = keys.config();
    let payload = serde_json::to_vec(answer)?;
    let reply_key = key.clone();
    session
        .declare_queryable(key.clone())
        .allowed_origin(Locality::Remote)
        .callback(move |query| {
            if let Err(e) = query.reply(reply_key.clone(), payload.clone()).wait() {
                tracing::warn!(
                    "could not answer an actor host's question: {}",
                    zenoh_message(&e)
                );
            }
        })
        .wait()
        .map_err(|e| anyhow::anyhow!("declaring the queryable {key}: {}", zenoh_message(&e)))
}

/// Asks the hub at `hub` for run `run`'s answer (`connect_timeout` for the link and for the
/// answer).
pub fn ask(
    hub: &Endpoint,
    security: &Security,
    run: &RunId,
    config_hash: u64,
    connect_timeout: Duration,
) -> anyhow::Result<RunAnswer> {
    let keys = Keys::new(run, config_hash);
    let tuning = Tuning {
        max_message_size: MAX_ANSWER,
        lease: Duration::from_secs(5),
        connect_timeout,
    };
    let session = session::open(&Side::Spoke(hub.clone()), security, &keys, tuning)?;
    let replies = session
        .get(keys.config())
        .allowed_destination(Locality::Remote)
        .timeout(connect_timeout)
        .wait()
        .map_err(|e| anyhow::anyhow!("asking the hub at {hub}: {}", zenoh_message(&e)))?;
    let answer = match replies.recv() {
        Ok(reply) => match reply.result() {
            Ok(sample) => {
                let bytes = sample.payload().to_bytes();
                if bytes.len() > MAX_ANSWER {
                    bail!("the hub at {hub} answered with {} bytes", bytes.len());
                }
                serde_json::from_slice::<RunAnswer>(&bytes).with_context(|| {
                    format!("the hub at {hub} answered with something else than a run")
                })?
            }
            Err(e) => bail!("the hub at {hub} refused: {:?}", e.payload().to_bytes()),
        },
        Err(_) => bail!(
            "the hub at {hub} has no run {} with config {config_hash:016x} (no answer within {:.0} s): is its bridge running, and is this its bundle?",
            run.as_str(),
            connect_timeout.as_secs_f64()
        ),
    };
    let _ = session.close().wait();
    Ok(answer)
}
