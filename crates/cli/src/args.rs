//! The command line's words: every command and flag as clap parses them, each list, range and
//! band checked by its value parser. Nothing here acts; [`crate::plan`] turns these into a plan.

use std::path::PathBuf;

use clap::{Parser, Subcommand, ValueEnum};

use crate::{export, sweep};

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
pub(crate) struct Cli {
    #[command(subcommand)]
    pub command: Command,
    /// The Python interpreter of a Gymnasium env's workers (`--env gym:ID`), the one that has
    /// Gymnasium and your packages [default: $FULCRUM_PYTHON, or python3]. The roles a run
    /// starts inherit it.
    #[arg(long, global = true, value_name = "PATH")]
    pub python: Option<PathBuf>,
}

#[derive(Debug, Subcommand)]
pub(crate) enum Command {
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
        /// The file format [default: --out's extension, .onnx or .safetensors].
        #[arg(long, value_enum)]
        format: Option<export::Format>,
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
        #[arg(long, default_value = "all", value_parser = algo_list)]
        algos: AlgoList,
        /// Hidden sizes, comma-separated.
        #[arg(long, default_value = "24,32,64", value_delimiter = ',', value_parser = clap::value_parser!(u64).range(1..=4096))]
        hidden: Vec<u64>,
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
        #[arg(long, default_value_t = 0.05, value_parser = band)]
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
        #[arg(long, value_delimiter = ',', value_parser = clap::value_parser!(u64).range(1..=crate::sweep_grid::MAX_POINTS as u64))]
        points: Option<Vec<u64>>,
        /// The table's order [default: mean, or env-steps with --until-solved].
        #[arg(long, value_enum)]
        rank_by: Option<sweep::RankBy>,
        /// Settling band as a fraction of the steady state.
        #[arg(long, default_value_t = 0.05, value_parser = band)]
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
        #[arg(long, default_value_t = 0.05, value_parser = band)]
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
    /// Print a run's resolved config with every key's meaning beside it (what `train` with the
    /// same flags would write as config.toml), or the reference of every key.
    Config {
        /// Environment [default: cartpole, or the config file's].
        #[arg(long, value_parser = env_parser)]
        env: Option<envs::EnvKind>,
        /// Algorithm [default: a2c (sac on a continuous env), or the config file's].
        #[arg(long, value_parser = algo_parser())]
        algo: Option<rl::Algo>,
        /// Preset [default: fast, or the config file's].
        #[arg(long, value_enum)]
        preset: Option<PresetArg>,
        /// Width of every hidden layer [default: 32, or the config file's].
        #[arg(long, value_parser = clap::value_parser!(u64).range(1..=4096))]
        hidden: Option<u64>,
        /// A TOML file overriding preset values field by field (as `train --config`).
        #[arg(long)]
        config: Option<PathBuf>,
        /// Print the reference of every key instead, as Markdown (docs/config.md).
        #[arg(long, conflicts_with_all = ["env", "algo", "preset", "hidden", "config"])]
        reference: bool,
    },
    /// Remove the shared-memory files of runs whose processes are all gone (a run with a live
    /// process is refused by name: exit code 2).
    Clean {
        /// Only this run [default: every run with files left that has no live process].
        #[arg(long)]
        run_id: Option<String>,
    },
    /// The far side of a `bench ipc` measurement (started by it).
    #[command(hide = true)]
    BenchPeer {
        /// What it measures.
        #[arg(value_parser = peer_kind())]
        kind: bench::ipc::PeerKind,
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
        /// Which side of the link.
        #[arg(value_enum)]
        side: BridgeSide,
        #[arg(long)]
        run_dir: PathBuf,
        #[arg(long)]
        run_id: String,
        /// The message case.
        #[arg(long, value_parser = bridge_case())]
        case: bench::bridge::peers::Case,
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
    #[command(subcommand)]
    Bench(BenchCommand),
}

#[derive(Debug, Subcommand)]
pub(crate) enum RoleCommand {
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
pub(crate) struct TrainArgs {
    /// Environment: cartpole, acrobot, mountaincar, or one this program registered [default:
    /// cartpole, or the config file's]; pendulum and mountaincar-continuous, whose actions are
    /// continuous, train with --algo sac or td3 and --backend local.
    #[arg(long, value_parser = env_parser)]
    pub env: Option<envs::EnvKind>,
    /// Algorithm [default: a2c (sac on a continuous env), or the config file's].
    #[arg(long, value_parser = algo_parser())]
    pub algo: Option<rl::Algo>,
    /// Preset the other settings start from [default: fast, or the config file's].
    #[arg(long, value_enum)]
    pub preset: Option<PresetArg>,
    /// Width of every hidden layer [default: 32, or the config file's].
    #[arg(long, value_parser = clap::value_parser!(u64).range(1..=4096))]
    pub hidden: Option<u64>,
    /// Number of actors [default: 2, or the config file's].
    #[arg(long, value_parser = clap::value_parser!(u64).range(1..=256))]
    pub actors: Option<u64>,
    /// Envs each actor steps at once [default: the preset's].
    #[arg(long, value_parser = clap::value_parser!(u64).range(1..=4096))]
    pub envs_per_actor: Option<u64>,
    /// Episode budget of the run [default: the preset's: CartPole 500, Acrobot 200,
    /// MountainCar 600]; with --resume, a new budget for the run, more than it has logged (a
    /// finished run trains on to it).
    #[arg(long, value_parser = clap::value_parser!(u64).range(1..))]
    pub episodes: Option<u64>,
    /// The one seed all randomness derives from [default: 0].
    #[arg(long)]
    pub seed: Option<u64>,
    /// A TOML file overriding preset values field by field (flags override the file).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Where to write the run [default: runs/<algo>-<preset>-h<hidden>-s<seed>-<time>].
    #[arg(long)]
    pub run_dir: Option<PathBuf>,
    /// `distributed`: learner, actors (and replay server) as separate roles over shared memory;
    /// `local`: the single-process reference trainer (it refuses the flags that only the
    /// distributed backend reads: --mode, --lockstep, --connect-timeout, --checkpoint-every,
    /// --prepare, --resume).
    #[arg(long, value_enum, default_value_t = Backend::Distributed)]
    pub backend: Backend,
    /// Distributed roles as separate processes or as threads of this process.
    #[arg(long, value_enum, default_value_t = ModeArg::Process)]
    pub mode: ModeArg,
    /// Actors wait for the learner after every message, in turn: the distributed run then
    /// equals the local backend exactly (DQN family, A3C, IMPALA; A2C, REINFORCE and PPO always
    /// do).
    #[arg(long)]
    pub lockstep: bool,
    /// Seconds roles wait for each other before giving up.
    #[arg(long, default_value_t = 30.0, value_parser = positive_seconds, allow_negative_numbers = true)]
    pub connect_timeout: f64,
    /// End the run as soon as it is solved (trailing 10-episode mean at the env's threshold:
    /// CartPole 475, Acrobot −100, MountainCar −110) instead of at the episode budget (which
    /// stays the limit).
    #[arg(long)]
    pub until_solved: bool,
    /// End the run at the first evaluation during training (every eval.every_episodes
    /// episodes, greedy, on eval.episodes validation episodes) whose mean return reaches R;
    /// `off` trains to the episode budget. The best evaluated params are kept either way
    /// (snapshot_best.bin) and evaluated at the end on eval.final_episodes fresh episodes.
    /// [default: CartPole 500, Acrobot −100, MountainCar −110; a resumed run keeps its own]
    #[arg(long, value_name = "R|off", allow_negative_numbers = true)]
    pub stop_on_eval: Option<roles::role_flags::StopOnEval>,
    /// Write no TensorBoard event files (RUN_DIR/tb/; `tensorboard --logdir runs` shows them).
    #[arg(long)]
    pub no_tensorboard: bool,
    /// Only write the run directory (its resolved config.toml) and print the commands that start
    /// its roles by hand; start nothing (distributed backend; see deploy/README.md).
    #[arg(long)]
    pub prepare: bool,
    /// Go on with the stopped or crashed distributed run in this directory from its
    /// checkpoint.bin, with its own config.toml (params version, episode and step counters
    /// continue; its logs are appended to). With it, only --episodes (a new budget: a finished
    /// run goes on to it), --mode, --lockstep, --connect-timeout, --checkpoint-every,
    /// --until-solved, --stop-on-eval and --no-tensorboard apply (the run keeps its own
    /// --until-solved and --stop-on-eval unless they are given); the run's config sets
    /// everything else.
    #[arg(
        long,
        value_name = "RUN_DIR",
        conflicts_with_all = ["algo", "preset", "hidden", "actors", "envs_per_actor", "seed", "config", "run_dir", "prepare"]
    )]
    pub resume: Option<PathBuf>,
    /// Learner steps between two checkpoints (the learner also writes one when it starts and
    /// when it stops).
    #[arg(long, default_value_t = roles::role::CHECKPOINT_EVERY, value_parser = clap::value_parser!(u64).range(1..))]
    pub checkpoint_every: u64,
    /// Actors on other hosts: listen on HOST:PORT (an address of this host the actor hosts can
    /// reach) for their bridges, over mutual TLS with certificates of this run (RUN_DIR/tls/);
    /// the learner starts once --remote-actors have joined (`fulcrum join`, printed).
    #[arg(long, value_name = "HOST:PORT", requires = "remote_actors", conflicts_with_all = ["resume", "prepare"])]
    pub listen: Option<bridge::session::Endpoint>,
    /// How many of the run's --actors run on other hosts (the last ones: with --actors 4
    /// --remote-actors 2, actors 2 and 3).
    #[arg(long, value_name = "R", requires = "listen", value_parser = clap::value_parser!(u64).range(1..=256))]
    pub remote_actors: Option<u64>,
    /// With --listen: plain TCP, no authentication and no encryption (only on a network you
    /// trust entirely).
    #[arg(long, requires = "listen")]
    pub insecure: bool,
}

/// `--algo`: one of the names `rl::Algo` knows, listed in `--help`.
/// `--env`: any env of this program (the shipped ones and those it registered); an unknown name
/// is refused with the list.
fn env_parser(text: &str) -> Result<envs::EnvKind, String> {
    envs::EnvKind::parse(text).map_err(|e| e.to_string())
}

fn algo_parser() -> impl clap::builder::TypedValueParser<Value = rl::Algo> {
    use clap::builder::TypedValueParser as _;
    clap::builder::PossibleValuesParser::new(rl::Algo::every().map(rl::Algo::name))
        // Proven invariant: clap admitted only the names listed above.
        .map(|name: String| rl::Algo::parse(&name).expect("a listed algorithm name"))
}

#[derive(Debug, Clone, Copy, ValueEnum)]
pub(crate) enum PresetArg {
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
pub(crate) enum Backend {
    /// The single-process reference trainer (`rl::local`).
    Local,
    /// Learner, actors and replay server as separate roles over iceoryx2.
    Distributed,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub(crate) enum ModeArg {
    /// Separate OS processes.
    Process,
    /// Threads of one process.
    Thread,
}

/// `fulcrum bench <target>`: each target with its own flags.
#[derive(Debug, Subcommand)]
pub(crate) enum BenchCommand {
    /// Steps per second of every env, one env and a batch of 64; with --gym ID, a Gymnasium
    /// env's batches through fulcrum's Python worker beside Gymnasium's own loop.
    Env {
        #[command(flatten)]
        time: BenchSeconds,
        /// A Gymnasium env (`CartPole-v1`, or `module:EnvId`) to measure instead, in the
        /// interpreter FULCRUM_PYTHON names (default python3): the cost per env step of
        /// stepping it in fulcrum's actors over Gymnasium's own `step`.
        #[arg(long, value_name = "ID")]
        gym: Option<String>,
    },
    /// DQN-style updates per second and inference latency.
    Nn {
        #[command(flatten)]
        time: BenchSeconds,
        /// Measures the same update in PyTorch beside each (one thread, eager), in the venv of
        /// `bench solve --against sb3` (built once if it is not there: 5.7 GB), and prints the
        /// ratio.
        #[arg(long, value_parser = ["torch"])]
        against: Option<String>,
        /// Where `--against torch` keeps its venv [default: $XDG_CACHE_HOME/fulcrum or
        /// ~/.cache/fulcrum].
        #[arg(long, requires = "against")]
        sb3_venv: Option<PathBuf>,
    },
    /// Rollout throughput, params broadcast latency and the gradient round trip over iceoryx2,
    /// processes and threads.
    Ipc {
        #[command(flatten)]
        time: BenchSeconds,
    },
    /// Distributed runs with actors, the learner, the replay server or everything SIGKILLed: do
    /// they complete and solve?
    Faults {
        /// Seeds per scenario.
        #[arg(long, default_value_t = 3, value_parser = clap::value_parser!(u64).range(1..=100))]
        seeds: u64,
        /// Scenarios: `all` or a comma-separated list of their names (e.g. `impala-actor-kills`).
        #[arg(long, default_value = "all", value_parser = scenario_list)]
        scenarios: Scenarios,
    },
    /// Wall time, env steps and episodes to solve, every algorithm, local and distributed (no
    /// evaluation during training: its time is the learning's).
    Solve {
        /// Environment.
        #[arg(long, value_parser = env_parser, default_value = "cartpole")]
        env: envs::EnvKind,
        /// Algorithms: `all` or a comma-separated list.
        #[arg(long, default_value = "all", value_parser = algo_list)]
        algos: AlgoList,
        /// Hidden width.
        #[arg(long, default_value_t = 32, value_parser = clap::value_parser!(u64).range(1..=4096))]
        hidden: u64,
        /// Seeds per algorithm and backend.
        #[arg(long, default_value_t = 10, value_parser = clap::value_parser!(u64).range(1..=100))]
        seeds: u64,
        /// Backends, comma-separated.
        #[arg(
            long,
            value_enum,
            value_delimiter = ',',
            default_value = "local,distributed"
        )]
        backends: Vec<Backend>,
        /// A TOML file overriding each algorithm's preset (fast, `train`'s default) field by
        /// field, as `fulcrum train --config` does.
        #[arg(long)]
        config: Option<PathBuf>,
        /// Runs an anchor beside every seed: `sb3` is Stable-Baselines3 with RL Zoo's tuned
        /// settings — its PPO on CartPole-v1, its SAC and TD3 (those of `--algos`) on
        /// Pendulum-v1 — in a venv this command builds once with python3 from PyPI (5.7 GB:
        /// PyPI's torch brings CUDA's libraries), and prints each algorithm's median time to
        /// solve as a ratio to its median.
        #[arg(long, value_parser = ["sb3"])]
        against: Option<String>,
        /// Where `--against sb3` keeps its venv [default: $XDG_CACHE_HOME/fulcrum or
        /// ~/.cache/fulcrum].
        #[arg(long, requires = "against")]
        sb3_venv: Option<PathBuf>,
    },
    /// A3C, A2C and DDQN (or PPO, IMPALA, the DQN family) with 1-8 actors, processes and
    /// threads: env and learner steps/s, policy lag, time to solve, CPU use, and a prediction
    /// for bigger machines.
    Scaling {
        /// Algorithms: `all` or a comma-separated list.
        #[arg(long, default_value = "a3c,a2c,ddqn", value_parser = algo_list)]
        algos: AlgoList,
        /// Hidden width.
        #[arg(long, default_value_t = 32, value_parser = clap::value_parser!(u64).range(1..=4096))]
        hidden: u64,
        /// Actor counts, comma-separated.
        #[arg(long, default_value = "1,2,4,8", value_delimiter = ',', value_parser = clap::value_parser!(u64).range(1..=64))]
        actors: Vec<u64>,
        /// Modes, comma-separated.
        #[arg(
            long,
            value_enum,
            value_delimiter = ',',
            default_value = "process,thread"
        )]
        modes: Vec<ModeArg>,
        /// Envs per actor, comma-separated: each actor steps them at once with batched
        /// inference.
        #[arg(long, default_value = "1,16", value_delimiter = ',', value_parser = clap::value_parser!(u64).range(1..=4096))]
        envs_per_actor: Vec<u64>,
        /// Seeds of each run.
        #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u64).range(1..=100))]
        seeds: u64,
        #[command(flatten)]
        time: BenchSeconds,
    },
    /// Across a second simulated host (network namespaces; needs root) against one: rollouts,
    /// params and the gradient round trip through the bridges, and runs with half their actors
    /// there (time to solve, env steps/s, policy lag).
    Bridge {
        /// Parts, comma-separated: `messages` (single messages across the link, --seconds
        /// each), `runs` (whole runs).
        #[arg(
            long,
            value_enum,
            value_delimiter = ',',
            default_value = "messages,runs"
        )]
        parts: Vec<BridgePart>,
        /// Algorithms of the runs: `all` or a comma-separated list.
        #[arg(long, default_value = "a3c,a2c,ddqn", value_parser = algo_list)]
        algos: AlgoList,
        /// The actors of each run, half of them on the second host.
        #[arg(long, default_value_t = 4, value_parser = clap::value_parser!(u64).range(2..=64))]
        actors: u64,
        /// Seeds per run case.
        #[arg(long, default_value_t = 3, value_parser = clap::value_parser!(u64).range(1..=100))]
        seeds: u64,
        #[command(flatten)]
        time: BenchSeconds,
    },
}

/// `--seconds`: time spent on each figure.
#[derive(Debug, Clone, Copy, clap::Args)]
pub(crate) struct BenchSeconds {
    /// Seconds to spend on each figure (the best of three rounds is reported).
    #[arg(long, default_value_t = 1.0, value_parser = positive_seconds, allow_negative_numbers = true)]
    pub seconds: f64,
}

/// A part of `bench bridge`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub(crate) enum BridgePart {
    /// Single messages across the link.
    Messages,
    /// Whole runs with half their actors on the second host.
    Runs,
}

/// A side of a `bench bridge` message case.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub(crate) enum BridgeSide {
    /// The learner's host.
    Learner,
    /// The actor's host.
    Actor,
}

/// `all`, or a comma-separated list of algorithm names.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct AlgoList(pub Vec<rl::Algo>);

fn algo_list(text: &str) -> Result<AlgoList, String> {
    if text == "all" {
        return Ok(AlgoList(rl::Algo::ALL.to_vec()));
    }
    text.split(',')
        .map(|name| {
            rl::Algo::parse(name.trim()).ok_or_else(|| {
                let known: Vec<&str> = rl::Algo::every().map(|a| a.name()).collect();
                format!(
                    "unknown algorithm {name:?} (expected all or a list of {})",
                    known.join(", ")
                )
            })
        })
        .collect::<Result<_, _>>()
        .map(AlgoList)
}

/// `all`, or a comma-separated list of `bench faults` scenario names.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct Scenarios(pub Vec<&'static str>);

fn scenario_list(text: &str) -> Result<Scenarios, String> {
    bench::faults::parse_scenarios(text)
        .map(Scenarios)
        .map_err(|e| e.to_string())
}

fn peer_kind() -> impl clap::builder::TypedValueParser<Value = bench::ipc::PeerKind> {
    use clap::builder::TypedValueParser as _;
    clap::builder::PossibleValuesParser::new(
        bench::ipc::PeerKind::ALL.map(bench::ipc::PeerKind::name),
    )
    // Proven invariant: clap admitted only the names listed above.
    .map(|name: String| {
        bench::ipc::PeerKind::ALL
            .into_iter()
            .find(|k| k.name() == name)
            .expect("a listed peer kind")
    })
}

fn bridge_case() -> impl clap::builder::TypedValueParser<Value = bench::bridge::peers::Case> {
    use bench::bridge::peers::Case;
    use clap::builder::TypedValueParser as _;
    clap::builder::PossibleValuesParser::new(Case::ALL.map(Case::name))
        // Proven invariant: clap admitted only the names listed above.
        .map(|name: String| Case::parse(&name).expect("a listed case"))
}

/// A settling band: a fraction of the steady state in (0, 1).
fn band(text: &str) -> Result<f64, String> {
    match text.parse::<f64>() {
        Ok(b) if b.is_finite() && b > 0.0 && b < 1.0 => Ok(b),
        _ => Err(format!("expected a fraction in (0, 1), got {text:?}")),
    }
}

pub(crate) fn positive_seconds(text: &str) -> Result<f64, String> {
    match text.parse::<f64>() {
        Ok(v) if v.is_finite() && v > 0.0 => Ok(v),
        _ => Err(format!(
            "expected a positive number of seconds, got {text:?}"
        )),
    }
}
