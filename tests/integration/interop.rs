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
        let mut args = vec![
            "--backend",
            backend,
            "--algo",
            algo,
            "--episodes",
            "40",
            "--stop-on-eval",
            "off",
        ];
        // In lock-step, so that the learner's steps follow the env steps (709 here, two
        // records): an asynchronous learner on a loaded machine may take fewer than a record's
        // 250 in 40 episodes, and then there is no learner scalar to compare.
        if backend == "distributed" {
            args.push("--lockstep");
        }
        train(&dir, &args);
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
        // The local backend evaluates inline (due at episodes 5, 10, ... 35; the 40th ends the
        // run); the learner's thread skips what comes while it is busy, so a loaded machine
        // sees fewer, never none.
        let least = if backend == "local" { 7 } else { 1 };
        assert!(
            evals.len() >= least,
            "{backend}: {} evaluations",
            evals.len()
        );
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

/// 1000 observations of `env` a policy meets: states of episodes played at random from seeded
/// resets (every reachable region of the state space, CartPole's edges included).
fn observations(env: envs::EnvKind) -> Vec<Vec<f32>> {
    let mut game = env.single(7);
    let n_actions = env.n_actions() as u8;
    let mut obs = Vec::with_capacity(1000);
    let mut action = 0u8;
    let mut state = game.reset_unseeded();
    while obs.len() < 1000 {
        obs.push(state.to_vec());
        // A cheap, deterministic, unbalanced choice: CartPole's runs reach the failure bounds.
        action = if obs.len() % 7 < 4 {
            action
        } else {
            (action + 1) % n_actions
        };
        let step = game.step(envs::Action::Discrete(action));
        state = if step.done() {
            game.reset_unseeded()
        } else {
            step.obs
        };
    }
    obs
}

#[test]
fn an_exported_policy_acts_in_onnxruntime_as_it_does_in_fulcrum() {
    let root = tempfile::tempdir().expect("tempdir");
    // A policy head with separate networks, a Q head on a trunk, a dueling head; and the other
    // envs' widths (Acrobot: 6 inputs, 3 actions; MountainCar: 2 inputs); and networks with an
    // input map (`network.obs_norm = "bounds"`), which the exports fold into the layers that read
    // the input: a trunk's first, and the policy network's first of two separate networks (the
    // exported acting head; the value network's fold is checked by nn's unit test).
    let cases = [
        ("a2c", envs::EnvKind::CartPole, false),
        ("dqn", envs::EnvKind::CartPole, false),
        ("d3qn", envs::EnvKind::CartPole, false),
        ("a2c", envs::EnvKind::Acrobot, false),
        ("dqn", envs::EnvKind::MountainCar, false),
        ("dqn", envs::EnvKind::Acrobot, true),
        ("a2c", envs::EnvKind::MountainCar, true),
    ];
    for (algo, env, obs_norm) in cases {
        let obs = observations(env);
        let algo_name = algo;
        let algo = &*format!("{algo}-{env}{}", if obs_norm { "-bounds" } else { "" });
        let dir = root.path().join(algo);
        let config = root.path().join(format!("{algo}.toml"));
        let network = if obs_norm {
            "[network]\nobs_norm = \"bounds\"\n"
        } else {
            ""
        };
        fs::write(&config, network).expect("config");
        train(
            &dir,
            &[
                "--backend",
                "local",
                "--env",
                env.name(),
                "--algo",
                algo_name,
                "--episodes",
                "20",
                "--stop-on-eval",
                "off",
                "--config",
                config.to_str().expect("utf-8"),
            ],
        );
        let model = root.path().join(format!("{algo}.onnx"));
        let weights = root.path().join(format!("{algo}.safetensors"));
        let d = dir.to_str().expect("utf-8");
        // ONNX named by --format, safetensors by the file's extension alone.
        for (format, out) in [(Some("onnx"), &model), (None, &weights)] {
            let mut args = vec!["export", d, "--out", out.to_str().expect("utf-8")];
            args.extend(format.iter().flat_map(|f| ["--format", *f]));
            let run = fulcrum(&args);
            assert!(
                run.status.success(),
                "{algo} {format:?}: {}",
                text(&run.stderr)
            );
        }
        // A picture of it, at the env's own frame rate.
        let gif = root.path().join(format!("{algo}.gif"));
        let run = fulcrum(&[
            "render",
            d,
            "--out",
            gif.to_str().expect("utf-8"),
            "--max-steps",
            "20",
        ]);
        assert!(run.status.success(), "{algo}: {}", text(&run.stderr));
        assert_eq!(&fs::read(&gif).expect("the gif")[..6], b"GIF89a");
        let rate = match env {
            envs::EnvKind::CartPole => "50",
            envs::EnvKind::Acrobot => "14.3",
            envs::EnvKind::MountainCar
            | envs::EnvKind::MountainCarContinuous
            | envs::EnvKind::Pendulum
            | envs::EnvKind::Registered(_) => "33.3",
        };
        assert!(
            text(&run.stdout).contains(&format!(" frames at {rate} per second")),
            "{algo}: {}",
            text(&run.stdout)
        );
        // fulcrum's own forward pass of the same params, on every observation.
        let policy = rundir::snapshot::Policy::load(&dir, false).expect("the best params");
        assert_eq!(
            policy.snapshot.net_spec.input_norm.is_some(),
            obs_norm,
            "{algo}"
        );
        let net = nn::Network::new(policy.snapshot.net_spec.clone()).expect("net");
        let mut ws = net.workspace(1);
        let mut outputs = Vec::new();
        let mut actions = Vec::new();
        for o in &obs {
            net.forward(&policy.snapshot.params, o, 1, &mut ws);
            outputs.push(ws.output(0).to_vec());
            actions.push(rl::actor::greedy(ws.output(0)));
        }
        let cases = root.path().join(format!("{algo}.json"));
        let dueling = matches!(net.head_kind(0), nn::HeadKind::DuelingQ { .. });
        let json = serde_json::json!({
            "obs": obs,
            "outputs": outputs,
            "actions": actions,
            "dueling": dueling,
        });
        fs::write(&cases, json.to_string()).expect("write cases");
        let report: serde_json::Value = serde_json::from_str(&run_script(
            "onnx_parity.py",
            &[
                model.to_str().expect("utf-8"),
                cases.to_str().expect("utf-8"),
                weights.to_str().expect("utf-8"),
            ],
        ))
        .expect("the script's JSON");
        eprintln!("{algo}: {report}");
        assert_eq!(report["n"], 1000);
        let diff = report["max_abs_diff"].as_f64().expect("diff");
        assert!(diff <= 1e-5, "{algo}: max abs difference {diff}");
        assert_eq!(report["action_mismatches"], 0, "{algo}: {report}");
        let st = report["safetensors_max_abs_diff"].as_f64().expect("diff");
        assert!(st <= 1e-5, "{algo}: safetensors forward differs by {st}");
    }
}

/// Every file of `dir` (not its subdirectories) with its bytes, by name.
fn files_of(dir: &Path) -> Vec<(String, Vec<u8>)> {
    let mut files: Vec<_> = fs::read_dir(dir)
        .expect("dir")
        .filter_map(Result::ok)
        .filter(|e| e.path().is_file())
        .map(|e| {
            (
                e.file_name().to_string_lossy().into_owned(),
                fs::read(e.path()).expect("read"),
            )
        })
        .collect();
    files.sort();
    files
}

#[test]
fn export_and_render_refuse_bad_input_and_change_nothing() {
    let root = tempfile::tempdir().expect("tempdir");
    let dir = root.path().join("run");
    train(
        &dir,
        &[
            "--backend",
            "local",
            "--episodes",
            "5",
            "--stop-on-eval",
            "off",
        ],
    );
    let d = dir.to_str().expect("utf-8");
    let before = files_of(&dir);
    let out = |name: &str| root.path().join(name).to_str().expect("utf-8").to_owned();
    // A damaged snapshot beside the run's config.
    let damaged = root.path().join("run/damaged.bin");
    let mut bytes = fs::read(dir.join("snapshot.bin")).expect("snapshot");
    let last = bytes.len() - 1;
    bytes[last] ^= 0xff;
    fs::write(&damaged, bytes).expect("write");
    // A snapshot of another network: another run's, beside this run's config.
    let other = root.path().join("other");
    train(
        &other,
        &[
            "--backend",
            "local",
            "--episodes",
            "2",
            "--hidden",
            "24",
            "--stop-on-eval",
            "off",
        ],
    );
    let foreign = dir.join("foreign.bin");
    fs::copy(other.join("snapshot.bin"), &foreign).expect("copy");
    let unwritable = format!("{}/no/such/dir/p.onnx", out("x"));
    let cases: Vec<(Vec<String>, &str)> = vec![
        (
            vec![
                "export".into(),
                damaged.to_str().expect("utf-8").into(),
                "--out".into(),
                out("a.onnx"),
            ],
            "checksum",
        ),
        (
            vec![
                "export".into(),
                foreign.to_str().expect("utf-8").into(),
                "--out".into(),
                out("b.onnx"),
            ],
            "another config",
        ),
        (
            vec![
                "export".into(),
                d.into(),
                "--format".into(),
                "tflite".into(),
                "--out".into(),
                out("c"),
            ],
            "tflite",
        ),
        (
            vec![
                "export".into(),
                d.into(),
                "--out".into(),
                unwritable.clone(),
            ],
            "no/such/dir",
        ),
        (
            vec![
                "export".into(),
                d.into(),
                "--format".into(),
                "onnx".into(),
                "--out".into(),
                dir.join("config.toml").to_str().expect("utf-8").into(),
            ],
            "exists",
        ),
        // The format is the extension's: a contradicting --format, or a name without either
        // extension and no --format, is refused before anything is read.
        (
            vec![
                "export".into(),
                d.into(),
                "--format".into(),
                "onnx".into(),
                "--out".into(),
                out("p.safetensors"),
            ],
            "--format onnx but --out",
        ),
        (
            vec!["export".into(), d.into(), "--out".into(), out("p.bin")],
            "cannot tell the format of --out",
        ),
        (
            vec!["render".into(), d.into(), "--out".into(), out("e.png")],
            "GIF",
        ),
        (
            vec![
                "render".into(),
                root.path().join("nowhere").to_str().expect("utf-8").into(),
                "--out".into(),
                out("f.gif"),
            ],
            "nowhere",
        ),
        (
            vec!["train".into(), "--stop-on-eval".into(), "600".into()],
            "CartPole-v1's returns are 1 to 500",
        ),
        (
            vec![
                "train".into(),
                "--env".into(),
                "acrobot".into(),
                "--stop-on-eval".into(),
                "1".into(),
            ],
            "Acrobot-v1's returns are -500 to 0",
        ),
        (
            vec!["train".into(), "--env".into(), "lunarlander".into()],
            "unknown env \"lunarlander\": the envs are cartpole, acrobot, mountaincar, pendulum, mountaincar-continuous",
        ),
        (
            vec![
                "train".into(),
                "--env".into(),
                "mountaincar-continuous".into(),
                "--algo".into(),
                "dqn".into(),
            ],
            "MountainCarContinuous-v0's actions are continuous (Box(-1.0, 1.0, (1,))), and DQN acts in a discrete space: train it with a2c, ppo, sac, td3",
        ),
    ];
    for (args, needle) in cases {
        let argv: Vec<&str> = args.iter().map(String::as_str).collect();
        let run = fulcrum(&argv);
        assert_eq!(run.status.code(), Some(2), "{args:?}");
        let err = text(&run.stderr);
        assert!(err.contains(needle), "{args:?}: {err}");
    }
    fs::remove_file(&damaged).expect("rm");
    fs::remove_file(&foreign).expect("rm");
    let after = files_of(&dir);
    assert!(before == after, "the run's files changed");
    // And a picture of a greedy episode: one frame per state, the last one held.
    let gif = root.path().join("episode.gif");
    let run = fulcrum(&[
        "render",
        d,
        "--out",
        gif.to_str().expect("utf-8"),
        "--max-steps",
        "30",
    ]);
    assert!(run.status.success(), "{}", text(&run.stderr));
    let bytes = fs::read(&gif).expect("the gif");
    assert_eq!(&bytes[..6], b"GIF89a");
    assert!(
        text(&run.stdout).contains("frames at 50 per second"),
        "{}",
        text(&run.stdout)
    );
}
