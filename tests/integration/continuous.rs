//! Continuous actions: SAC and TD3 on Pendulum-v1 with the local backend, end to end; A2C's and
//! PPO's Gaussian policy on both backends, equal; and the refusals where they cannot go yet.

use std::fs;

use crate::distributed::{episode_lines_without_time, path, summary};
use crate::{fulcrum, text};

#[test]
fn sac_trains_pendulum_locally_evaluates_it_and_is_refused_where_it_cannot_go() {
    let root = tempfile::tempdir().expect("tempdir");
    let dir = root.path().join("sac");
    let run = fulcrum(&[
        "train",
        "--env",
        "pendulum",
        "--algo",
        "sac",
        "--backend",
        "local",
        "--episodes",
        "6",
        "--hidden",
        "16",
        "--no-tensorboard",
        "--run-dir",
        path(&dir),
    ]);
    assert!(run.status.success(), "{}", text(&run.stderr));
    let out = text(&run.stdout);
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

    // TD3 through the same doors: its own section read from a config file, its deterministic
    // actor exported.
    let td3 = root.path().join("td3");
    let file = root.path().join("td3.toml");
    fs::write(&file, "[td3]\nlearning_starts = 100\n").expect("config");
    let run = fulcrum(&[
        "train",
        "--env",
        "pendulum",
        "--algo",
        "td3",
        "--backend",
        "local",
        "--episodes",
        "4",
        "--hidden",
        "16",
        "--no-tensorboard",
        "--config",
        path(&file),
        "--run-dir",
        path(&td3),
    ]);
    assert!(run.status.success(), "{}", text(&run.stderr));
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

    // Refused before anything is written: the distributed backend, a discrete env, the paper
    // preset, a discrete algorithm on a box env.
    for (args, needle) in [
        (
            vec!["train", "--env", "pendulum", "--algo", "sac"],
            "SAC trains on the local backend only",
        ),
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
            vec!["train", "--env", "pendulum", "--algo", "td3"],
            "TD3 trains on the local backend only",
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

/// The Gaussian policy's runs: `extra` flags beside a small Pendulum-v1 run of `algo`.
fn gaussian_run(dir: &std::path::Path, algo: &str, extra: &[&str]) -> serde_json::Value {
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
