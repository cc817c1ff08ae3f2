//! What leaves the project, read back by the other tools' own code: TensorBoard's event loader
//! on a run's `tb/`, onnxruntime on an exported policy.

use std::collections::BTreeMap;
use std::fs;
use std::path::Path;

use crate::python::run_script;
use crate::{fulcrum, text};

fn jsonl(path: &Path) -> Vec<serde_json::Value> {
    fs::read_to_string(path)
        .unwrap_or_else(|e| panic!("{}: {e}", path.display()))
        .lines()
        .map(|l| serde_json::from_str(l).expect("a JSON line"))
        .collect()
}

fn train(dir: &Path, args: &[&str]) {
    let mut all = vec!["train", "--run-dir", dir.to_str().expect("utf-8")];
    all.extend(args);
    let out = fulcrum(&all);
    assert!(out.status.success(), "{}", text(&out.stderr));
}

type Scalars = BTreeMap<String, Vec<(u64, f64)>>;

fn scalars(dir: &Path) -> Scalars {
    let out = run_script("tensorboard_scalars.py", &[dir.to_str().expect("utf-8")]);
    let raw: BTreeMap<String, Vec<(u64, f64)>> =
        serde_json::from_str(&out).expect("the reader's JSON");
    raw
}

/// `values` as TensorBoard holds them (float32), against `steps`.
fn as_f32(pairs: impl Iterator<Item = (u64, f64)>) -> Vec<(u64, f64)> {
    pairs.map(|(s, v)| (s, f64::from(v as f32))).collect()
}

#[test]
fn tensorboard_reads_every_scalar_a_run_logs_for_both_backends() {
    let root = tempfile::tempdir().expect("tempdir");
    for (backend, algo) in [("local", "a2c"), ("distributed", "ddqn")] {
        let dir = root.path().join(backend);
        train(
            &dir,
            &[
                "--backend",
                backend,
                "--algo",
                algo,
                "--episodes",
                "40",
                "--stop-on-eval",
                "off",
            ],
        );
        let tb = scalars(&dir.join("tb"));
        let episodes = jsonl(&dir.join("episodes.jsonl"));
        let from_log = |field: &str| {
            as_f32(episodes.iter().map(|e| {
                (
                    e["env_steps"].as_u64().expect("steps"),
                    e[field].as_f64().expect("a number"),
                )
            }))
        };
        assert_eq!(tb["episode/return"], from_log("return"), "{backend}");
        assert_eq!(tb["episode/length"], from_log("length"), "{backend}");
        let evals = jsonl(&dir.join("eval.jsonl"));
        assert!(evals.len() >= 4, "{backend}: {} evaluations", evals.len());
        let eval_means = as_f32(evals.iter().map(|e| {
            (
                e["env_steps"].as_u64().expect("steps"),
                e["mean"].as_f64().expect("mean"),
            )
        }));
        assert_eq!(tb["eval/mean_return"], eval_means, "{backend}");
        let learner = jsonl(&dir.join("learner.jsonl"));
        assert!(!learner.is_empty());
        let losses = as_f32(learner.iter().map(|l| {
            (
                l["env_steps"].as_u64().expect("steps"),
                l["loss"].as_f64().expect("loss"),
            )
        }));
        assert_eq!(tb["train/loss"], losses, "{backend}");
        let family_tags: &[&str] = if algo == "ddqn" {
            &["train/epsilon", "train/mean_q", "train/grad_norm"]
        } else {
            &["train/value_loss", "train/entropy"]
        };
        for tag in family_tags.iter().chain(&[
            "train/policy_lag",
            "rate/env_steps_per_s",
            "eval/min_return",
        ]) {
            assert!(
                tb.get(*tag).is_some_and(|v| !v.is_empty()),
                "{backend}: no {tag} in {:?}",
                tb.keys()
            );
        }
    }
    // --no-tensorboard: no event file.
    let dir = root.path().join("without");
    train(
        &dir,
        &["--backend", "local", "--episodes", "3", "--no-tensorboard"],
    );
    assert!(!dir.join("tb").exists());
}
