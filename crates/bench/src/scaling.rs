//! `fulcrum bench scaling`: how the distributed runtime scales with actors, and what it should do
//! on a bigger machine.
//!
//! Three parts, one machine-readable line per figure:
//!
//! 1. `cost` — the work of one actor and of the learner, each alone on one thread (no IPC): env
//!    steps/s of one actor with `M` envs and batched inference (for A3C including the gradient of
//!    each rollout, which its actors compute), and learner steps/s (DDQN: replay sampling and one
//!    update; A3C: one Adam step on a received gradient; A2C: the gradient of every actor's rollout
//!    and one Adam step, which grows with the actor count, as PPO's round of passes does; IMPALA:
//!    V-trace and one Adam step on a batch of trajectories).
//! 2. `run` — `fulcrum train` (this binary) per algorithm × envs per actor × mode × actor count ×
//!    seed, one after another: env steps/s and learner steps/s on the trainer's clock, the mean
//!    and largest policy lag, the episode and seconds at which it was solved, the final greedy
//!    return, and CPU utilisation (user + system time of the whole command over its wall time and
//!    the machine's cores).
//! 3. `model` — a prediction from the costs ([`crate::throughput`]) for `C` cores: `C - 1` actors and
//!    the learner, each on a core of its own. It ignores IPC and scheduling costs, so the
//!    prediction for this machine is printed beside its best measurement to show how far off it is.

use std::path::Path;
use std::time::Instant;

use crate::throughput::{env_steps_per_learner_step, predict, takes_turns};
use anyhow::{Context, bail};
use rl::actor::{PolicyActor, ValueActor};
use rl::dqn::DqnLearner;
use rl::replay::{ReplayTable, SampledBatch};
use rl::seeds::{self, Stream};
use rl::{Algo, EpisodeStats, Rollout, Transition, ValidConfig, collect, init, pg};
use rundir::run_dir::RunDir;

use crate::measure::best_rate;

/// What to run.
#[derive(Debug, Clone)]
pub struct ScalingBench {
    pub algos: Vec<Algo>,
    pub hidden: usize,
    pub actors: Vec<usize>,
    pub modes: Vec<&'static str>,
    pub envs_per_actor: Vec<usize>,
    /// Seeds of each `run` (0, 1, ...).
    pub seeds: u64,
    /// Seconds per `cost` figure.
    pub seconds: f64,
}

/// The algorithms the benchmark covers by default: one per data flow.
pub const DEFAULT_ALGOS: [Algo; 3] = [Algo::A3c, Algo::A2c, Algo::Ddqn];

/// Cores the `model` lines predict for.
const MODEL_CORES: [usize; 3] = [2, 16, 64];

/// The tuned config of `algo` with `actors` actors of `envs` envs each (PPO: its batches no
/// larger than the smaller rounds of fewer actors or envs than its preset's).
fn config(algo: Algo, hidden: usize, actors: usize, envs: usize) -> ValidConfig {
    let mut c = rl::presets::preset(algo, rl::Preset::Tuned, hidden);
    c.actors = actors;
    c.envs_per_actor = envs;
    let round = actors * envs * c.pg.rollout_len;
    if let Some(ppo) = &mut c.ppo {
        ppo.batch_size = ppo.batch_size.min(round);
    }
    ValidConfig::new(c).expect("a tuned preset with these counts is valid")
}

/// Env steps/s of one actor of `config`, alone on this thread.
fn actor_rate(config: &ValidConfig, seconds: f64) -> f64 {
    let params = init::initial_params(config);
    let mut episodes: Vec<EpisodeStats> = Vec::new();
    if config.algo.is_value_based() {
        let mut actor = ValueActor::new(config, 0, &params);
        let mut out: Vec<Transition> = Vec::with_capacity(256 * config.envs_per_actor);
        return best_rate(seconds, || {
            out.clear();
            episodes.clear();
            for _ in 0..256 {
                actor.step(&mut out, &mut episodes);
            }
            (256 * config.envs_per_actor) as u64
        });
    }
    let mut actor = PolicyActor::new(config, 0, &params);
    let mut pw = pg::PgWorkspace::new(config);
    let mut grads = vec![0.0f32; params.len()];
    best_rate(seconds, || {
        episodes.clear();
        let rollout = collect::collect_rollout(&mut actor, 0, config.pg.rollout_len, &mut episodes);
        if config.algo == Algo::A3c {
            pg::actor_critic_gradient(config, &mut pw, actor.params(), &[&rollout], &mut grads);
        }
        rollout.transitions.len() as u64
    })
}

/// Rollouts of `n` actors of `config` at the initial params (inputs for the A2C and IMPALA
/// learners).
fn rollouts_of(config: &ValidConfig, n: usize) -> Vec<Rollout> {
    let params = init::initial_params(config);
    let mut episodes = Vec::new();
    (0..n)
        .map(|i| {
            let mut actor = PolicyActor::new(config, i, &params);
            collect::collect_rollout(&mut actor, i, config.pg.rollout_len, &mut episodes)
        })
        .collect()
}

/// Learner steps/s of `config` (A2C: with `config.actors` rollouts per step; PPO: rounds of
/// passes over them), alone on this thread.
fn learner_rate(config: &ValidConfig, seconds: f64) -> f64 {
    let params = init::initial_params(config);
    if config.algo.is_value_based() {
        // A full table of real transitions, sampled as the replay server does.
        let d = &config.dqn;
        let capacity = d.replay_capacity.min(50_000);
        let mut table = ReplayTable::new(capacity, None);
        let mut actor = ValueActor::new(config, 0, &params);
        let (mut out, mut episodes) = (Vec::new(), Vec::new());
        while table.len() < capacity {
            out.clear();
            actor.step(&mut out, &mut episodes);
            for t in out.drain(..) {
                table.insert(t);
            }
        }
        let mut learner = DqnLearner::new(config, params);
        let mut rng = seeds::rng(0, Stream::Replay, 0);
        let mut batch = SampledBatch::default();
        return best_rate(seconds, || {
            for _ in 0..64 {
                table.sample(d.batch_size, 0.0, &mut rng, &mut batch);
                learner.step(&batch);
            }
            64
        });
    }
    let mut params = params;
    let mut adam = init::make_adam(config);
    let mut grads = vec![0.0f32; params.len()];
    let mut pw = pg::PgWorkspace::new(config);
    if let Some(impala) = &config.impala {
        // A batch of trajectories at the initial params, acted on by them.
        let trajectories = rollouts_of(config, impala.batch_trajectories);
        let refs: Vec<&Rollout> = trajectories.iter().collect();
        return best_rate(seconds, || {
            pg::impala_update(
                config,
                impala,
                &mut pw,
                pg::Trained {
                    params: &mut params,
                    adam: &mut adam,
                },
                &refs,
                &mut grads,
            );
            1
        });
    }
    if config.algo == Algo::A3c {
        // The learner only applies gradients the actors computed.
        for (i, g) in grads.iter_mut().enumerate() {
            *g = ((i % 17) as f32 - 8.0) * 1e-3;
        }
        return best_rate(seconds, || {
            for _ in 0..64 {
                adam.step(&mut params, &grads);
            }
            64
        });
    }
    let rollouts = rollouts_of(config, config.actors);
    let refs: Vec<&Rollout> = rollouts.iter().collect();
    let mut rng = seeds::rng(0, Stream::Learner, 0);
    best_rate(seconds, || {
        pg::rollout_update(
            config,
            &mut pw,
            pg::Trained {
                params: &mut params,
                adam: &mut adam,
            },
            &refs,
            &mut rng,
            &mut grads,
        );
        1
    })
}

/// CPU seconds (user + system) of this process's waited-for children so far.
fn children_cpu_s() -> f64 {
    // SAFETY: getrusage writes into the struct we pass and nothing else.
    let usage = unsafe {
        let mut u: libc::rusage = std::mem::zeroed();
        libc::getrusage(libc::RUSAGE_CHILDREN, &mut u);
        u
    };
    let secs = |t: libc::timeval| t.tv_sec as f64 + t.tv_usec as f64 * 1e-6;
    secs(usage.ru_utime) + secs(usage.ru_stime)
}

/// Episodes per `run`: long enough for a few seconds of each data flow on 2 cores.
fn episode_budget(algo: Algo) -> u64 {
    match algo {
        Algo::A3c | Algo::Impala => 3000,
        Algo::A2c | Algo::Ppo => 1000,
        // Four learner steps per env step: the DQN family is learner-bound and slow per step.
        _ => 100,
    }
}

/// What the learner of one configuration costs.
#[derive(Debug, Clone, Copy)]
struct LearnerCost {
    /// Actors it serves (A2C, PPO: rollouts per step).
    actors: usize,
    steps_per_s: f64,
    env_steps_per_step: f64,
}

/// One `run`: a point of the grid the benchmark walks, which `fulcrum train` is asked to run.
#[derive(Debug, Clone, Copy)]
struct RunPoint {
    /// The algorithm (its tuned config, [`config`]).
    algo: Algo,
    /// Hidden units of its networks.
    hidden: usize,
    /// How its roles run (`--mode`: as processes or as threads).
    mode: &'static str,
    /// Actors.
    actors: usize,
    /// Envs per actor.
    envs: usize,
    /// The run's seed.
    seed: u64,
}

/// Runs `point` in `dir` with this binary (`exe`) and prints its line; `cores` are the machine's,
/// over which its CPU utilisation is measured. Returns its env steps/s.
fn run_one(exe: &Path, point: RunPoint, cores: usize, dir: &Path) -> anyhow::Result<f64> {
    let RunPoint {
        algo,
        hidden,
        mode,
        actors,
        envs,
        seed,
    } = point;
    let cpu_before = children_cpu_s();
    let start = Instant::now();
    let episodes = episode_budget(algo);
    let counts = [
        seed.to_string(),
        hidden.to_string(),
        actors.to_string(),
        envs.to_string(),
        episodes.to_string(),
    ];
    let mut args = vec![
        "--algo",
        algo.name(),
        "--seed",
        &counts[0],
        "--hidden",
        &counts[1],
        "--actors",
        &counts[2],
        "--envs-per-actor",
        &counts[3],
        "--episodes",
        &counts[4],
        "--mode",
        mode,
    ];
    // PPO's batches as `config` sets them for this round's size.
    let batches = dir.with_extension("toml");
    if let Some(ppo) = config(algo, hidden, actors, envs).ppo {
        std::fs::write(
            &batches,
            format!("[ppo]\nbatch_size = {}\n", ppo.batch_size),
        )
        .with_context(|| format!("cannot write {}", batches.display()))?;
        args.extend(["--config", batches.to_str().context("a UTF-8 temp path")?]);
    }
    let status = crate::measure::quiet_train(exe, &args, "off", dir)?;
    let command_s = start.elapsed().as_secs_f64();
    let cpu_s = children_cpu_s() - cpu_before;
    if !status.success() {
        bail!(
            "fulcrum train --algo {} --actors {actors} --mode {mode} failed ({status}); see {}",
            algo.name(),
            dir.display()
        );
    }
    let run_dir = RunDir::open_existing(dir)?;
    let s = run_dir.read_summary()?;
    let env_steps_per_s = s.env_steps as f64 / s.wall_s;
    let max_lag = largest_policy_lag(&run_dir)?;
    let or_none = |v: Option<String>| v.unwrap_or_else(|| "none".into());
    roles::say!(
        "bench scaling run algo={} hidden={hidden} mode={mode} actors={actors} envs_per_actor={envs} seed={seed} episodes={} env_steps={} learner_steps={} wall_s={:.3} env_steps_per_s={:.0} learner_steps_per_s={:.0} mean_policy_lag={:.2} max_policy_lag={} solved_episode={} solved_s={} eval_return_mean={:.1} command_s={:.2} cpu_s={:.2} cpu_util={:.2}",
        algo.name(),
        s.episodes,
        s.env_steps,
        s.learner_steps,
        s.wall_s,
        env_steps_per_s,
        s.learner_steps as f64 / s.wall_s,
        s.mean_policy_lag,
        or_none(max_lag.map(|m| format!("{m:.0}"))),
        or_none(s.solved_episode.map(|e| e.to_string())),
        or_none(s.solved_wall_s.map(|w| format!("{w:.2}"))),
        s.eval_return_mean,
        command_s,
        cpu_s,
        cpu_s / (command_s * cores as f64),
    );
    Ok(env_steps_per_s)
}

/// The largest policy lag a run's learner records name (none where they name none: the
/// synchronous families).
fn largest_policy_lag(run_dir: &RunDir) -> anyhow::Result<Option<f64>> {
    Ok(run_dir
        .read_learner_lines()?
        .iter()
        .filter_map(|l| l.record.policy_lag_max)
        .reduce(f64::max))
}

/// Runs the benchmark.
pub fn scaling(bench: &ScalingBench) -> anyhow::Result<()> {
    if bench.algos.contains(&Algo::Reinforce) {
        bail!(
            "bench scaling covers A3C, A2C, PPO, IMPALA and the DQN family, not REINFORCE (an update is a whole episode per actor)"
        );
    }
    let exe = std::env::current_exe().context("finding this binary")?;
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    let root = std::env::temp_dir().join(format!("fulcrum-bench-scaling-{}", std::process::id()));
    std::fs::create_dir_all(&root).with_context(|| format!("cannot create {}", root.display()))?;
    roles::say!("bench scaling machine cores={cores}");
    for &algo in &bench.algos {
        for &envs in &bench.envs_per_actor {
            // Costs, alone on one thread.
            let one = config(algo, bench.hidden, 1, envs);
            let actor = actor_rate(&one, bench.seconds);
            roles::say!(
                "bench scaling cost algo={} hidden={} envs_per_actor={envs} actor_env_steps_per_s={actor:.0}",
                algo.name(),
                bench.hidden
            );
            // The A2C and PPO learners' step grows with the actors they wait for; the others'
            // does not.
            let learner_actor_counts: Vec<usize> = if takes_turns(algo) {
                let mut n: Vec<usize> = bench.actors.clone();
                n.extend(MODEL_CORES.iter().map(|c| c - 1));
                n.sort_unstable();
                n.dedup();
                n
            } else {
                vec![1]
            };
            let mut learner_costs = Vec::new();
            for &n in &learner_actor_counts {
                let c = config(algo, bench.hidden, n, envs);
                let cost = LearnerCost {
                    actors: n,
                    steps_per_s: learner_rate(&c, bench.seconds),
                    env_steps_per_step: env_steps_per_learner_step(&c)
                        .context("a rollout length for every actor-critic config")?,
                };
                roles::say!(
                    "bench scaling cost algo={} hidden={} envs_per_actor={envs} learner_actors={n} learner_steps_per_s={:.0} env_steps_per_learner_step={} learner_bound_env_steps_per_s={:.0}",
                    algo.name(),
                    bench.hidden,
                    cost.steps_per_s,
                    cost.env_steps_per_step,
                    cost.steps_per_s * cost.env_steps_per_step
                );
                learner_costs.push(cost);
            }
            // Measured runs.
            let mut best_measured = 0.0f64;
            for &mode in &bench.modes {
                for &actors in &bench.actors {
                    for seed in 0..bench.seeds {
                        let dir =
                            root.join(format!("{}-{mode}-a{actors}-e{envs}-s{seed}", algo.name()));
                        let point = RunPoint {
                            algo,
                            hidden: bench.hidden,
                            mode,
                            actors,
                            envs,
                            seed,
                        };
                        let rate = run_one(&exe, point, cores, &dir)?;
                        best_measured = best_measured.max(rate);
                        let _ = std::fs::remove_dir_all(&dir);
                    }
                }
            }
            // The model.
            for c in MODEL_CORES {
                let actor_cores = c.saturating_sub(1).max(1);
                let learner = learner_costs
                    .iter()
                    .find(|l| l.actors == actor_cores || !takes_turns(algo))
                    .expect("a learner cost for every modelled actor count");
                let (predicted, bound) = predict(
                    algo,
                    actor_cores,
                    actor,
                    learner.steps_per_s,
                    learner.env_steps_per_step,
                );
                let bound = bound.name();
                let measured = if c == cores {
                    format!(" measured_best={best_measured:.0}")
                } else {
                    String::new()
                };
                roles::say!(
                    "bench scaling model algo={} hidden={} envs_per_actor={envs} cores={c} actors={actor_cores} predicted_env_steps_per_s={predicted:.0} bound={bound}{measured}",
                    algo.name(),
                    bench.hidden
                );
            }
        }
    }
    let _ = std::fs::remove_dir_all(&root);
    Ok(())
}
