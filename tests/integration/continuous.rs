//! Continuous actions: SAC and TD3 on Pendulum-v1, end to end, in lock-step as on the local
//! backend; A2C's and PPO's Gaussian policy on both backends, equal; and the refusals where they
//! cannot go.

use std::fs;

use crate::distributed::{episode_lines_without_time, path, summary};
use crate::{fulcrum, text};

/// A small Pendulum-v1 run of `algo` (hidden 16; `extra`: the backend and the rest), its
/// standard output.
fn pendulum_run(dir: &std::path::Path, algo: &str, extra: &[&str]) -> String {
    let mut args = vec![
        "train",
        "--env",
        "pendulum",
        "--algo",
        algo,
        "--hidden",
        "16",
        "--no-tensorboard",
        "--run-dir",
        path(dir),
    ];
    args.extend(extra);
    let run = fulcrum(&args);
    assert!(
        run.status.success(),
        "{algo} {extra:?}: {}",
        text(&run.stderr)
    );
    text(&run.stdout)
}

/// The lines of `file` in `dir` without the fields `drop` (clocks, rates).
pub(crate) fn lines_without(
    dir: &std::path::Path,
    file: &str,
    drop: &[&str],
) -> Vec<serde_json::Value> {
    fs::read_to_string(dir.join(file))
        .expect("a log")
        .lines()
        .map(|l| {
            let mut v: serde_json::Value = serde_json::from_str(l).expect("a JSON line");
            for key in drop {
                v.as_object_mut().expect("an object").remove(*key);
            }
            v
        })
        .collect()
}

/// A lock-step distributed run of SAC or TD3 (`distributed`) is the local one (`local`): every
/// episode, in the same order, at the same params version, and every learner record. Not the
/// episodes' `env_steps`: the learner logs an episode as it arrives, with the other actor's
/// steps as its last report gave them, where the local trainer counts every actor's steps so
/// far. Nor the final learner step: the distributed learner stops when the episode that fills
/// the budget arrives, before the learner step of the one-step rollout it ended in.
fn assert_lockstep_equals_local(local: &std::path::Path, distributed: &std::path::Path) {
    let episodes = |dir| lines_without(dir, "episodes.jsonl", &["wall_s", "env_steps"]);
    assert_eq!(episodes(local), episodes(distributed));
    let rates = ["wall_s", "env_steps_per_s", "learner_steps_per_s"];
    let records = |dir| lines_without(dir, "learner.jsonl", &rates);
    assert_eq!(records(local), records(distributed));
    let steps = |dir| {
        summary(dir)["learner_steps"]
            .as_u64()
            .expect("learner steps")
    };
    assert_eq!(steps(local), steps(distributed) + 1);
}

#[test]
fn sac_and_td3_train_pendulum_in_lockstep_as_locally_and_their_policies_go_everywhere() {
    let root = tempfile::tempdir().expect("tempdir");
    let dir = root.path().join("sac");
    let out = pendulum_run(&dir, "sac", &["--episodes", "6", "--backend", "local"]);
    assert!(
        out.contains("sac on Pendulum-v1") && out.contains("Pendulum-v1 names no solved threshold"),
        "{out}"
    );
    let s = summary(&dir);
    assert_eq!(
        (s["env"].as_str(), s["algo"].as_str()),
        (Some("pendulum"), Some("sac"))
    );
    assert_eq!(s["env_steps"], 6 * 200);
    // Learner steps from the 101st transition on, one per env step.
    assert_eq!(s["learner_steps"], 6 * 200 - 100 + 1);
    let mean = s["eval_return_mean"].as_f64().expect("a final evaluation");
    let (lo, hi) = (-3254.8, 0.0);
    assert!((lo..=hi).contains(&mean), "{mean}");
    // The distributed default's actor processes and replay server, in lock-step.
    let distributed = root.path().join("sac-distributed");
    pendulum_run(&distributed, "sac", &["--episodes", "6", "--lockstep"]);
    assert_lockstep_equals_local(&dir, &distributed);
    assert!(
        !fs::read_to_string(dir.join("learner.jsonl"))
            .expect("records")
            .is_empty()
    );
    // Every head in safetensors; the policy's mode as an ONNX model.
    let weights = root.path().join("sac.safetensors");
    let export = fulcrum(&[
        "export",
        path(&dir),
        "--format",
        "safetensors",
        "--out",
        path(&weights),
    ]);
    assert!(export.status.success(), "{}", text(&export.stderr));
    assert!(fs::metadata(&weights).expect("written").len() > 0);
    let model = root.path().join("sac.onnx");
    let onnx = plays_as_evaluated(&dir, &model, mean);
    assert!(
        onnx.contains("outputs mean [batch, 1] and action [batch, 1] float32"),
        "{onnx}"
    );
    // A picture of it: the rod, 30 frames a second as Gymnasium draws it, the torque in the
    // caption.
    let gif = root.path().join("sac.gif");
    let render = fulcrum(&[
        "render",
        path(&dir),
        "--out",
        path(&gif),
        "--max-steps",
        "20",
    ]);
    assert!(render.status.success(), "{}", text(&render.stderr));
    assert!(
        text(&render.stdout).contains("21 frames at 33.3 per second"),
        "{}",
        text(&render.stdout)
    );
    assert_eq!(&fs::read(&gif).expect("the gif")[..6], b"GIF89a");

    // TD3 through the same doors: its own section read from a config file, lock-step actor
    // threads as the local backend, its deterministic actor exported.
    let td3 = root.path().join("td3");
    let file = root.path().join("td3.toml");
    fs::write(&file, "[td3]\nlearning_starts = 100\n").expect("config");
    let td3_run = |dir: &std::path::Path, backend: &[&str]| {
        let mut args = vec!["--episodes", "4", "--config", path(&file)];
        args.extend(backend);
        pendulum_run(dir, "td3", &args);
    };
    td3_run(&td3, &["--backend", "local"]);
    let threads = root.path().join("td3-threads");
    td3_run(&threads, &["--lockstep", "--mode", "thread"]);
    assert_lockstep_equals_local(&td3, &threads);
    let s = summary(&td3);
    assert_eq!(s["algo"].as_str(), Some("td3"));
    // Critic steps from the 101st transition on, one per env step.
    assert_eq!(s["env_steps"], 4 * 200);
    assert_eq!(s["learner_steps"], 4 * 200 - 100 + 1);
    let model = root.path().join("td3.onnx");
    let onnx = fulcrum(&[
        "export",
        path(&td3),
        "--format",
        "onnx",
        "--out",
        path(&model),
    ]);
    assert!(onnx.status.success(), "{}", text(&onnx.stderr));
    assert!(fs::metadata(&model).expect("written").len() > 0);

    // Refused before anything is written: a discrete env, the paper preset, a discrete algorithm
    // on a box env.
    for (args, needle) in [
        (
            vec!["train", "--algo", "sac", "--backend", "local"],
            "CartPole-v1's actions are discrete (Discrete(2)), and SAC acts in a box",
        ),
        (
            vec![
                "train", "--env", "pendulum", "--algo", "sac", "--preset", "paper",
            ],
            "the chapter has no SAC",
        ),
        (
            vec![
                "train",
                "--env",
                "pendulum",
                "--algo",
                "reinforce",
                "--backend",
                "local",
            ],
            "and Reinforce acts in a discrete space: train it with a2c, ppo, sac, td3",
        ),
    ] {
        let refused = root.path().join("refused");
        let mut argv = args.clone();
        argv.extend(["--run-dir", path(&refused)]);
        let run = fulcrum(&argv);
        assert_eq!(run.status.code(), Some(2), "{args:?}");
        assert!(
            text(&run.stderr).contains(needle),
            "{args:?}: {}",
            text(&run.stderr)
        );
        assert!(!refused.exists(), "{args:?}");
    }
}

/// The Gaussian policy's runs: a small Pendulum-v1 run of `algo` with `extra`, its summary.
fn gaussian_run(dir: &std::path::Path, algo: &str, extra: &[&str]) -> serde_json::Value {
    pendulum_run(dir, algo, extra);
    summary(dir)
}

#[test]
fn gaussian_ppo_and_a2c_train_pendulum_distributed_exactly_as_locally() {
    let root = tempfile::tempdir().expect("tempdir");
    // PPO: five rounds of 2 actors × 2 envs × 1 024 steps (102 episodes); the distributed
    // default, actor processes.
    let local = root.path().join("ppo-local");
    let s = gaussian_run(&local, "ppo", &["--episodes", "100", "--backend", "local"]);
    assert_eq!(s["learner_steps"], 5);
    let distributed = root.path().join("ppo-distributed");
    gaussian_run(&distributed, "ppo", &["--episodes", "100"]);
    let episodes = episode_lines_without_time(&local);
    assert_eq!(episodes.len(), 100);
    assert_eq!(episodes, episode_lines_without_time(&distributed));
    // A2C: rounds of 8 steps of 4 envs per actor, actor threads.
    let local = root.path().join("a2c-local");
    let s = gaussian_run(&local, "a2c", &["--episodes", "30", "--backend", "local"]);
    // 2 × 4 envs end their episodes together every 200 steps: four waves, 800 steps an env.
    assert_eq!(s["learner_steps"], 800 / 8);
    let threads = root.path().join("a2c-threads");
    gaussian_run(&threads, "a2c", &["--episodes", "30", "--mode", "thread"]);
    assert_eq!(
        episode_lines_without_time(&local),
        episode_lines_without_time(&threads)
    );

    // The greedy policy is the mean clipped to the torque's bounds: `fulcrum eval`, and the ONNX
    // model in Gymnasium's own Pendulum-v1, play it alike.
    let s = summary(&distributed);
    let mean = s["eval_return_mean"].as_f64().expect("a final evaluation");
    let onnx = plays_as_evaluated(&distributed, &root.path().join("ppo.onnx"), mean);
    assert!(
        onnx.contains("(the mean, clipped to the env's bounds)"),
        "{onnx}"
    );
}

/// `fulcrum eval --final-params` of the run in `dir` replays its final evaluation's greedy mean
/// `mean` (the summary's, of the final params: a distributed run's best params, chosen by an
/// evaluation during training in a thread of its own, may be another version), and those params
/// exported to `model` as ONNX, run by onnxruntime, play Gymnasium's own Pendulum-v1 on those
/// episodes to within 1 % of it (onnxruntime's products are not fulcrum's to the last bit,
/// and a swing-up that starts a step earlier moves its episode's return: measured 0.1 apart on
/// −162, a trained SAC policy, 0.9 on −1664, an untrained one). Returns what `export` printed.
fn plays_as_evaluated(dir: &std::path::Path, model: &std::path::Path, mean: f64) -> String {
    let eval = fulcrum(&["eval", path(dir), "--final-params"]);
    assert!(eval.status.success(), "{}", text(&eval.stderr));
    assert!(
        text(&eval.stdout).contains(&format!("mean_return={mean:.1}")),
        "{} vs {mean}",
        text(&eval.stdout)
    );
    let onnx = fulcrum(&["export", path(dir), "--final-params", "--out", path(model)]);
    assert!(onnx.status.success(), "{}", text(&onnx.stderr));
    let seed = rl::eval::EpisodeSet::Final.seed(0);
    let played: serde_json::Value = serde_json::from_str(&crate::python::run_script(
        "onnx_gym_pendulum.py",
        &[path(model), "Pendulum-v1", &seed.to_string(), "100"],
    ))
    .expect("the script's JSON");
    let gym_mean = played["mean"].as_f64().expect("a mean");
    assert!(
        (gym_mean - mean).abs() <= 0.01 * mean.abs(),
        "Gymnasium with the ONNX model {gym_mean}, fulcrum {mean}"
    );
    text(&onnx.stdout)
}
