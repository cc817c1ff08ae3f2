//! A program of the user's with an env of its own (`examples/pendulum_swingup.rs`): it trains on
//! both backends (the roles it starts are the program again, so they know the env), the
//! distributed run equals the local one, and the plain `fulcrum`, which lacks the env, refuses it
//! by name.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use crate::distributed::episode_lines_without_time as episodes;
use crate::{fulcrum, text};

/// The example's binary, built beside the test binary by `cargo test`.
fn example() -> PathBuf {
    let exe = std::env::current_exe().expect("the test binary");
    // target/<profile>/deps/integration-… → target/<profile>/examples/pendulum_swingup
    let profile = exe
        .parent()
        .and_then(Path::parent)
        .expect("the profile directory");
    profile.join("examples").join("pendulum_swingup")
}

fn run_example(args: &[&str]) -> Output {
    Command::new(example())
        .args(args)
        .env("RUST_LOG", "warn")
        .output()
        .expect("the example runs")
}

#[test]
fn a_programs_own_env_trains_on_both_backends_and_plain_fulcrum_refuses_it() {
    let root = tempfile::tempdir().expect("tempdir");
    let (local, distributed) = (root.path().join("local"), root.path().join("distributed"));
    let common = [
        "train",
        "--env",
        "pendulum-swingup",
        "--algo",
        "a2c",
        "--episodes",
        "12",
        "--seed",
        "4",
        "--stop-on-eval",
        "off",
        "--no-tensorboard",
    ];
    for (dir, backend) in [(&local, "local"), (&distributed, "distributed")] {
        let mut args = common.to_vec();
        args.extend([
            "--backend",
            backend,
            "--run-dir",
            dir.to_str().expect("utf-8"),
        ]);
        let out = run_example(&args);
        assert!(out.status.success(), "{backend}: {}", text(&out.stderr));
        assert!(
            text(&out.stdout).contains("a2c on PendulumSwingUp-v0"),
            "{}",
            text(&out.stdout)
        );
        let summary: serde_json::Value = serde_json::from_str(
            &std::fs::read_to_string(dir.join("summary.json")).expect("summary"),
        )
        .expect("JSON");
        assert_eq!(summary["env"], "pendulum-swingup");
        for e in episodes(dir) {
            let r = e["return"].as_f64().expect("a return");
            assert!((-200.0..=0.0).contains(&r), "{backend}: return {r}");
        }
    }
    // Two actor processes stepped the pendulum exactly as the local trainer did.
    assert_eq!(episodes(&local), episodes(&distributed));
    // The program evaluates its own runs; the plain fulcrum cannot read them, and says why.
    let d = distributed.to_str().expect("utf-8");
    let eval = run_example(&["eval", d, "--episodes", "5"]);
    assert!(eval.status.success(), "{}", text(&eval.stderr));
    let plain = fulcrum(&["eval", d]);
    assert_eq!(plain.status.code(), Some(2));
    assert!(
        text(&plain.stderr).contains("unknown env \"pendulum-swingup\""),
        "{}",
        text(&plain.stderr)
    );
    let plain = fulcrum(&["train", "--env", "pendulum-swingup"]);
    assert_eq!(plain.status.code(), Some(2));
    assert!(
        text(&plain.stderr).contains("the envs are cartpole, acrobot, mountaincar"),
        "{}",
        text(&plain.stderr)
    );
    // No picture of an env fulcrum does not ship: refused, naming it.
    let gif = root.path().join("e.gif");
    let render = run_example(&["render", d, "--out", gif.to_str().expect("utf-8")]);
    assert_eq!(render.status.code(), Some(2));
    assert!(
        text(&render.stderr).contains("pendulum-swingup, an env this program registered"),
        "{}",
        text(&render.stderr)
    );
    assert!(!gif.exists());
}
