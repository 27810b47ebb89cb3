//! The source layout's rule (ARCHITECTURE.md, `src/lib.rs`): imports point one way.
//!
//! * No file imports, directly or through others, a file that imports it: the graph of
//!   `crate::…` and `super::…` paths between the files of `src/` (unit tests left out)
//!   has no cycle.
//! * The layers: `cli` is imported by no library file; `analysis` only by `cli`;
//!   `drivers` only by `cli` and `analysis`; `io` not by `pipeline`, `stats` or `sph`
//!   (the scene reads its initial-condition file through `io::npy` and `io::gadget_hdf5`).

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

/// The library's files as module paths (`drivers::stream::records`) → file.
fn modules(root: &Path) -> BTreeMap<Vec<String>, PathBuf> {
    let mut out = BTreeMap::new();
    let mut stack = vec![root.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                stack.push(p);
                continue;
            }
            if p.extension().is_none_or(|x| x != "rs") {
                continue;
            }
            let rel = p.strip_prefix(root).unwrap();
            let mut parts: Vec<String> = rel
                .iter()
                .map(|c| c.to_string_lossy().trim_end_matches(".rs").to_string())
                .collect();
            if parts.last().is_some_and(|l| l == "mod" || l == "lib") {
                parts.pop();
            }
            if parts == ["main"] {
                continue;
            }
            out.insert(parts, p);
        }
    }
    out
}

/// The longest module prefix of `path` that is a file.
fn resolve(mods: &BTreeMap<Vec<String>, PathBuf>, path: &[String]) -> Option<Vec<String>> {
    (1..=path.len())
        .rev()
        .map(|k| path[..k].to_vec())
        .find(|p| mods.contains_key(p))
}

/// Identifier characters.
fn ident(c: char) -> bool {
    c.is_alphanumeric() || c == '_'
}

/// The module paths a file's code (before its unit tests) refers to.
fn references(me: &[String], text: &str) -> Vec<Vec<String>> {
    let code = text.split("#[cfg(test)]").next().unwrap();
    let code: String = code
        .lines()
        .filter(|l| !l.trim_start().starts_with("//"))
        .collect::<Vec<_>>()
        .join("\n");
    let mut out = Vec::new();
    // `super::` is the parent of this file's module.
    let parent = me[..me.len().saturating_sub(1)].to_vec();
    for (key, base) in [("crate::", Vec::new()), ("super::", parent)] {
        let mut rest = code.as_str();
        while let Some(i) = rest.find(key) {
            let before = rest[..i].chars().last();
            rest = &rest[i + key.len()..];
            if before.is_some_and(ident) {
                continue;
            }
            let seg: String = rest.chars().take_while(|&c| ident(c) || c == ':').collect();
            let mut path = base.clone();
            path.extend(
                seg.split("::")
                    .filter(|s| !s.is_empty())
                    .map(|s| s.to_string()),
            );
            out.push(path);
        }
    }
    out
}

/// A module path, and the module paths each file imports.
type Module = Vec<String>;
type Edges = BTreeMap<Module, BTreeSet<Module>>;

fn graph() -> (BTreeMap<Module, PathBuf>, Edges) {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("src");
    let mods = modules(&root);
    let mut edges = BTreeMap::new();
    for (m, file) in &mods {
        let text = std::fs::read_to_string(file).unwrap();
        let mut to = BTreeSet::new();
        for r in references(m, &text) {
            if let Some(t) = resolve(&mods, &r) {
                if &t != m && !t.is_empty() {
                    to.insert(t);
                }
            }
        }
        edges.insert(m.clone(), to);
    }
    (mods, edges)
}

#[test]
fn no_file_imports_a_file_that_imports_it() {
    let (_, edges) = graph();
    // Depth-first search for a back edge; the cycle is printed when found.
    fn visit(
        m: &Vec<String>,
        edges: &BTreeMap<Vec<String>, BTreeSet<Vec<String>>>,
        state: &mut BTreeMap<Vec<String>, u8>,
        stack: &mut Vec<Vec<String>>,
    ) -> Option<Vec<Vec<String>>> {
        state.insert(m.clone(), 1);
        stack.push(m.clone());
        for t in edges.get(m).into_iter().flatten() {
            match state.get(t).copied().unwrap_or(0) {
                1 => {
                    let k = stack.iter().position(|s| s == t).unwrap();
                    let mut c = stack[k..].to_vec();
                    c.push(t.clone());
                    return Some(c);
                }
                0 => {
                    if let Some(c) = visit(t, edges, state, stack) {
                        return Some(c);
                    }
                }
                _ => {}
            }
        }
        stack.pop();
        state.insert(m.clone(), 2);
        None
    }
    let mut state = BTreeMap::new();
    for m in edges.keys() {
        if state.get(m).copied().unwrap_or(0) == 0 {
            if let Some(c) = visit(m, &edges, &mut state, &mut Vec::new()) {
                let names: Vec<String> = c.iter().map(|p| p.join("::")).collect();
                panic!("import cycle: {}", names.join(" → "));
            }
        }
    }
    // The graph is not empty: the search saw the crate.
    assert!(edges.len() > 40, "{} files", edges.len());
    assert!(edges[&vec!["drivers".to_string(), "run".to_string()]]
        .contains(&vec!["sph".to_string(), "engine".to_string()]));
}

#[test]
fn layers_are_imported_only_from_above() {
    let (_, edges) = graph();
    let allowed: &[(&str, &[&str])] = &[
        ("cli", &[]),
        ("analysis", &["cli"]),
        ("drivers", &["cli", "analysis"]),
        ("io", &["cli", "analysis", "drivers", "scene"]),
    ];
    let mut bad = Vec::new();
    for (from, tos) in &edges {
        for to in tos {
            let (f, t) = (from[0].as_str(), to[0].as_str());
            if f == t {
                continue;
            }
            if let Some((_, ok)) = allowed.iter().find(|(layer, _)| *layer == t) {
                if !ok.contains(&f) {
                    bad.push(format!("{} imports {}", from.join("::"), to.join("::")));
                }
            }
        }
    }
    assert!(bad.is_empty(), "imports against the layers: {bad:#?}");
}
