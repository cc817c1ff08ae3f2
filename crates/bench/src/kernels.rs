//! `fulcrum bench env|nn`: throughput of the kernels everything else stands on.
//!
//! Every figure runs single-threaded for a time budget split into three rounds and reports the best
//! round (the machine is shared; the best round is the one least disturbed). Output lines are
//! `bench <group> <case> key=value ...`, meant for scripts.

use std::hint::black_box;

use envs::cartpole::{CartPoleV1, N_ACTIONS, OBS_DIM};
use envs::{Dynamics, Env, EnvKind};
use nn::loss::{self, QLoss, QTargets};
use nn::{Adam, AdamConfig, HeadKind, HeadSpec, Init, NetSpec, Network};
use rand::SeedableRng;

use crate::measure::best_rate;

/// A cheap action source, so the benchmark measures the env and not the RNG.
struct XorShift(u64);

impl XorShift {
    fn next(&mut self) -> u64 {
        self.0 ^= self.0 << 13;
        self.0 ^= self.0 >> 7;
        self.0 ^= self.0 << 17;
        self.0 >> 40
    }

    fn next_bit(&mut self) -> u8 {
        self.next() as u8 & 1
    }

    /// A float in [0, 1).
    fn next_unit(&mut self) -> f32 {
        (self.next() & 0xff_ffff) as f32 / (1u32 << 24) as f32
    }

    /// A component of a box action between `low` and `high`.
    fn next_component(&mut self, low: f32, high: f32) -> f32 {
        low + (high - low) * self.next_unit()
    }

    /// An action below `n_actions`.
    fn next_action(&mut self, n_actions: usize) -> u8 {
        (self.next() % n_actions as u64) as u8
    }
}

/// `fulcrum bench env`: steps per second of every env, one env and a batch of 64 (the batch as
/// actors step it, through [`envs::EnvBatch`]).
pub fn env(seconds: f64) {
    for kind in EnvKind::ALL {
        let n_actions = kind.n_actions();
        let discrete = |rng: &mut XorShift| rng.next_action(n_actions);
        let torque = |rng: &mut XorShift| [rng.next_component(-2.0, 2.0)];
        let force = |rng: &mut XorShift| [rng.next_component(-1.0, 1.0)];
        let single = match kind {
            EnvKind::CartPole => single_rate::<CartPoleV1>(seconds, discrete),
            EnvKind::Acrobot => single_rate::<envs::acrobot::AcrobotV1>(seconds, discrete),
            EnvKind::MountainCar => {
                single_rate::<envs::mountain_car::MountainCarV0>(seconds, discrete)
            }
            EnvKind::Pendulum => single_rate::<envs::pendulum::PendulumV1>(seconds, torque),
            EnvKind::MountainCarContinuous => single_rate::<
                envs::mountain_car_continuous::MountainCarContinuousV0,
            >(seconds, force),
            // The shipped envs only: a registered one has no type here.
            EnvKind::Registered(_) => continue,
        };
        roles::say!(
            "bench env single env={kind} steps_per_s={single:.0} ns_per_step={:.2}",
            1e9 / single
        );

        const N_ENVS: usize = 64;
        let mut batch = kind.batch(N_ENVS, 0);
        let mut actions = XorShift(0x9e37_79b9_7f4a_7c15);
        let mut batch_actions = [0u8; N_ENVS];
        let space = kind.action_space();
        let dim = match space {
            envs::ActionSpace::Box(b) => b.dim(),
            envs::ActionSpace::Discrete(_) => 0,
        };
        let mut box_actions = vec![0.0f32; N_ENVS * dim];
        let batched = best_rate(seconds, || {
            const STEPS: u64 = 2_000;
            for _ in 0..STEPS {
                match space {
                    envs::ActionSpace::Discrete(n) => {
                        for a in &mut batch_actions {
                            *a = actions.next_action(n);
                        }
                        batch.step(envs::Actions::Discrete(&batch_actions));
                    }
                    envs::ActionSpace::Box(b) => {
                        for (k, a) in box_actions.iter_mut().enumerate() {
                            *a = actions.next_component(b.low[k % dim], b.high[k % dim]);
                        }
                        batch.step(envs::Actions::Continuous(&box_actions));
                    }
                }
                black_box(batch.obs());
            }
            STEPS * N_ENVS as u64
        });
        roles::say!(
            "bench env batch64 env={kind} steps_per_s={batched:.0} ns_per_step={:.2}",
            1e9 / batched
        );
    }
}

/// Gymnasium's own loop over M envs, in Python: `env.step` of each with a random action
/// (resetting one whose episode ended), timed as the best of three rounds; prints env steps/s.
const GYMNASIUM_LOOP: &str = r#"
import sys, time
import gymnasium as gym
env_id, n, seconds = sys.argv[1], int(sys.argv[2]), float(sys.argv[3])
envs = [gym.make(env_id) for _ in range(n)]
for i, e in enumerate(envs):
    e.reset(seed=i)
    e.action_space.seed(i)
best = 0.0
for _ in range(3):
    start, steps = time.perf_counter(), 0
    while time.perf_counter() - start < seconds / 3:
        for _ in range(100):
            for e in envs:
                _, _, term, trunc, _ = e.step(e.action_space.sample())
                if term or trunc:
                    e.reset()
            steps += n
    best = max(best, steps / (time.perf_counter() - start))
print(best)
"#;

/// `fulcrum bench env --gym ID`: a Gymnasium env's batches of 1, 16 and 64 envs stepped through
/// fulcrum's Python worker (what an actor of a `gym:ID` run does: one exchange per batch step),
/// beside Gymnasium's own loop over as many envs in one Python process; the difference per env
/// step is what stepping it in fulcrum's actors costs.
pub fn gym_env(id: &str, seconds: f64) -> anyhow::Result<()> {
    use anyhow::Context as _;
    let kind = EnvKind::parse(&format!("{}{id}", envs::gym::PREFIX))?;
    let n_actions = kind.n_actions();
    for n_envs in [1usize, 16, 64] {
        let mut batch = kind.batch(n_envs, 0);
        let mut rng = XorShift(0x9e37_79b9_7f4a_7c15);
        let mut actions = vec![0u8; n_envs];
        let fulcrum = best_rate(seconds, || {
            const STEPS: u64 = 200;
            for _ in 0..STEPS {
                for a in &mut actions {
                    *a = rng.next_action(n_actions);
                }
                batch.step(envs::Actions::Discrete(&actions));
                black_box(batch.obs());
            }
            STEPS * n_envs as u64
        });
        let out = std::process::Command::new(envs::gym::python())
            .args(["-c", GYMNASIUM_LOOP, id, &n_envs.to_string()])
            .arg(seconds.to_string())
            .output()
            .context("running Gymnasium's own loop")?;
        let own: f64 = String::from_utf8_lossy(&out.stdout)
            .trim()
            .parse()
            .with_context(|| {
                format!(
                    "Gymnasium's own loop printed no rate: {}",
                    String::from_utf8_lossy(&out.stderr)
                )
            })?;
        roles::say!(
            "bench env gym env={id} n_envs={n_envs} fulcrum_steps_per_s={fulcrum:.0} gymnasium_steps_per_s={own:.0} us_per_step_fulcrum={:.2} us_per_step_gymnasium={:.2} us_added_per_step={:.2}",
            1e6 / fulcrum,
            1e6 / own,
            1e6 / fulcrum - 1e6 / own
        );
    }
    Ok(())
}

/// Steps per second of one env of `D` with the random actions `next_action` draws, reset when
/// its episode ends.
fn single_rate<D: Dynamics>(
    seconds: f64,
    mut next_action: impl FnMut(&mut XorShift) -> D::Action,
) -> f64 {
    let mut env = Env::<D>::new(0);
    let mut actions = XorShift(0x9e37_79b9_7f4a_7c15);
    best_rate(seconds, || {
        const STEPS: u64 = 100_000;
        for _ in 0..STEPS {
            let step = env.step(next_action(&mut actions));
            if step.done() {
                env.reset_unseeded();
            }
            black_box(&step);
        }
        STEPS
    })
}

/// The Q network the kernel and IPC figures are measured with (two hidden layers of `hidden`).
pub(crate) fn q_network(hidden: usize) -> anyhow::Result<Network> {
    q_network_of(&[hidden, hidden])
}

/// A Q network of CartPole's width with the hidden layers `trunk`.
fn q_network_of(trunk: &[usize]) -> anyhow::Result<Network> {
    Ok(Network::new(NetSpec {
        n_inputs: OBS_DIM,
        trunk: trunk.to_vec(),
        trunk_init: Init::HeUniform,
        heads: vec![HeadSpec {
            kind: HeadKind::Q {
                n_actions: N_ACTIONS,
            },
            hidden: vec![],
            init: Init::HeUniform,
        }],
        input_norm: None,
    })?)
}

/// Observations of real cart-pole states, `n` of them, so activations look like training's.
fn observations(n: usize, seed: u64) -> Vec<f32> {
    let mut batch = EnvKind::CartPole.batch(n, seed);
    let mut actions = XorShift(seed | 1);
    let mut acts = vec![0u8; n];
    for _ in 0..20 {
        for a in &mut acts {
            *a = actions.next_bit();
        }
        batch.step(envs::Actions::Discrete(&acts));
    }
    batch.obs().to_vec()
}

/// The networks `bench nn` measures: the chapter's widths (two hidden layers of 24, 32, 64), and
/// those of Stable-Baselines3's off-policy defaults (256-256) and RL Zoo's TD3 (400-300).
const NN_TRUNKS: [[usize; 2]; 5] = [[24, 24], [32, 32], [64, 64], [256, 256], [400, 300]];

/// The batches of its updates: the chapter's 64 and Stable-Baselines3's 256.
const NN_BATCHES: [usize; 2] = [64, 256];

/// `fulcrum bench nn`: DQN-style updates per second at each width and batch, and inference
/// latency; with `torch` (a Python that has it), the same update in PyTorch (one thread,
/// eager, `python/torch_update.py`) measured in the same run, and each ratio.
pub fn nn(seconds: f64, torch: Option<&std::path::Path>) -> anyhow::Result<()> {
    const GAMMA: f32 = 0.99;
    for trunk in NN_TRUNKS {
        let label = format!("{}x{}", trunk[0], trunk[1]);
        let net = q_network_of(&trunk)?;
        for batch in NN_BATCHES {
            let mut rng = rand_pcg::Pcg64Mcg::seed_from_u64(trunk[0] as u64);
            let mut params = net.init_params(&mut rng);
            let target_params = params.clone();
            let mut adam = Adam::new(net.n_params(), AdamConfig::default())?;
            let mut grads = vec![0.0; net.n_params()];
            let mut ws = net.workspace(batch);
            let mut ws_target = net.workspace(batch);
            let obs = observations(batch, 1);
            let next_obs = observations(batch, 2);
            let actions: Vec<u32> = (0..batch as u32).map(|i| i % 2).collect();
            let rewards = vec![1.0f32; batch];
            let discounts: Vec<f32> = (0..batch)
                .map(|i| if i % 10 == 0 { 0.0 } else { 1.0 })
                .collect();
            let mut targets = vec![0.0f32; batch];
            let mut td_errors = vec![0.0f32; batch];

            // One DQN-style update: target forward, online forward, loss, backward, Adam step.
            let updates = best_rate(seconds, || {
                const UPDATES: u64 = 20;
                for _ in 0..UPDATES {
                    net.forward(&target_params, &next_obs, batch, &mut ws_target);
                    for (i, q_next) in ws_target.output(0).chunks_exact(N_ACTIONS).enumerate() {
                        let best = q_next.iter().copied().fold(f32::NEG_INFINITY, f32::max);
                        targets[i] = rewards[i] + GAMMA * discounts[i] * best;
                    }
                    net.forward(&params, &obs, batch, &mut ws);
                    let (q, d_q) = ws.output_and_grad_mut(0);
                    let l = loss::q_regression(
                        q,
                        N_ACTIONS,
                        QTargets {
                            actions: &actions,
                            targets: &targets,
                            weights: None,
                        },
                        QLoss::Squared,
                        d_q,
                        &mut td_errors,
                    );
                    black_box(l);
                    net.backward(&params, &mut ws, &mut grads);
                    adam.step(&mut params, &grads);
                }
                UPDATES
            });
            let against = match torch {
                Some(python) => {
                    let theirs = torch_updates(python, &label, batch, seconds)?;
                    format!(
                        " torch_updates_per_s={theirs:.0} over_torch={:.1}",
                        updates / theirs
                    )
                }
                None => String::new(),
            };
            roles::say!(
                "bench nn update batch={batch} hidden={label} params={} updates_per_s={updates:.0} us_per_update={:.2}{against}",
                net.n_params(),
                1e6 / updates
            );
        }
        let params = net.init_params(&mut rand_pcg::Pcg64Mcg::seed_from_u64(7));

        // Acting: one observation in, greedy action out.
        let mut ws_one = net.workspace(1);
        let one = observations(1, 3);
        let infer = best_rate(seconds, || {
            const CALLS: u64 = 1_000;
            for _ in 0..CALLS {
                net.forward(&params, black_box(&one), 1, &mut ws_one);
                let q = ws_one.output(0);
                black_box(u8::from(q[1] > q[0]));
            }
            CALLS
        });
        roles::say!(
            "bench nn infer batch=1 hidden={label} latency_ns={:.0}",
            1e9 / infer
        );

        // Batched acting, as an actor stepping 64 envs does.
        const ACTING_BATCH: usize = 64;
        let obs = observations(ACTING_BATCH, 1);
        let mut ws_many = net.workspace(ACTING_BATCH);
        let batched = best_rate(seconds, || {
            const CALLS: u64 = 50;
            for _ in 0..CALLS {
                net.forward(&params, black_box(&obs), ACTING_BATCH, &mut ws_many);
                black_box(ws_many.output(0));
            }
            CALLS * ACTING_BATCH as u64
        });
        roles::say!(
            "bench nn infer batch={ACTING_BATCH} hidden={label} samples_per_s={batched:.0} ns_per_sample={:.1}",
            1e9 / batched
        );
    }
    Ok(())
}

/// PyTorch's rate of the same update (`python/torch_update.py`, one thread), for `trunk` (`AxB`)
/// at `batch`, measured by `python`.
fn torch_updates(
    python: &std::path::Path,
    trunk: &str,
    batch: usize,
    seconds: f64,
) -> anyhow::Result<f64> {
    use anyhow::Context as _;
    const SCRIPT: &str = include_str!("../python/torch_update.py");
    let out = std::process::Command::new(python)
        .args(["-c", SCRIPT])
        .arg(seconds.to_string())
        .arg(format!("{trunk}:{batch}"))
        .output()
        .context("running PyTorch's update")?;
    let stdout = String::from_utf8_lossy(&out.stdout);
    stdout
        .lines()
        .find(|l| l.starts_with("torch "))
        .and_then(|l| {
            l.split_whitespace()
                .find_map(|kv| kv.strip_prefix("updates_per_s="))
                .and_then(|v| v.parse().ok())
        })
        .with_context(|| {
            format!(
                "PyTorch's update printed no rate: {}",
                String::from_utf8_lossy(&out.stderr)
            )
        })
}
