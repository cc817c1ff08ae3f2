//! Gymnasium's own envs stepped in fulcrum's actors (`--env gym:ID`): Gymnasium's CartPole-v1
//! and Pendulum-v1, made by `gymnasium.make` in a Python worker per batch, give exactly the
//! episodes of fulcrum's own `cartpole` and `pendulum` with the same seed, on the local backend
//! and across actor processes — the test that the whole path (seeding, autoreset, the true final
//! observation, discrete and box actions, the exchange) is right; a user's own env trains from
//! its module; and what cannot be made is refused before anything is written, naming why.

use std::path::Path;
use std::process::{Command, Output};

use crate::continuous::lines_without;
use crate::distributed::{episode_lines_without_time, path, summary};
use crate::text;

/// `fulcrum args` with the test venv's Python (it has Gymnasium) as the workers' interpreter and
/// the test envs' module (`tests/python/fulcrum_test_envs.py`) on its path.
fn fulcrum_with(python: &Path, args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_fulcrum"))
        .args(args)
        .env("RUST_LOG", "warn")
        .env("FULCRUM_PYTHON", python)
        .env("PYTHONPATH", crate::repo_root().join("tests/python"))
        .output()
        .expect("fulcrum runs")
}

fn train(dir: &Path, env: &str, extra: &[&str]) {
    let mut args = vec![
        "train",
        "--env",
        env,
        "--seed",
        "3",
        "--no-tensorboard",
        "--stop-on-eval",
        "off",
        "--run-dir",
        path(dir),
    ];
    args.extend(extra);
    let run = fulcrum_with(crate::python::python(), &args);
    assert!(
        run.status.success(),
        "{env} {extra:?}: {}",
        text(&run.stderr)
    );
}

#[test]
fn gymnasiums_cartpole_trains_exactly_as_fulcrums_own() {
    let root = tempfile::tempdir().expect("tempdir");
    for (label, extra) in [
        (
            "a2c-local",
            &["--algo", "a2c", "--episodes", "40", "--backend", "local"][..],
        ),
        (
            "ddqn-local",
            &["--algo", "ddqn", "--episodes", "30", "--backend", "local"],
        ),
        // Actor processes, each with its own Python worker stepping its 2 envs.
        (
            "a2c-processes",
            &["--algo", "a2c", "--episodes", "40", "--envs-per-actor", "2"],
        ),
    ] {
        let native = root.path().join(format!("{label}-native"));
        let gym = root.path().join(format!("{label}-gym"));
        train(&native, "cartpole", extra);
        train(&gym, "gym:CartPole-v1", extra);
        let episodes = episode_lines_without_time(&native);
        assert!(!episodes.is_empty());
        assert_eq!(episodes, episode_lines_without_time(&gym), "{label}");
        // The final greedy evaluation plays Gymnasium's env too: the same returns.
        let (a, b) = (summary(&native), summary(&gym));
        assert_eq!(a["eval_return_mean"], b["eval_return_mean"], "{label}");
        assert_eq!(b["env"].as_str(), Some("gym:CartPole-v1"));
    }
}

/// A box action space through the worker: Gymnasium's own Pendulum-v1 (float32 torques, clipped
/// by its `step`) gives exactly fulcrum's `pendulum` — SAC locally (its learner records too), and
/// PPO's Gaussian policy, whose samples go beyond the bounds, across actor processes.
#[test]
fn gymnasiums_pendulum_trains_exactly_as_fulcrums_own() {
    let root = tempfile::tempdir().expect("tempdir");
    for (label, extra) in [
        (
            "sac-local",
            &[
                "--algo",
                "sac",
                "--episodes",
                "8",
                "--hidden",
                "16",
                "--backend",
                "local",
            ][..],
        ),
        (
            "ppo-processes",
            &["--algo", "ppo", "--episodes", "24", "--hidden", "16"],
        ),
    ] {
        let native = root.path().join(format!("{label}-native"));
        let gym = root.path().join(format!("{label}-gym"));
        train(&native, "pendulum", extra);
        train(&gym, "gym:Pendulum-v1", extra);
        assert_eq!(
            episode_lines_without_time(&native),
            episode_lines_without_time(&gym),
            "{label}"
        );
        let rates = ["wall_s", "env_steps_per_s", "learner_steps_per_s"];
        let records = |dir: &Path| lines_without(dir, "learner.jsonl", &rates);
        let steps = |dir: &Path| summary(dir)["learner_steps"].as_u64().expect("steps");
        assert!(steps(&native) > 0, "{label}: it learned");
        assert_eq!(steps(&native), steps(&gym), "{label}");
        assert_eq!(records(&native), records(&gym), "{label}");
        assert_eq!(
            summary(&native)["eval_return_mean"],
            summary(&gym)["eval_return_mean"],
            "{label}"
        );
    }
}

#[test]
fn a_gymnasium_env_that_cannot_be_made_is_refused_naming_why() {
    let root = tempfile::tempdir().expect("tempdir");
    let python = crate::python::python();
    for (flags, env, needle) in [
        (&[][..], "gym:NoSuchEnv-v0", "NoSuchEnv"),
        (&[], "gym:no_such_module:Thing-v0", "no_such_module"),
        // Blackjack observes a Tuple.
        (&[], "gym:Blackjack-v1", "its observation space is Tuple"),
        // --python names the interpreter over FULCRUM_PYTHON.
        (
            &["--python", "/nonexistent/python3"],
            "gym:CartPole-v1",
            "cannot start the Python interpreter /nonexistent/python3",
        ),
    ] {
        let dir = root.path().join("refused");
        let mut args = vec!["train", "--env", env, "--run-dir", path(&dir)];
        args.extend(flags);
        let run = fulcrum_with(python, &args);
        assert!(!run.status.success(), "{env}");
        assert!(
            text(&run.stderr).contains(needle),
            "{env}: {}",
            text(&run.stderr)
        );
        assert!(!dir.exists(), "{env}: nothing is written");
    }
}

/// A user's own Gymnasium env, defined and registered by a module of theirs
/// (`tests/python/fulcrum_test_envs.py`), named as Gymnasium's `module:EnvId`: the distributed
/// default trains it across two actor processes, each importing the module in its own worker,
/// to a greedy policy at the env's threshold on the fresh episodes.
#[test]
fn a_users_own_gymnasium_env_trains_from_its_module() {
    let root = tempfile::tempdir().expect("tempdir");
    let dir = root.path().join("corridor");
    let python = crate::python::python();
    // Named by --python, as a user would.
    let run = fulcrum_with(
        python,
        &[
            "train",
            "--env",
            "gym:fulcrum_test_envs:Corridor-v0",
            "--algo",
            "a2c",
            "--no-tensorboard",
            "--python",
            python.to_str().expect("a UTF-8 path"),
            "--run-dir",
            path(&dir),
        ],
    );
    assert!(run.status.success(), "{}", text(&run.stderr));
    let s = summary(&dir);
    assert_eq!(s["env"].as_str(), Some("gym:fulcrum_test_envs:Corridor-v0"));
    // The env's registration names 0.6 as solved; the best policy returns 0.6 to 0.8. The final
    // params' mean over the fresh episodes: the run's 500 episodes take a fraction of a second,
    // in which the learner's evaluation thread (each of its episodes a Python worker's steps)
    // may have evaluated only the first params.
    let fresh = s["eval_return_mean"].as_f64().expect("a final evaluation");
    assert!((0.6..=0.8 + 1e-6).contains(&fresh), "{s}");
}

/// A user's env that raises mid-run ends the run with an error naming the env, its traceback in
/// the output, no panic — on the local backend and in the distributed roles — and the episodes
/// logged before stay.
#[test]
fn a_gymnasium_env_that_fails_mid_run_ends_it_with_an_error_naming_it() {
    let root = tempfile::tempdir().expect("tempdir");
    for backend in ["local", "distributed"] {
        let dir = root.path().join(backend);
        let run = fulcrum_with(
            crate::python::python(),
            &[
                "train",
                "--env",
                "gym:fulcrum_test_envs:Failing-v0",
                "--algo",
                "a2c",
                "--backend",
                backend,
                "--no-tensorboard",
                "--run-dir",
                path(&dir),
            ],
        );
        let stderr = text(&run.stderr);
        assert_eq!(run.status.code(), Some(2), "{backend}: {stderr}");
        assert!(
            stderr.contains("the simulator lost its licence")
                && stderr.contains(
                    "the Gymnasium env fulcrum_test_envs:Failing-v0 failed in its Python worker"
                )
                && !stderr.contains("panicked"),
            "{backend}: {stderr}"
        );
        assert!(
            !episode_lines_without_time(&dir).is_empty(),
            "{backend}: the episodes before the failure stay"
        );
    }
}
