//! From the command line's words to a plan: every flag converted and checked once, the config
//! resolved (preset, config file, flags), refusals said before anything is written. What runs a
//! plan ([`crate::run`]) only dispatches.

use std::path::PathBuf;
use std::time::Duration;

use clap::ArgMatches;
use clap::parser::ValueSource;
use roles::role::RoleOptions;
use rundir::config_file::{self, Overrides};

use crate::args::{
    Backend, BenchCommand, BridgePart, BridgeSide, Cli, Command, ModeArg, RoleCommand, TrainArgs,
};
use crate::{export, join, reproduce, sweep, train};

/// What the command line asked for, checked.
#[derive(Debug)]
pub(crate) enum Plan {
    Train(Box<train::Train>),
    Resume(train::Resume),
    Join(join::Join),
    Clean {
        run_id: Option<String>,
    },
    /// A resolved config, explained (or, `None`, the reference of every key).
    Config(Option<Box<rl::ValidConfig>>),
    Eval {
        target: PathBuf,
        final_params: bool,
        episodes: u32,
    },
    Export {
        target: PathBuf,
        final_params: bool,
        format: export::Format,
        out: PathBuf,
    },
    Render {
        target: PathBuf,
        final_params: bool,
        options: export::RenderOptions,
        out: PathBuf,
    },
    Reproduce(reproduce::Grid),
    Sweep(sweep::Sweep),
    Report {
        runs: Vec<PathBuf>,
        out: PathBuf,
        band: f64,
    },
    Parity {
        file: PathBuf,
        ulp_tolerance: u64,
    },
    Bench(Bench),
    BenchPeer {
        kind: bench::ipc::PeerKind,
        run_id: String,
        args: bench::ipc::PeerArgs,
    },
    BenchBridgePeer {
        side: BridgeSide,
        args: bench::bridge::peers::PeerArgs,
    },
    Role(RoleCommand),
}

/// A benchmark, with its settings.
#[derive(Debug)]
pub(crate) enum Bench {
    Env {
        seconds: f64,
        gym: Option<String>,
    },
    Nn {
        seconds: f64,
        /// `--against torch`, its venv's directory (`None`: the cache's).
        against_torch: Option<Option<PathBuf>>,
    },
    Ipc {
        seconds: f64,
    },
    Faults {
        seeds: u64,
        scenarios: Vec<&'static str>,
    },
    Solve(bench::solve::SolveBench),
    Scaling(bench::scaling::ScalingBench),
    Bridge(bench::bridge::BridgeBench),
}

/// The flags only the distributed backend reads (argument id, flag).
const DISTRIBUTED_ONLY: [(&str, &str); 9] = [
    ("mode", "--mode"),
    ("lockstep", "--lockstep"),
    ("connect_timeout", "--connect-timeout"),
    ("checkpoint_every", "--checkpoint-every"),
    ("prepare", "--prepare"),
    ("resume", "--resume"),
    ("listen", "--listen"),
    ("remote_actors", "--remote-actors"),
    ("insecure", "--insecure"),
];

/// A command line refused after clap parsed it: a usage error, as clap's own.
#[derive(Debug)]
pub(crate) enum Refusal {
    /// Flags of the distributed backend on a `train --backend local`, which would do nothing
    /// there.
    DistributedOnly(Vec<&'static str>),
}

impl std::fmt::Display for Refusal {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Refusal::DistributedOnly(flags) => {
                let (verb, them) = if flags.len() == 1 {
                    ("applies", "it")
                } else {
                    ("apply", "them")
                };
                write!(
                    f,
                    "{} only {verb} to the distributed backend: drop {them}, or drop --backend local",
                    flags.join(", ")
                )
            }
        }
    }
}

impl std::error::Error for Refusal {}

impl Plan {
    /// The plan of the command line `cli` that clap matched as `matches`. A [`Refusal`] is a
    /// usage error; any other error is the input's (e.g. a config file that does not resolve).
    pub fn new(cli: Cli, matches: &ArgMatches) -> anyhow::Result<Self> {
        if let Some(train) = matches.subcommand_matches("train") {
            let ignored = ignored_by_local(train);
            if !ignored.is_empty() {
                return Err(Refusal::DistributedOnly(ignored).into());
            }
        }
        Ok(match cli.command {
            Command::Train(args) => train_plan(args)?,
            Command::Join {
                hub,
                bundle,
                actors,
                run_dir,
                insecure,
                connect_timeout,
            } => Plan::Join(join::Join {
                hub,
                bundle,
                actors,
                run_dir,
                insecure,
                connect_timeout: Duration::from_secs_f64(connect_timeout),
            }),
            Command::Clean { run_id } => Plan::Clean { run_id },
            Command::Config {
                env,
                algo,
                preset,
                hidden,
                config,
                reference,
            } => Plan::Config(
                (!reference)
                    .then(|| {
                        let overrides = Overrides {
                            env,
                            algo,
                            preset: preset.map(Into::into),
                            hidden: hidden.map(|h| h as usize),
                            default_actors: Some(config_file::TRAIN_DEFAULT_ACTORS),
                            ..Overrides::default()
                        };
                        config_file::resolve(config.as_deref(), &overrides).map(Box::new)
                    })
                    .transpose()?,
            ),
            Command::Eval {
                target,
                final_params,
                episodes,
            } => Plan::Eval {
                target,
                final_params,
                episodes,
            },
            Command::Export {
                target,
                final_params,
                format,
                out,
            } => Plan::Export {
                target,
                final_params,
                format: export::Format::resolve(format, &out)?,
                out,
            },
            Command::Render {
                target,
                final_params,
                out,
                seed,
                episodes,
                max_steps,
            } => Plan::Render {
                target,
                final_params,
                options: export::RenderOptions {
                    seed,
                    episodes,
                    max_steps,
                },
                out,
            },
            Command::Reproduce {
                env,
                algos,
                hidden,
                seeds,
                seed_base,
                episodes,
                preset,
                out,
                jobs,
                band,
                config,
            } => Plan::Reproduce(reproduce::Grid {
                env,
                algos: algos.0,
                hidden: hidden.into_iter().map(|h| h as usize).collect(),
                seeds: seed_base..seed_base + seeds,
                episodes,
                preset: preset.into(),
                out,
                jobs: jobs_or_cores(jobs),
                band,
                config,
            }),
            Command::Sweep {
                file,
                seeds,
                seed_base,
                out,
                jobs,
                until_solved,
                points,
                rank_by,
                band,
            } => {
                let out = out.unwrap_or_else(|| {
                    let stem = file
                        .file_stem()
                        .map_or_else(|| "sweep".to_owned(), |s| s.to_string_lossy().into_owned());
                    PathBuf::from("sweeps").join(stem)
                });
                Plan::Sweep(sweep::Sweep {
                    file,
                    out,
                    seeds: seed_base..seed_base + seeds,
                    jobs: jobs_or_cores(jobs),
                    until_solved,
                    points: points.map(|p| p.into_iter().map(|i| i as usize).collect()),
                    rank_by,
                    band,
                })
            }
            Command::Report { runs, out, band } => Plan::Report { runs, out, band },
            Command::Parity {
                file,
                ulp_tolerance,
            } => Plan::Parity {
                file,
                ulp_tolerance,
            },
            Command::Bench(target) => Plan::Bench(bench_plan(target)),
            Command::BenchPeer {
                kind,
                run_id,
                max_records,
                index,
                readers,
                n_params,
                barrier,
                driver_pid,
            } => Plan::BenchPeer {
                kind,
                run_id,
                args: bench::ipc::PeerArgs {
                    max_records,
                    index,
                    readers,
                    n_params,
                    barrier,
                    driver_pid,
                },
            },
            Command::BenchBridgePeer {
                side,
                run_dir,
                run_id,
                case,
                index,
                seconds,
                stop_file,
                out,
                driver_pid,
            } => Plan::BenchBridgePeer {
                side,
                args: bench::bridge::peers::PeerArgs {
                    run_dir,
                    run_id,
                    case,
                    index,
                    seconds,
                    stop_file,
                    out,
                    driver: bench::ipc::Driver(Some(driver_pid)),
                },
            },
            Command::Role(role) => Plan::Role(role),
        })
    }
}

/// `train`'s flags over the config file and the preset, as the plan of a new run (or of a
/// resumed one).
fn train_plan(args: TrainArgs) -> anyhow::Result<Plan> {
    let mode = match args.mode {
        ModeArg::Process => launch::Mode::Process,
        ModeArg::Thread => launch::Mode::Thread,
    };
    let options = RoleOptions {
        lockstep: args.lockstep,
        connect_timeout: Duration::from_secs_f64(args.connect_timeout),
        tensorboard: !args.no_tensorboard,
        checkpoint_every: args.checkpoint_every,
        ..RoleOptions::default()
    };
    if let Some(run_dir) = args.resume {
        return Ok(Plan::Resume(train::Resume {
            run_dir,
            episodes: args.episodes,
            mode,
            options,
            until_solved: args.until_solved,
            stop_on_eval: args.stop_on_eval,
        }));
    }
    let backend = match args.backend {
        Backend::Local => train::Backend::Local,
        Backend::Distributed => train::Backend::Distributed(train::Distributed {
            mode,
            prepare_only: args.prepare,
            listen: args.listen.clone().map(|at| train::Listen {
                at,
                remote_actors: args.remote_actors.unwrap_or(0) as usize,
                insecure: args.insecure,
            }),
        }),
    };
    let overrides = Overrides {
        env: args.env,
        algo: args.algo,
        preset: args.preset.map(Into::into),
        hidden: args.hidden.map(|h| h as usize),
        seed: args.seed,
        episodes: args.episodes,
        actors: args.actors.map(|a| a as usize),
        envs_per_actor: args.envs_per_actor.map(|e| e as usize),
        default_actors: Some(config_file::TRAIN_DEFAULT_ACTORS),
    };
    let config = config_file::resolve(args.config.as_deref(), &overrides)?;
    Ok(Plan::Train(Box::new(train::Train::new(
        config,
        args.run_dir,
        backend,
        options,
        args.until_solved,
        args.stop_on_eval,
    )?)))
}

fn bench_plan(target: BenchCommand) -> Bench {
    let backends = |list: Vec<Backend>| -> Vec<&'static str> {
        list.into_iter()
            .map(|b| match b {
                Backend::Local => "local",
                Backend::Distributed => "distributed",
            })
            .collect()
    };
    match target {
        BenchCommand::Env { time, gym } => Bench::Env {
            seconds: time.seconds,
            gym,
        },
        BenchCommand::Nn {
            time,
            against,
            sb3_venv,
        } => Bench::Nn {
            seconds: time.seconds,
            against_torch: against.map(|_| sb3_venv),
        },
        BenchCommand::Ipc { time } => Bench::Ipc {
            seconds: time.seconds,
        },
        BenchCommand::Faults { seeds, scenarios } => Bench::Faults {
            seeds,
            scenarios: scenarios.0,
        },
        BenchCommand::Solve {
            env,
            algos,
            hidden,
            seeds,
            backends: chosen,
            config,
            against,
            sb3_venv,
        } => Bench::Solve(bench::solve::SolveBench {
            env,
            algos: algos.0,
            hidden: hidden as usize,
            seeds,
            backends: backends(chosen),
            config,
            against_sb3: against.map(|_| sb3_venv),
        }),
        BenchCommand::Scaling {
            algos,
            hidden,
            actors,
            modes,
            envs_per_actor,
            seeds,
            time,
        } => Bench::Scaling(bench::scaling::ScalingBench {
            algos: algos.0,
            hidden: hidden as usize,
            actors: actors.into_iter().map(|a| a as usize).collect(),
            modes: modes
                .into_iter()
                .map(|m| match m {
                    ModeArg::Process => "process",
                    ModeArg::Thread => "thread",
                })
                .collect(),
            envs_per_actor: envs_per_actor.into_iter().map(|e| e as usize).collect(),
            seeds,
            seconds: time.seconds,
        }),
        BenchCommand::Bridge {
            parts,
            algos,
            actors,
            seeds,
            time,
        } => Bench::Bridge(bench::bridge::BridgeBench {
            messages: parts
                .contains(&BridgePart::Messages)
                .then_some(time.seconds),
            runs: parts.contains(&BridgePart::Runs),
            algos: algos.0,
            actors: actors as usize,
            seeds,
        }),
    }
}

/// The distributed-only flags given on the command line of a `train --backend local`, which
/// would do nothing there.
fn ignored_by_local(train: &ArgMatches) -> Vec<&'static str> {
    if train.get_one::<Backend>("backend") != Some(&Backend::Local) {
        return Vec::new();
    }
    DISTRIBUTED_ONLY
        .iter()
        .filter(|(id, _)| train.value_source(id) == Some(ValueSource::CommandLine))
        .map(|(_, flag)| *flag)
        .collect()
}

/// `--jobs`, or one run per core.
fn jobs_or_cores(jobs: Option<u64>) -> usize {
    jobs.map_or_else(
        || std::thread::available_parallelism().map_or(1, usize::from),
        |j| j as usize,
    )
}

#[cfg(test)]
mod tests {
    use clap::{CommandFactory as _, FromArgMatches as _};

    use super::*;

    /// The plan of `fulcrum ARGS...`, or the error that refuses it (clap's or the plan's).
    fn plan(args: &[&str]) -> anyhow::Result<Plan> {
        let argv = std::iter::once("fulcrum").chain(args.iter().copied());
        let matches = Cli::command().try_get_matches_from(argv)?;
        Plan::new(Cli::from_arg_matches(&matches)?, &matches)
    }

    fn refusal(args: &[&str]) -> String {
        format!("{:#}", plan(args).expect_err("refused"))
    }

    #[test]
    fn train_defaults_to_the_main_job() {
        let Plan::Train(t) = plan(&["train"]).expect("plan") else {
            panic!("a train plan");
        };
        assert_eq!(t.config.algo, config_file::MAIN_JOB_ALGO);
        assert_eq!(t.config.actors, config_file::TRAIN_DEFAULT_ACTORS);
        assert_eq!(t.config.preset, rl::Preset::Fast);
        assert_eq!(t.config.hidden, 32);
        assert_eq!(t.options.ends_early.at_eval, Some(500.0));
        assert!(!t.options.ends_early.when_solved);
        assert!(t.options.tensorboard);
        assert!(!t.options.lockstep);
        assert_eq!(t.options.connect_timeout, Duration::from_secs(30));
        let train::Backend::Distributed(d) = &t.backend else {
            panic!("the distributed backend");
        };
        assert_eq!(d.mode, launch::Mode::Process);
        assert!(!d.prepare_only && d.listen.is_none());
        assert!(t.run_dir.starts_with("runs"), "{}", t.run_dir.display());
    }

    #[test]
    fn train_flags_reach_the_config_and_the_options() {
        let Plan::Train(t) = plan(&[
            "train",
            "--env",
            "acrobot",
            "--algo",
            "dqn",
            "--hidden",
            "64",
            "--seed",
            "7",
            "--actors",
            "3",
            "--episodes",
            "20",
            "--lockstep",
            "--mode",
            "thread",
            "--connect-timeout",
            "5",
            "--stop-on-eval",
            "off",
            "--until-solved",
            "--no-tensorboard",
            "--run-dir",
            "somewhere",
        ])
        .expect("plan") else {
            panic!("a train plan");
        };
        let c = &t.config;
        assert_eq!(
            (c.env, c.algo, c.hidden, c.seed, c.actors, c.episodes),
            (envs::EnvKind::Acrobot, rl::Algo::Dqn, 64, 7, 3, 20)
        );
        assert_eq!(t.options.ends_early.at_eval, None);
        assert!(t.options.ends_early.when_solved && t.options.lockstep && !t.options.tensorboard);
        assert_eq!(t.options.connect_timeout, Duration::from_secs(5));
        assert_eq!(t.run_dir, PathBuf::from("somewhere"));
        let train::Backend::Distributed(d) = &t.backend else {
            panic!("the distributed backend");
        };
        assert_eq!(d.mode, launch::Mode::Thread);
        // Acrobot's own goal when --stop-on-eval is not given.
        let Plan::Train(t) = plan(&["train", "--env", "acrobot"]).expect("plan") else {
            panic!("a train plan");
        };
        assert_eq!(t.options.ends_early.at_eval, Some(-100.0));
    }

    #[test]
    fn resume_keeps_the_flags_that_may_change_and_refuses_the_others() {
        let Plan::Resume(r) = plan(&[
            "train",
            "--resume",
            "old",
            "--until-solved",
            "--mode",
            "thread",
        ])
        .expect("plan") else {
            panic!("a resume plan");
        };
        assert_eq!(r.run_dir, PathBuf::from("old"));
        assert!(r.until_solved && r.stop_on_eval.is_none() && r.episodes.is_none());
        assert_eq!(r.mode, launch::Mode::Thread);
        let Plan::Resume(r) =
            plan(&["train", "--resume", "old", "--episodes", "900"]).expect("plan")
        else {
            panic!("a resume plan");
        };
        assert_eq!(r.episodes, Some(900));
        for flag in [
            &["--algo", "dqn"][..],
            &["--seed", "1"],
            &["--hidden", "64"],
            &["--config", "c.toml"],
            &["--run-dir", "x"],
            &["--prepare"],
        ] {
            let mut args = vec!["train", "--resume", "old"];
            args.extend_from_slice(flag);
            assert!(refusal(&args).contains("cannot be used with"), "{flag:?}");
        }
    }

    #[test]
    fn the_local_backend_refuses_the_distributed_flags_by_name() {
        assert_eq!(
            refusal(&["train", "--backend", "local", "--lockstep"]),
            "--lockstep only applies to the distributed backend: drop it, or drop --backend local"
        );
        assert_eq!(
            refusal(&[
                "train",
                "--backend",
                "local",
                "--mode",
                "thread",
                "--prepare"
            ]),
            "--mode, --prepare only apply to the distributed backend: drop them, or drop --backend local"
        );
        let Plan::Train(t) = plan(&["train", "--backend", "local"]).expect("plan") else {
            panic!("a train plan");
        };
        assert_eq!(t.backend, train::Backend::Local);
    }

    #[test]
    fn train_refuses_bad_values_and_contradictions_before_anything_is_written() {
        for (args, needle) in [
            (&["train", "--algo", "sarsa"][..], "sarsa"),
            (&["train", "--env", "lunarlander"], "lunarlander"),
            (
                &["train", "--env", "pendulum", "--algo", "impala"],
                "Pendulum-v1's actions are continuous",
            ),
            (&["train", "--hidden", "0"], "--hidden"),
            (&["train", "--actors", "0"], "--actors"),
            (
                &["train", "--connect-timeout", "-1"],
                "positive number of seconds",
            ),
            (&["train", "--stop-on-eval", "soon"], "a mean return or off"),
            (&["train", "--stop-on-eval", "900"], "900"),
            (
                &["train", "--config", "/nonexistent/c.toml"],
                "cannot read config file",
            ),
            (&["train", "--listen", "10.0.0.5:7447"], "--remote-actors"),
            (&["train", "--remote-actors", "1"], "--listen"),
            (&["train", "--insecure"], "--listen"),
            (
                &["train", "--listen", "10.0.0.5:7447", "--remote-actors", "3"],
                "more than the run's 2 actors",
            ),
            (
                &[
                    "train",
                    "--listen",
                    "10.0.0.5:7447",
                    "--remote-actors",
                    "1",
                    "--mode",
                    "thread",
                ],
                "--mode process",
            ),
            (
                &["train", "--listen", "0.0.0.0:7447", "--remote-actors", "1"],
                "not on every address",
            ),
            (
                &["train", "--listen", "nowhere", "--remote-actors", "1"],
                "no port",
            ),
        ] {
            let message = refusal(args);
            assert!(message.contains(needle), "{args:?}: {message}");
        }
    }

    #[test]
    fn bench_targets_take_only_their_own_flags_and_parse_their_lists() {
        let Plan::Bench(Bench::Scaling(s)) = plan(&[
            "bench",
            "scaling",
            "--algos",
            "a2c,ppo",
            "--actors",
            "1,4",
            "--modes",
            "thread",
            "--envs-per-actor",
            "16",
        ])
        .expect("plan") else {
            panic!("a scaling plan");
        };
        assert_eq!(s.algos, [rl::Algo::A2c, rl::Algo::Ppo]);
        assert_eq!(s.actors, [1, 4]);
        assert_eq!(s.modes, ["thread"]);
        assert_eq!(s.envs_per_actor, [16]);
        assert_eq!(s.seconds, 1.0);
        let Plan::Bench(Bench::Solve(s)) = plan(&["bench", "solve"]).expect("plan") else {
            panic!("a solve plan");
        };
        assert_eq!(s.algos, rl::Algo::ALL);
        assert_eq!((s.seeds, s.hidden), (10, 32));
        assert_eq!(s.backends, ["local", "distributed"]);
        assert!(s.against_sb3.is_none());
        let Plan::Bench(Bench::Bridge(b)) =
            plan(&["bench", "bridge", "--parts", "runs"]).expect("plan")
        else {
            panic!("a bridge plan");
        };
        assert!(b.runs && b.messages.is_none());
        assert_eq!((b.actors, b.seeds), (4, 3));
        let Plan::Bench(Bench::Faults { seeds, scenarios }) =
            plan(&["bench", "faults"]).expect("plan")
        else {
            panic!("a faults plan");
        };
        assert_eq!(seeds, 3);
        assert_eq!(
            scenarios,
            bench::faults::scenario_names().collect::<Vec<_>>()
        );
        let Plan::Bench(Bench::Ipc { seconds }) =
            plan(&["bench", "ipc", "--seconds", "0.3"]).expect("plan")
        else {
            panic!("an ipc plan");
        };
        assert_eq!(seconds, 0.3);
    }

    #[test]
    fn bench_refuses_another_targets_flags_and_bad_lists_by_name() {
        for (args, needle) in [
            (&["bench", "env", "--algos", "dqn"][..], "--algos"),
            (&["bench", "ipc", "--against", "sb3"], "--against"),
            (&["bench", "scaling", "--backends", "local"], "--backends"),
            (
                &["bench", "env", "--seconds", "-1"],
                "positive number of seconds",
            ),
            (
                &["bench", "solve", "--algos", "dqn,sarsa"],
                "unknown algorithm \"sarsa\"",
            ),
            (&["bench", "scaling", "--actors", "0"], "--actors"),
            (&["bench", "scaling", "--actors", "1,x"], "--actors"),
            (&["bench", "scaling", "--modes", "fiber"], "fiber"),
            (&["bench", "solve", "--backends", "cloud"], "cloud"),
            (&["bench", "bridge", "--actors", "1"], "--actors"),
            (&["bench", "bridge", "--parts", "all"], "all"),
            (
                &["bench", "faults", "--scenarios", "meteor"],
                "unknown scenario \"meteor\"",
            ),
            (&["bench", "solve", "--sb3-venv", "v"], "--against"),
            (&["bench", "warp"], "warp"),
        ] {
            let message = refusal(args);
            assert!(message.contains(needle), "{args:?}: {message}");
        }
    }

    #[test]
    fn reproduce_and_sweep_parse_their_lists_ranges_and_bands() {
        let Plan::Reproduce(g) = plan(&[
            "reproduce",
            "--algos",
            "dqn,a2c",
            "--hidden",
            "24,64",
            "--seeds",
            "3",
            "--seed-base",
            "200",
            "--band",
            "0.1",
            "--jobs",
            "2",
        ])
        .expect("plan") else {
            panic!("a reproduce plan");
        };
        assert_eq!(g.algos, [rl::Algo::Dqn, rl::Algo::A2c]);
        assert_eq!(g.hidden, [24, 64]);
        assert_eq!(g.seeds, 200..203);
        assert_eq!((g.band, g.jobs), (0.1, 2));
        assert_eq!(g.preset, rl::Preset::Paper);
        let Plan::Sweep(s) =
            plan(&["sweep", "deploy/sweeps/x.toml", "--points", "3,7"]).expect("plan")
        else {
            panic!("a sweep plan");
        };
        assert_eq!(s.points, Some(vec![3, 7]));
        assert_eq!(s.out, PathBuf::from("sweeps/x"));
        assert_eq!(s.seeds, 0..10);
        for (args, needle) in [
            (&["reproduce", "--hidden", "0"][..], "--hidden"),
            (&["reproduce", "--hidden", "32,big"], "--hidden"),
            (&["reproduce", "--band", "1.5"], "fraction in (0, 1)"),
            (&["reproduce", "--band", "0"], "fraction in (0, 1)"),
            (&["reproduce", "--algos", "sarsa"], "unknown algorithm"),
            (&["reproduce", "--seeds", "0"], "--seeds"),
            (&["report", "r", "--band", "nan"], "fraction in (0, 1)"),
            (&["sweep", "f.toml", "--points", "0"], "--points"),
            (&["sweep", "f.toml", "--points", "1,two"], "--points"),
        ] {
            let message = refusal(args);
            assert!(message.contains(needle), "{args:?}: {message}");
        }
    }

    #[test]
    fn the_other_commands_plan_what_they_were_given() {
        let Plan::Render { options, out, .. } =
            plan(&["render", "runs/x", "--episodes", "2"]).expect("plan")
        else {
            panic!("a render plan");
        };
        assert_eq!(
            (options.seed, options.episodes, options.max_steps),
            (0, 2, 500)
        );
        assert_eq!(out, PathBuf::from("episode.gif"));
        let Plan::Join(j) =
            plan(&["join", "--bundle", "b", "--actors", "2,3", "--insecure"]).expect("plan")
        else {
            panic!("a join plan");
        };
        assert_eq!(j.actors, Some(vec![2, 3]));
        assert!(j.insecure && j.hub.is_none());
        let Plan::BenchPeer { kind, .. } = plan(&[
            "bench-peer",
            "params-reader",
            "--run-id",
            "r1",
            "--driver-pid",
            "1",
        ])
        .expect("plan") else {
            panic!("a bench peer plan");
        };
        assert_eq!(kind, bench::ipc::PeerKind::ParamsReader);
        let Plan::Config(Some(c)) =
            plan(&["config", "--algo", "ppo", "--env", "acrobot"]).expect("plan")
        else {
            panic!("a config plan");
        };
        assert_eq!(
            (c.algo, c.env, c.actors),
            (rl::Algo::Ppo, envs::EnvKind::Acrobot, 2)
        );
        assert!(matches!(
            plan(&["config", "--reference"]).expect("plan"),
            Plan::Config(None)
        ));
        for (args, needle) in [
            (&["eval", "runs/x", "--episodes", "0"][..], "--episodes"),
            (&["render", "runs/x", "--max-steps", "501"], "--max-steps"),
            (&["export", "runs/x"], "--out"),
            (&["join"], "--bundle"),
            (
                &["config", "--reference", "--algo", "dqn"],
                "cannot be used with",
            ),
            (
                &[
                    "bench-peer",
                    "telepathy",
                    "--run-id",
                    "r",
                    "--driver-pid",
                    "1",
                ],
                "telepathy",
            ),
            (
                &[
                    "bench-bridge-peer",
                    "middle",
                    "--run-dir",
                    "d",
                    "--run-id",
                    "r",
                    "--case",
                    "params",
                    "--seconds",
                    "1",
                    "--stop-file",
                    "s",
                    "--out",
                    "o",
                    "--driver-pid",
                    "1",
                ],
                "middle",
            ),
        ] {
            let message = refusal(args);
            assert!(message.contains(needle), "{args:?}: {message}");
        }
    }
}
