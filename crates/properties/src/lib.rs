//! What fulcrum reads from outside, as properties: whatever the input, an error or a valid value,
//! never a panic; and what a role does with a message that passes its channel's check never
//! panics either.
//!
//! Two drivers share these functions: the fuzz targets (`tests/fuzz`, libFuzzer on nightly; they
//! turn raw bytes into the typed messages) and the property tests (`tests/integration`,
//! proptest on stable, bounded, in CI). A property that fails panics with what it found.

use std::cell::RefCell;
use std::sync::OnceLock;

use ipc::channel::Channel;
use ipc::control::{ControlChannel, ControlHeader};
use ipc::episodes::{EpisodeEntry, EpisodeLimits, EpisodesChannel, EpisodesHeader};
use ipc::gradients::{GradientHeader, GradientLimits, GradientsChannel};
use ipc::params::{Expect, ParamsChannel, ParamsHeader};
use ipc::replay::{
    PrioritiesChannel, PrioritiesHeader, PriorityRecord, ReplayLimits, SampleRequest,
    SampleResponseHeader, SampleStatus, Samples,
};
use ipc::rollouts::{RolloutHeader, RolloutLimits, RolloutsChannel};
use rl::dqn::DqnLearner;
use rl::replay::{Prioritization, ReplayTable, SampleKey, SampledBatch};
use roles::wire;
use rundir::config_file::{self, Overrides};
use rundir::{binfile, checkpoint, snapshot};

/// Any text as a complete `config.toml` (what `--resume` and the roles read) and as a `--config`
/// file over a preset: an error or a valid config, and a config that parses round-trips through
/// its own TOML with the same hash. Returns whether it parsed as a complete config.
pub fn config_text(text: &str) -> bool {
    let parsed = config_file::parse_complete(text);
    if let Ok(config) = &parsed {
        let again = config_file::to_toml(config).expect("a valid config serialises");
        let back = config_file::parse_complete(&again).expect("its TOML parses");
        assert_eq!(back.config_hash(), config.config_hash(), "{text}");
    }
    let _ = config_file::resolve_text(text, &Overrides::default());
    parsed.is_ok()
}

/// The main job's config (`fulcrum train` with its defaults: a checkpoint of it passes the config
/// check), a DDQN one (a learner with a target network and a replay feed) and a SAC one on
/// Pendulum-v1 (critics, their targets and the temperature).
fn checkpoint_configs() -> &'static [rl::ValidConfig] {
    static CONFIGS: OnceLock<Vec<rl::ValidConfig>> = OnceLock::new();
    CONFIGS.get_or_init(|| {
        [
            (None, config_file::MAIN_JOB_ALGO),
            (None, rl::Algo::Ddqn),
            (Some(envs::EnvKind::Pendulum), rl::Algo::Sac),
        ]
        .into_iter()
        .map(|(env, algo)| {
            let overrides = Overrides {
                env,
                algo: Some(algo),
                default_actors: Some(2),
                ..Default::default()
            };
            config_file::resolve(None, &overrides).expect("a preset resolves")
        })
        .collect()
    })
}

/// Any bytes as `checkpoint.bin` and `snapshot.bin` — raw, and framed with a valid header and
/// checksum so that the bincode body and the checks behind it are reached: an error, never a
/// panic or an allocation beyond the input. Returns how many of the readings were accepted.
pub fn checkpoint_bytes(data: &[u8]) -> usize {
    let framed = binfile::frame(checkpoint::MAGIC, checkpoint::FORMAT_VERSION, data);
    // The version before SAC's state, which a reader takes too.
    let framed_v3 = binfile::frame(checkpoint::MAGIC, 3, data);
    let mut accepted = 0;
    for config in checkpoint_configs() {
        for bytes in [data, &framed, &framed_v3] {
            accepted += usize::from(checkpoint::decode_for(bytes, config).is_ok());
        }
    }
    accepted += usize::from(snapshot::decode(data).is_ok());
    let framed = binfile::frame(snapshot::MAGIC, snapshot::FORMAT_VERSION, data);
    accepted += usize::from(snapshot::decode(&framed).is_ok());
    accepted
}

/// The config hash every message's limits expect.
pub const CONFIG_HASH: u64 = 7;
/// Actors the messages' limits allow.
pub const N_ACTORS: u32 = 2;
/// Envs per actor the messages' limits allow.
pub const N_ENVS: u32 = 2;
/// Largest rollout the limits allow.
pub const MAX_RECORDS: usize = 64;

/// One message of any channel, typed (the fuzz target reads it from bytes).
#[derive(Debug, Clone)]
pub enum Message {
    /// Into the replay table.
    /// (its records' words: [`ipc::record`]'s, of CartPole's shape)
    Rollout(RolloutHeader, Vec<u32>),
    /// Into the episode stats.
    Episodes(EpisodesHeader, Vec<EpisodeEntry>),
    /// Into Adam.
    Gradient(GradientHeader, Vec<f32>),
    /// Into an actor.
    Params(ParamsHeader, Vec<f32>),
    /// Into a replay-table sample.
    Request(SampleRequest),
    /// Into a DQN learner step.
    /// (each sample's record and key words)
    Answer(SampleResponseHeader, Vec<u32>),
    /// Into the replay table's priorities.
    Priorities(PrioritiesHeader, Vec<PriorityRecord>),
    /// Checked only.
    Control(ControlHeader, Vec<u64>),
}

/// What the receiving roles hold: a small prioritized table, a DQN learner, Adam and params.
struct Roles {
    config: rl::ValidConfig,
    table: ReplayTable,
    learner: DqnLearner,
    adam: nn::Adam,
    params: Vec<f32>,
    expect: Expect,
}

impl Roles {
    fn new() -> Self {
        let mut config = rl::presets::preset(rl::Algo::Per, rl::Preset::Tuned, 24);
        config.dqn.replay_capacity = 64;
        config.dqn.batch_size = 8;
        config.dqn.min_size = 8;
        let config = rl::ValidConfig::new(config).expect("a valid config");
        let params = rl::init::initial_params(&config);
        let net = config.network();
        Roles {
            table: ReplayTable::new(
                64,
                Some(Prioritization {
                    alpha: 0.6,
                    eps: 1e-3,
                }),
            ),
            learner: DqnLearner::new(&config, params.clone()),
            adam: rl::init::make_adam(&config),
            expect: Expect {
                config_hash: CONFIG_HASH,
                layout_hash: net.layout_hash(),
                n_params: params.len(),
            },
            params,
            config,
        }
    }
}

thread_local! {
    static ROLES: RefCell<Option<Roles>> = const { RefCell::new(None) };
}

/// The params shape and hashes the messages' limits expect (a gradient or params message of this
/// shape can pass).
pub fn expect() -> Expect {
    ROLES.with(|r| r.borrow_mut().get_or_insert_with(Roles::new).expect)
}

/// The limits of the replay channels.
pub fn replay_limits() -> ReplayLimits {
    ROLES.with(|r| {
        let mut r = r.borrow_mut();
        let config = &r.get_or_insert_with(Roles::new).config;
        ReplayLimits {
            config_hash: CONFIG_HASH,
            capacity: config.dqn.replay_capacity as u32,
            max_batch: config.dqn.batch_size as u32,
            shape: wire::record_shape(config),
        }
    })
}

/// `message` through its channel's check and, when it passes, through what its receiving role
/// does with it: no panic, whatever the message. Returns whether the check passed.
pub fn receive(message: &Message) -> bool {
    let replay_limits = replay_limits();
    ROLES.with(|r| {
        let mut r = r.borrow_mut();
        let r = r.get_or_insert_with(Roles::new);
        match message {
            Message::Rollout(h, recs) => {
                let lim = RolloutLimits {
                    config_hash: CONFIG_HASH,
                    n_actors: N_ACTORS,
                    n_envs: N_ENVS,
                    shape: wire::record_shape(&r.config),
                    max_records: MAX_RECORDS,
                };
                let ok = RolloutsChannel::validate(h, recs, &lim).is_ok();
                if ok {
                    for rec in lim.shape.records(recs).iter() {
                        r.table.insert(wire::from_record(rec));
                    }
                }
                ok
            }
            Message::Episodes(h, entries) => {
                let lim = EpisodeLimits {
                    config_hash: CONFIG_HASH,
                    n_actors: N_ACTORS,
                    n_envs: N_ENVS,
                    max_length: 500,
                };
                let ok = EpisodesChannel::validate(h, entries, &lim).is_ok();
                if ok {
                    for e in entries {
                        let _ = wire::from_entry(e, h.actor_idx as usize);
                    }
                }
                ok
            }
            Message::Gradient(h, grads) => {
                let lim = GradientLimits {
                    expect: r.expect,
                    n_actors: N_ACTORS as usize,
                };
                let ok = GradientsChannel::validate(h, grads, &lim).is_ok();
                if ok {
                    r.adam.step(&mut r.params, grads);
                }
                ok
            }
            Message::Params(h, params) => {
                let ok = ParamsChannel::validate(h, params, &r.expect).is_ok();
                if ok {
                    let mut actor = rl::actor::PolicyActor::new(&r.config, 0, params);
                    actor.set_params(params, h.params_version);
                }
                ok
            }
            Message::Request(req) => {
                let ok = ipc::replay::validate_request(req, &replay_limits).is_ok();
                if ok && !r.table.is_empty() {
                    let mut batch = SampledBatch::default();
                    let mut rng = rl::seeds::rng(0, rl::seeds::Stream::Replay, 0);
                    r.table
                        .sample(req.batch_size as usize, req.beta, &mut rng, &mut batch);
                }
                ok
            }
            Message::Answer(h, recs) => {
                match ipc::replay::validate_response(h, recs, &replay_limits) {
                    Ok(SampleStatus::Batch) => {
                        let samples = Samples::new(recs, &replay_limits.shape);
                        let per = samples.len() / h.n_batches as usize;
                        let mut batch = SampledBatch::default();
                        for k in 0..h.n_batches as usize {
                            wire::from_sampled(&samples, k * per..(k + 1) * per, &mut batch);
                            r.learner.step(&batch);
                        }
                        true
                    }
                    Ok(SampleStatus::Limited) => true,
                    Err(_) => false,
                }
            }
            Message::Priorities(h, recs) => {
                let ok = PrioritiesChannel::validate(h, recs, &replay_limits).is_ok();
                if ok {
                    let keys: Vec<SampleKey> = recs
                        .iter()
                        .map(|p| SampleKey {
                            slot: p.slot,
                            insertion: p.insertion,
                        })
                        .collect();
                    let td: Vec<f32> = recs.iter().map(|p| p.td_error).collect();
                    r.table.update_priorities(&keys, &td);
                }
                ok
            }
            Message::Control(h, values) => {
                ControlChannel::validate(h, values, &CONFIG_HASH).is_ok()
            }
        }
    })
}
