//! The library is built in layers (issue 31; `docs/architecture.md` draws them): a top-level
//! module of `src/` may use only modules of lower layers, so the import graph has no circle and a
//! ground-floor idea (a grid box, a file primitive) never lives upstairs.
//!
//! The test reads every `.rs` file under `src/` (not `src/bin`, not `lib.rs`, which only declares
//! and re-exports), strips comments, strings and character literals, and collects each file's
//! references to `crate::name` and `crate::{name, …}`. A name re-exported at the crate root
//! (`crate::Result`) counts as the module that defines it, read from `lib.rs`'s `pub use` lines.

use std::collections::{BTreeMap, BTreeSet};
use std::fs;
use std::path::Path;

/// Lowest first. A module may use modules of strictly lower layers only.
const LAYERS: &[(&str, &[&str])] = &[
    ("errors", &["error"]),
    (
        "samples and primitives",
        &[
            "volume",
            "directions",
            "files",
            "heuristic",
            "cancel",
            "host",
        ],
    ),
    (
        "grids, subsets, lines, transfer functions",
        &["grid", "subset", "lines", "tf", "synthetic"],
    ),
    (
        "the problem: parameters, field, scenes",
        &["params", "field", "render"],
    ),
    ("backends", &["cpu", "gpu"]),
    ("engine, formats, benchmarks", &["engine", "io", "bench"]),
    ("runs: bricks and reports", &["brick", "report"]),
    ("run plans", &["run"]),
];

/// `text` with comments, string literals and character literals blanked out, so that only code
/// is searched.
fn code_only(text: &str) -> String {
    let c: Vec<char> = text.chars().collect();
    let mut out = String::with_capacity(text.len());
    let mut i = 0;
    while i < c.len() {
        match (c[i], c.get(i + 1).copied()) {
            ('/', Some('/')) => {
                while i < c.len() && c[i] != '\n' {
                    i += 1;
                }
            }
            ('/', Some('*')) => {
                let mut depth = 0;
                while i < c.len() {
                    if c[i] == '/' && c.get(i + 1) == Some(&'*') {
                        depth += 1;
                        i += 2;
                    } else if c[i] == '*' && c.get(i + 1) == Some(&'/') {
                        depth -= 1;
                        i += 2;
                        if depth == 0 {
                            break;
                        }
                    } else {
                        i += 1;
                    }
                }
                out.push(' ');
            }
            ('"', _) => {
                i += 1;
                while i < c.len() && c[i] != '"' {
                    i += if c[i] == '\\' { 2 } else { 1 };
                }
                i += 1;
                out.push_str("\"\"");
            }
            ('\'', Some('\\')) => {
                i += 2;
                while i < c.len() && c[i] != '\'' {
                    i += 1;
                }
                i += 1;
                out.push_str("' '");
            }
            ('\'', Some(_)) if c.get(i + 2) == Some(&'\'') => {
                i += 3;
                out.push_str("' '");
            }
            (ch, _) => {
                out.push(ch);
                i += 1;
            }
        }
    }
    out
}

fn ident_at(s: &str) -> &str {
    let end = s
        .find(|ch: char| !(ch.is_alphanumeric() || ch == '_'))
        .unwrap_or(s.len());
    &s[..end]
}

/// The first path segment of each top-level item of a `use` group's body (`a, b::{c, d}, e`).
fn group_heads(body: &str) -> Vec<&str> {
    let mut heads = Vec::new();
    let (mut depth, mut start) = (0, 0);
    for (i, ch) in body.char_indices() {
        match ch {
            '{' => depth += 1,
            '}' => depth -= 1,
            ',' if depth == 0 => {
                heads.push(ident_at(body[start..i].trim()));
                start = i + 1;
            }
            _ => {}
        }
    }
    heads.push(ident_at(body[start..].trim()));
    heads.retain(|h| !h.is_empty());
    heads
}

/// The names each `crate::` path in `code` starts with.
fn crate_references(code: &str) -> Vec<&str> {
    let mut names = Vec::new();
    for (at, _) in code.match_indices("crate::") {
        let preceded_by_ident = code[..at]
            .chars()
            .next_back()
            .is_some_and(|ch| ch.is_alphanumeric() || ch == '_' || ch == '$');
        if preceded_by_ident {
            continue;
        }
        let rest = &code[at + "crate::".len()..];
        if let Some(body) = rest.strip_prefix('{') {
            let mut depth = 1;
            let end = body
                .char_indices()
                .find(|&(_, ch)| {
                    match ch {
                        '{' => depth += 1,
                        '}' => depth -= 1,
                        _ => {}
                    }
                    depth == 0
                })
                .map_or(body.len(), |(i, _)| i);
            names.extend(group_heads(&body[..end]));
        } else {
            names.push(ident_at(rest));
        }
    }
    names
}

/// The modules `lib.rs` declares, and the module each root re-export comes from.
fn root_items(lib: &str) -> (BTreeSet<String>, BTreeMap<String, String>) {
    let code = code_only(lib);
    let mut modules = BTreeSet::new();
    let mut reexports = BTreeMap::new();
    for statement in code.split(';') {
        let s = statement.split_whitespace().collect::<Vec<_>>().join(" ");
        let s = s.rsplit(']').next().unwrap_or(&s).trim();
        if let Some(name) = s.strip_prefix("pub mod ") {
            modules.insert(name.trim().to_string());
        } else if let Some(path) = s.strip_prefix("pub use ") {
            let module = ident_at(path).to_string();
            let rest = &path[module.len()..].trim_start_matches("::");
            let names = match rest.strip_prefix('{') {
                Some(body) => group_heads(body.trim_end_matches('}')),
                None => vec![rest.rsplit("::").next().unwrap_or(rest)],
            };
            for name in names {
                reexports.insert(name.to_string(), module.clone());
            }
        }
    }
    (modules, reexports)
}

fn rust_files(dir: &Path, out: &mut Vec<std::path::PathBuf>) {
    for entry in fs::read_dir(dir).unwrap() {
        let path = entry.unwrap().path();
        if path.is_dir() {
            rust_files(&path, out);
        } else if path.extension().is_some_and(|e| e == "rs") {
            out.push(path);
        }
    }
}

/// Top-level module → the top-level modules its files use.
fn module_graph(src: &Path) -> BTreeMap<String, BTreeSet<String>> {
    let (modules, reexports) = root_items(&fs::read_to_string(src.join("lib.rs")).unwrap());
    let mut files = Vec::new();
    rust_files(src, &mut files);
    let mut graph: BTreeMap<String, BTreeSet<String>> = BTreeMap::new();
    for file in files {
        let rel = file.strip_prefix(src).unwrap();
        let first = rel
            .components()
            .next()
            .unwrap()
            .as_os_str()
            .to_str()
            .unwrap();
        if first == "bin" || first == "lib.rs" {
            continue;
        }
        let top = first.trim_end_matches(".rs").to_string();
        assert!(
            modules.contains(&top),
            "{} is not under a `pub mod` of lib.rs",
            rel.display()
        );
        let code = code_only(&fs::read_to_string(&file).unwrap());
        let uses = graph.entry(top.clone()).or_default();
        for name in crate_references(&code) {
            let module = if modules.contains(name) {
                name.to_string()
            } else if let Some(module) = reexports.get(name) {
                module.clone()
            } else {
                panic!(
                    "{}: crate::{name} is neither a module nor a root re-export",
                    rel.display()
                )
            };
            if module != top {
                uses.insert(module);
            }
        }
    }
    graph
}

fn layer_of(module: &str) -> Option<usize> {
    LAYERS
        .iter()
        .position(|(_, members)| members.contains(&module))
}

#[test]
fn every_module_uses_only_lower_layers() {
    let graph = module_graph(&Path::new(env!("CARGO_MANIFEST_DIR")).join("src"));
    let mut wrong = Vec::new();
    for (module, uses) in &graph {
        let Some(own) = layer_of(module) else {
            wrong.push(format!(
                "{module} is in no layer: add it to LAYERS and docs/architecture.md"
            ));
            continue;
        };
        for used in uses {
            match layer_of(used) {
                Some(layer) if layer < own => {}
                layer => wrong.push(format!(
                    "{module} (layer {own}, {}) uses {used} (layer {})",
                    LAYERS[own].0,
                    layer.map_or("none".to_string(), |l| format!("{l}, {}", LAYERS[l].0)),
                )),
            }
        }
    }
    assert!(
        wrong.is_empty(),
        "the module layers are broken:\n{}",
        wrong.join("\n")
    );
    for (_, members) in LAYERS {
        for member in *members {
            assert!(
                graph.contains_key(*member),
                "LAYERS names {member}, which src/ lacks"
            );
        }
    }
}

#[test]
fn the_reader_of_references_sees_what_rustc_sees() {
    let code = code_only(
        "use crate::{a, b::{c, d}, e::f};\n// crate::comment\n/* crate::block /* nested */ */\n\
         let s = \"crate::string\"; let q = '\"'; fn g<'x>() { crate::h::i(); }\n\
         macro_rules! m { () => { $crate::j } }",
    );
    assert_eq!(crate_references(&code), ["a", "b", "e", "h"]);
    let (modules, reexports) = root_items(
        "pub mod a;\n#[cfg(feature = \"gpu\")]\npub mod b;\npub use a::{X, Y};\npub use b::Z;",
    );
    assert_eq!(modules.into_iter().collect::<Vec<_>>(), ["a", "b"]);
    assert_eq!(reexports["X"], "a");
    assert_eq!(reexports["Z"], "b");
}
