//! criterion benchmarks of the kernels the throughput of a run stands on: the env, the network's
//! forward pass, a DQN update, replay sampling and priority updates, an actor's step with batched
//! inference, an actor-critic gradient and an Adam step. `cargo bench -p rl` (statistics and
//! regressions against the last run); `fulcrum bench env|nn|scaling` print the same figures as
//! machine-readable lines.

use std::hint::black_box;

use criterion::{BenchmarkId, Criterion, Throughput, criterion_group, criterion_main};
use envs::EnvKind;
use rl::actor::{PolicyActor, ValueActor};
use rl::dqn::DqnLearner;
use rl::replay::{Prioritization, ReplayTable, SampledBatch};
use rl::seeds::{self, Stream};
use rl::{Algo, Preset, Transition, ValidConfig, collect, init, pg};

fn tuned(algo: Algo, hidden: usize, envs: usize) -> ValidConfig {
    let mut c = rl::presets::preset(algo, Preset::Tuned, hidden);
    c.envs_per_actor = envs;
    ValidConfig::new(c).expect("a tuned preset is valid")
}

/// A table of `n` transitions an actor of `config` produced.
fn filled_table(
    config: &ValidConfig,
    n: usize,
    prioritization: Option<Prioritization>,
) -> ReplayTable {
    let mut table = ReplayTable::new(n, prioritization);
    let mut actor = ValueActor::new(config, 0, &init::initial_params(config));
    let (mut out, mut episodes) = (Vec::new(), Vec::new());
    while table.len() < n {
        out.clear();
        actor.step(&mut out, &mut episodes);
        for t in out.drain(..) {
            table.insert(t);
        }
    }
    table
}

fn env(c: &mut Criterion) {
    let mut group = c.benchmark_group("cartpole");
    for n in [1usize, 64] {
        let mut batch = EnvKind::CartPole.batch(n, 7);
        let actions: Vec<u8> = (0..n).map(|i| (i % 2) as u8).collect();
        group.throughput(Throughput::Elements(n as u64));
        group.bench_function(BenchmarkId::new("step_batch", n), |b| {
            b.iter(|| batch.step(envs::Actions::Discrete(black_box(&actions))))
        });
    }
    group.finish();
}

fn network(c: &mut Criterion) {
    let mut group = c.benchmark_group("nn_forward");
    for hidden in [32usize, 64] {
        for n in [1usize, 64] {
            let config = tuned(Algo::Ddqn, hidden, 1);
            let net = config.network();
            let params = init::initial_params(&config);
            let mut ws = net.workspace(n);
            let obs = EnvKind::CartPole.batch(n, 3).obs().to_vec();
            group.throughput(Throughput::Elements(n as u64));
            group.bench_function(BenchmarkId::new(format!("h{hidden}"), n), |b| {
                b.iter(|| net.forward(black_box(&params), black_box(&obs), n, &mut ws))
            });
        }
    }
    group.finish();
}

fn dqn_update(c: &mut Criterion) {
    let mut group = c.benchmark_group("dqn_update_batch64");
    for hidden in [24usize, 32, 64] {
        let config = tuned(Algo::Ddqn, hidden, 1);
        let table = filled_table(&config, 10_000, None);
        let mut learner = DqnLearner::new(&config, init::initial_params(&config));
        let mut rng = seeds::rng(0, Stream::Replay, 0);
        let mut batch = SampledBatch::default();
        table.sample(64, 0.0, &mut rng, &mut batch);
        group.bench_function(BenchmarkId::from_parameter(format!("h{hidden}")), |b| {
            b.iter(|| learner.step(black_box(&batch)))
        });
    }
    group.finish();
}

fn replay(c: &mut Criterion) {
    let config = tuned(Algo::Per, 32, 1);
    let mut group = c.benchmark_group("replay_50k");
    group.throughput(Throughput::Elements(64));
    let uniform = filled_table(&config, 50_000, None);
    let prioritization = Prioritization {
        alpha: config.dqn.per_alpha,
        eps: config.dqn.per_eps,
    };
    let mut prioritized = filled_table(&config, 50_000, Some(prioritization));
    let mut rng = seeds::rng(0, Stream::Replay, 0);
    let mut batch = SampledBatch::default();
    group.bench_function("sample_uniform_64", |b| {
        b.iter(|| uniform.sample(64, 0.0, &mut rng, &mut batch))
    });
    group.bench_function("sample_prioritized_64", |b| {
        b.iter(|| prioritized.sample(64, 0.4, &mut rng, &mut batch))
    });
    prioritized.sample(64, 0.4, &mut rng, &mut batch);
    let keys = batch.keys.clone();
    let td: Vec<f32> = (0..64).map(|i| (i as f32 - 32.0) * 0.1).collect();
    group.bench_function("update_priorities_64", |b| {
        b.iter(|| prioritized.update_priorities(black_box(&keys), black_box(&td)))
    });
    let t = Transition {
        obs: [0.1; 4].into(),
        action: 1,
        log_prob: 0.0,
        reward: 1.0,
        discount: 1.0,
        next_obs: [0.2; 4].into(),
        episode_end: false,
    };
    group.throughput(Throughput::Elements(1));
    group.bench_function("insert_prioritized", |b| b.iter(|| prioritized.insert(t)));
    group.finish();
}

fn actors(c: &mut Criterion) {
    let mut group = c.benchmark_group("actor_step_h32");
    for envs in [1usize, 16, 64] {
        group.throughput(Throughput::Elements(envs as u64));
        let config = tuned(Algo::Ddqn, 32, envs);
        let mut actor = ValueActor::new(&config, 0, &init::initial_params(&config));
        let (mut out, mut episodes) = (Vec::new(), Vec::new());
        group.bench_function(BenchmarkId::new("value", envs), |b| {
            b.iter(|| {
                out.clear();
                episodes.clear();
                actor.step(&mut out, &mut episodes);
            })
        });
        let config = tuned(Algo::A3c, 32, envs);
        let mut actor = PolicyActor::new(&config, 0, &init::initial_params(&config));
        group.bench_function(BenchmarkId::new("policy", envs), |b| {
            b.iter(|| {
                out.clear();
                episodes.clear();
                actor.step(&mut out, &mut episodes);
            })
        });
    }
    group.finish();
}

fn actor_critic(c: &mut Criterion) {
    let mut group = c.benchmark_group("actor_critic_h32");
    let config = tuned(Algo::A3c, 32, 1);
    let mut params = init::initial_params(&config);
    let mut actor = PolicyActor::new(&config, 0, &params);
    let mut episodes = Vec::new();
    let rollout = collect::collect_rollout(&mut actor, 0, config.pg.rollout_len, &mut episodes);
    let mut pw = pg::PgWorkspace::new(&config);
    let mut grads = vec![0.0f32; params.len()];
    let id = BenchmarkId::new("gradient_rollout", config.pg.rollout_len);
    group.bench_function(id, |b| {
        b.iter(|| pg::actor_critic_gradient(&config, &mut pw, &params, &[&rollout], &mut grads))
    });
    let mut adam = init::make_adam(&config);
    group.bench_function("adam_step", |b| {
        b.iter(|| adam.step(&mut params, black_box(&grads)))
    });
    group.finish();
}

criterion_group!(
    kernels,
    env,
    network,
    dqn_update,
    replay,
    actors,
    actor_critic
);
criterion_main!(kernels);
