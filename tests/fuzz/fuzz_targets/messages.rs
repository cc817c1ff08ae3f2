//! Any bytes as an IPC message of each kind (header, then records), through the receiving
//! channel's validator, and — when it passes — through what the receiving role does with it: a
//! rollout into the replay table, an answer into a learner step, priorities into the table, a
//! gradient into Adam, episodes into their stats, params into an actor. No panic, whatever the
//! bytes.
#![no_main]

use std::cell::RefCell;

use ipc::channel::Channel;
use ipc::control::{ControlChannel, ControlHeader};
use ipc::episodes::{EpisodeEntry, EpisodeLimits, EpisodesChannel, EpisodesHeader};
use ipc::gradients::{GradientHeader, GradientLimits, GradientsChannel};
use ipc::params::{Expect, ParamsChannel, ParamsHeader};
use ipc::replay::{
    PrioritiesChannel, PrioritiesHeader, PriorityRecord, ReplayLimits, SampleRequest,
    SampleResponseHeader, SampleStatus, SampledRecord,
};
use ipc::rollouts::{RolloutHeader, RolloutLimits, RolloutsChannel, TransitionRecord};
use libfuzzer_sys::fuzz_target;
use rl::dqn::DqnLearner;
use rl::replay::{Prioritization, ReplayTable, SampleKey, SampledBatch};
use roles::wire;

/// Reads `T` from the front of `bytes` (zero-filled when short) and returns the rest.
///
/// Only for the plain `#[repr(C)]` message types above: integers and floats, for which every bit
/// pattern is a value.
fn take<T: Copy + Default>(bytes: &[u8]) -> (T, &[u8]) {
    let n = size_of::<T>();
    let mut buf = vec![0u8; n];
    let k = n.min(bytes.len());
    buf[..k].copy_from_slice(&bytes[..k]);
    // SAFETY: `buf` holds `size_of::<T>()` initialised bytes; `T` is one of this file's POD
    // message types (every bit pattern valid); the read is unaligned-safe.
    let value = unsafe { std::ptr::read_unaligned(buf.as_ptr().cast::<T>()) };
    (value, &bytes[k..])
}

/// As many `T` as `bytes` holds whole.
fn records<T: Copy + Default>(bytes: &[u8]) -> Vec<T> {
    bytes
        .chunks_exact(size_of::<T>())
        .map(|c| take::<T>(c).0)
        .collect()
}

struct Roles {
    config: rl::Config,
    table: ReplayTable,
    learner: DqnLearner,
    adam: nn::Adam,
    params: Vec<f32>,
    expect: Expect,
}

thread_local! {
    static ROLES: RefCell<Option<Roles>> = const { RefCell::new(None) };
}

const CONFIG_HASH: u64 = 7;

fn with_roles(f: impl FnOnce(&mut Roles)) {
    ROLES.with(|r| {
        let mut r = r.borrow_mut();
        let roles = r.get_or_insert_with(|| {
            let mut config = rl::presets::preset(rl::Algo::Per, rl::Preset::Tuned, 24);
            config.dqn.replay_capacity = 64;
            config.dqn.batch_size = 8;
            let params = rl::init::initial_params(&config);
            let net = nn::Network::new(config.net_spec()).expect("net");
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
        });
        f(roles);
    });
}

fuzz_target!(|data: &[u8]| {
    let Some((&kind, rest)) = data.split_first() else {
        return;
    };
    with_roles(|r| {
        let replay_limits = ReplayLimits {
            config_hash: CONFIG_HASH,
            capacity: r.config.dqn.replay_capacity as u32,
            max_batch: r.config.dqn.batch_size as u32,
            n_actions: 2,
        };
        match kind % 8 {
            0 => {
                let (h, body) = take::<RolloutHeader>(rest);
                let recs = records::<TransitionRecord>(body);
                let lim = RolloutLimits {
                    config_hash: CONFIG_HASH,
                    n_actors: 2,
                    n_envs: 2,
                    n_actions: 2,
                    max_records: 64,
                };
                if RolloutsChannel::validate(&h, &recs, &lim).is_ok() {
                    for rec in &recs {
                        r.table.insert(wire::from_record(rec));
                    }
                }
            }
            1 => {
                let (h, body) = take::<EpisodesHeader>(rest);
                let entries = records::<EpisodeEntry>(body);
                let lim = EpisodeLimits {
                    config_hash: CONFIG_HASH,
                    n_actors: 2,
                    n_envs: 2,
                    max_length: 500,
                };
                if EpisodesChannel::validate(&h, &entries, &lim).is_ok() {
                    for e in &entries {
                        let _ = wire::from_entry(e, h.actor_idx as usize);
                    }
                }
            }
            2 => {
                let (h, body) = take::<GradientHeader>(rest);
                let grads = records::<f32>(body);
                let lim = GradientLimits {
                    expect: r.expect,
                    n_actors: 2,
                };
                if GradientsChannel::validate(&h, &grads, &lim).is_ok() {
                    r.adam.step(&mut r.params, &grads);
                }
            }
            3 => {
                let (h, body) = take::<ParamsHeader>(rest);
                let params = records::<f32>(body);
                if ParamsChannel::validate(&h, &params, &r.expect).is_ok() {
                    let mut actor = rl::actor::PolicyActor::new(&r.config, 0, &params);
                    actor.set_params(&params, h.params_version);
                }
            }
            4 => {
                let (req, _) = take::<SampleRequest>(rest);
                if ipc::replay::validate_request(&req, &replay_limits).is_ok()
                    && !r.table.is_empty()
                {
                    let mut batch = SampledBatch::default();
                    let mut rng = rl::seeds::rng(0, rl::seeds::Stream::Replay, 0);
                    r.table
                        .sample(req.batch_size as usize, req.beta, &mut rng, &mut batch);
                }
            }
            5 => {
                let (h, body) = take::<SampleResponseHeader>(rest);
                let recs = records::<SampledRecord>(body);
                if ipc::replay::validate_response(&h, &recs, &replay_limits)
                    == Ok(SampleStatus::Batch)
                {
                    let per = recs.len() / h.n_batches as usize;
                    let mut batch = SampledBatch::default();
                    for chunk in recs.chunks(per) {
                        wire::from_sampled(chunk, &mut batch);
                        r.learner.step(&batch);
                    }
                }
            }
            6 => {
                let (h, body) = take::<PrioritiesHeader>(rest);
                let recs = records::<PriorityRecord>(body);
                if PrioritiesChannel::validate(&h, &recs, &replay_limits).is_ok() {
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
            }
            _ => {
                let (h, body) = take::<ControlHeader>(rest);
                let values = records::<u64>(body);
                let _ = ControlChannel::validate(&h, &values, &CONFIG_HASH);
            }
        }
    });
});
