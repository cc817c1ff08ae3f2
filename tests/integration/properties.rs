//! The fuzz targets' properties on stable, bounded: every message kind, the config parser and the
//! checkpoint and snapshot loaders get generated inputs near the valid ones (a valid value with
//! fields or bytes spoiled), so both sides of every check are reached — each test also asserts
//! that some inputs were accepted and some refused, so it cannot pass by never reaching the code
//! behind the check. The properties themselves are the `properties` crate's (the fuzz targets
//! call the same functions with raw bytes). A fixed-seed RNG: a failure here is reproducible,
//! and the open-ended search is the fuzz targets' job (tests/fuzz/README.md).

use std::cell::Cell;

use ipc::control::ControlHeader;
use ipc::episodes::{EpisodeEntry, EpisodesHeader};
use ipc::gradients::GradientHeader;
use ipc::params::ParamsHeader;
use ipc::record::{ActionValue, Fields};
use ipc::replay::{
    KEY_WORDS, PrioritiesHeader, PriorityRecord, SampleRequest, SampleResponseHeader, SampledKey,
};
use ipc::rollouts::RolloutHeader;
use properties::{CONFIG_HASH, MAX_RECORDS, Message};
use proptest::prelude::*;
use proptest::test_runner::{Config, RngAlgorithm, TestRng, TestRunner};

/// Cases per property: a few seconds in all on a loaded 2-core machine.
const CASES: u32 = 1000;

/// Runs `property` on `CASES` values of `strategy` with a fixed seed; returns how many it
/// accepted and how many it refused.
fn run<S: Strategy>(strategy: S, property: impl Fn(&S::Value) -> bool) -> (u32, u32) {
    let config = Config {
        cases: CASES,
        failure_persistence: None,
        ..Config::default()
    };
    let rng = TestRng::deterministic_rng(RngAlgorithm::ChaCha);
    let mut runner = TestRunner::new_with_rng(config, rng);
    let (accepted, refused) = (Cell::new(0), Cell::new(0));
    let result = runner.run(&strategy, |value| {
        let counter = if property(&value) {
            &accepted
        } else {
            &refused
        };
        counter.set(counter.get() + 1);
        Ok(())
    });
    if let Err(e) = result {
        panic!("{e}");
    }
    (accepted.get(), refused.get())
}

/// Asserts that a property saw both accepted and refused inputs.
fn both_sides(what: &str, (accepted, refused): (u32, u32)) {
    eprintln!("{what}: {accepted} accepted, {refused} refused");
    assert!(
        accepted > 0 && refused > 0,
        "{what}: {accepted} accepted and {refused} refused, of {CASES} cases: the generated \
         inputs do not reach both sides of the check"
    );
}

/// Mostly `valid`, sometimes anything.
fn mostly<T: Arbitrary + Clone + 'static>(
    valid: impl Strategy<Value = T> + 'static,
) -> BoxedStrategy<T> {
    prop_oneof![6 => valid, 1 => any::<T>()].boxed()
}

/// A float near the ones messages carry, or an edge: NaN, infinities, -0, the extremes.
fn float() -> BoxedStrategy<f32> {
    prop_oneof![
        12 => -3.0f32..3.0,
        1 => prop::sample::select(vec![
            f32::NAN,
            f32::INFINITY,
            f32::NEG_INFINITY,
            -0.0,
            f32::MAX,
            f32::MIN,
            1e-45,
        ]),
    ]
    .boxed()
}

fn hash() -> BoxedStrategy<u64> {
    mostly(Just(CONFIG_HASH))
}

fn index() -> BoxedStrategy<u32> {
    mostly(0u32..3)
}

/// The header's record count: mostly the true one.
fn count(len: usize) -> BoxedStrategy<u32> {
    mostly(Just(len as u32))
}

/// Finite values of `len` (or of another length), with one spoiled now and then.
fn payload(len: usize) -> BoxedStrategy<Vec<f32>> {
    let sized = prop_oneof![8 => Just(len), 1 => 0..len + 2];
    sized
        .prop_flat_map(|n| one_spoiled((-1.0f32..1.0).boxed(), float(), n))
        .boxed()
}

/// One record's words (the properties' runs are CartPole's: four observation values, two
/// actions), its flags word as given.
fn record(
    obs: [f32; 4],
    next_obs: [f32; 4],
    (reward, log_prob, discount): (f32, f32, f32),
    action: u32,
    flags: u32,
) -> Vec<u32> {
    let shape = properties::replay_limits().shape;
    let mut words = vec![0; shape.words()];
    shape.write(
        &Fields {
            obs: &obs,
            next_obs: &next_obs,
            reward,
            log_prob,
            discount,
            episode_end: false,
            action: ActionValue::Index(action),
        },
        &mut words,
    );
    // The flags word: after the observations, the reward, the log-probability and the discount.
    words[2 * 4 + 3] = flags;
    words
}

/// A transition every check passes.
fn good_transition() -> BoxedStrategy<Vec<u32>> {
    let obs = || prop::array::uniform4(-3.0f32..3.0);
    (
        (obs(), obs()),
        (-1.0f32..1.0, -20.0f32..=0.0, 0.0f32..=1.0),
        0u32..2,
        0u32..2,
    )
        .prop_map(|((obs, next_obs), floats, action, flags)| {
            record(obs, next_obs, floats, action, flags)
        })
        .boxed()
}

/// A transition with any of its fields near or past the edges.
fn any_transition() -> BoxedStrategy<Vec<u32>> {
    let obs = || prop::array::uniform4(float());
    (
        (obs(), obs()),
        (float(), float(), float()),
        mostly(0u32..3),
        mostly(0u32..3),
    )
        .prop_map(|((obs, next_obs), floats, action, flags)| {
            record(obs, next_obs, floats, action, flags)
        })
        .boxed()
}

/// `n` good values with, now and then, one replaced by one of `spoiled`.
fn one_spoiled<T: Clone + std::fmt::Debug + 'static>(
    good: BoxedStrategy<T>,
    spoiled: BoxedStrategy<T>,
    n: usize,
) -> BoxedStrategy<Vec<T>> {
    (
        prop::collection::vec(good, n),
        prop::option::weighted(0.3, (any::<prop::sample::Index>(), spoiled)),
    )
        .prop_map(|(mut values, spoil)| {
            if let (Some((at, v)), false) = (spoil, values.is_empty()) {
                let i = at.index(values.len());
                values[i] = v;
            }
            values
        })
        .boxed()
}

/// The words of `items`, now and then one word short or one word long (a message whose size is
/// no whole number of records).
fn words(items: BoxedStrategy<Vec<Vec<u32>>>) -> BoxedStrategy<Vec<u32>> {
    (
        items,
        prop_oneof![10 => Just(0i8), 1 => Just(-1), 1 => Just(1)],
    )
        .prop_map(|(items, cut)| {
            let mut words: Vec<u32> = items.concat();
            match cut {
                -1 => {
                    words.pop();
                }
                1 => words.push(0),
                _ => {}
            }
            words
        })
        .boxed()
}

fn transitions(n: usize) -> BoxedStrategy<Vec<u32>> {
    words(one_spoiled(good_transition(), any_transition(), n))
}

fn rollout() -> impl Strategy<Value = Message> {
    (0..MAX_RECORDS + 4)
        .prop_flat_map(|n| {
            (
                (
                    hash(),
                    any::<u64>(),
                    any::<u64>(),
                    index(),
                    mostly(Just(properties::N_ENVS)),
                    count(n),
                ),
                mostly(0u32..3),
                transitions(n),
            )
        })
        .prop_map(
            |((config_hash, params_version, seq, actor_idx, n_envs, n_records), layout, recs)| {
                let header = RolloutHeader {
                    config_hash,
                    params_version,
                    seq,
                    // Any process: no value of it is refused.
                    incarnation: seq.rotate_left(17),
                    actor_idx,
                    n_envs,
                    n_records,
                    layout,
                };
                Message::Rollout(header, recs)
            },
        )
}

fn episodes() -> impl Strategy<Value = Message> {
    let entry = (
        float(),
        mostly(1u32..=500),
        index(),
        any::<u64>(),
        any::<u64>(),
    )
        .prop_map(
            |(episode_return, length, env_idx, params_version, actor_env_steps)| EpisodeEntry {
                episode_return,
                length,
                env_idx,
                reserved: 0,
                params_version,
                actor_env_steps,
            },
        );
    (0usize..4)
        .prop_flat_map(move |n| {
            (
                (hash(), any::<u64>(), any::<u64>(), index(), count(n)),
                prop::collection::vec(entry.clone(), n),
            )
        })
        .prop_map(
            |((config_hash, rollout_seq, incarnation, actor_idx, n_entries), entries)| {
                let header = EpisodesHeader {
                    config_hash,
                    rollout_seq,
                    incarnation,
                    actor_idx,
                    n_entries,
                };
                Message::Episodes(header, entries)
            },
        )
}

fn gradient() -> impl Strategy<Value = Message> {
    let expect = properties::expect();
    (
        (
            hash(),
            mostly(Just(expect.layout_hash)),
            any::<u64>(),
            index(),
        ),
        (float(), float(), float()),
        payload(expect.n_params),
    )
        .prop_map(
            move |((config_hash, layout_hash, seq, actor_idx), losses, grads)| {
                let header = GradientHeader {
                    config_hash,
                    layout_hash,
                    params_version: seq,
                    seq,
                    incarnation: seq.rotate_left(17),
                    n_params: grads.len() as u64,
                    actor_idx,
                    n_transitions: 16,
                    policy_loss: losses.0,
                    value_loss: losses.1,
                    entropy: losses.2,
                    reserved: 0,
                };
                Message::Gradient(header, grads)
            },
        )
}

fn params() -> impl Strategy<Value = Message> {
    let expect = properties::expect();
    (
        hash(),
        mostly(Just(expect.layout_hash)),
        any::<u64>(),
        payload(expect.n_params),
    )
        .prop_map(|(config_hash, layout_hash, params_version, params)| {
            let header = ParamsHeader {
                config_hash,
                layout_hash,
                params_version,
                n_params: params.len() as u64,
                ..ParamsHeader::default()
            };
            Message::Params(header, params)
        })
}

fn request() -> impl Strategy<Value = Message> {
    let lim = properties::replay_limits();
    (
        hash(),
        any::<u64>(),
        mostly(0u32..=lim.max_batch),
        mostly(0u32..=ipc::replay::MAX_BATCHES_PER_ANSWER),
        prop_oneof![4 => 0.0f64..=1.0, 1 => any::<f64>()],
    )
        .prop_map(
            |(config_hash, learner_steps, batch_size, max_batches, beta)| {
                Message::Request(SampleRequest {
                    config_hash,
                    learner_steps,
                    priorities_sent: learner_steps,
                    beta,
                    batch_size,
                    max_batches,
                    generation: 0,
                })
            },
        )
}

fn answer() -> impl Strategy<Value = Message> {
    let lim = properties::replay_limits();
    let sampled = |transition: BoxedStrategy<Vec<u32>>, weight: BoxedStrategy<f32>| {
        (transition, any::<u64>(), mostly(0..lim.capacity), weight)
            .prop_map(|(mut words, insertion, slot, weight)| {
                let mut key = [0; KEY_WORDS];
                SampledKey {
                    slot,
                    insertion,
                    weight,
                }
                .write(&mut key);
                words.extend(key);
                words
            })
            .boxed()
    };
    let good = sampled(good_transition(), (0.0f32..1.0).boxed());
    let spoiled = sampled(any_transition(), float());
    (0u32..3, 1..=lim.max_batch as usize)
        .prop_flat_map(move |(n_batches, per)| {
            let n = n_batches as usize * per;
            (
                (hash(), mostly(0u32..2), mostly(Just(n_batches)), count(n)),
                (0u64..10, 0u64..10),
                words(one_spoiled(good.clone(), spoiled.clone(), n)),
            )
        })
        .prop_map(
            |((config_hash, status, n_batches, n_records), (rollouts, ends), recs)| {
                let header = SampleResponseHeader {
                    config_hash,
                    inserted: 100,
                    rollouts,
                    episode_end_rollouts: ends,
                    params_version: 1,
                    rollouts_skipped: ends,
                    server_id: 1,
                    status,
                    n_records,
                    n_batches,
                    reserved: 0,
                };
                Message::Answer(header, recs)
            },
        )
}

fn priorities() -> impl Strategy<Value = Message> {
    let lim = properties::replay_limits();
    let record =
        (any::<u64>(), mostly(0..lim.capacity), float()).prop_map(|(insertion, slot, td_error)| {
            PriorityRecord {
                insertion,
                slot,
                td_error,
            }
        });
    (0..=lim.max_batch as usize + 1)
        .prop_flat_map(move |n| {
            (
                (hash(), any::<u64>(), count(n)),
                prop::collection::vec(record.clone(), n),
            )
        })
        .prop_map(|((config_hash, seq, n_records), recs)| {
            let header = PrioritiesHeader {
                config_hash,
                seq,
                n_records,
                reserved: 0,
            };
            Message::Priorities(header, recs)
        })
}

fn control() -> impl Strategy<Value = Message> {
    (
        hash(),
        mostly(1u32..=2),
        mostly(1u32..=4),
        index(),
        prop::collection::vec(any::<u64>(), 0..3),
    )
        .prop_map(|(config_hash, kind, role, index, values)| {
            let header = ControlHeader {
                config_hash,
                kind,
                role,
                index,
                reserved: 0,
            };
            Message::Control(header, values)
        })
}

#[test]
fn every_message_kind_is_checked_and_handled_without_a_panic() {
    both_sides("rollouts", run(rollout(), properties::receive));
    both_sides("episodes", run(episodes(), properties::receive));
    both_sides("gradients", run(gradient(), properties::receive));
    both_sides("params", run(params(), properties::receive));
    both_sides("sample requests", run(request(), properties::receive));
    both_sides("sample answers", run(answer(), properties::receive));
    both_sides("priorities", run(priorities(), properties::receive));
    both_sides("control", run(control(), properties::receive));
}

/// The fuzz targets' seed files of `dir`.
fn seeds(dir: &str) -> Vec<Vec<u8>> {
    let dir = crate::repo_root().join("tests/fuzz/seeds").join(dir);
    let mut paths: Vec<_> = std::fs::read_dir(&dir)
        .unwrap_or_else(|e| panic!("{}: {e}", dir.display()))
        .map(|entry| entry.expect("a directory entry").path())
        .collect();
    paths.sort();
    paths
        .iter()
        .map(|p| std::fs::read(p).unwrap_or_else(|e| panic!("{}: {e}", p.display())))
        .collect()
}

/// One edit of a byte string: at a position (a fraction of its length), delete some bytes,
/// insert some, or overwrite one.
#[derive(Debug, Clone)]
enum Edit {
    Delete(prop::sample::Index, usize),
    Insert(prop::sample::Index, Vec<u8>),
    Overwrite(prop::sample::Index, u8),
    Truncate(prop::sample::Index),
}

fn apply(bytes: &mut Vec<u8>, edit: &Edit) {
    if bytes.is_empty() {
        return;
    }
    match edit {
        Edit::Delete(at, n) => {
            let i = at.index(bytes.len());
            bytes.drain(i..(i + n).min(bytes.len()));
        }
        Edit::Insert(at, more) => {
            let i = at.index(bytes.len());
            bytes.splice(i..i, more.iter().copied());
        }
        Edit::Overwrite(at, b) => {
            let i = at.index(bytes.len());
            bytes[i] = *b;
        }
        Edit::Truncate(at) => bytes.truncate(at.index(bytes.len())),
    }
}

/// A seed with up to `max_edits` edits whose inserted and written bytes come from `byte`.
fn edited(
    seeds: Vec<Vec<u8>>,
    byte: BoxedStrategy<u8>,
    max_edits: usize,
) -> impl Strategy<Value = Vec<u8>> {
    let index = any::<prop::sample::Index>;
    let edit = prop_oneof![
        (index(), 1usize..16).prop_map(|(at, n)| Edit::Delete(at, n)),
        (index(), prop::collection::vec(byte.clone(), 1..8))
            .prop_map(|(at, more)| Edit::Insert(at, more)),
        (index(), byte).prop_map(|(at, b)| Edit::Overwrite(at, b)),
        index().prop_map(Edit::Truncate),
    ];
    (
        prop::sample::select(seeds),
        prop_oneof![1 => Just(0usize), 3 => 1..=max_edits],
        prop::collection::vec(edit, max_edits),
    )
        .prop_map(|(mut bytes, n, edits)| {
            for edit in &edits[..n] {
                apply(&mut bytes, edit);
            }
            bytes
        })
}

#[test]
fn config_files_near_valid_ones_parse_or_are_refused_without_a_panic() {
    // Bytes a TOML file is made of, so that an edit makes a near miss more often than noise.
    let toml_byte = prop_oneof![
        4 => prop::sample::select(b"=\"'[]{},.-+_ \n#0123456789eEinfatrue".to_vec()),
        1 => any::<u8>(),
    ]
    .boxed();
    let texts = edited(seeds("config_file"), toml_byte, 3);
    let outcome = run(texts, |bytes| match std::str::from_utf8(bytes) {
        Ok(text) => properties::config_text(text),
        Err(_) => false,
    });
    both_sides("config files", outcome);
}

#[test]
fn checkpoints_and_snapshots_near_valid_ones_load_or_are_refused_without_a_panic() {
    let outcome = run(
        edited(seeds("checkpoint"), any::<u8>().boxed(), 2),
        |bytes| properties::checkpoint_bytes(bytes) > 0,
    );
    both_sides("checkpoints and snapshots", outcome);
}

#[test]
fn the_fuzz_seeds_are_inputs_the_code_accepts_today() {
    // A seed the code refuses whole starts every mutation on the refusing side: the fuzz targets
    // and the properties above would no longer reach what lies behind the checks.
    for (i, seed) in seeds("config_file").iter().enumerate() {
        let text = std::str::from_utf8(seed).expect("a text seed");
        assert!(properties::config_text(text), "config seed {i} is refused");
    }
    for (i, seed) in seeds("checkpoint").iter().enumerate() {
        assert!(
            properties::checkpoint_bytes(seed) > 0,
            "checkpoint seed {i} is refused by every reading"
        );
    }
}
