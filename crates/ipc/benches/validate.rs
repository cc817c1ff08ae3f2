//! criterion benchmark of the check every received rollout goes through (`cargo bench -p ipc`):
//! a good rollout of 1, 32 and 256 records, which the branch-free pass vouches for, and one whose
//! last record is not finite, which that pass cannot vouch for and the exact check then walks.

use std::hint::black_box;

use criterion::{BenchmarkId, Criterion, Throughput, criterion_group, criterion_main};
use ipc::channel::Channel;
use ipc::record::{ActionValue, ActionWords, Fields, RecordShape};
use ipc::rollouts::{Layout, RolloutHeader, RolloutLimits, RolloutsChannel};

fn rollout_validation(c: &mut Criterion) {
    let mut group = c.benchmark_group("rollout_validation");
    // CartPole's records.
    let shape = RecordShape {
        obs_dim: 4,
        action: ActionWords::Index { n: 2 },
    };
    let mut good = vec![0; shape.words()];
    shape.write(
        &Fields {
            obs: &[0.01, -0.2, 0.03, 0.4],
            next_obs: &[0.02, -0.1, 0.04, 0.3],
            reward: 1.0,
            log_prob: -0.7,
            discount: 1.0,
            episode_end: false,
            action: ActionValue::Index(1),
        },
        &mut good,
    );
    for n in [1usize, 32, 256] {
        let limits = RolloutLimits {
            config_hash: 7,
            n_actors: 1,
            n_envs: 1,
            shape: shape.clone(),
            max_records: n,
        };
        let header = RolloutHeader {
            config_hash: 7,
            params_version: 0,
            seq: 0,
            incarnation: 1,
            actor_idx: 0,
            n_envs: 1,
            n_records: n as u32,
            layout: Layout::TimeMajor as u32,
        };
        let records: Vec<u32> = (0..n).flat_map(|_| good.iter().copied()).collect();
        let mut last_bad = records.clone();
        // The last record's reward.
        last_bad[(n - 1) * shape.words() + 8] = f32::NAN.to_bits();
        group.throughput(Throughput::Elements(n as u64));
        group.bench_with_input(BenchmarkId::new("good", n), &records, |b, r| {
            b.iter(|| RolloutsChannel::validate(black_box(&header), black_box(r), &limits))
        });
        group.bench_with_input(BenchmarkId::new("last_record_bad", n), &last_bad, |b, r| {
            b.iter(|| RolloutsChannel::validate(black_box(&header), black_box(r), &limits))
        });
    }
    group.finish();
}

criterion_group!(benches, rollout_validation);
criterion_main!(benches);
