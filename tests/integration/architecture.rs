//! ARCHITECTURE.md §2 checked against the code: its dependency table equals `cargo metadata`'s
//! workspace edges, crate by crate (code and tests apart); no forbidden edge exists; no declared
//! dependency goes unused; and no crate's modules import each other in a circle.
//!
//! Forbidden: `nn`/`envs`/`runfiles` -> any workspace crate; `interop` -> any but `nn`;
//! `rl -> ipc, rundir`; `rundir -> ipc, roles, launch`; `ipc -> rl, nn`; tokio in any package
//! but `launch`; zenoh (which brings its own tokio runtimes) in any package but `bridge`; `bench`
//! and `bridge` in any package but the command line (`cli`) and the root; `properties` (test
//! code) and `cli` in any but the root.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::Command;

/// Package name -> names of its declared (normal, build and dev) dependencies.
type Graph = BTreeMap<String, Vec<String>>;

/// Package name -> the directories its code lives in.
type Sources = BTreeMap<String, Vec<PathBuf>>;

fn forbidden_edges(graph: &Graph) -> Vec<String> {
    let members: Vec<&str> = graph.keys().map(String::as_str).collect();
    let mut problems = Vec::new();
    for (package, deps) in graph {
        for dep in deps {
            let is_member = members.contains(&dep.as_str());
            let forbidden = match (package.as_str(), dep.as_str()) {
                ("nn" | "envs" | "runfiles", _) if is_member => true,
                ("interop", d) if is_member && d != "nn" => true,
                ("rl", "ipc" | "rundir") => true,
                ("rundir", "ipc" | "roles" | "launch") => true,
                ("ipc", "rl" | "nn") => true,
                (p, "tokio") if p != "launch" => true,
                (p, "zenoh") if p != "bridge" => true,
                (p, "bench" | "bridge") if p != "fulcrum" && p != "cli" => true,
                (p, "properties" | "cli") if p != "fulcrum" => true,
                _ => false,
            };
            if forbidden {
                problems.push(format!("{package} -> {dep}"));
            }
        }
    }
    problems
}

/// The edges of `graph` whose dependency no source file of the package names (as `dep::` or
/// `use dep`, with `-` read as `_`).
fn unused_edges(graph: &Graph, code: impl Fn(&str) -> String) -> Vec<String> {
    let mut problems = Vec::new();
    for (package, deps) in graph {
        let text = code(package);
        for dep in deps {
            let ident = dep.replace('-', "_");
            if !text.contains(&format!("{ident}::")) && !text.contains(&format!("use {ident}")) {
                problems.push(format!("{package} -> {dep}"));
            }
        }
    }
    problems
}

/// Every `.rs` file below `dir`, concatenated.
fn rust_text(dir: &Path, out: &mut String) {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return;
    };
    for entry in entries.flatten() {
        let path = entry.path();
        if path.is_dir() {
            rust_text(&path, out);
        } else if path.extension().is_some_and(|e| e == "rs") {
            out.push_str(&std::fs::read_to_string(&path).unwrap_or_default());
        }
    }
}

/// `cargo metadata` of the workspace (its own packages only), as JSON.
fn metadata() -> serde_json::Value {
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
    serde_json::from_slice(&output.stdout).expect("cargo metadata prints JSON")
}

fn workspace_metadata() -> (Graph, Sources) {
    let metadata = metadata();
    let packages = metadata["packages"].as_array().expect("packages array");
    let mut graph = Graph::new();
    let mut sources = Sources::new();
    for p in packages {
        let name = p["name"].as_str().expect("package name").to_owned();
        let deps = p["dependencies"]
            .as_array()
            .expect("dependencies array")
            .iter()
            .map(|d| d["name"].as_str().expect("dependency name").to_owned())
            .collect();
        let dir = Path::new(p["manifest_path"].as_str().expect("manifest path"))
            .parent()
            .expect("a manifest's directory")
            .to_owned();
        // The root package's code is its binaries, tests and examples; crates/ holds the other packages.
        let dirs = if name == "fulcrum" {
            vec![
                dir.join("bin"),
                dir.join("tests/integration"),
                dir.join("examples"),
            ]
        } else {
            vec![dir]
        };
        graph.insert(name.clone(), deps);
        sources.insert(name, dirs);
    }
    (graph, sources)
}

#[test]
fn workspace_has_no_forbidden_dependency_edge() {
    let (graph, _) = workspace_metadata();
    for crate_name in [
        "fulcrum",
        "envs",
        "nn",
        "interop",
        "rl",
        "ipc",
        "roles",
        "launch",
        "report",
        "runfiles",
        "rundir",
        "bench",
        "properties",
        "cli",
        "bridge",
    ] {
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
        ("envs", &["serde"]),
        ("nn", &["nalgebra"]),
        ("rl", &["nn", "envs"]),
        ("ipc", &["iceoryx2"]),
        ("roles", &["rl", "ipc", "rundir"]),
        ("rundir", &["rl", "nn", "interop"]),
        ("launch", &["roles", "tokio"]),
        ("interop", &["nn", "crc32c"]),
        ("bridge", &["roles", "zenoh"]),
    ]);
    assert!(forbidden_edges(&allowed).is_empty());
    for (package, dep) in [
        ("nn", "envs"),
        ("envs", "nn"),
        ("rl", "ipc"),
        ("ipc", "rl"),
        ("ipc", "nn"),
        ("roles", "tokio"),
        ("roles", "bench"),
        ("launch", "bench"),
        ("roles", "properties"),
        ("interop", "rl"),
        ("interop", "roles"),
        ("roles", "zenoh"),
        ("ipc", "zenoh"),
        ("launch", "bridge"),
        ("roles", "bridge"),
        ("rundir", "ipc"),
        ("rundir", "roles"),
        ("rl", "rundir"),
    ] {
        let mut bad = allowed.clone();
        bad.get_mut(package).expect("package").push(dep.to_owned());
        assert_eq!(forbidden_edges(&bad), [format!("{package} -> {dep}")]);
    }
}

#[test]
fn every_declared_dependency_is_used() {
    let (graph, sources) = workspace_metadata();
    let problems = unused_edges(&graph, |package| {
        let mut text = String::new();
        for dir in &sources[package] {
            rust_text(dir, &mut text);
        }
        text
    });
    assert!(
        problems.is_empty(),
        "dependencies declared but not used: {problems:?}"
    );
}

#[test]
fn the_unused_rule_catches_an_edge_no_code_names() {
    let graph: Graph = [(
        "launch".to_owned(),
        vec!["roles".to_owned(), "rl".to_owned()],
    )]
    .into();
    let code = |_: &str| "use roles::role::RunContext;\nlet x = tokio_util::x();".to_owned();
    assert_eq!(unused_edges(&graph, code), ["launch -> rl"]);
    let graph: Graph = [("p".to_owned(), vec!["tiny-skia".to_owned()])].into();
    assert!(unused_edges(&graph, |_| "tiny_skia::Pixmap".to_owned()).is_empty());
}

#[test]
fn the_documents_cite_only_documents_that_exist() {
    // The README once cited a design document the repository did not have.
    let root = crate::repo_root();
    let docs = [
        "README.md",
        "ARCHITECTURE.md",
        "deploy/README.md",
        "tests/fuzz/README.md",
        "tests/data/README.md",
        "docs/across-hosts.md",
        "docs/commands.md",
        "docs/config.md",
        "docs/paper-preset.md",
        "docs/results.md",
        "docs/trust.md",
        "docs/tuning.md",
    ];
    // Files the commands write, named in the documents as outputs.
    let outputs = ["table.md", "OUT/sweep.md"];
    let mut missing = Vec::new();
    for doc in docs {
        let path = root.join(doc);
        let text = std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{doc}: {e}"));
        let dir = path.parent().expect("a document's directory").to_path_buf();
        for word in text.split(|c: char| !(c.is_ascii_alphanumeric() || "_./-".contains(c))) {
            let name = word.trim_end_matches('.');
            if !name.ends_with(".md") || outputs.contains(&name) || name.starts_with("../") {
                continue;
            }
            if !root.join(name).exists() && !dir.join(name).exists() {
                missing.push(format!("{doc} cites {name}"));
            }
        }
    }
    assert!(
        missing.is_empty(),
        "documents that do not exist: {missing:?}"
    );
}

/// A crate's top-level modules -> the other top-level modules its code names (`crate::m`, or
/// `super::m` one level down), comments and unit tests (a file's `#[cfg(test)]` tail) left out:
/// doc links and test helpers are no imports.
type ModuleGraph = BTreeMap<String, std::collections::BTreeSet<String>>;

/// The module graph of the crate whose sources are in `src`.
fn module_graph(src: &Path) -> ModuleGraph {
    fn files(dir: &Path, out: &mut Vec<PathBuf>) {
        for entry in std::fs::read_dir(dir).into_iter().flatten().flatten() {
            let path = entry.path();
            if path.is_dir() {
                files(&path, out);
            } else if path.extension().is_some_and(|e| e == "rs") {
                out.push(path);
            }
        }
    }
    let mut paths = Vec::new();
    files(src, &mut paths);
    // A file's top-level module, and whether `super::` in it is the crate root.
    let place = |path: &Path| -> Option<(String, bool)> {
        let rel = path.strip_prefix(src).ok()?;
        let parts: Vec<&str> = rel.iter().filter_map(|p| p.to_str()).collect();
        match parts.as_slice() {
            ["lib.rs" | "main.rs"] => None,
            [file] => Some((file.trim_end_matches(".rs").to_owned(), true)),
            [dir, "mod.rs"] => Some(((*dir).to_owned(), true)),
            [dir, ..] => Some(((*dir).to_owned(), false)),
            [] => None,
        }
    };
    let mut graph = ModuleGraph::new();
    for path in &paths {
        if let Some((module, _)) = place(path) {
            graph.entry(module).or_default();
        }
    }
    let modules: Vec<String> = graph.keys().cloned().collect();
    for path in &paths {
        let Some((module, super_is_root)) = place(path) else {
            continue;
        };
        let text = std::fs::read_to_string(path).unwrap_or_default();
        let code = text.split("#[cfg(test)]").next().unwrap_or_default();
        let text: String = code
            .lines()
            .filter(|l| !l.trim_start().starts_with("//"))
            .collect::<Vec<_>>()
            .join("\n");
        let mut named = Vec::new();
        let mut prefixes = vec!["crate::"];
        if super_is_root {
            prefixes.push("super::");
        }
        for prefix in prefixes {
            for (at, _) in text.match_indices(prefix) {
                if prefix == "crate::" && text[..at].ends_with('$') {
                    continue; // a macro's `$crate::`: the crate the macro is expanded in
                }
                named.extend(paths_after(&text[at + prefix.len()..]));
            }
        }
        for name in named {
            if name != module && modules.contains(&name) {
                graph.get_mut(&module).expect("a module").insert(name);
            }
        }
    }
    graph
}

/// The first segments a path names after `crate::`: `a` in `a::B`, `a` and `b` in `{a::X, b}`.
fn paths_after(rest: &str) -> Vec<String> {
    let ident = |s: &str| -> String {
        s.chars()
            .take_while(|c| c.is_ascii_alphanumeric() || *c == '_')
            .collect()
    };
    let Some(group) = rest.strip_prefix('{') else {
        return vec![ident(rest)];
    };
    let mut names = Vec::new();
    let mut depth = 0usize;
    let mut item_start = true;
    for (i, c) in group.char_indices() {
        match c {
            '{' => depth += 1,
            '}' if depth == 0 => break,
            '}' => depth -= 1,
            ',' if depth == 0 => item_start = true,
            c if item_start && !c.is_whitespace() => {
                names.push(ident(&group[i..]));
                item_start = false;
            }
            _ => {}
        }
    }
    names
}

/// The import circles of `graph`: each as its modules in order, starting at the smallest name.
fn import_circles(graph: &ModuleGraph) -> Vec<Vec<String>> {
    fn visit(
        graph: &ModuleGraph,
        node: &str,
        path: &mut Vec<String>,
        done: &mut std::collections::BTreeSet<String>,
        circles: &mut Vec<Vec<String>>,
    ) {
        if let Some(at) = path.iter().position(|p| p == node) {
            let mut circle = path[at..].to_vec();
            let start = (0..circle.len())
                .min_by_key(|&i| &circle[i])
                .expect("a circle has a module");
            circle.rotate_left(start);
            if !circles.contains(&circle) {
                circles.push(circle);
            }
            return;
        }
        if done.contains(node) {
            return;
        }
        path.push(node.to_owned());
        for next in &graph[node] {
            visit(graph, next, path, done, circles);
        }
        path.pop();
        done.insert(node.to_owned());
    }
    let mut circles = Vec::new();
    let mut done = std::collections::BTreeSet::new();
    for node in graph.keys() {
        visit(graph, node, &mut Vec::new(), &mut done, &mut circles);
    }
    circles
}

#[test]
fn no_crate_has_an_import_circle() {
    let (_, sources) = workspace_metadata();
    let mut problems = Vec::new();
    for (package, dirs) in &sources {
        for dir in dirs {
            let src = if package == "fulcrum" {
                dir.clone()
            } else {
                dir.join("src")
            };
            for circle in import_circles(&module_graph(&src)) {
                problems.push(format!("{package}: {}", circle.join(" -> ")));
            }
        }
    }
    // FIXME: `envs::register` returns an `EnvKind`, and `EnvKind` dispatches to the registry's
    // table. The env interface is reshaped for envs with parameters and widths of their own
    // (issue 33, item 7); the registry's table goes below `kind` then, and this line goes.
    let known = ["envs: kind -> registry"];
    assert_eq!(problems, known, "import circles");
}

#[test]
fn the_circle_rule_reads_paths_and_finds_each_circle() {
    assert_eq!(paths_after("run_log::RunLog;"), ["run_log"]);
    assert_eq!(
        paths_after("{role::{Role, RunContext}, wire, patience::Patience};"),
        ["role", "wire", "patience"]
    );
    let graph = |edges: &[(&str, &[&str])]| -> ModuleGraph {
        edges
            .iter()
            .map(|(m, to)| (m.to_string(), to.iter().map(|t| t.to_string()).collect()))
            .collect()
    };
    let tree = graph(&[("a", &["b", "c"]), ("b", &["c"]), ("c", &[])]);
    assert!(import_circles(&tree).is_empty());
    let circled = graph(&[("a", &["b"]), ("b", &["c"]), ("c", &["a"]), ("d", &["d"])]);
    assert_eq!(
        import_circles(&circled),
        [vec!["a", "b", "c"], vec!["d"]]
            .map(|c| c.iter().map(|s| s.to_string()).collect::<Vec<_>>())
    );
}

/// Package name -> (its code's workspace dependencies, its tests' further ones).
type Edges = BTreeMap<
    String,
    (
        std::collections::BTreeSet<String>,
        std::collections::BTreeSet<String>,
    ),
>;

/// The workspace's edges as `cargo metadata` has them.
fn metadata_edges() -> Edges {
    let metadata = metadata();
    let packages = metadata["packages"].as_array().expect("packages array");
    let members: Vec<&str> = packages
        .iter()
        .map(|p| p["name"].as_str().expect("package name"))
        .collect();
    let mut edges = Edges::new();
    for p in packages {
        let (mut code, mut tests) = (
            std::collections::BTreeSet::new(),
            std::collections::BTreeSet::new(),
        );
        for d in p["dependencies"].as_array().expect("dependencies array") {
            let name = d["name"].as_str().expect("dependency name");
            if !members.contains(&name) {
                continue;
            }
            if d["kind"].as_str() == Some("dev") {
                tests.insert(name.to_owned());
            } else {
                code.insert(name.to_owned());
            }
        }
        let tests = tests.difference(&code).cloned().collect();
        edges.insert(
            p["name"].as_str().expect("package name").to_owned(),
            (code, tests),
        );
    }
    edges
}

/// The edges ARCHITECTURE.md §2's dependency table draws: the rows after its marker line, each
/// `| \`crate\` ... | \`dep\` \`dep\` ... | \`test dep\` ... |`.
fn documented_edges(text: &str) -> Edges {
    let ticked = |cell: &str| -> std::collections::BTreeSet<String> {
        cell.split('`')
            .skip(1)
            .step_by(2)
            .map(str::to_owned)
            .collect()
    };
    let mut edges = Edges::new();
    let Some((_, table)) = text.split_once(DEPENDENCY_TABLE) else {
        return edges;
    };
    for line in table.lines().skip_while(|l| !l.starts_with('|')) {
        if !line.starts_with('|') {
            break;
        }
        let cells: Vec<&str> = line.split('|').collect();
        let Some(name) = cells.get(1).and_then(|c| ticked(c).into_iter().next()) else {
            continue; // the header and its rule
        };
        let code = cells.get(2).map_or_else(Default::default, |c| ticked(c));
        let tests = cells.get(3).map_or_else(Default::default, |c| ticked(c));
        edges.insert(name, (code, tests));
    }
    edges
}

/// The line above ARCHITECTURE.md's dependency table.
const DEPENDENCY_TABLE: &str = "<!-- the dependency table: checked against `cargo metadata` -->";

#[test]
fn the_architecture_draws_exactly_the_workspace_edges() {
    let text = std::fs::read_to_string(crate::repo_root().join("ARCHITECTURE.md"))
        .expect("ARCHITECTURE.md");
    let documented = documented_edges(&text);
    assert!(
        !documented.is_empty(),
        "ARCHITECTURE.md has no dependency table"
    );
    let actual = metadata_edges();
    let mut problems = Vec::new();
    for (package, (code, tests)) in &actual {
        match documented.get(package) {
            None => problems.push(format!("{package}: not in the table")),
            Some((doc_code, doc_tests)) => {
                if doc_code != code {
                    problems.push(format!(
                        "{package}: the table says {doc_code:?}, cargo {code:?}"
                    ));
                }
                if doc_tests != tests {
                    problems.push(format!(
                        "{package}'s tests: the table says {doc_tests:?}, cargo {tests:?}"
                    ));
                }
            }
        }
    }
    for package in documented.keys().filter(|p| !actual.contains_key(*p)) {
        problems.push(format!("{package}: in the table, not in the workspace"));
    }
    assert!(
        problems.is_empty(),
        "ARCHITECTURE.md §2 drifted: {problems:#?}"
    );
}

#[test]
fn the_table_reader_reads_rows_until_the_table_ends() {
    let text = format!(
        "intro `x`\n{DEPENDENCY_TABLE}\n\n| crate | on | tests |\n|---|---|---|\n| `a` | — | |\n| `b` (the root) | `a` | `c` `d` |\n\nafter `z` |\n"
    );
    let edges = documented_edges(&text);
    let set = |names: &[&str]| names.iter().map(|n| n.to_string()).collect();
    assert_eq!(edges.len(), 2);
    assert_eq!(edges["a"], (set(&[]), set(&[])));
    assert_eq!(edges["b"], (set(&["a"]), set(&["c", "d"])));
}
