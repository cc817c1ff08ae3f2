//! A sweep's grid: the points a sweep file describes, each a table of config-file keys.
//!
//! A sweep file is TOML of three parts, each optional:
//! - `[base]`: keys every point has, as a config file writes them (`env`, `algo`, `preset`,
//!   `hidden`, `episodes`, any section);
//! - `[axes]`: keys with a list of values each; the points are every combination of them;
//! - `[[variants]]`: named sets of keys (`name = "..."` beside them), each crossed with the axes.
//!
//! Keys may be nested (`[axes.optim]` then `lr = [...]`) or dotted (`"optim.lr" = [...]`). A
//! point's table is the base, its variant's keys over it, then its axis values; resolving it is
//! [`rundir::config_file`]'s (the preset, then the table), so a bad value is an error naming the
//! field, and the caller names the point. The seeds are not part of a grid: they are the sweep's
//! own (every point runs the same seeds).

use std::collections::BTreeSet;

use anyhow::{Context, bail};

use rundir::config_file::merge;

/// Points of one sweep at most: a grid larger than this is a typo more often than a plan.
pub const MAX_POINTS: usize = 1000;

/// One point of a grid.
#[derive(Debug, Clone, PartialEq)]
pub struct Point {
    /// Its place in the grid, from 1 (variants outermost in the file's order, then the axes in
    /// their keys' order, the last fastest).
    pub index: usize,
    /// The variant's name and each axis's value: `lr-high, optim.lr=0.001, dqn.n_step=3`
    /// (`base` for a grid of no axis and no variant).
    pub label: String,
    /// The config-file keys of the point (nested tables).
    pub table: toml::Table,
}

impl Point {
    /// The point as a config file with which `train --config` runs what the sweep ran: its keys,
    /// and `actors` (the resolved count, unless the point sets it: `train` runs 2 actors when its
    /// file names none, where a sweep's runs have their preset's), its label in a comment.
    pub fn config_file_text(&self, actors: usize) -> anyhow::Result<String> {
        let mut table = self.table.clone();
        if !table.contains_key("actors") {
            table.insert("actors".to_owned(), toml::Value::Integer(actors as i64));
        }
        let keys = toml::to_string(&table).context("writing a sweep point as TOML")?;
        Ok(format!(
            "# sweep point {}: {}\n{keys}",
            self.index, self.label
        ))
    }

    /// A directory name for the point's runs: its label with `,` between the parts and any
    /// character outside `[A-Za-z0-9._=+-]` as `_`; a label too long for a file name is replaced
    /// by a hash of it. The same label always gives the same name, so a sweep run again finds its
    /// runs whatever the order of its points.
    pub fn dir_name(&self) -> String {
        let name: String = self
            .label
            .replace(", ", ",")
            .chars()
            .map(|c| {
                if c.is_ascii_alphanumeric() || "._=+-,".contains(c) {
                    c
                } else {
                    '_'
                }
            })
            .collect();
        if name.len() <= 120 {
            return name;
        }
        format!(
            "point-{:016x}",
            rundir::binfile::fnv1a(self.label.as_bytes())
        )
    }
}

/// A parsed sweep file.
#[derive(Debug, Clone, PartialEq)]
pub struct SweepGrid {
    base: toml::Table,
    /// (dotted key, values), in the keys' order.
    axes: Vec<(String, Vec<toml::Value>)>,
    /// (name, keys).
    variants: Vec<(String, toml::Table)>,
}

impl SweepGrid {
    /// Parses a sweep file's text.
    pub fn parse(text: &str) -> anyhow::Result<Self> {
        let mut file: toml::Table = toml::from_str(text).context("not valid TOML")?;
        let base = match file.remove("base") {
            None => toml::Table::new(),
            Some(toml::Value::Table(t)) => nested(t).context("[base]")?,
            Some(_) => bail!("`base` must be a table of config keys ([base])"),
        };
        let axes = match file.remove("axes") {
            None => Vec::new(),
            Some(toml::Value::Table(t)) => axes_of(t)?,
            Some(_) => bail!("`axes` must be a table of config keys, each with a list of values"),
        };
        let variants = match file.remove("variants") {
            None => Vec::new(),
            Some(toml::Value::Array(list)) => variants_of(list)?,
            Some(_) => bail!("`variants` must be an array of tables ([[variants]])"),
        };
        if let Some(key) = file.keys().next() {
            bail!(
                "unknown key `{key}`: a sweep file has [base], [axes] and [[variants]] (config keys go in [base])"
            );
        }
        let base_keys = leaves(&base, "");
        refuse_the_seed(&base_keys, "[base]")?;
        for (axis, _) in &axes {
            refuse_the_seed(std::slice::from_ref(axis), "[axes]")?;
            if let Some(key) = base_keys.iter().find(|k| overlaps(k, axis)) {
                bail!(
                    "`{axis}` is an axis and [base] sets `{key}`: a key is either the same for every point or an axis"
                );
            }
        }
        for (name, keys) in &variants {
            let keys = leaves(keys, "");
            refuse_the_seed(&keys, &format!("variant `{name}`"))?;
            for (axis, _) in &axes {
                if let Some(key) = keys.iter().find(|k| overlaps(k, axis)) {
                    bail!(
                        "`{axis}` is an axis and variant `{name}` sets `{key}`: a key is either a variant's or an axis"
                    );
                }
            }
        }
        let grid = SweepGrid {
            base,
            axes,
            variants,
        };
        let count = grid.len();
        if count > MAX_POINTS {
            bail!(
                "the grid has {count} points, more than {MAX_POINTS}: split it into several sweeps"
            );
        }
        Ok(grid)
    }

    /// Number of points.
    pub fn len(&self) -> usize {
        let combinations = self
            .axes
            .iter()
            .map(|(_, values)| values.len())
            .fold(1usize, usize::saturating_mul);
        combinations.saturating_mul(self.variants.len().max(1))
    }

    /// Every point, in order.
    pub fn points(&self) -> Vec<Point> {
        let unnamed = [(String::new(), toml::Table::new())];
        let variants: &[(String, toml::Table)] = if self.variants.is_empty() {
            &unnamed
        } else {
            &self.variants
        };
        let combinations: usize = self.axes.iter().map(|(_, v)| v.len()).product();
        let mut points = Vec::with_capacity(self.len());
        for (name, keys) in variants {
            for combination in 0..combinations {
                let mut table = self.base.clone();
                merge(&mut table, keys.clone());
                let mut parts = Vec::new();
                if !name.is_empty() {
                    parts.push(name.clone());
                }
                // The last axis changes fastest.
                let mut rest = combination;
                let mut chosen = Vec::with_capacity(self.axes.len());
                for (key, values) in self.axes.iter().rev() {
                    chosen.push((key, &values[rest % values.len()]));
                    rest /= values.len();
                }
                for (key, value) in chosen.into_iter().rev() {
                    parts.push(format!("{key}={}", show(value)));
                    insert_dotted(&mut table, key, value.clone())
                        .expect("axis keys were checked when the file was parsed");
                }
                let label = if parts.is_empty() {
                    "base".to_owned()
                } else {
                    parts.join(", ")
                };
                points.push(Point {
                    index: points.len() + 1,
                    label,
                    table,
                });
            }
        }
        points
    }
}

/// A value as a label shows it: strings without their quotes.
fn show(value: &toml::Value) -> String {
    match value {
        toml::Value::String(s) => s.clone(),
        other => other.to_string(),
    }
}

/// `a.b` and `a.b.c` overlap (one sets what the other is in); `a.b` and `a.bc` do not.
fn overlaps(a: &str, b: &str) -> bool {
    let within = |long: &str, short: &str| {
        long.strip_prefix(short)
            .is_some_and(|rest| rest.is_empty() || rest.starts_with('.'))
    };
    within(a, b) || within(b, a)
}

fn refuse_the_seed(keys: &[String], part: &str) -> anyhow::Result<()> {
    if keys.iter().any(|k| k == "seed") {
        bail!(
            "{part} sets `seed`: a sweep's seeds are its own (--seeds, --seed-base), the same for every point"
        );
    }
    Ok(())
}

/// The dotted paths of a table's values (a table is walked into; any other value, arrays
/// included, is a leaf).
fn leaves(table: &toml::Table, prefix: &str) -> Vec<String> {
    let mut out = Vec::new();
    for (key, value) in table {
        let path = if prefix.is_empty() {
            key.clone()
        } else {
            format!("{prefix}.{key}")
        };
        match value {
            toml::Value::Table(t) => out.extend(leaves(t, &path)),
            _ => out.push(path),
        }
    }
    out
}

/// The table with its dotted keys (`"optim.lr" = ...`) made nested (`optim = { lr = ... }`).
fn nested(table: toml::Table) -> anyhow::Result<toml::Table> {
    let mut out = toml::Table::new();
    for (key, value) in table {
        let value = match value {
            toml::Value::Table(t) => toml::Value::Table(nested(t)?),
            other => other,
        };
        match value {
            toml::Value::Table(t) if !key.contains('.') => {
                let mut wrapped = toml::Table::new();
                wrapped.insert(key, toml::Value::Table(t));
                merge(&mut out, wrapped);
            }
            value => insert_dotted(&mut out, &key, value)?,
        }
    }
    Ok(out)
}

fn check_key(key: &str) -> anyhow::Result<()> {
    if key.split('.').any(str::is_empty) {
        bail!("`{key}` is not a config key (an empty part between dots)");
    }
    Ok(())
}

/// Sets `a.b.c` in `table`, making the tables on the way; refuses a path through a value that is
/// not a table.
fn insert_dotted(table: &mut toml::Table, key: &str, value: toml::Value) -> anyhow::Result<()> {
    check_key(key)?;
    let mut parts: Vec<&str> = key.split('.').collect();
    let last = parts.pop().expect("split gives at least one part");
    let mut at = table;
    for (i, part) in parts.iter().enumerate() {
        let entry = at
            .entry((*part).to_owned())
            .or_insert_with(|| toml::Value::Table(toml::Table::new()));
        at = match entry {
            toml::Value::Table(t) => t,
            _ => bail!(
                "`{key}`: `{}` is a value, not a table of keys",
                parts[..=i].join(".")
            ),
        };
    }
    match (at.get_mut(last), value) {
        (Some(toml::Value::Table(existing)), toml::Value::Table(new)) => merge(existing, new),
        (_, value) => {
            at.insert(last.to_owned(), value);
        }
    }
    Ok(())
}

fn axes_of(table: toml::Table) -> anyhow::Result<Vec<(String, Vec<toml::Value>)>> {
    // In their keys' order: toml's tables are sorted (its `preserve_order` feature is off).
    let mut axes = Vec::new();
    collect_axes(table, "", &mut axes)?;
    if axes.is_empty() {
        bail!("[axes] has no key: give each axis a list of values, or leave [axes] out");
    }
    let mut seen = BTreeSet::new();
    for (key, _) in &axes {
        check_key(key)?;
        if !seen.insert(key.clone()) {
            bail!("axis `{key}` is given twice");
        }
    }
    for (i, (a, _)) in axes.iter().enumerate() {
        if let Some((b, _)) = axes[i + 1..].iter().find(|(b, _)| overlaps(a, b)) {
            bail!("axes `{a}` and `{b}` overlap: one sets what the other is in");
        }
    }
    Ok(axes)
}

fn collect_axes(
    table: toml::Table,
    prefix: &str,
    out: &mut Vec<(String, Vec<toml::Value>)>,
) -> anyhow::Result<()> {
    for (key, value) in table {
        let path = if prefix.is_empty() {
            key
        } else {
            format!("{prefix}.{key}")
        };
        match value {
            toml::Value::Table(t) => collect_axes(t, &path, out)?,
            toml::Value::Array(values) => {
                if values.is_empty() {
                    bail!("axis `{path}` has no values");
                }
                let mut shown = BTreeSet::new();
                for v in &values {
                    if !shown.insert(show(v)) {
                        bail!("axis `{path}` has the value {} twice", show(v));
                    }
                }
                out.push((path, values));
            }
            other => bail!(
                "axis `{path}` is {} {other}, not a list of values (write `{path} = [{other}]`, or put it in [base])",
                other.type_str()
            ),
        }
    }
    Ok(())
}

fn variants_of(list: Vec<toml::Value>) -> anyhow::Result<Vec<(String, toml::Table)>> {
    let mut variants: Vec<(String, toml::Table)> = Vec::new();
    for (i, value) in list.into_iter().enumerate() {
        let toml::Value::Table(mut table) = value else {
            bail!("variant {} is not a table ([[variants]])", i + 1);
        };
        let name = match table.remove("name") {
            Some(toml::Value::String(name)) => name,
            Some(other) => bail!(
                "variant {}: `name` must be a string, not {}",
                i + 1,
                other.type_str()
            ),
            None => bail!(
                "variant {} has no `name` (it names the variant's rows)",
                i + 1
            ),
        };
        if name.is_empty()
            || !name
                .chars()
                .all(|c| c.is_ascii_alphanumeric() || "._-".contains(c))
        {
            bail!(
                "variant name {name:?}: use letters, digits, `.`, `_` and `-` (it is part of directory names)"
            );
        }
        if variants.iter().any(|(n, _)| *n == name) {
            bail!("variant name `{name}` is given twice");
        }
        let keys = nested(table).with_context(|| format!("variant `{name}`"))?;
        variants.push((name, keys));
    }
    if variants.is_empty() {
        bail!("[[variants]] is empty: leave it out for a grid of the axes alone");
    }
    Ok(variants)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn labels(text: &str) -> Vec<String> {
        SweepGrid::parse(text)
            .expect("valid")
            .points()
            .into_iter()
            .map(|p| p.label)
            .collect()
    }

    #[test]
    fn points_are_every_combination_of_the_axes_for_each_variant() {
        let text = "[base]\nalgo = \"ddqn\"\n[axes]\n\"optim.lr\" = [0.001, 0.002]\n[axes.dqn]\nn_step = [1, 3]\n\n[[variants]]\nname = \"small\"\ndqn.batch_size = 32\n[[variants]]\nname = \"large\"\n\"dqn.batch_size\" = 128\n";
        let grid = SweepGrid::parse(text).expect("valid");
        assert_eq!(grid.len(), 8);
        let points = grid.points();
        let got: Vec<&str> = points.iter().map(|p| p.label.as_str()).collect();
        // Axes in key order (dqn.n_step before optim.lr), the last fastest; variants outermost.
        assert_eq!(
            got,
            [
                "small, dqn.n_step=1, optim.lr=0.001",
                "small, dqn.n_step=1, optim.lr=0.002",
                "small, dqn.n_step=3, optim.lr=0.001",
                "small, dqn.n_step=3, optim.lr=0.002",
                "large, dqn.n_step=1, optim.lr=0.001",
                "large, dqn.n_step=1, optim.lr=0.002",
                "large, dqn.n_step=3, optim.lr=0.001",
                "large, dqn.n_step=3, optim.lr=0.002",
            ]
        );
        assert_eq!(
            points.iter().map(|p| p.index).collect::<Vec<_>>(),
            (1..=8).collect::<Vec<_>>()
        );
        let p = &points[6];
        assert_eq!(p.table["algo"].as_str(), Some("ddqn"));
        assert_eq!(p.table["dqn"]["batch_size"].as_integer(), Some(128));
        assert_eq!(p.table["dqn"]["n_step"].as_integer(), Some(3));
        assert_eq!(p.table["optim"]["lr"].as_float(), Some(0.001));
        assert_eq!(p.dir_name(), "large,dqn.n_step=3,optim.lr=0.001");
    }

    #[test]
    fn a_grid_of_its_base_alone_is_one_point() {
        assert_eq!(labels("[base]\nalgo = \"a2c\"\n"), ["base"]);
        assert_eq!(labels(""), ["base"]);
        let named = labels("[[variants]]\nname = \"a\"\n[[variants]]\nname = \"b\"\nhidden = 64\n");
        assert_eq!(named, ["a", "b"]);
    }

    #[test]
    fn a_variant_overrides_the_base_key_by_key() {
        let text = "[base.optim]\nlr = 0.001\nlr_decay = { final_fraction = 0.1, learner_steps = 100 }\n[[variants]]\nname = \"v\"\n\"optim.lr_decay.learner_steps\" = 50\n";
        let point = &SweepGrid::parse(text).expect("valid").points()[0];
        let optim = point.table["optim"].as_table().expect("table");
        assert_eq!(optim["lr"].as_float(), Some(0.001));
        assert_eq!(
            optim["lr_decay"]["final_fraction"].as_float(),
            Some(0.1),
            "kept"
        );
        assert_eq!(optim["lr_decay"]["learner_steps"].as_integer(), Some(50));
    }

    #[test]
    fn long_labels_get_a_stable_hashed_directory_name() {
        let values: Vec<String> = (0..3)
            .map(|i| format!("\"{}{i}\"", "x".repeat(130)))
            .collect();
        let text = format!(
            "[axes]\nenv_tag = [{}]\nother = [\"a b/c\"]\n",
            values.join(", ")
        );
        let points = SweepGrid::parse(&text).expect("valid").points();
        let names: BTreeSet<String> = points.iter().map(Point::dir_name).collect();
        assert_eq!(names.len(), 3);
        assert!(
            names
                .iter()
                .all(|n| n.starts_with("point-") && n.len() == 22),
            "{names:?}"
        );
        assert_eq!(points[0].dir_name(), points[0].clone().dir_name());
        let short = &SweepGrid::parse("[axes]\ntag = [\"a b/c\"]\n")
            .expect("valid")
            .points()[0];
        assert_eq!(short.dir_name(), "tag=a_b_c");
    }

    #[test]
    fn bad_sweep_files_are_refused_naming_the_problem() {
        let cases = [
            ("not toml at all", "TOML"),
            ("algo = \"dqn\"\n", "unknown key `algo`"),
            ("base = 3\n", "`base` must be a table"),
            (
                "[axes]\n\"optim.lr\" = []\n",
                "axis `optim.lr` has no values",
            ),
            ("[axes]\n\"optim.lr\" = 0.001\n", "not a list of values"),
            ("[axes]\nlr = [1, 1]\n", "the value 1 twice"),
            ("[axes]\n", "[axes] has no key"),
            ("[axes]\nseed = [1, 2]\n", "sets `seed`"),
            ("[base]\nseed = 3\n", "sets `seed`"),
            ("[[variants]]\nname = \"a\"\nseed = 3\n", "sets `seed`"),
            (
                "[base.optim]\nlr = 0.1\n[axes]\n\"optim.lr\" = [0.1, 0.2]\n",
                "`optim.lr` is an axis and [base] sets `optim.lr`",
            ),
            (
                "[base]\noptim = 3\n[axes]\n\"optim.lr\" = [0.1]\n",
                "[base] sets `optim`",
            ),
            (
                "[axes]\n\"optim.lr\" = [0.1]\n[[variants]]\nname = \"v\"\noptim.lr = 0.2\n",
                "variant `v` sets `optim.lr`",
            ),
            (
                "[axes]\n\"optim\" = [{ lr = 0.1 }]\n\"optim.lr\" = [0.2]\n",
                "overlap",
            ),
            ("[axes]\n\"optim..lr\" = [0.1]\n", "an empty part"),
            ("[[variants]]\nhidden = 3\n", "has no `name`"),
            ("[[variants]]\nname = 3\n", "`name` must be a string"),
            ("[[variants]]\nname = \"a b\"\n", "variant name \"a b\""),
            (
                "[[variants]]\nname = \"a\"\n[[variants]]\nname = \"a\"\n",
                "`a` is given twice",
            ),
            ("variants = 3\n", "array of tables"),
            (
                "[base]\n\"dqn\" = 1\n\"dqn.n_step\" = 3\n",
                "`dqn` is a value, not a table",
            ),
        ];
        for (text, needle) in cases {
            let err = SweepGrid::parse(text).expect_err(text);
            let message = format!("{err:#}");
            assert!(message.contains(needle), "{text:?}: {message}");
        }
        let axes: Vec<String> = (0..4)
            .map(|i| {
                format!(
                    "a{i} = [{}]",
                    (0..6).map(|v| v.to_string()).collect::<Vec<_>>().join(", ")
                )
            })
            .collect();
        let big = format!("[axes]\n{}\n", axes.join("\n"));
        let err = SweepGrid::parse(&big).expect_err("1296 points");
        assert!(format!("{err:#}").contains("1296 points"), "{err:#}");
    }

    #[test]
    fn the_shipped_sweep_files_parse_and_every_point_resolves() {
        let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../deploy/sweeps");
        let mut files = 0;
        for entry in std::fs::read_dir(&dir).expect("deploy/sweeps") {
            let path = entry.expect("entry").path();
            let text = std::fs::read_to_string(&path).expect("read");
            let grid =
                SweepGrid::parse(&text).unwrap_or_else(|e| panic!("{}: {e:#}", path.display()));
            for point in grid.points() {
                rundir::config_file::resolve_table(point.table, &Default::default())
                    .unwrap_or_else(|e| panic!("{} {}: {e:#}", path.display(), point.label));
            }
            files += 1;
        }
        assert!(files >= 7, "{files} sweep files");
    }

    #[test]
    fn dotted_and_nested_keys_overlap_only_on_whole_parts() {
        assert!(overlaps("optim.lr", "optim"));
        assert!(overlaps("optim", "optim.lr"));
        assert!(overlaps("optim.lr", "optim.lr"));
        assert!(!overlaps("optim.lr", "optim.lr_decay"));
        assert!(!overlaps("dqn", "dqn2"));
    }
}
