//! The config keys a user can set, each with its meaning, read from the definitions themselves.
//!
//! Every key of a config file is a field of `rl::config`'s structs, and its meaning is that
//! field's doc comment. This module reads the source of `rl::config` ([`rl::config::SOURCE`])
//! and walks its types from [`rl::Config`] down: a struct field is a key (a struct-typed one a
//! table of keys), a `kind`-tagged enum a table whose `kind` picks a variant and whose other keys
//! are that variant's fields. So the reference (`fulcrum config --reference`, `docs/config.md`)
//! and the comments of an explained config (`fulcrum config`) cannot drift from the code: a field
//! added is a key documented, and a test checks that every key any preset writes is in it.

use std::collections::BTreeMap;

/// A type of `rl::config`, as its source defines it.
#[derive(Debug, Clone, PartialEq)]
enum Shape {
    /// A struct: its fields are keys.
    Struct(Vec<Field>),
    /// An enum of unit variants: a value, one of them.
    Values(Vec<Variant>),
    /// A `kind`-tagged enum: a table, its `kind` one of the variants, its other keys theirs.
    Tagged(Vec<Variant>),
}

#[derive(Debug, Clone, PartialEq)]
struct Field {
    /// The key (the field's name).
    name: String,
    doc: String,
    /// The field's type with any `Option<…>` taken off.
    ty: String,
    optional: bool,
}

#[derive(Debug, Clone, PartialEq)]
struct Variant {
    /// As serde writes it (the enum's `rename_all`).
    name: String,
    doc: String,
    fields: Vec<Field>,
}

/// One key of the reference.
#[derive(Debug, Clone, PartialEq)]
pub struct Key {
    /// Its dotted path: `dqn.epsilon.decay.factor`.
    pub path: String,
    /// What it means (the field's doc comment, with the values it takes).
    pub meaning: String,
    /// A table of keys rather than a value.
    pub table: bool,
}

/// Every key of a config, in the order of the definitions.
pub fn keys() -> Vec<Key> {
    let types = parse(rl::config::SOURCE);
    let mut out = Vec::new();
    walk(&types, "Config", "", &mut out);
    out
}

/// The reference as a Markdown document (what `docs/config.md` holds).
pub fn markdown() -> String {
    let mut text = String::from(
        "# Config keys\n\n\
         Every key a config file (`fulcrum train --config FILE`, a sweep's points, a run's \
         `config.toml`) can set, with its meaning. A file sets only what it changes: its values \
         replace the preset's key by key (a table only the keys it names), flags replace both. \
         `fulcrum config` prints a run's resolved config with these meanings beside its values.\n\n\
         Generated from the definitions in `crates/rl/src/config.rs` by `fulcrum config \
         --reference` (a test keeps this file equal to its output).\n\n\
         | key | meaning |\n|---|---|\n",
    );
    for key in keys() {
        let path = if key.table {
            format!("`[{}]`", key.path)
        } else {
            format!("`{}`", key.path)
        };
        text.push_str(&format!(
            "| {path} | {} |\n",
            key.meaning.replace('|', "\\|")
        ));
    }
    text
}

/// `toml_text` (a resolved config as [`crate::config_file::to_toml`] writes it) with each key's
/// meaning above it as a comment.
pub fn explained(toml_text: &str) -> String {
    let meanings: BTreeMap<String, String> =
        keys().into_iter().map(|k| (k.path, k.meaning)).collect();
    let mut out = String::new();
    let mut section = String::new();
    for line in toml_text.lines() {
        let trimmed = line.trim();
        let path = if let Some(header) = trimmed.strip_prefix('[').and_then(|h| h.strip_suffix(']'))
        {
            section = header.to_owned();
            if !out.is_empty() && !out.ends_with("\n\n") {
                out.push('\n');
            }
            Some(header.to_owned())
        } else {
            trimmed.split_once(" = ").map(|(key, _)| {
                if section.is_empty() {
                    key.to_owned()
                } else {
                    format!("{section}.{key}")
                }
            })
        };
        if let Some(meaning) = path.as_ref().and_then(|p| meanings.get(p)) {
            for comment in wrap(meaning, 98) {
                out.push_str(&format!("# {comment}\n"));
            }
        }
        out.push_str(line);
        out.push('\n');
    }
    out
}

/// `text` in lines of at most `width` characters, broken at spaces.
fn wrap(text: &str, width: usize) -> Vec<String> {
    let mut lines = Vec::new();
    let mut line = String::new();
    for word in text.split_whitespace() {
        if !line.is_empty() && line.chars().count() + 1 + word.chars().count() > width {
            lines.push(std::mem::take(&mut line));
        }
        if !line.is_empty() {
            line.push(' ');
        }
        line.push_str(word);
    }
    if !line.is_empty() {
        lines.push(line);
    }
    lines
}

fn walk(types: &BTreeMap<String, Shape>, ty: &str, prefix: &str, out: &mut Vec<Key>) {
    let Some(Shape::Struct(fields)) = types.get(ty) else {
        return;
    };
    for field in fields {
        let path = format!("{prefix}{}", field.name);
        let optional = if field.optional {
            " Optional: absent unless set."
        } else {
            ""
        };
        match types.get(&field.ty) {
            Some(Shape::Struct(_)) => {
                out.push(Key {
                    path: path.clone(),
                    meaning: format!("{}{optional}", field.doc),
                    table: true,
                });
                walk(types, &field.ty, &format!("{path}."), out);
            }
            Some(Shape::Values(variants)) => out.push(Key {
                path,
                meaning: format!("{} One of: {}.{optional}", field.doc, listed(variants)),
                table: false,
            }),
            Some(Shape::Tagged(variants)) => {
                out.push(Key {
                    path: path.clone(),
                    meaning: format!("{}{optional}", field.doc),
                    table: true,
                });
                out.push(Key {
                    path: format!("{path}.kind"),
                    meaning: format!("One of: {}.", listed(variants)),
                    table: false,
                });
                for variant in variants {
                    for f in &variant.fields {
                        out.push(Key {
                            path: format!("{path}.{}", f.name),
                            meaning: format!("{} (with `kind = \"{}\"`)", f.doc, variant.name),
                            table: false,
                        });
                    }
                }
            }
            None if field.ty == "EnvKind" => {
                let names = envs::EnvKind::ALL.map(|e| format!("`{}`", e.name()));
                out.push(Key {
                    path,
                    meaning: format!(
                        "{} One of: {}, the name of an env the program registered (`envs::register`), or `gym:ID` for any Gymnasium env `gymnasium.make(ID)` builds (`module:EnvId` included), stepped by a Python worker (`--python`).",
                        field.doc,
                        names.join(", ")
                    ),
                    table: false,
                });
            }
            None => out.push(Key {
                path,
                meaning: format!("{}{optional}", field.doc),
                table: false,
            }),
        }
    }
}

/// `` `a` (its doc), `b` (its doc) ``.
fn listed(variants: &[Variant]) -> String {
    variants
        .iter()
        .map(|v| {
            if v.doc.is_empty() {
                format!("`{}`", v.name)
            } else {
                format!("`{}` ({})", v.name, v.doc.trim_end_matches('.'))
            }
        })
        .collect::<Vec<_>>()
        .join(", ")
}

/// The structs and enums `source` defines, by name.
fn parse(source: &str) -> BTreeMap<String, Shape> {
    let mut types = BTreeMap::new();
    let mut doc: Vec<String> = Vec::new();
    let mut attrs: Vec<String> = Vec::new();
    let mut lines = source.lines().peekable();
    while let Some(line) = lines.next() {
        if let Some(d) = line.strip_prefix("///") {
            doc.push(d.trim().to_owned());
            continue;
        }
        if line.starts_with("#[") {
            attrs.push(line.to_owned());
            continue;
        }
        let header = line.strip_suffix(" {");
        if let Some(name) = header.and_then(|h| h.strip_prefix("pub struct ")) {
            let body: Vec<&str> = take_body(&mut lines);
            types.insert(
                name.to_owned(),
                Shape::Struct(fields(&body, "    ", "pub ")),
            );
        } else if let Some(name) = header.and_then(|h| h.strip_prefix("pub enum ")) {
            let body: Vec<&str> = take_body(&mut lines);
            let rename = attrs
                .iter()
                .find_map(|a| a.split_once("rename_all = \"").map(|(_, r)| r.to_owned()))
                .and_then(|r| r.split('"').next().map(str::to_owned))
                .unwrap_or_default();
            let tagged = attrs.iter().any(|a| a.contains("tag = \"kind\""));
            let variants = variants(&body, &rename);
            types.insert(
                name.to_owned(),
                if tagged {
                    Shape::Tagged(variants)
                } else {
                    Shape::Values(variants)
                },
            );
        }
        if !line.trim().is_empty() {
            doc.clear();
            attrs.clear();
        }
    }
    types
}

/// The lines of a block up to its closing `}` at the start of a line.
fn take_body<'s>(lines: &mut impl Iterator<Item = &'s str>) -> Vec<&'s str> {
    lines.take_while(|l| *l != "}").collect()
}

/// The fields of a block's lines at `indent`, each `{visibility}name: Type,` with its doc.
fn fields(body: &[&str], indent: &str, visibility: &str) -> Vec<Field> {
    let mut out = Vec::new();
    let mut doc: Vec<&str> = Vec::new();
    for line in body {
        let Some(rest) = line.strip_prefix(indent) else {
            continue;
        };
        if let Some(d) = rest.strip_prefix("///") {
            doc.push(d.trim());
            continue;
        }
        if rest.starts_with("#[") || rest.starts_with(' ') {
            continue;
        }
        if let Some((name, ty)) = rest
            .strip_prefix(visibility)
            .and_then(|r| r.strip_suffix(','))
            .and_then(|r| r.split_once(": "))
        {
            let (ty, optional) = match ty.strip_prefix("Option<").and_then(|t| t.strip_suffix('>'))
            {
                Some(inner) => (inner, true),
                None => (ty, false),
            };
            out.push(Field {
                name: name.to_owned(),
                doc: doc.join(" "),
                ty: ty.to_owned(),
                optional,
            });
        }
        doc.clear();
    }
    out
}

/// The variants of an enum's body lines, named as serde's `rename_all` writes them.
fn variants(body: &[&str], rename: &str) -> Vec<Variant> {
    let mut out = Vec::new();
    let mut doc: Vec<&str> = Vec::new();
    let mut i = 0;
    while i < body.len() {
        let line = body[i];
        i += 1;
        let Some(rest) = line.strip_prefix("    ") else {
            continue;
        };
        if let Some(d) = rest.strip_prefix("///") {
            doc.push(d.trim());
            continue;
        }
        if rest.starts_with("#[") || rest.starts_with(' ') || rest.is_empty() {
            continue;
        }
        let (name, block) = match rest.strip_suffix(" {") {
            Some(name) => (name, true),
            None => (rest.trim_end_matches(','), false),
        };
        let mut fields_of = Vec::new();
        if block {
            let start = i;
            while i < body.len() && body[i] != "    }," && body[i] != "    }" {
                i += 1;
            }
            fields_of = fields(&body[start..i], "        ", "");
            i += 1;
        }
        out.push(Variant {
            name: renamed(name, rename),
            doc: doc.join(" "),
            fields: fields_of,
        });
        doc.clear();
    }
    out
}

/// A variant's name as serde writes it under `rename_all`.
fn renamed(name: &str, rename: &str) -> String {
    match rename {
        "lowercase" => name.to_lowercase(),
        "snake_case" => {
            let mut out = String::new();
            for (i, c) in name.chars().enumerate() {
                if c.is_uppercase() && i > 0 {
                    out.push('_');
                }
                out.extend(c.to_lowercase());
            }
            out
        }
        _ => name.to_owned(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every key path of a TOML table.
    fn paths(table: &toml::Table, prefix: &str, out: &mut Vec<String>) {
        for (key, value) in table {
            let path = format!("{prefix}{key}");
            if let toml::Value::Table(t) = value {
                paths(t, &format!("{path}."), out);
            }
            out.push(path);
        }
    }

    #[test]
    fn every_key_any_preset_writes_is_in_the_reference_with_a_meaning() {
        let documented: Vec<String> = keys().into_iter().map(|k| k.path).collect();
        for key in keys() {
            assert!(
                !key.meaning.trim().is_empty(),
                "{} has no meaning",
                key.path
            );
        }
        let mut written = Vec::new();
        for env in envs::EnvKind::ALL {
            for algo in rl::Algo::every() {
                for preset in [rl::Preset::Paper, rl::Preset::Tuned, rl::Preset::Fast] {
                    let config = rl::presets::preset_for(env, algo, preset, 32);
                    let text = crate::config_file::to_toml(&config).expect("toml");
                    let table: toml::Table = toml::from_str(&text).expect("parses");
                    paths(&table, "", &mut written);
                }
            }
        }
        // Keys only a config file sets (none of the presets does): one of each kind.
        let text = "env = \"mountaincar\"\n[network]\nobs_norm = \"bounds\"\n[optim]\nvalue_lr = 0.001\nmax_grad_norm = 0.5\n[optim.lr_decay]\nfinal_fraction = 0.1\nlearner_steps = 100\n";
        let config = crate::config_file::resolve_text(text, &Default::default()).expect("valid");
        let table: toml::Table =
            toml::from_str(&crate::config_file::to_toml(&config).expect("toml")).expect("parses");
        paths(&table, "", &mut written);
        written.sort();
        written.dedup();
        let missing: Vec<&String> = written.iter().filter(|p| !documented.contains(p)).collect();
        assert!(
            missing.is_empty(),
            "keys with no meaning in the reference: {missing:?}"
        );
        assert!(documented.len() > 60, "{documented:?}");
    }

    #[test]
    fn tagged_enums_list_their_kinds_and_their_fields() {
        let keys = keys();
        let meaning = |path: &str| {
            keys.iter()
                .find(|k| k.path == path)
                .unwrap_or_else(|| panic!("no {path}"))
                .meaning
                .clone()
        };
        assert!(meaning("dqn.target_update.kind").contains("`episode_end`"));
        assert!(meaning("dqn.target_update.kind").contains("`soft`"));
        assert!(meaning("dqn.target_update.tau").contains("with `kind = \"soft\"`"));
        assert!(meaning("algo").contains("`d3qn`"), "{}", meaning("algo"));
        assert!(meaning("optim.lr_decay").contains("Optional"));
        assert!(meaning("gamma").contains("Discount"));
    }

    #[test]
    fn an_explained_config_carries_each_keys_meaning_above_it() {
        let config = rl::presets::preset(rl::Algo::Ddqn, rl::Preset::Tuned, 32);
        let text = crate::config_file::to_toml(&config).expect("toml");
        let explained = explained(&text);
        // The same config: comments only.
        let back: rl::ValidConfig =
            crate::config_file::parse_complete(&explained).expect("an explained config parses");
        assert_eq!(back.config(), &config);
        assert!(
            explained.contains("# Discount factor γ.\ngamma = "),
            "{explained}"
        );
        assert!(explained.contains("[dqn.epsilon]"), "{explained}");
    }

    #[test]
    fn docs_config_md_is_the_generated_reference() {
        let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../../docs/config.md");
        let text = std::fs::read_to_string(path).expect("docs/config.md");
        assert!(
            text == markdown(),
            "docs/config.md is not the reference the definitions give: `fulcrum config --reference > docs/config.md`"
        );
    }

    #[test]
    fn the_parser_reads_fields_variants_and_their_docs() {
        let source = "/// A thing.\n#[derive(Debug)]\npub struct Thing {\n    /// How many.\n    /// Really.\n    pub count: usize,\n    #[serde(default)]\n    pub maybe: Option<Mode>,\n}\n\n#[serde(rename_all = \"snake_case\", tag = \"kind\")]\npub enum Mode {\n    /// Quick.\n    FastPath,\n    /// Slow.\n    Slow {\n        /// How slow.\n        factor: f64,\n    },\n}\n";
        let types = parse(source);
        assert_eq!(
            types["Thing"],
            Shape::Struct(vec![
                Field {
                    name: "count".into(),
                    doc: "How many. Really.".into(),
                    ty: "usize".into(),
                    optional: false
                },
                Field {
                    name: "maybe".into(),
                    doc: String::new(),
                    ty: "Mode".into(),
                    optional: true
                },
            ])
        );
        let Shape::Tagged(variants) = &types["Mode"] else {
            panic!("a tagged enum");
        };
        assert_eq!(variants[0].name, "fast_path");
        assert_eq!(variants[1].fields[0].name, "factor");
        assert_eq!(variants[1].fields[0].doc, "How slow.");
    }
}
