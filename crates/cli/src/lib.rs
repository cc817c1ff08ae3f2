//! `fulcrum`'s command line as a library: [`main`] parses flags, runs one command and maps the
//! outcome to an exit code. The `fulcrum` binary is a call of it; a program of the user's may be
//! one too.
//!
//! Exit codes: 0 success, 1 a check failed (e.g. parity found a mismatch), 2 an error (bad flags,
//! unreadable or malformed input), printed with its chain of causes, 130 a training run
//! interrupted (Ctrl-C, SIGTERM). Output goes through `roles::say!`, so a closed pipe drops lines
//! instead of panicking.

use std::path::PathBuf;
use std::process::ExitCode;

use clap::parser::ValueSource;
use clap::{ArgMatches, CommandFactory as _, FromArgMatches as _, Parser, Subcommand, ValueEnum};

mod export;
mod join;
mod local_runs;
mod reproduce;
mod sweep;
mod sweep_grid;
mod train;

/// Deep-RL on Gymnasium's classic control with actors and learners as separate processes.
#[derive(Debug, Parser)]
#[command(
    name = "fulcrum",
    version,
    about,
    after_help = "The role binaries learner, actor and replay-server (beside this one) start a \
                  run's roles by hand: `train --prepare` prints their commands; see \
                  deploy/README.md.\n\nExit codes: 0 success; 1 a check failed (parity); 2 an \
                  error; 130 a training run interrupted by Ctrl-C or SIGTERM (train --resume \
                  continues it)."
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Train an agent; writes a run directory and prints a summary.
    Train(TrainArgs),
    /// Evaluate a trained policy greedily.
    Eval {
        /// A run directory (its best params, snapshot_best.bin, or snapshot.bin when it has no
        /// evaluation during training) or a snapshot file in a run directory.
        target: PathBuf,
        /// The run directory's final params (snapshot.bin) rather than its best ones.
        #[arg(long)]
        final_params: bool,
        /// Episodes to run.
        #[arg(long, default_value_t = 100, value_parser = clap::value_parser!(u32).range(1..=1_000_000))]
        episodes: u32,
    },
    /// Export a trained policy for another runtime (ONNX) or its raw weights (safetensors).
    Export {
        /// A run directory (its best params, or snapshot.bin when it has none) or a snapshot file
        /// in a run directory.
        target: PathBuf,
        /// The run directory's final params (snapshot.bin) rather than its best ones.
        #[arg(long)]
        final_params: bool,
        /// The file format.
        #[arg(long, value_enum, default_value_t = export::Format::Onnx)]
        format: export::Format,
        /// The file to write (it must not exist).
        #[arg(long)]
        out: PathBuf,
    },
    /// Play greedy episodes of a trained policy and draw them as an animated GIF.
    Render {
        /// A run directory (its best params, or snapshot.bin when it has none) or a snapshot file
        /// in a run directory.
        target: PathBuf,
        /// The run directory's final params (snapshot.bin) rather than its best ones.
        #[arg(long)]
        final_params: bool,
        /// The GIF to write (it must not exist).
        #[arg(long, default_value = "episode.gif")]
        out: PathBuf,
        /// The first episode's reset seed (as Gymnasium's env.reset(seed=...)).
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Episodes to play, one after the other.
        #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u32).range(1..=100))]
        episodes: u32,
        /// Steps of an episode at most.
        #[arg(long, default_value_t = 500, value_parser = clap::value_parser!(u32).range(1..=500))]
        max_steps: u32,
    },
    /// Run the chapter's grid (algorithms x hidden sizes x seeds) and write its Table 10.6 and figures.
    Reproduce {
        /// Environment of every run.
        #[arg(long, value_parser = env_parser, default_value = "cartpole")]
        env: envs::EnvKind,
        /// Algorithms, comma-separated, or `all`.
        #[arg(long, default_value = "all")]
        algos: String,
        /// Hidden sizes, comma-separated.
        #[arg(long, default_value = "24,32,64")]
        hidden: String,
        /// Seeds per cell (B, B+1, ... B+N-1, B the --seed-base).
        #[arg(long, default_value_t = 10, value_parser = clap::value_parser!(u64).range(1..=1000))]
        seeds: u64,
        /// The first seed: a set of seeds no tuning has seen is e.g. --seed-base 200.
        #[arg(long, default_value_t = 0, value_parser = clap::value_parser!(u64).range(0..=1_000_000_000))]
        seed_base: u64,
        /// Episodes per run [default: the preset's: CartPole 500 (the chapter's), Acrobot 200,
        /// MountainCar 600].
        #[arg(long, value_parser = clap::value_parser!(u64).range(1..))]
        episodes: Option<u64>,
        /// Preset of every run.
        #[arg(long, value_enum, default_value_t = PresetArg::Paper)]
        preset: PresetArg,
        /// Output directory (runs/ inside, then the report files).
        #[arg(long, default_value = "reproduce")]
        out: PathBuf,
        /// Runs at once [default: the number of cores].
        #[arg(long, value_parser = clap::value_parser!(u64).range(1..=256))]
        jobs: Option<u64>,
        /// Settling band as a fraction of the steady state.
        #[arg(long, default_value_t = 0.05)]
        band: f64,
        /// A TOML file overriding preset values of every run (as `train --config`).
        #[arg(long)]
        config: Option<PathBuf>,
    },
    /// Run every point of a sweep file on the same seeds and write one table row per point.
    Sweep {
        /// The sweep file: [base] (config keys of every point), [axes] (keys with a list of
        /// values: every combination is a point), [[variants]] (named sets of keys, each crossed
        /// with the axes).
        file: PathBuf,
        /// Seeds per point (B, B+1, ... B+N-1, B the --seed-base).
        #[arg(long, default_value_t = 10, value_parser = clap::value_parser!(u64).range(1..=1000))]
        seeds: u64,
        /// The first seed: tune on one set, choose on another (e.g. --seed-base 100), report on a
        /// third.
        #[arg(long, default_value_t = 0, value_parser = clap::value_parser!(u64).range(0..=1_000_000_000))]
        seed_base: u64,
        /// Output directory (runs/ and configs/ inside, then sweep.md and sweep.csv) [default:
        /// sweeps/ and the file's name without .toml].
        #[arg(long)]
        out: Option<PathBuf>,
        /// Runs at once [default: the number of cores].
        #[arg(long, value_parser = clap::value_parser!(u64).range(1..=256))]
        jobs: Option<u64>,
        /// End each run when it is solved (time and env steps to solve; no mean reward, rise or
        /// settling).
        #[arg(long)]
        until_solved: bool,
        /// Only these points, by their number in the table (comma-separated), e.g. the best
        /// three of one seed set run on another.
        #[arg(long)]
        points: Option<String>,
        /// The table's order [default: mean, or env-steps with --until-solved].
        #[arg(long, value_enum)]
        rank_by: Option<sweep::RankBy>,
        /// Settling band as a fraction of the steady state.
        #[arg(long, default_value_t = 0.05)]
        band: f64,
    },
    /// Compute the Table 10.6 metrics and figures from run directories already written.
    Report {
        /// Run directories (each with summary.json and episodes.jsonl).
        #[arg(required = true)]
        runs: Vec<PathBuf>,
        /// Output directory.
        #[arg(long, default_value = "report")]
        out: PathBuf,
        /// Settling band as a fraction of the steady state.
        #[arg(long, default_value_t = 0.05)]
        band: f64,
    },
    /// Replay recorded Gymnasium CartPole-v1 trajectories and report the maximum deviation.
    Parity {
        /// A reference file (JSON Lines, as tests/data/cartpole_v1_trajectories.jsonl).
        file: PathBuf,
        /// Largest deviation, in ULPs, still accepted (0: bit-exact, the expectation with glibc's
        /// libm; allow a few ULPs with another libm). Flag and reset mismatches are never accepted.
        #[arg(long, default_value_t = 0)]
        ulp_tolerance: u64,
    },
    /// Join a run whose learner is on another host: run this host's share of its actors (the
    /// hub's `train --listen` prints the command).
    Join {
        /// The hub's HOST:PORT [default: the bundle's].
        hub: Option<bridge::session::Endpoint>,
        /// The run's join bundle (a copy of the hub's RUN_DIR/tls/join.bundle: its certificates
        /// are this host's proof that it may join).
        #[arg(long, value_name = "FILE")]
        bundle: PathBuf,
        /// This host's actors, comma-separated [default: every actor the run expects from other
        /// hosts].
        #[arg(long, value_delimiter = ',')]
        actors: Option<Vec<usize>>,
        /// This host's run directory, for its config and logs [default: runs/join-<run-id>].
        #[arg(long)]
        run_dir: Option<PathBuf>,
        /// The hub speaks plain TCP (its `train --listen ... --insecure`).
        #[arg(long)]
        insecure: bool,
        /// Seconds to wait for the hub, and for the learner, before giving up.
        #[arg(long, default_value_t = 30.0, value_parser = positive_seconds, allow_negative_numbers = true)]
        connect_timeout: f64,
    },
    /// Remove the shared-memory files of runs whose processes are all gone.
    Clean {
        /// Only this run [default: every run with files left that has no live process].
        #[arg(long)]
        run_id: Option<String>,
    },
    /// The far side of a `bench ipc` measurement (started by it).
    #[command(hide = true)]
    BenchPeer {
        /// `rollout-reader`, `params-reader` or `gradient-echo`.
        kind: String,
        #[arg(long)]
        run_id: String,
        #[arg(long, default_value_t = 256)]
        max_records: usize,
        #[arg(long, default_value_t = 0)]
        index: u32,
        #[arg(long, default_value_t = 1)]
        readers: usize,
        #[arg(long, default_value_t = 1)]
        n_params: usize,
        /// Params readers report every version they take (a barrier).
        #[arg(long)]
        barrier: bool,
        /// The driving `fulcrum bench ipc`: the peer gives up when it is gone.
        #[arg(long)]
        driver_pid: u32,
    },
    /// A side of a `bench bridge` message case (started by it).
    #[command(hide = true)]
    BenchBridgePeer {
        /// `learner` or `actor`.
        side: String,
        #[arg(long)]
        run_dir: PathBuf,
        #[arg(long)]
        run_id: String,
        /// `rollouts`, `params` or `gradients`.
        #[arg(long)]
        case: String,
        #[arg(long, default_value_t = 0)]
        index: usize,
        #[arg(long, value_parser = positive_seconds)]
        seconds: f64,
        #[arg(long)]
        stop_file: PathBuf,
        #[arg(long)]
        out: PathBuf,
        /// The driving `fulcrum bench bridge`: the side gives up when it is gone.
        #[arg(long)]
        driver_pid: u32,
    },
    /// Run one role of a distributed run (what the launcher starts; also the `learner`,
    /// `actor` and `replay-server` binaries).
    #[command(hide = true, subcommand)]
    Role(RoleCommand),
    /// Measure throughput, or recovery from faults; prints one machine-readable line per figure.
    Bench {
        /// What to measure.
        target: BenchTarget,
        /// Seconds to spend on each figure (the best of three rounds is reported).
        #[arg(long, default_value_t = 1.0, value_parser = positive_seconds, allow_negative_numbers = true)]
        seconds: f64,
        /// Seeds per scenario [faults: 3; solve: 10; bridge: 3; scaling: 1].
        #[arg(long, value_parser = clap::value_parser!(u64).range(1..=100))]
        seeds: Option<u64>,
        /// Environment (solve).
        #[arg(long, value_parser = env_parser, default_value = "cartpole")]
        env: envs::EnvKind,
        /// Algorithms (solve, scaling, bridge): `all` or a comma-separated list [solve: all;
        /// scaling, bridge: a3c,a2c,ddqn].
        #[arg(long)]
        algos: Option<String>,
        /// Actor counts (scaling), comma-separated [scaling: 1,2,4,8]; the actors of each run
        /// (bridge: one count, half of them on the second host) [bridge: 4].
        #[arg(long)]
        actors: Option<String>,
        /// Parts (bridge): `messages` (single messages across the link, --seconds each),
        /// `runs` (whole runs) or both, comma-separated.
        #[arg(long, default_value = "messages,runs")]
        parts: String,
        /// Scenarios (faults): `all` or a comma-separated list of their names (e.g.
        /// `impala-actor-kills`).
        #[arg(long, default_value = "all")]
        scenarios: String,
        /// Modes (scaling): `process`, `thread` or both, comma-separated.
        #[arg(long, default_value = "process,thread")]
        modes: String,
        /// Envs per actor (scaling), comma-separated: each actor steps them at once with batched
        /// inference.
        #[arg(long, default_value = "1,16")]
        envs_per_actor: String,
        /// Hidden width (solve, scaling).
        #[arg(long, default_value_t = 32, value_parser = clap::value_parser!(u64).range(1..=4096))]
        hidden: u64,
        /// Backends (solve): `local`, `distributed` or both, comma-separated.
        #[arg(long, default_value = "local,distributed")]
        backends: String,
        /// A TOML file overriding each algorithm's preset (fast, `train`'s default) field by
        /// field, as `fulcrum train --config` does (solve).
        #[arg(long)]
        config: Option<PathBuf>,
        /// Runs an anchor beside every seed (solve, CartPole): `sb3` is Stable-Baselines3's PPO
        /// with RL Zoo's tuned settings, in a venv this command builds once with python3 from
        /// PyPI (5.7 GB: PyPI's torch brings CUDA's libraries), and prints each algorithm's
        /// median time to solve as a ratio to its median.
        #[arg(long, value_parser = ["sb3"])]
        against: Option<String>,
        /// Where `--against sb3` keeps its venv [default: $XDG_CACHE_HOME/fulcrum or
        /// ~/.cache/fulcrum].
        #[arg(long, requires = "against")]
        sb3_venv: Option<PathBuf>,
    },
}

#[derive(Debug, Subcommand)]
enum RoleCommand {
    /// The learner.
    Learner(roles::role_flags::RoleArgs),
    /// An actor.
    Actor {
        /// This actor's index (0 to actors - 1).
        #[arg(long)]
        actor_idx: usize,
        #[command(flatten)]
        role: roles::role_flags::RoleArgs,
    },
    /// The replay server.
    ReplayServer(roles::role_flags::RoleArgs),
    /// A bridge to other hosts (one per host: the learner's listens, each actor host's
    /// connects).
    Bridge(bridge::BridgeArgs),
}

#[derive(Debug, clap::Args)]
struct TrainArgs {
    /// Environment: cartpole, acrobot, mountaincar, or one this program registered [default:
    /// cartpole, or the config file's].
    #[arg(long, value_parser = env_parser)]
    env: Option<envs::EnvKind>,
    /// Algorithm [default: a2c, or the config file's].
    #[arg(long, value_parser = algo_parser())]
    algo: Option<rl::Algo>,
    /// Preset the other settings start from [default: fast, or the config file's].
    #[arg(long, value_enum)]
    preset: Option<PresetArg>,
    /// Width of every hidden layer [default: 32, or the config file's].
    #[arg(long, value_parser = clap::value_parser!(u64).range(1..=4096))]
    hidden: Option<u64>,
    /// Number of actors [default: 2, or the config file's].
    #[arg(long, value_parser = clap::value_parser!(u64).range(1..=256))]
    actors: Option<u64>,
    /// Envs each actor steps at once [default: the preset's].
    #[arg(long, value_parser = clap::value_parser!(u64).range(1..=4096))]
    envs_per_actor: Option<u64>,
    /// Episode budget of the run [default: 500].
    #[arg(long, value_parser = clap::value_parser!(u64).range(1..))]
    episodes: Option<u64>,
    /// The one seed all randomness derives from [default: 0].
    #[arg(long)]
    seed: Option<u64>,
    /// A TOML file overriding preset values field by field (flags override the file).
    #[arg(long)]
    config: Option<PathBuf>,
    /// Where to write the run [default: runs/<algo>-<preset>-h<hidden>-s<seed>-<time>].
    #[arg(long)]
    run_dir: Option<PathBuf>,
    /// `distributed`: learner, actors (and replay server) as separate roles over shared memory;
    /// `local`: the single-process reference trainer (it refuses the flags that only the
    /// distributed backend reads: --mode, --lockstep, --connect-timeout, --checkpoint-every,
    /// --prepare, --resume).
    #[arg(long, value_enum, default_value_t = Backend::Distributed)]
    backend: Backend,
    /// Distributed roles as separate processes or as threads of this process.
    #[arg(long, value_enum, default_value_t = ModeArg::Process)]
    mode: ModeArg,
    /// Actors wait for the learner after every message, in turn: the distributed run then
    /// equals the local backend exactly (DQN family, A3C; A2C, REINFORCE and PPO always do).
    #[arg(long)]
    lockstep: bool,
    /// Seconds roles wait for each other before giving up.
    #[arg(long, default_value_t = 30.0, value_parser = positive_seconds, allow_negative_numbers = true)]
    connect_timeout: f64,
    /// End the run as soon as it is solved (trailing 10-episode mean at the env's threshold:
    /// CartPole 475, Acrobot −100, MountainCar −110) instead of at the episode budget (which
    /// stays the limit).
    #[arg(long)]
    until_solved: bool,
    /// End the run at the first evaluation during training (every eval.every_episodes
    /// episodes, greedy, on eval.episodes validation episodes) whose mean return reaches R;
    /// `off` trains to the episode budget. The best evaluated params are kept either way
    /// (snapshot_best.bin) and evaluated at the end on eval.final_episodes fresh episodes.
    /// [default: CartPole 500, Acrobot −100, MountainCar −110; a resumed run keeps its own]
    #[arg(long, value_name = "R|off", allow_negative_numbers = true)]
    stop_on_eval: Option<roles::role_flags::StopOnEval>,
    /// Write no TensorBoard event files (RUN_DIR/tb/; `tensorboard --logdir runs` shows them).
    #[arg(long)]
    no_tensorboard: bool,
    /// Only write the run directory (its resolved config.toml) and print the commands that start
    /// its roles by hand; start nothing (distributed backend; see deploy/README.md).
    #[arg(long)]
    prepare: bool,
    /// Go on with the stopped or crashed distributed run in this directory from its
    /// checkpoint.bin, with its own config.toml (params version, episode and step counters
    /// continue; its logs are appended to). With it, only --mode, --lockstep, --connect-timeout,
    /// --checkpoint-every, --until-solved, --stop-on-eval and --no-tensorboard apply (the
    /// run keeps its own --until-solved and --stop-on-eval unless they are given); the run's config sets everything else.
    #[arg(
        long,
        value_name = "RUN_DIR",
        conflicts_with_all = ["algo", "preset", "hidden", "actors", "envs_per_actor", "episodes", "seed", "config", "run_dir", "prepare"]
    )]
    resume: Option<PathBuf>,
    /// Learner steps between two checkpoints (the learner also writes one when it starts and
    /// when it stops).
    #[arg(long, default_value_t = roles::role::CHECKPOINT_EVERY, value_parser = clap::value_parser!(u64).range(1..))]
    checkpoint_every: u64,
    /// Actors on other hosts: listen on HOST:PORT (an address of this host the actor hosts can
    /// reach) for their bridges, over mutual TLS with certificates of this run (RUN_DIR/tls/);
    /// the learner starts once --remote-actors have joined (`fulcrum join`, printed).
    #[arg(long, value_name = "HOST:PORT", requires = "remote_actors", conflicts_with_all = ["resume", "prepare"])]
    listen: Option<bridge::session::Endpoint>,
    /// How many of the run's --actors run on other hosts (the last ones: with --actors 4
    /// --remote-actors 2, actors 2 and 3).
    #[arg(long, value_name = "R", requires = "listen", value_parser = clap::value_parser!(u64).range(1..=256))]
    remote_actors: Option<u64>,
    /// With --listen: plain TCP, no authentication and no encryption (only on a network you
    /// trust entirely).
    #[arg(long, requires = "listen")]
    insecure: bool,
}

/// `--algo`: one of the names `rl::Algo` knows, listed in `--help`.
/// `--env`: any env of this program (the shipped ones and those it registered); an unknown name
/// is refused with the list.
fn env_parser(text: &str) -> Result<envs::EnvKind, String> {
    envs::EnvKind::parse(text).map_err(|e| e.to_string())
}

fn algo_parser() -> impl clap::builder::TypedValueParser<Value = rl::Algo> {
    use clap::builder::TypedValueParser as _;
    clap::builder::PossibleValuesParser::new(rl::Algo::ALL.map(rl::Algo::name))
        // Proven invariant: clap admitted only the names listed above.
        .map(|name: String| rl::Algo::parse(&name).expect("a listed algorithm name"))
}

#[derive(Debug, Clone, Copy, ValueEnum)]
enum PresetArg {
    /// The chapter's own settings (its bugs fixed).
    Paper,
    /// Tuned for the chapter's metrics over 500 episodes (mean reward, rise, settling).
    Tuned,
    /// Tuned for wall time to a solved run and a verified agent (`tuned`, but the DQN family
    /// does one learner step per env step instead of four on CartPole, with ε ×0.98).
    Fast,
}

impl From<PresetArg> for rl::Preset {
    fn from(p: PresetArg) -> Self {
        match p {
            PresetArg::Paper => rl::Preset::Paper,
            PresetArg::Tuned => rl::Preset::Tuned,
            PresetArg::Fast => rl::Preset::Fast,
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
enum Backend {
    /// The single-process reference trainer (`rl::local`).
    Local,
    /// Learner, actors and replay server as separate roles over iceoryx2.
    Distributed,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
enum ModeArg {
    /// Separate OS processes.
    Process,
    /// Threads of one process.
    Thread,
}

impl TrainArgs {
    fn overrides(&self) -> rundir::config_file::Overrides {
        rundir::config_file::Overrides {
            env: self.env,
            algo: self.algo,
            preset: self.preset.map(Into::into),
            hidden: self.hidden.map(|h| h as usize),
            seed: self.seed,
            episodes: self.episodes,
            actors: self.actors.map(|a| a as usize),
            envs_per_actor: self.envs_per_actor.map(|e| e as usize),
            default_actors: Some(rundir::config_file::TRAIN_DEFAULT_ACTORS),
        }
    }
}

#[derive(Debug, Clone, Copy, ValueEnum)]
enum BenchTarget {
    /// Steps per second of every env, one env and a batch of 64.
    Env,
    /// DQN-style updates per second and inference latency.
    Nn,
    /// Rollout throughput, params broadcast latency and the gradient round trip over iceoryx2, processes and threads.
    Ipc,
    /// Distributed runs with actors, the learner, the replay server or everything SIGKILLed:
    /// do they complete and solve?
    Faults,
    /// Wall time, env steps and episodes to solve, every algorithm, local and distributed (no
    /// evaluation during training: its time is the learning's).
    Solve,
    /// A3C, A2C and DDQN (or PPO, IMPALA, the DQN family) with 1-8 actors, processes and threads: env
    /// and learner steps/s, policy lag, time to solve, CPU use, and a prediction for bigger
    /// machines.
    Scaling,
    /// Across a second simulated host (network namespaces; needs root) against one: rollouts,
    /// params and the gradient round trip through the bridges, and runs with half their actors
    /// there (time to solve, env steps/s, policy lag).
    Bridge,
}

fn parse_algos(text: &str) -> anyhow::Result<Vec<rl::Algo>> {
    if text == "all" {
        return Ok(rl::Algo::ALL.to_vec());
    }
    text.split(',')
        .map(|name| {
            rl::Algo::parse(name.trim()).ok_or_else(|| {
                let known: Vec<&str> = rl::Algo::ALL.iter().map(|a| a.name()).collect();
                anyhow::anyhow!(
                    "--algos: unknown algorithm {name:?} (expected all or a list of {})",
                    known.join(", ")
                )
            })
        })
        .collect()
}

/// A comma-separated list of either or both of `choices`, for the flag `flag` (whose values are
/// called `noun`s in the error).
fn parse_either(
    flag: &str,
    noun: &str,
    choices: [&'static str; 2],
    text: &str,
) -> anyhow::Result<Vec<&'static str>> {
    text.split(',')
        .map(|name| {
            let name = name.trim();
            choices.into_iter().find(|c| *c == name).ok_or_else(|| {
                anyhow::anyhow!(
                    "{flag}: unknown {noun} {name:?} (expected {}, {} or both)",
                    choices[0],
                    choices[1]
                )
            })
        })
        .collect()
}

/// A comma-separated list of counts in `1..=max`, for the flag `flag`.
fn parse_counts(flag: &str, text: &str, max: usize) -> anyhow::Result<Vec<usize>> {
    text.split(',')
        .map(|n| match n.trim().parse::<usize>() {
            Ok(v) if (1..=max).contains(&v) => Ok(v),
            _ => Err(anyhow::anyhow!("{flag}: {n:?} is not a count in 1..={max}")),
        })
        .collect()
}

fn parse_hidden(text: &str) -> anyhow::Result<Vec<usize>> {
    text.split(',')
        .map(|h| match h.trim().parse::<usize>() {
            Ok(v) if (1..=4096).contains(&v) => Ok(v),
            _ => Err(anyhow::anyhow!(
                "--hidden: {h:?} is not a width in 1..=4096"
            )),
        })
        .collect()
}

/// `--jobs`, or one run per core.
fn jobs_or_cores(jobs: Option<u64>) -> usize {
    jobs.map_or_else(
        || std::thread::available_parallelism().map_or(1, usize::from),
        |j| j as usize,
    )
}

fn check_band(band: f64) -> anyhow::Result<f64> {
    anyhow::ensure!(
        band.is_finite() && band > 0.0 && band < 1.0,
        "--band must be in (0, 1), got {band}"
    );
    Ok(band)
}

fn positive_seconds(text: &str) -> Result<f64, String> {
    match text.parse::<f64>() {
        Ok(v) if v.is_finite() && v > 0.0 => Ok(v),
        _ => Err(format!(
            "expected a positive number of seconds, got {text:?}"
        )),
    }
}

fn run(cli: Cli) -> anyhow::Result<ExitCode> {
    match cli.command {
        Command::Train(args) => {
            let backend = match args.backend {
                Backend::Local => train::Backend::Local,
                Backend::Distributed => train::Backend::Distributed {
                    mode: match args.mode {
                        ModeArg::Process => launch::Mode::Process,
                        ModeArg::Thread => launch::Mode::Thread,
                    },
                    lockstep: args.lockstep,
                    connect_timeout: std::time::Duration::from_secs_f64(args.connect_timeout),
                    prepare_only: args.prepare,
                    checkpoint_every: args.checkpoint_every,
                    listen: args.listen.clone().map(|at| train::Listen {
                        at,
                        remote_actors: args.remote_actors.unwrap_or(0) as usize,
                        insecure: args.insecure,
                    }),
                },
            };
            let tensorboard = !args.no_tensorboard;
            if let Some(dir) = &args.resume {
                return Ok(train::resume(
                    dir,
                    &backend,
                    (args.until_solved, args.stop_on_eval),
                    tensorboard,
                )?
                .exit_code());
            }
            let ended = train::train(
                args.config.as_deref(),
                &args.overrides(),
                args.run_dir.clone(),
                &backend,
                (args.until_solved, args.stop_on_eval),
                tensorboard,
            )?;
            Ok(ended.exit_code())
        }
        Command::Join {
            hub,
            bundle,
            actors,
            run_dir,
            insecure,
            connect_timeout,
        } => {
            let stop = train::stop_on_signals()?;
            join::join(
                &join::Join {
                    hub,
                    bundle,
                    actors,
                    run_dir,
                    insecure,
                    connect_timeout: std::time::Duration::from_secs_f64(connect_timeout),
                },
                &stop,
            )?;
            Ok(ExitCode::SUCCESS)
        }
        Command::Clean { run_id } => {
            train::clean(run_id.as_deref())?;
            Ok(ExitCode::SUCCESS)
        }
        Command::BenchPeer {
            kind,
            run_id,
            max_records,
            index,
            readers,
            n_params,
            barrier,
            driver_pid,
        } => {
            bench::ipc::peer(
                &kind,
                &run_id,
                &bench::ipc::PeerArgs {
                    max_records,
                    index,
                    readers,
                    n_params,
                    barrier,
                    driver_pid,
                },
            )?;
            Ok(ExitCode::SUCCESS)
        }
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
        } => {
            let args = bench::bridge::peers::PeerArgs {
                run_dir,
                run_id,
                case: bench::bridge::peers::Case::parse(&case)?,
                index,
                seconds,
                stop_file,
                out,
                driver: bench::ipc::Driver(Some(driver_pid)),
            };
            match side.as_str() {
                "learner" => bench::bridge::peers::learner(&args)?,
                "actor" => bench::bridge::peers::actor(&args)?,
                other => anyhow::bail!("unknown side {other:?} (learner or actor)"),
            }
            Ok(ExitCode::SUCCESS)
        }
        Command::Role(role) => {
            match role {
                RoleCommand::Learner(args) => {
                    roles::role_flags::run_role(roles::role::Role::Learner, &args)?
                }
                RoleCommand::Actor { actor_idx, role } => {
                    roles::role_flags::run_role(roles::role::Role::Actor(actor_idx), &role)?
                }
                RoleCommand::ReplayServer(args) => {
                    roles::role_flags::run_role(roles::role::Role::ReplayServer, &args)?
                }
                RoleCommand::Bridge(args) => bridge::run_role(&args)?,
            }
            Ok(ExitCode::SUCCESS)
        }
        Command::Eval {
            target,
            final_params,
            episodes,
        } => {
            train::eval(&target, final_params, episodes)?;
            Ok(ExitCode::SUCCESS)
        }
        Command::Export {
            target,
            final_params,
            format,
            out,
        } => {
            export::export(&target, final_params, format, &out)?;
            Ok(ExitCode::SUCCESS)
        }
        Command::Render {
            target,
            final_params,
            out,
            seed,
            episodes,
            max_steps,
        } => {
            let opts = export::RenderOptions {
                seed,
                episodes,
                max_steps,
            };
            export::render(&target, final_params, opts, &out)?;
            Ok(ExitCode::SUCCESS)
        }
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
        } => {
            let grid = reproduce::Grid {
                env,
                algos: parse_algos(&algos)?,
                hidden: parse_hidden(&hidden)?,
                seeds: seed_base..seed_base + seeds,
                episodes,
                preset: preset.into(),
                out,
                jobs: jobs_or_cores(jobs),
                band: check_band(band)?,
                config,
            };
            reproduce::reproduce(&grid)?;
            Ok(ExitCode::SUCCESS)
        }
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
            let sweep = sweep::Sweep {
                file,
                out,
                seeds: seed_base..seed_base + seeds,
                jobs: jobs_or_cores(jobs),
                until_solved,
                points: points
                    .map(|p| parse_counts("--points", &p, sweep_grid::MAX_POINTS))
                    .transpose()?,
                rank_by,
                band: check_band(band)?,
            };
            sweep::sweep(&sweep)?;
            Ok(ExitCode::SUCCESS)
        }
        Command::Report { runs, out, band } => {
            reproduce::report(&runs, &out, check_band(band)?)?;
            Ok(ExitCode::SUCCESS)
        }
        Command::Parity {
            file,
            ulp_tolerance,
        } => {
            let report = envs::reference::check_file(&file)?;
            roles::say!("{}", report.summary_line());
            if report.passed(ulp_tolerance) {
                Ok(ExitCode::SUCCESS)
            } else {
                if let Some(first) = &report.first_mismatch {
                    eprintln!("first mismatch: {first}");
                }
                if report.max_ulp > ulp_tolerance {
                    eprintln!(
                        "max_ulp {} exceeds the tolerance {ulp_tolerance}",
                        report.max_ulp
                    );
                }
                Ok(ExitCode::from(1))
            }
        }
        Command::Bench {
            target,
            env,
            seconds,
            seeds,
            algos,
            hidden,
            backends,
            actors,
            modes,
            parts,
            scenarios,
            envs_per_actor,
            config,
            against,
            sb3_venv,
        } => {
            if against.is_some() && !matches!(target, BenchTarget::Solve) {
                anyhow::bail!("--against is a flag of bench solve only");
            }
            match target {
                BenchTarget::Env => bench::kernels::env(seconds),
                BenchTarget::Nn => bench::kernels::nn(seconds)?,
                BenchTarget::Ipc => bench::ipc::ipc(seconds)?,
                BenchTarget::Faults => bench::faults::faults(
                    seeds.unwrap_or(3),
                    &bench::faults::parse_scenarios(&scenarios)?,
                )?,
                BenchTarget::Scaling => bench::scaling::scaling(&bench::scaling::ScalingBench {
                    algos: match algos {
                        Some(list) => parse_algos(&list)?,
                        None => bench::scaling::DEFAULT_ALGOS.to_vec(),
                    },
                    hidden: hidden as usize,
                    actors: parse_counts("--actors", actors.as_deref().unwrap_or("1,2,4,8"), 64)?,
                    modes: parse_either("--modes", "mode", ["process", "thread"], &modes)?,
                    envs_per_actor: parse_counts("--envs-per-actor", &envs_per_actor, 4096)?,
                    seeds: seeds.unwrap_or(1),
                    seconds,
                })?,
                BenchTarget::Bridge => {
                    let counts = parse_counts("--actors", actors.as_deref().unwrap_or("4"), 64)?;
                    let [actors] = counts.as_slice() else {
                        anyhow::bail!("bench bridge takes one --actors count, got {counts:?}");
                    };
                    if *actors < 2 {
                        anyhow::bail!(
                            "bench bridge needs --actors 2 or more (half of them on the second host)"
                        );
                    }
                    let parts = parse_either("--parts", "part", ["messages", "runs"], &parts)?;
                    bench::bridge::run(&bench::bridge::BridgeBench {
                        messages: parts.contains(&"messages").then_some(seconds),
                        runs: parts.contains(&"runs"),
                        algos: parse_algos(algos.as_deref().unwrap_or("a3c,a2c,ddqn"))?,
                        actors: *actors,
                        seeds: seeds.unwrap_or(3),
                    })?
                }
                BenchTarget::Solve => bench::solve::solve(&bench::solve::SolveBench {
                    env,
                    algos: parse_algos(algos.as_deref().unwrap_or("all"))?,
                    hidden: hidden as usize,
                    seeds: seeds.unwrap_or(10),
                    backends: parse_either(
                        "--backends",
                        "backend",
                        ["local", "distributed"],
                        &backends,
                    )?,
                    config,
                    against_sb3: against.map(|_| sb3_venv),
                })?,
            }
            Ok(ExitCode::SUCCESS)
        }
    }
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

/// The `fulcrum` command: parses the process's arguments, runs the command, and says how it
/// ended.
pub fn main() -> ExitCode {
    let matches = Cli::command().get_matches();
    let cli = Cli::from_arg_matches(&matches).unwrap_or_else(|e| e.exit());
    if let Some(train) = matches.subcommand_matches("train") {
        let ignored = ignored_by_local(train);
        if !ignored.is_empty() {
            Cli::command()
                .error(
                    clap::error::ErrorKind::ArgumentConflict,
                    if ignored.len() == 1 {
                        format!(
                            "{} only applies to the distributed backend: drop it, or drop --backend local",
                            ignored[0]
                        )
                    } else {
                        format!(
                            "{} only apply to the distributed backend: drop them, or drop --backend local",
                            ignored.join(", ")
                        )
                    },
                )
                .exit();
        }
    }
    roles::role_flags::init_tracing();
    match run(cli) {
        Ok(code) => code,
        Err(err) => {
            eprintln!("error: {err:#}");
            ExitCode::from(2)
        }
    }
}
