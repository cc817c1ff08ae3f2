//! `fulcrum bench faults`: distributed runs that lose processes on purpose, and whether they
//! still complete and solve. Each scenario runs `fulcrum train` (this binary) for several seeds,
//! SIGKILLs roles of the run while it goes on (found by their command lines in /proc), and
//! prints one machine-readable line per run and one per scenario.

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use anyhow::{Context, bail};
use rundir::run_dir::RunDir;

/// What a scenario kills.
#[derive(Debug, Clone, Copy)]
enum Fault {
    /// Nothing: the same runs without faults, for reference.
    None,
    /// An actor (indices in turn) every `period`.
    Actors { period: Duration },
    /// The learner once a third of the budget is logged, then the replay server at two thirds
    /// (the launcher resumes the learner from its checkpoint and restarts the server).
    LearnerThenReplayServer,
    /// Every process of the run, launcher included, at 150 episodes; then `train --resume`.
    Crash,
}

struct Scenario {
    name: &'static str,
    algo: &'static str,
    episodes: u64,
    fault: Fault,
}

const SCENARIOS: [Scenario; 8] = [
    Scenario {
        name: "ddqn-no-faults",
        algo: "ddqn",
        episodes: 500,
        fault: Fault::None,
    },
    Scenario {
        name: "ddqn-actor-kills",
        algo: "ddqn",
        episodes: 500,
        fault: Fault::Actors {
            period: Duration::from_millis(1500),
        },
    },
    Scenario {
        name: "a2c-actor-kills",
        algo: "a2c",
        episodes: 1000,
        fault: Fault::Actors {
            period: Duration::from_millis(1000),
        },
    },
    Scenario {
        name: "ppo-actor-kills",
        algo: "ppo",
        episodes: 500,
        fault: Fault::Actors {
            period: Duration::from_millis(1000),
        },
    },
    Scenario {
        name: "a3c-actor-kills",
        algo: "a3c",
        episodes: 3000,
        fault: Fault::Actors {
            period: Duration::from_millis(500),
        },
    },
    Scenario {
        name: "impala-actor-kills",
        algo: "impala",
        episodes: 3000,
        fault: Fault::Actors {
            period: Duration::from_millis(500),
        },
    },
    Scenario {
        name: "ddqn-learner-and-replay-server-kills",
        algo: "ddqn",
        episodes: 500,
        fault: Fault::LearnerThenReplayServer,
    },
    Scenario {
        name: "ddqn-crash-then-resume",
        algo: "ddqn",
        episodes: 500,
        fault: Fault::Crash,
    },
];

/// The longest a faulted run may take before the bench gives up on it.
const RUN_LIMIT: Duration = Duration::from_secs(300);

/// Process ids whose command line contains every one of `needles`.
fn pids_with(needles: &[&str]) -> Vec<i32> {
    let mut out = Vec::new();
    let own = std::process::id() as i32;
    for entry in std::fs::read_dir("/proc").into_iter().flatten().flatten() {
        let Ok(pid) = entry.file_name().to_string_lossy().parse::<i32>() else {
            continue;
        };
        let Ok(raw) = std::fs::read(entry.path().join("cmdline")) else {
            continue;
        };
        let cmdline = String::from_utf8_lossy(&raw).replace('\0', " ");
        if pid != own && needles.iter().all(|n| cmdline.contains(n)) {
            out.push(pid);
        }
    }
    out
}

/// SIGKILLs the processes of the run in `dir` whose command line has all of `needles`.
fn kill(dir: &Path, needles: &[&str]) -> usize {
    let dir = dir.display().to_string();
    let mut all = needles.to_vec();
    all.push(&dir);
    let pids = pids_with(&all);
    for &pid in &pids {
        // SAFETY: kill(2) on a process of the bench's own run (its directory is in the command
        // line).
        unsafe {
            libc::kill(pid, libc::SIGKILL);
        }
    }
    pids.len()
}

fn logged(dir: &Path) -> u64 {
    std::fs::read_to_string(dir.join("episodes.jsonl")).map_or(0, |t| t.lines().count() as u64)
}

/// Starts `fulcrum train ARGS`, its stderr appended to `log`.
fn train(exe: &Path, args: &[String], log: &Path) -> anyhow::Result<Child> {
    let stderr = std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(log)
        .with_context(|| format!("cannot open {}", log.display()))?;
    Command::new(exe)
        .arg("train")
        // The scenarios run to their budget: do they complete and solve?
        .args(["--stop-on-eval", "off"])
        .args(args)
        .env("RUST_LOG", "error")
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(stderr)
        .spawn()
        .context("starting fulcrum train")
}

/// The last line of the commands' stderr (why a run failed), quoted for a key=value line.
fn last_error(log: &Path) -> String {
    let text = std::fs::read_to_string(log).unwrap_or_default();
    let last = text
        .lines()
        .rev()
        .find(|l| !l.trim().is_empty())
        .unwrap_or("");
    format!("{:?}", last.trim())
}

/// Polls `child` until it exits, calling `tick` every 50 ms meanwhile; its exit success.
fn supervise(mut child: Child, mut tick: impl FnMut(Duration)) -> anyhow::Result<bool> {
    let start = Instant::now();
    loop {
        if let Some(status) = child.try_wait()? {
            return Ok(status.success());
        }
        if start.elapsed() > RUN_LIMIT {
            let _ = child.kill();
            let _ = child.wait();
            bail!("a run did not finish within {} s", RUN_LIMIT.as_secs());
        }
        tick(start.elapsed());
        std::thread::sleep(Duration::from_millis(50));
    }
}

/// One faulted run: the kills done, and whether `fulcrum train` (and the resume) succeeded.
fn run_once(
    exe: &Path,
    s: &Scenario,
    seed: u64,
    dir: &Path,
    log: &Path,
) -> anyhow::Result<(u64, bool)> {
    let args: Vec<String> = [
        "--algo",
        s.algo,
        "--episodes",
        &s.episodes.to_string(),
        "--seed",
        &seed.to_string(),
        "--run-dir",
        &dir.display().to_string(),
    ]
    .iter()
    .map(|a| a.to_string())
    .collect();
    let child = train(exe, &args, log)?;
    let mut kills = 0u64;
    let ok = match s.fault {
        Fault::None => supervise(child, |_| {})?,
        Fault::Actors { period } => {
            let mut next = period;
            supervise(child, |elapsed| {
                if elapsed >= next {
                    next += period;
                    let idx = format!("role actor --actor-idx {} ", kills % 2);
                    kills += kill(dir, &[&idx]) as u64;
                }
            })?
        }
        Fault::LearnerThenReplayServer => {
            let mut stage = 0;
            supervise(child, |_| {
                let n = logged(dir);
                if stage == 0 && n >= s.episodes / 3 {
                    kills += kill(dir, &["role learner "]) as u64;
                    stage = 1;
                } else if stage == 1 && n >= 2 * s.episodes / 3 {
                    kills += kill(dir, &["role replay-server "]) as u64;
                    stage = 2;
                }
            })?
        }
        Fault::Crash => {
            let mut child = child;
            let start = Instant::now();
            while logged(dir) < 150 {
                if child.try_wait()?.is_some() {
                    bail!("{}: the run ended before the crash", s.name);
                }
                if start.elapsed() > RUN_LIMIT {
                    bail!("{}: the run did not reach 150 episodes", s.name);
                }
                std::thread::sleep(Duration::from_millis(20));
            }
            kills += kill(dir, &[]) as u64;
            let _ = child.wait();
            let resume = train(
                exe,
                &["--resume".to_owned(), dir.display().to_string()],
                log,
            )?;
            supervise(resume, |_| {})?
        }
    };
    Ok((kills, ok))
}

/// The scenarios' names, in the order they run.
pub fn scenario_names() -> impl Iterator<Item = &'static str> {
    SCENARIOS.iter().map(|s| s.name)
}

/// The scenarios a comma-separated list names (`all`: every one, in order), or an error naming
/// the first unknown name and the known ones.
pub fn parse_scenarios(text: &str) -> anyhow::Result<Vec<&'static str>> {
    if text.trim() == "all" {
        return Ok(scenario_names().collect());
    }
    text.split(',')
        .map(|name| {
            let name = name.trim();
            scenario_names().find(|s| *s == name).ok_or_else(|| {
                anyhow::anyhow!(
                    "--scenarios: unknown scenario {name:?} (expected `all` or some of {})",
                    scenario_names().collect::<Vec<_>>().join(", ")
                )
            })
        })
        .collect()
}

/// Runs the `chosen` scenarios (names of [`scenario_names`]) for `seeds` seeds each.
pub fn faults(seeds: u64, chosen: &[&str]) -> anyhow::Result<()> {
    let exe = std::env::current_exe().context("finding this binary")?;
    let root: PathBuf =
        std::env::temp_dir().join(format!("fulcrum-bench-faults-{}", std::process::id()));
    std::fs::create_dir_all(&root).with_context(|| format!("cannot create {}", root.display()))?;
    for s in SCENARIOS.iter().filter(|s| chosen.contains(&s.name)) {
        let (mut completed, mut solved, mut clean) = (0, 0, 0);
        for seed in 0..seeds {
            let dir = root.join(format!("{}-s{seed}", s.name));
            let log = root.join(format!("{}-s{seed}.stderr", s.name));
            let (kills, ok) = run_once(&exe, s, seed, &dir, &log)?;
            let summary = RunDir::open_existing(&dir).and_then(|d| d.read_summary());
            let run = roles::role::run_id_of(&dir)?;
            let files_left = roles::role::run_files(&run)?.len();
            if files_left > 0 {
                // Counted above; not left to pollute the machine.
                let _ = roles::role::clean_run(&run);
            }
            clean += u64::from(files_left == 0);
            let Ok(sum) = summary else {
                roles::say!(
                    "faults scenario={} algo={} seed={seed} kills={kills} completed=false files_left={files_left} error={}",
                    s.name,
                    s.algo,
                    last_error(&log)
                );
                continue;
            };
            let done = ok && !sum.stopped_early && sum.episodes == s.episodes;
            completed += u64::from(done);
            solved += u64::from(sum.solved_episode.is_some());
            let opt = |v: Option<u64>| v.map_or("none".to_owned(), |v| v.to_string());
            roles::say!(
                "faults scenario={} algo={} seed={seed} kills={kills} completed={done} episodes={} solved_episode={} solved_wall_s={} wall_s={:.2} actor_restarts={} replay_server_restarts={} resumes={} eval_return_mean={:.1} files_left={files_left}",
                s.name,
                s.algo,
                sum.episodes,
                opt(sum.solved_episode),
                sum.solved_wall_s
                    .map_or("none".to_owned(), |w| format!("{w:.2}")),
                sum.wall_s,
                sum.actor_restarts,
                sum.replay_server_restarts,
                sum.resumes,
                sum.eval_return_mean,
            );
        }
        roles::say!(
            "faults scenario={} seeds={seeds} completed={completed} solved={solved} clean={clean}",
            s.name
        );
    }
    let _ = std::fs::remove_dir_all(&root);
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn scenarios_are_chosen_by_name_and_an_unknown_one_is_named() {
        assert_eq!(
            parse_scenarios("all").expect("all"),
            scenario_names().collect::<Vec<_>>()
        );
        assert_eq!(
            parse_scenarios("impala-actor-kills, ddqn-no-faults").expect("two"),
            ["impala-actor-kills", "ddqn-no-faults"]
        );
        let err = parse_scenarios("impala-actor-kills,impala-kills").expect_err("unknown");
        let message = err.to_string();
        assert!(
            message.contains("\"impala-kills\"") && message.contains("a3c-actor-kills"),
            "{message}"
        );
    }
}
