//! The dependency arrows of DESIGN.md §1, checked on `cargo metadata`.
//!
//! Allowed: `rl -> nn, cartpole`; `roles -> rl, ipc`; `launch -> roles`; root -> roles, launch,
//! report. Forbidden: `nn`/`cartpole` -> any workspace crate; `rl -> ipc`; `ipc -> rl, nn`; tokio in
//! any package but `launch`.

use std::collections::BTreeMap;
use std::process::Command;

/// Package name -> names of its declared (normal, build and dev) dependencies.
type Graph = BTreeMap<String, Vec<String>>;

fn forbidden_edges(graph: &Graph) -> Vec<String> {
    let members: Vec<&str> = graph.keys().map(String::as_str).collect();
    let mut problems = Vec::new();
    for (package, deps) in graph {
        for dep in deps {
            let is_member = members.contains(&dep.as_str());
            let forbidden = match (package.as_str(), dep.as_str()) {
                ("nn" | "cartpole", _) if is_member => true,
                ("rl", "ipc") => true,
                ("ipc", "rl" | "nn") => true,
                (p, "tokio") if p != "launch" => true,
                _ => false,
            };
            if forbidden {
                problems.push(format!("{package} -> {dep}"));
            }
        }
    }
    problems
}

fn workspace_graph() -> Graph {
    let output = Command::new(env!("CARGO"))
        .args([
            "metadata",
            "--format-version",
            "1",
            "--no-deps",
            "--offline",
        ])
        .current_dir(super::repo_root())
        .output()
        .expect("cargo metadata runs");
    assert!(
        output.status.success(),
        "cargo metadata failed: {}",
        String::from_utf8_lossy(&output.stderr)
    );
    let metadata: serde_json::Value =
        serde_json::from_slice(&output.stdout).expect("cargo metadata prints JSON");
    let packages = metadata["packages"].as_array().expect("packages array");
    packages
        .iter()
        .map(|p| {
            let name = p["name"].as_str().expect("package name").to_owned();
            let deps = p["dependencies"]
                .as_array()
                .expect("dependencies array")
                .iter()
                .map(|d| d["name"].as_str().expect("dependency name").to_owned())
                .collect();
            (name, deps)
        })
        .collect()
}

#[test]
fn workspace_has_no_forbidden_dependency_edge() {
    let graph = workspace_graph();
    for crate_name in ["fulcrum", "cartpole", "nn", "rl", "ipc", "roles", "report"] {
        assert!(
            graph.contains_key(crate_name),
            "{crate_name} is a workspace member"
        );
    }
    let problems = forbidden_edges(&graph);
    assert!(
        problems.is_empty(),
        "forbidden dependency edges: {problems:?}"
    );
}

#[test]
fn the_rule_catches_each_forbidden_edge() {
    let graph = |pairs: &[(&str, &[&str])]| -> Graph {
        pairs
            .iter()
            .map(|(p, deps)| (p.to_string(), deps.iter().map(|d| d.to_string()).collect()))
            .collect()
    };
    let allowed = graph(&[
        ("cartpole", &["serde"]),
        ("nn", &["nalgebra"]),
        ("rl", &["nn", "cartpole"]),
        ("ipc", &["iceoryx2"]),
        ("roles", &["rl", "ipc"]),
        ("launch", &["roles", "tokio"]),
    ]);
    assert!(forbidden_edges(&allowed).is_empty());
    for (package, dep) in [
        ("nn", "cartpole"),
        ("cartpole", "nn"),
        ("rl", "ipc"),
        ("ipc", "rl"),
        ("ipc", "nn"),
        ("roles", "tokio"),
    ] {
        let mut bad = allowed.clone();
        bad.get_mut(package).expect("package").push(dep.to_owned());
        assert_eq!(forbidden_edges(&bad), [format!("{package} -> {dep}")]);
    }
}
