//! criterion benchmark of the check every received rollout goes through (`cargo bench -p ipc`):
//! a good rollout of 1, 32 and 256 records, which the branch-free pass vouches for, and one whose
//! last record is not finite, which that pass cannot vouch for and the exact check then walks.

use std::hint::black_box;

use criterion::{BenchmarkId, Criterion, Throughput, criterion_group, criterion_main};
use ipc::channel::Channel;
use ipc::rollouts::{Layout, RolloutHeader, RolloutLimits, RolloutsChannel, TransitionRecord};

fn rollout_validation(c: &mut Criterion) {
    let mut group = c.benchmark_group("rollout_validation");
    let good = TransitionRecord {
        obs: [0.01, -0.2, 0.03, 0.4, 0.0, 0.0, 0.0, 0.0],
        next_obs: [0.02, -0.1, 0.04, 0.3, 0.0, 0.0, 0.0, 0.0],
        reward: 1.0,
        log_prob: -0.7,
        discount: 1.0,
        action: 1,
        flags: 0,
    };
    for n in [1usize, 32, 256] {
        let limits = RolloutLimits {
            config_hash: 7,
            n_actors: 1,
            n_envs: 1,
            n_actions: 2,
            obs_dim: 4,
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
        let records = vec![good; n];
        let mut last_bad = records.clone();
        last_bad[n - 1].reward = f32::NAN;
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
