//! `fulcrum bench solve`: time, env steps and episodes to solve an env (trailing 10-episode
//! mean at its threshold: CartPole-v1 475, Acrobot-v1 −100, MountainCar-v0 −110) for each
//! algorithm with its default preset (fast, as `train` runs it), several seeds, on the local and
//! the distributed backend.
//! Every run is `fulcrum train --until-solved` (this binary) run alone, one after another, so
//! runs do not share the cores; a run not solved within its episode budget counts as unsolved.
//! The runs evaluate nothing during training (`eval.every_episodes = 0`, and `--stop-on-eval off`
//! as every bench run of `train`): the local backend's greedy evaluations run on the trainer's
//! clock (every 5 episodes, 100 episodes each by default, most of a fast learner's time) and the
//! distributed learner's take a core, while SB3 evaluates nothing either; a run's final greedy
//! evaluation comes after it has solved, in `command_s` only.
//! Pendulum-v1 names no threshold: there the goal is RL Zoo's greedy return, −200 — each run is
//! `fulcrum train --stop-on-eval -200` with its preset's evaluation during training (20 greedy
//! episodes every 10), solved at the first evaluation at the goal (its params' time, env steps
//! and episodes), and those params' mean over 100 fresh episodes is printed beside it.
//! The seeds are the outer loop, so the machine's drift over the bench falls on every algorithm
//! alike; with `--against sb3`, Stable-Baselines3 ([`crate::sb3`]: PPO on CartPole-v1, against
//! every algorithm; SAC and TD3 on Pendulum-v1, each against fulcrum's own) runs each seed beside
//! them and its median time to solve is printed over each algorithm's (the ratios compare medians
//! that count unsolved runs as never, so none is printed where half or more are unsolved).
use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, bail};
use report::metrics::{median_with_unsolved, quantile};
use rundir::run_dir::RunDir;

use crate::measure::{Outcome, fmt};

/// What to run.
#[derive(Debug, Clone)]
pub struct SolveBench {
    pub env: envs::EnvKind,
    pub algos: Vec<rl::Algo>,
    pub hidden: usize,
    pub seeds: u64,
    pub backends: Vec<&'static str>,
    /// Overrides of the presets (`fulcrum train --config`).
    pub config: Option<PathBuf>,
    /// Runs SB3's PPO beside them (CartPole only), its venv in this directory (`None`: the
    /// cache directory).
    pub against_sb3: Option<Option<PathBuf>>,
}

/// What a run of the bench must reach.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Goal {
    /// The env's threshold on the trailing 10-episode mean of training returns.
    TrainingCurve,
    /// A greedy return at an evaluation during training (an env without a threshold).
    GreedyReturn(f64),
}

/// RL Zoo's goal for Pendulum-v1, which names no threshold: a greedy mean of −200.
const PENDULUM_GOAL: f64 = -200.0;

fn goal_of(env: envs::EnvKind) -> anyhow::Result<Goal> {
    match env {
        envs::EnvKind::Pendulum => Ok(Goal::GreedyReturn(PENDULUM_GOAL)),
        _ if env.reward_threshold().is_some() => Ok(Goal::TrainingCurve),
        _ => bail!("bench solve has no goal for {env}: it names no solved threshold"),
    }
}

/// The SB3 algorithm run beside fulcrum's `algo` on `env`, if there is one.
fn anchor_of(env: envs::EnvKind, algo: rl::Algo) -> Option<&'static str> {
    match (env, algo) {
        (envs::EnvKind::CartPole, _) => Some("ppo"),
        (envs::EnvKind::Pendulum, rl::Algo::Sac) => Some("sac"),
        (envs::EnvKind::Pendulum, rl::Algo::Td3) => Some("td3"),
        _ => None,
    }
}

#[allow(clippy::too_many_arguments)]
fn run_one(
    exe: &Path,
    bench: &SolveBench,
    goal: Goal,
    run_config: &Path,
    algo: rl::Algo,
    seed: u64,
    backend: &str,
    dir: &Path,
) -> anyhow::Result<Outcome> {
    let start = Instant::now();
    let (hidden, seed_text) = (bench.hidden.to_string(), seed.to_string());
    // The budget stays the limit either way.
    let stop_on_eval = match goal {
        Goal::TrainingCurve => "off".to_owned(),
        Goal::GreedyReturn(r) => r.to_string(),
    };
    let mut args = vec![
        "--env",
        bench.env.name(),
        "--algo",
        algo.name(),
        "--hidden",
        &hidden,
        "--seed",
        &seed_text,
        "--backend",
        backend,
    ];
    if goal == Goal::TrainingCurve {
        args.push("--until-solved");
    }
    let config_text = run_config.to_string_lossy();
    args.extend(["--config", &config_text]);
    let status = crate::measure::quiet_train(exe, &args, &stop_on_eval, dir)?;
    let command_s = start.elapsed().as_secs_f64();
    if !status.success() {
        bail!(
            "fulcrum train --algo {} --seed {seed} --backend {backend} failed ({status}); see {}",
            algo.name(),
            dir.display()
        );
    }
    let s = RunDir::open_existing(dir)?.read_summary()?;
    Ok(match goal {
        Goal::TrainingCurve => Outcome {
            solve_s: s.solved_wall_s,
            env_steps: s.solved_env_steps,
            episodes: s.solved_episode.map(|e| e + 1),
            command_s,
            final_mean: None,
        },
        Goal::GreedyReturn(r) => {
            // The run stops at the first evaluation at the goal (`--stop-on-eval`), which is
            // then its best: a best below the goal is a run that never reached it.
            let reached = s.best_eval.filter(|b| b.chosen_by.mean >= r);
            Outcome {
                solve_s: reached.map(|b| b.chosen_by.wall_s),
                env_steps: reached.map(|b| b.chosen_by.env_steps),
                episodes: reached.map(|b| b.chosen_by.episodes),
                command_s,
                final_mean: reached.map(|b| b.final_return_mean),
            }
        }
    })
}

/// The medians of one (algorithm, backend)'s runs, printed as its summary line (over the solved
/// runs). Returns the median time to solve with the unsolved runs counted as never (undefined when
/// half or more are unsolved): what the ratios to SB3 compare.
fn summarize(label: &str, outcomes: &[Outcome]) -> Option<f64> {
    let solved: Vec<&Outcome> = outcomes.iter().filter(|o| o.solve_s.is_some()).collect();
    let times: Vec<f64> = solved.iter().filter_map(|o| o.solve_s).collect();
    let med = quantile(&times, 0.5);
    let median_of = |field: fn(&Outcome) -> Option<f64>| {
        quantile(
            &solved.iter().filter_map(|o| field(o)).collect::<Vec<_>>(),
            0.5,
        )
    };
    roles::say!(
        "solve {label} seeds={} solved={} median_solve_s={} p25_solve_s={} p75_solve_s={} median_env_steps={} median_episodes={} median_command_s={}",
        outcomes.len(),
        solved.len(),
        fmt(med, 3),
        fmt(quantile(&times, 0.25), 3),
        fmt(quantile(&times, 0.75), 3),
        fmt(median_of(|o| o.env_steps.map(|v| v as f64)), 0),
        fmt(median_of(|o| o.episodes.map(|v| v as f64)), 0),
        fmt(median_of(|o| Some(o.command_s)), 2),
    );
    median_with_unsolved(&outcomes.iter().map(|o| o.solve_s).collect::<Vec<_>>())
}

/// The user's config file (`--config`) as a table, or an empty one.
fn user_table(user: Option<&Path>) -> anyhow::Result<toml::Table> {
    Ok(match user {
        Some(path) => std::fs::read_to_string(path)
            .with_context(|| format!("cannot read config file {}", path.display()))?
            .parse::<toml::Table>()
            .with_context(|| format!("{} is not TOML", path.display()))?,
        None => toml::Table::new(),
    })
}

/// The config file every run is given where the goal is a greedy return: the user's, or none,
/// the presets' evaluation during training kept (it decides when the goal is reached).
fn with_evaluation(user: Option<&Path>) -> anyhow::Result<String> {
    Ok(user_table(user)?.to_string())
}

/// The config file every run is given: the user's (`--config`), or none, with no evaluation
/// during training (`eval.every_episodes = 0`).
fn without_evaluation(user: Option<&Path>) -> anyhow::Result<String> {
    let mut table = user_table(user)?;
    let eval = table
        .entry("eval")
        .or_insert_with(|| toml::Value::Table(toml::Table::new()));
    let Some(eval) = eval.as_table_mut() else {
        bail!("the config's `eval` must be a table");
    };
    eval.insert("every_episodes".into(), toml::Value::Integer(0));
    Ok(table.to_string())
}

/// Runs the benchmark and prints one line per run and per (algorithm, backend).
pub fn solve(bench: &SolveBench) -> anyhow::Result<()> {
    let goal = goal_of(bench.env)?;
    // A bad config file is refused here, by name, not by every run failing (resolved as each
    // run's `fulcrum train` will resolve it).
    let run_config_text = match goal {
        Goal::TrainingCurve => without_evaluation(bench.config.as_deref())?,
        Goal::GreedyReturn(_) => with_evaluation(bench.config.as_deref())?,
    };
    for &algo in &bench.algos {
        rundir::config_file::resolve_text(
            &run_config_text,
            &rundir::config_file::Overrides {
                env: Some(bench.env),
                algo: Some(algo),
                hidden: Some(bench.hidden),
                default_actors: Some(rundir::config_file::TRAIN_DEFAULT_ACTORS),
                ..Default::default()
            },
        )
        .with_context(|| match &bench.config {
            Some(path) => format!(
                "bench solve --config {} for {}",
                path.display(),
                algo.name()
            ),
            None => format!("bench solve's config for {}", algo.name()),
        })?;
    }
    // The SB3 algorithms to run beside, each once per seed.
    let mut anchors: Vec<&'static str> = bench
        .algos
        .iter()
        .filter_map(|&a| anchor_of(bench.env, a))
        .collect();
    anchors.dedup();
    let sb3 = match &bench.against_sb3 {
        Some(_) if anchors.is_empty() => bail!(
            "bench solve --against sb3 runs RL Zoo's settings for PPO on CartPole-v1 and SAC and TD3 on Pendulum-v1; it has none for {} on {}",
            bench
                .algos
                .iter()
                .map(|a| a.name())
                .collect::<Vec<_>>()
                .join(", "),
            bench.env
        ),
        Some(venv) => Some(crate::sb3::Sb3::prepare(venv.as_deref())?),
        None => None,
    };
    let exe = std::env::current_exe().context("finding this binary")?;
    let root = std::env::temp_dir().join(format!("fulcrum-bench-solve-{}", std::process::id()));
    std::fs::create_dir_all(&root).with_context(|| format!("cannot create {}", root.display()))?;
    let run_config = root.join("config.toml");
    std::fs::write(&run_config, &run_config_text)
        .with_context(|| format!("cannot write {}", run_config.display()))?;
    let cases: Vec<(rl::Algo, &str)> = bench
        .algos
        .iter()
        .flat_map(|&algo| bench.backends.iter().map(move |&backend| (algo, backend)))
        .collect();
    let mut outcomes: Vec<Vec<Outcome>> = vec![Vec::new(); cases.len()];
    let mut sb3_outcomes: Vec<Vec<Outcome>> = vec![Vec::new(); anchors.len()];
    for seed in 0..bench.seeds {
        for (&(algo, backend), runs) in cases.iter().zip(&mut outcomes) {
            let dir = root.join(format!("{}-{backend}-s{seed}", algo.name()));
            let o = run_one(&exe, bench, goal, &run_config, algo, seed, backend, &dir)?;
            roles::say!(
                "solve env={} algo={} backend={backend} hidden={} seed={seed} {} command_s={:.2}",
                bench.env,
                algo.name(),
                bench.hidden,
                o.fields(),
                o.command_s
            );
            let _ = std::fs::remove_dir_all(&dir);
            runs.push(o);
        }
        if let Some(sb3) = &sb3 {
            for (anchor, runs) in anchors.iter().zip(&mut sb3_outcomes) {
                let o = sb3.run_seed(anchor, seed)?;
                roles::say!(
                    "solve env={} algo=sb3-{anchor} seed={seed} {} torch_threads={} command_s={:.2}",
                    bench.env,
                    o.run.fields(),
                    o.torch_threads,
                    o.run.command_s
                );
                runs.push(o.run);
            }
        }
    }
    let medians: Vec<Option<f64>> = cases
        .iter()
        .zip(&outcomes)
        .map(|(&(algo, backend), runs)| {
            let label = format!(
                "env={} algo={} backend={backend} hidden={}",
                bench.env,
                algo.name(),
                bench.hidden
            );
            summarize(&label, runs)
        })
        .collect();
    let of = |algo: rl::Algo, b: &str| {
        cases
            .iter()
            .zip(&medians)
            .find(|((a, backend), _)| *a == algo && *backend == b)
            .and_then(|(_, m)| *m)
    };
    // The distributed/local ratio of the median times, where both are defined.
    for &algo in &bench.algos {
        if let (Some(l), Some(d)) = (of(algo, "local"), of(algo, "distributed")) {
            roles::say!(
                "solve env={} algo={} distributed_over_local={:.2}",
                bench.env,
                algo.name(),
                d / l
            );
        }
    }
    if sb3.is_some() {
        for (anchor, runs) in anchors.iter().zip(&sb3_outcomes) {
            let label = format!("env={} algo=sb3-{anchor}", bench.env);
            let Some(anchor_median) = summarize(&label, runs) else {
                continue;
            };
            for (&(algo, backend), med) in cases.iter().zip(&medians) {
                if anchor_of(bench.env, algo) != Some(anchor) {
                    continue;
                }
                roles::say!(
                    "solve env={} algo={} backend={backend} sb3_{anchor}_over_this={}",
                    bench.env,
                    algo.name(),
                    med.map_or("none".into(), |m| format!("{:.1}", anchor_median / m))
                );
            }
        }
    }
    let _ = std::fs::remove_dir_all(&root);
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn resolved(text: &str) -> anyhow::Result<rl::ValidConfig> {
        rundir::config_file::resolve_text(
            text,
            &rundir::config_file::Overrides {
                algo: Some(rl::Algo::Ddqn),
                default_actors: Some(rundir::config_file::TRAIN_DEFAULT_ACTORS),
                ..Default::default()
            },
        )
    }

    #[test]
    fn runs_evaluate_nothing_during_training_and_keep_the_users_keys() {
        let dir = std::env::temp_dir().join(format!("fulcrum-solve-test-{}", std::process::id()));
        std::fs::create_dir_all(&dir).expect("dir");
        let none = resolved(&without_evaluation(None).expect("table")).expect("resolves");
        assert_eq!(none.eval.every_episodes, 0);
        let mut preset = resolved("").expect("the preset").into_config();
        assert_eq!(preset.eval.every_episodes, 5);
        preset.eval.every_episodes = 0;
        assert_eq!(none.config(), &preset, "nothing else changes");
        let user = dir.join("user.toml");
        std::fs::write(
            &user,
            "actors = 1\n[eval]\nevery_episodes = 5\nepisodes = 7\n",
        )
        .expect("file");
        let c = resolved(&without_evaluation(Some(&user)).expect("table")).expect("resolves");
        assert_eq!(
            (c.actors, c.eval.every_episodes, c.eval.episodes),
            (1, 0, 7)
        );
        std::fs::write(&user, "eval = 3\n").expect("file");
        let e = without_evaluation(Some(&user)).expect_err("not a table");
        assert!(format!("{e}").contains("`eval` must be a table"), "{e}");
        std::fs::write(&user, "[eval\n").expect("file");
        let e = without_evaluation(Some(&user)).expect_err("not TOML");
        assert!(format!("{e}").contains("is not TOML"), "{e}");
        let e = without_evaluation(Some(&dir.join("absent.toml"))).expect_err("absent");
        assert!(format!("{e}").contains("cannot read"), "{e}");
        let _ = std::fs::remove_dir_all(&dir);
    }
}
