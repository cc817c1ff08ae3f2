//! `fulcrum train` and `fulcrum eval`.

use std::io::IsTerminal;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

use anyhow::{Context, bail};
use indicatif::{ProgressBar, ProgressStyle};
use roles::local_run;
use roles::role::{RoleOptions, RunContext, StopFlag};
use rundir::run_dir::RunDir;
use rundir::run_log::{EndsEarly, Progress, ProgressUpdate};
use rundir::snapshot;
use runfiles::Summary;

/// Where a train run writes, when `--run-dir` is not given.
pub fn default_run_dir(config: &rl::Config) -> PathBuf {
    let stamp = SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map(|d| d.as_secs())
        .unwrap_or(0);
    PathBuf::from("runs").join(format!(
        "{}-{}-h{}-s{}-{stamp}",
        config.algo.name(),
        config.preset.name(),
        config.hidden,
        config.seed
    ))
}

/// A bar on a terminal, a log line every few seconds otherwise.
struct ProgressDisplay {
    bar: Option<ProgressBar>,
    last_line: Instant,
}

impl ProgressDisplay {
    fn new(budget: u64) -> Self {
        let bar = std::io::stderr().is_terminal().then(|| {
            let bar = ProgressBar::new(budget);
            let style = ProgressStyle::with_template(
                "{elapsed_precise} [{bar:30}] {pos}/{len} episodes, about {eta} left  {msg}",
            )
            .unwrap_or_else(|_| ProgressStyle::default_bar());
            bar.set_style(style.progress_chars("=> "));
            bar
        });
        Self {
            bar,
            last_line: Instant::now(),
        }
    }

    fn finish(&self) {
        if let Some(bar) = &self.bar {
            bar.finish_and_clear();
        }
    }
}

impl Progress for ProgressDisplay {
    fn update(&mut self, u: &ProgressUpdate) {
        match &self.bar {
            Some(bar) => {
                bar.set_position(u.episodes);
                bar.set_message(u.describe());
            }
            None => {
                if self.last_line.elapsed().as_secs_f64() >= 5.0 || u.episodes == u.budget {
                    self.last_line = Instant::now();
                    tracing::info!(
                        episodes = u.episodes,
                        budget = u.budget,
                        wall_s = format!("{:.1}", u.wall_s),
                        "progress: {}",
                        u.describe()
                    );
                }
            }
        }
    }
}

/// Where a run's roles run.
#[derive(Debug, Clone, PartialEq)]
pub enum Backend {
    /// `rl::local` in this process.
    Local,
    /// Learner, actors and replay server over iceoryx2, started by the launcher.
    Distributed(Distributed),
}

/// How the distributed backend starts the roles (how they behave is the run's
/// [`RoleOptions`]).
#[derive(Debug, Clone, PartialEq)]
pub struct Distributed {
    /// Processes or threads.
    pub mode: launch::Mode,
    /// Write the run directory and print how to start its roles; start nothing.
    pub prepare_only: bool,
    /// Some of the actors run on other hosts.
    pub listen: Option<Listen>,
}

/// `--listen`: the learner's host of a run whose last actors run on other hosts.
#[derive(Debug, Clone, PartialEq)]
pub struct Listen {
    /// Where the bridge listens.
    pub at: bridge::session::Endpoint,
    /// How many actors run elsewhere.
    pub remote_actors: usize,
    /// Plain TCP.
    pub insecure: bool,
}

/// A new run, planned: its config resolved and checked, its directory, where its roles run and
/// how they behave.
#[derive(Debug, Clone)]
pub struct Train {
    pub config: rl::ValidConfig,
    /// The run directory to create (it must not hold a run).
    pub run_dir: PathBuf,
    pub backend: Backend,
    /// How the roles behave: lock-step, patience, when the run ends early, TensorBoard,
    /// checkpoints; the local backend reads only the ends and TensorBoard. Its stop flag is set
    /// by Ctrl-C and SIGTERM once the run starts.
    pub options: RoleOptions,
}

impl Train {
    /// The plan of a run of `config` (resolved from the preset, the config file and the flags):
    /// `until_solved`, and `--stop-on-eval` when given (otherwise the main job's,
    /// [`main_job_stop_on_eval`]), checked against the config; `--listen` checked against it.
    pub fn new(
        config: rl::ValidConfig,
        run_dir: Option<PathBuf>,
        backend: Backend,
        mut options: RoleOptions,
        until_solved: bool,
        stop_on_eval: Option<roles::role_flags::StopOnEval>,
    ) -> anyhow::Result<Self> {
        options.ends_early = EndsEarly {
            when_solved: until_solved,
            at_eval: stop_on_eval.map_or(main_job_stop_on_eval(config.env), |s| s.0),
        };
        check_ends_early(&config, options.ends_early)?;
        if let Backend::Distributed(d) = &backend
            && let Some(listen) = &d.listen
        {
            check_listen(listen, &config, d.mode)?;
        }
        let run_dir = run_dir.unwrap_or_else(|| default_run_dir(&config));
        Ok(Self {
            config,
            run_dir,
            backend,
            options,
        })
    }
}

/// Trains as `plan` says and prints the summary (`--prepare`: writes the run and prints how to
/// start its roles, which is complete).
pub fn train(plan: Train) -> anyhow::Result<Ended> {
    let Train {
        config,
        run_dir,
        backend,
        options,
    } = plan;
    let run_dir = RunDir::create_new(&run_dir)?;
    let distributed = match backend {
        Backend::Local => {
            stop_on_signals(&options.stop)?;
            let mut progress = ProgressDisplay::new(config.episodes);
            let summary = local_run::run(
                &config,
                &run_dir,
                options.ends_early,
                options.tensorboard,
                &mut progress,
                &options.stop,
            );
            let launched = summary.map(|s| launch::Launched::Trained(Box::new(s)));
            return finish(progress, launched, &run_dir);
        }
        Backend::Distributed(d) => d,
    };
    run_dir.write_config(&config)?;
    // The config goes on in memory: the directory holds what every other role will read.
    let ctx = RunContext::new(run_dir, config, None)?;
    if distributed.prepare_only {
        prepare(&ctx, &options)?;
        return Ok(Ended::Complete);
    }
    stop_on_signals(&options.stop)?;
    let mut progress = ProgressDisplay::new(ctx.config.episodes);
    let dir = ctx.run_dir.clone();
    let summary = run_distributed(ctx, &distributed, options, false, &mut progress);
    finish(progress, summary, &dir)
}

/// `train --resume DIR`, planned: the run's directory, how its roles start again, and the flags
/// that may change how it ends (otherwise it keeps its own, from its checkpoint).
#[derive(Debug, Clone)]
pub struct Resume {
    pub run_dir: PathBuf,
    /// A new episode budget (`--episodes`): more than the run has logged; a finished run trains
    /// on to it.
    pub episodes: Option<u64>,
    pub mode: launch::Mode,
    /// How the roles behave (`ends_early` is decided from the checkpoint).
    pub options: RoleOptions,
    pub until_solved: bool,
    pub stop_on_eval: Option<roles::role_flags::StopOnEval>,
}

/// `train`'s `--stop-on-eval` unless it is given: on CartPole a greedy 500, every episode
/// balanced to the time limit (the main job's verified agent); on the other envs, which have no
/// perfect return, Gymnasium's solved threshold (Acrobot −100, MountainCar −110); none where
/// Gymnasium names none (Pendulum-v1).
pub fn main_job_stop_on_eval(env: envs::EnvKind) -> Option<f32> {
    match env {
        envs::EnvKind::CartPole => Some(env.max_episode_steps() as f32),
        _ => env.reward_threshold().map(|t| t as f32),
    }
}

/// `train --resume DIR`: goes on with the stopped (or crashed) distributed run in DIR from its
/// checkpoint, with its own config.toml; `episodes.jsonl` and the logs are appended to. The
/// plan's `--until-solved`, and `--stop-on-eval` if given; otherwise the run keeps its own (from
/// its checkpoint). With `--episodes N` the run's budget becomes N (config.toml rewritten: the
/// checkpoint does not depend on the budget), and a finished run trains on to it. The run
/// directory is opened once: its config and checkpoint read, the roles started on them.
pub fn resume(plan: Resume) -> anyhow::Result<Ended> {
    // `--backend local` and `--prepare` never come here: the command line refuses them with
    // `--resume` (the plan's refusals, clap's conflicts).
    let path = plan.run_dir.as_path();
    let run_dir = RunDir::open_existing(path)?;
    let config = run_dir.read_config()?;
    let ctx = RunContext::new(run_dir, config, None)?;
    // Roles killed a moment ago may take a little while to be gone.
    let mut alive = roles::role::live_role_names(&ctx.run)?;
    let start = Instant::now();
    while !alive.is_empty() && start.elapsed() < Duration::from_secs(3) {
        std::thread::sleep(Duration::from_millis(50));
        alive = roles::role::live_role_names(&ctx.run)?;
    }
    if !alive.is_empty() {
        bail!(
            "the run in {} is still running ({} alive): stop it first (Ctrl-C its launcher or SIGTERM its learner)",
            path.display(),
            alive.join(", ")
        );
    }
    let (run_dir, config) = (&ctx.run_dir, &ctx.config);
    let checkpoint_path = run_dir.checkpoint_path();
    if !checkpoint_path.exists() {
        if let Ok(summary) = run_dir.read_summary()
            && summary.backend == "local"
        {
            bail!(
                "{} was trained with the local backend, which keeps no checkpoint: --resume \
                 continues distributed runs only",
                path.display()
            );
        }
        bail!(
            "{} has no checkpoint.bin: nothing to resume from (a distributed run's learner \
             writes one as it starts; the local backend writes none)",
            path.display()
        );
    }
    let cp = rundir::checkpoint::read_for(&checkpoint_path, config)?;
    let mut options = plan.options;
    options.ends_early = EndsEarly {
        when_solved: plan.until_solved || cp.ends_early.when_solved,
        at_eval: plan.stop_on_eval.map_or(cp.ends_early.at_eval, |s| s.0),
    };
    check_ends_early(config, options.ends_early)?;
    // A new budget once nothing else refuses the resume (the checkpoint does not depend on it).
    let ctx = match plan.episodes {
        Some(budget) => {
            let config = with_budget(&ctx.run_dir, ctx.config.clone(), budget)?;
            RunContext::new(ctx.run_dir.clone(), config, None)?
        }
        None => ctx,
    };
    let (run_dir, config) = (&ctx.run_dir, &ctx.config);
    if let Ok(summary) = run_dir.read_summary()
        && rundir::run_log::is_complete(&summary, config)
    {
        bail!(
            "the run in {} is complete ({} episodes; see summary.json): nothing to resume \
             (--episodes N with N above {} trains it on)",
            path.display(),
            summary.episodes,
            summary.episodes
        );
    }
    let episodes_logged = rundir::run_log::read_episodes(&run_dir.episodes_path())?.len();
    // Files its dead roles left in shared memory.
    let removed = roles::role::clean_run(&ctx.run)?;
    tracing::info!(
        learner_steps = cp.learner_steps,
        episodes = cp.episodes,
        removed_files = removed,
        "resuming {}",
        path.display()
    );
    roles::say!(
        "resuming {} from its checkpoint: learner step {}, {} env steps, {} episodes logged",
        path.display(),
        cp.learner_steps,
        cp.env_steps,
        episodes_logged
    );
    stop_on_signals(&options.stop)?;
    let mut progress = ProgressDisplay::new(ctx.config.episodes);
    let dir = ctx.run_dir.clone();
    let distributed = Distributed {
        mode: plan.mode,
        prepare_only: false,
        listen: None,
    };
    let summary = run_distributed(ctx, &distributed, options, true, &mut progress);
    finish(progress, summary, &dir)
}

/// The run in `run_dir` (whose config is `config`) with the episode budget `budget`, which must be
/// more than the episodes it has logged; config.toml rewritten when the budget changes, after
/// the checks (a refused budget writes nothing).
fn with_budget(
    run_dir: &RunDir,
    config: rl::ValidConfig,
    budget: u64,
) -> anyhow::Result<rl::ValidConfig> {
    let logged = rundir::run_log::read_episodes(&run_dir.episodes_path())?.len() as u64;
    if budget <= logged {
        bail!(
            "--episodes {budget}: the run in {} has logged {logged} episodes already; a new budget must be more",
            run_dir.path().display()
        );
    }
    if budget == config.episodes {
        return Ok(config);
    }
    let mut changed = config.into_config();
    changed.episodes = budget;
    let changed = rl::ValidConfig::new(changed).context("the run's config with the new budget")?;
    run_dir.write_config(changed.config())?;
    Ok(changed)
}

/// The run's stop flag, set when Ctrl-C or SIGTERM asks to end the run: the trainer then stops
/// between steps, and the summary and snapshot are written as for a finished run (marked
/// `stopped_early`).
pub(crate) fn stop_on_signals(stop: &StopFlag) -> anyhow::Result<()> {
    let flag = stop.clone();
    ctrlc::set_handler(move || flag.set()).context("installing the Ctrl-C/SIGTERM handler")
}

/// How a training command ended (its exit code tells a script which).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Ended {
    /// The run did what it was asked: its episode budget, or solved with `--until-solved`.
    Complete,
    /// Ctrl-C or SIGTERM stopped it early (its files are written, `--resume` continues it).
    Interrupted,
}

impl Ended {
    /// 0 for a complete run; 130 for an interrupted one, as a shell reports a command ended by
    /// SIGINT (SIGTERM too: the stop is the same).
    pub fn exit_code(self) -> std::process::ExitCode {
        match self {
            Ended::Complete => std::process::ExitCode::SUCCESS,
            Ended::Interrupted => std::process::ExitCode::from(INTERRUPTED_EXIT),
        }
    }
}

/// The exit code of an interrupted run.
pub const INTERRUPTED_EXIT: u8 = 130;

/// Ends the display and prints how the run ended.
fn finish(
    progress: ProgressDisplay,
    launched: anyhow::Result<launch::Launched>,
    run_dir: &RunDir,
) -> anyhow::Result<Ended> {
    progress.finish();
    let summary = match launched? {
        launch::Launched::Trained(summary) => summary,
        launch::Launched::StoppedBeforeLearning(what) => {
            roles::say!("{what}");
            return Ok(Ended::Interrupted);
        }
        launch::Launched::ActorHost => bail!("the learner's host ran no learner"),
    };
    if summary.stopped_early {
        roles::say!(
            "interrupted: the run stopped early after {} episodes",
            summary.episodes
        );
    }
    print_summary(&summary, run_dir.path());
    Ok(if summary.stopped_early {
        Ended::Interrupted
    } else {
        Ended::Complete
    })
}

/// `--stop-on-eval` needs evaluation during training: refused before anything is written; said
/// when the budget is too short for any evaluation.
fn check_ends_early(config: &rl::Config, ends_early: EndsEarly) -> anyhow::Result<()> {
    rundir::evaluation::check_stop(config, ends_early.at_eval)?;
    if let Some(r) = ends_early.at_eval
        && config.eval.every_episodes >= config.episodes
    {
        tracing::warn!(
            every_episodes = config.eval.every_episodes,
            episodes = config.episodes,
            "no evaluation comes before the budget: --stop-on-eval {r} cannot end this run"
        );
    }
    Ok(())
}

/// Runs the roles of the run `ctx` as `distributed` says, behaving as `options` says
/// (`resume`: the run goes on from its checkpoint).
fn run_distributed(
    ctx: RunContext,
    distributed: &Distributed,
    options: RoleOptions,
    resume: bool,
    progress: &mut ProgressDisplay,
) -> anyhow::Result<launch::Launched> {
    let config = &ctx.config;
    let mode = distributed.mode;
    // The first line says whether the seed decides the run: an asynchronous family's does not.
    let reproducible = config.algo.reproducible_from_seed(options.lockstep);
    let first_line = if reproducible {
        "training (distributed backend)"
    } else {
        "training (distributed backend; not reproducible from its seed: the actors run asynchronously, add --lockstep for a run that is)"
    };
    tracing::info!(
        algo = config.algo.name(),
        preset = config.preset.name(),
        hidden = config.hidden,
        seed = config.seed,
        actors = config.actors,
        run = ctx.run.as_str(),
        mode = ?mode,
        "{first_line}"
    );
    let exe = std::env::current_exe().context("finding this binary to start the roles")?;
    let site = match &distributed.listen {
        None => launch::Site::Alone,
        Some(listen) => hub_site(&ctx, listen, &options)?,
    };
    launch::run(
        &launch::Launch {
            ctx,
            mode,
            options,
            exe,
            resume,
            site,
        },
        progress,
    )
}

/// `--listen`'s flags against the run, before anything is written.
fn check_listen(listen: &Listen, config: &rl::Config, mode: launch::Mode) -> anyhow::Result<()> {
    if listen.remote_actors > config.actors {
        bail!(
            "--remote-actors {} is more than the run's {} actors (--actors)",
            listen.remote_actors,
            config.actors
        );
    }
    if mode != launch::Mode::Process {
        bail!("a run across hosts runs its roles as processes: --listen needs --mode process");
    }
    if listen.at.is_unspecified() {
        bail!(
            "--listen {}: listen on an address of this host that the actor hosts reach (the hub's certificate names it), not on every address",
            listen.at
        );
    }
    Ok(())
}

/// The learner's host of a run across hosts: its bridge's flags and the remote actors, and the
/// command the actor hosts run (printed).
fn hub_site(
    ctx: &RunContext,
    listen: &Listen,
    options: &RoleOptions,
) -> anyhow::Result<launch::Site> {
    let n = ctx.config.actors;
    let remote_actors: Vec<usize> = (n - listen.remote_actors..n).collect();
    let args = bridge::BridgeArgs {
        run_dir: ctx.run_dir.path().to_owned(),
        run_id: Some(ctx.run.as_str().to_owned()),
        listen: Some(listen.at.clone()),
        connect: None,
        bundle: None,
        insecure: listen.insecure,
        connect_timeout: options.connect_timeout.as_secs_f64(),
        remote_actors: remote_actors.clone(),
        lockstep: options.lockstep,
    };
    let list = remote_actors
        .iter()
        .map(usize::to_string)
        .collect::<Vec<_>>()
        .join(",");
    roles::say!(
        "actors on other hosts: {list}; the learner starts when they have joined. On each actor host, with a copy of {}:\n  {}",
        bridge::bundle_path(ctx.run_dir.path()).display(),
        join_command(listen)
    );
    if listen.insecure {
        roles::say!(
            "the link is plain TCP (--insecure): no authentication, no encryption; the bundle holds no certificates, and the actor hosts join with --insecure too"
        );
    }
    Ok(launch::Site::Hub {
        bridge: args.to_args(),
        remote_actors,
    })
}

/// The command an actor host of a run listening as `listen` says runs its actors.
fn join_command(listen: &Listen) -> String {
    let insecure = if listen.insecure { " --insecure" } else { "" };
    format!(
        "fulcrum join {} --bundle join.bundle{insecure} [--actors K,L,...]",
        listen.at
    )
}

/// `--prepare`: the run directory and the commands that start its roles by hand.
fn prepare(ctx: &RunContext, options: &RoleOptions) -> anyhow::Result<()> {
    let config = &ctx.config;
    let ends_early = options.ends_early;
    let dir = ctx.run_dir.path().display();
    let flag = if options.lockstep { " --lockstep" } else { "" };
    roles::say!(
        "prepared run {} in {dir} ({} actors); start its roles, in any order:",
        ctx.run.as_str(),
        config.actors
    );
    let bin = |name: &str| role_binary(name);
    if config.algo.family() == rl::Family::Replay {
        roles::say!("  {} --run-dir {dir}", bin("replay-server"));
    }
    let until = if ends_early.when_solved {
        " --until-solved"
    } else {
        ""
    };
    let at_eval = ends_early
        .at_eval
        .map_or_else(String::new, |r| format!(" --stop-on-eval {r}"));
    let board = if options.tensorboard {
        ""
    } else {
        " --no-tensorboard"
    };
    roles::say!(
        "  {} --run-dir {dir}{until}{at_eval}{board}",
        bin("learner")
    );
    for k in 0..config.actors {
        roles::say!("  {} --run-dir {dir} --actor-idx {k}{flag}", bin("actor"));
    }
    roles::say!("the learner writes the summary when the run ends; stop it early with SIGTERM");
    Ok(())
}

/// How to call the role binary `name`: its path beside this `fulcrum` (cargo builds them into
/// one directory), or the bare name (on the PATH) when it is not there.
fn role_binary(name: &str) -> String {
    std::env::current_exe()
        .ok()
        .and_then(|exe| Some(exe.parent()?.join(name)))
        .filter(|path| path.is_file())
        .map_or_else(|| name.to_owned(), |path| path.display().to_string())
}

/// `fulcrum clean`: removes the shared-memory files of `run_id`, or of every run that has files
/// left and no live process.
pub fn clean(run_id: Option<&str>) -> anyhow::Result<()> {
    let ids: Vec<String> = match run_id {
        Some(id) => vec![id.to_owned()],
        None => roles::role::runs_with_files(),
    };
    if ids.is_empty() {
        roles::say!("clean: no run has files left in shared memory");
    }
    let mut failed = 0;
    for id in ids {
        let run = roles::role::RunId::new(&id).with_context(|| format!("--run-id {id:?}"))?;
        match roles::role::clean_run(&run) {
            Ok(n) => roles::say!(
                "clean: run {id}: removed {n} file{}",
                if n == 1 { "" } else { "s" }
            ),
            Err(e) => {
                failed += 1;
                eprintln!("clean: run {id}: {e:#}");
            }
        }
    }
    anyhow::ensure!(
        failed == 0,
        "{failed} runs were not cleaned (their processes are alive)"
    );
    Ok(())
}

fn print_summary(s: &Summary, dir: &Path) {
    let env = envs::EnvKind::parse(&s.env).unwrap_or_default();
    let on_env = if env == envs::EnvKind::CartPole {
        String::new()
    } else {
        format!(" on {}", env.gym_id())
    };
    roles::say!(
        "{}{on_env} ({} preset, hidden {}, seed {}, {} backend): {} episodes, {} env steps, {} learner steps in {:.2} s ({:.0} env steps/s)",
        s.algo,
        s.preset,
        s.hidden,
        s.seed,
        s.backend,
        s.episodes,
        s.env_steps,
        s.learner_steps,
        s.wall_s,
        s.env_steps as f64 / s.wall_s.max(1e-9)
    );
    let solved = match (
        env.reward_threshold(),
        s.solved_episode,
        s.solved_env_steps,
        s.solved_wall_s,
    ) {
        (Some(threshold), Some(ep), Some(steps), Some(secs)) => format!(
            "solved (10-episode mean >= {threshold}) at episode {ep}, {steps} env steps, {secs:.2} s"
        ),
        (Some(threshold), ..) => format!("the 10-episode mean never reached {threshold}"),
        (None, ..) => format!("{} names no solved threshold", env.gym_id()),
    };
    roles::say!("training returns: mean {:.1}; {solved}", s.mean_return);
    if s.reproducible == Some(false) {
        roles::say!(
            "not reproducible from its seed: its actors ran asynchronously (--lockstep makes a run that is)"
        );
    }
    match &s.best_eval {
        Some(best) => {
            let line = &best.chosen_by;
            let stopped = s
                .stop_on_eval
                .filter(|&r| line.mean >= f64::from(r) && !s.stopped_early)
                .map_or_else(String::new, |r| {
                    format!("; the run stopped there (--stop-on-eval {r})")
                });
            roles::say!(
                "evaluation during training: best of {}, greedy mean {:.1} (min {}) at episode {}, {:.2} s, params version {}{stopped}",
                s.evaluations,
                line.mean,
                line.min,
                line.episodes,
                line.wall_s,
                line.params_version
            );
            roles::say!(
                "greedy evaluation over {} fresh episodes: best params (snapshot_best.bin) mean {:.1}, min {}; final params mean {:.1}",
                s.eval_episodes,
                best.final_return_mean,
                best.final_return_min,
                s.eval_return_mean
            );
        }
        None => roles::say!(
            "greedy evaluation over {} fresh episodes: final params mean {:.1}",
            s.eval_episodes,
            s.eval_return_mean
        ),
    }
    roles::say!("run directory: {}", dir.display());
}

/// `fulcrum eval`: a run directory (its best params, unless `final_params` or it has none) or a
/// snapshot file inside a run directory.
pub fn eval(target: &Path, final_params: bool, episodes: u32) -> anyhow::Result<()> {
    let policy = snapshot::Policy::load(target, final_params)?;
    let returns = rl::eval::evaluate(&policy.config, &policy.snapshot.params, episodes);
    let r = rl::eval::Returns::of(&returns);
    roles::say!(
        "eval {}: episodes={} mean_return={:.1} min_return={} max_return={} params_version={}",
        policy.file_name(),
        returns.len(),
        r.mean,
        r.min,
        r.max,
        policy.snapshot.params_version
    );
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_printed_join_command_says_insecure_when_the_hub_is() {
        let mut listen = Listen {
            at: "10.99.0.1:7447".parse().expect("an endpoint"),
            remote_actors: 1,
            insecure: false,
        };
        assert_eq!(
            join_command(&listen),
            "fulcrum join 10.99.0.1:7447 --bundle join.bundle [--actors K,L,...]"
        );
        listen.insecure = true;
        assert_eq!(
            join_command(&listen),
            "fulcrum join 10.99.0.1:7447 --bundle join.bundle --insecure [--actors K,L,...]"
        );
    }
}
