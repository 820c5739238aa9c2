//! The layering rule (CONTRIBUTING.md): no two files of a crate import each other, directly or
//! round a loop. Read from the sources' own `crate::` / `super::` paths, so a new circle fails
//! here the day it is written.

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

/// Every `.rs` file under `dir`.
fn sources(dir: &Path, out: &mut Vec<PathBuf>) {
    for e in std::fs::read_dir(dir).unwrap().flatten() {
        let p = e.path();
        if p.is_dir() {
            sources(&p, out);
        } else if p.extension().is_some_and(|x| x == "rs") {
            out.push(p);
        }
    }
}

/// The module path of a file (`["synth", "shard"]` for `src/synth/shard.rs`; `[]` for the
/// crate root).
fn module_of(src: &Path, file: &Path) -> Vec<String> {
    let rel = file.strip_prefix(src).unwrap();
    let mut parts: Vec<String> = rel.iter().map(|c| c.to_string_lossy().into_owned()).collect();
    let last = parts.pop().unwrap();
    let stem = last.trim_end_matches(".rs");
    if !matches!(stem, "mod" | "lib" | "main") {
        parts.push(stem.to_string());
    }
    parts
}

/// The paths a file names: every `crate::a::b` and `super::x` (with `use` groups opened one
/// level: `crate::{a, b::c}`), resolved to module paths.
fn references(text: &str, own: &[String]) -> Vec<Vec<String>> {
    let code: String = text.lines().map(|l| l.split("//").next().unwrap_or_default()).collect::<Vec<_>>().join("\n");
    let word = |c: char| c.is_alphanumeric() || c == '_';
    let mut out = Vec::new();
    // `super` of `a/b.rs` (module `a::b`) is `a` (module roots are not read).
    let parent = own[..own.len().saturating_sub(1)].to_vec();
    for (prefix, base) in [("crate::", Vec::new()), ("super::", parent)] {
        let mut rest = code.as_str();
        while let Some(i) = rest.find(prefix) {
            let before = rest[..i].chars().last();
            rest = &rest[i + prefix.len()..];
            if before.is_some_and(word) {
                continue;
            }
            let mut heads = Vec::new();
            if let Some(group) = rest.strip_prefix('{') {
                let inner = &group[..group.find('}').unwrap_or(group.len())];
                heads.extend(inner.split(',').map(|s| s.trim().to_string()));
            } else {
                heads.push(rest.chars().take_while(|c| word(*c) || *c == ':').collect());
            }
            for h in heads {
                let mut path = base.clone();
                path.extend(h.split("::").filter(|s| !s.is_empty() && s.chars().all(word)).map(String::from));
                out.push(path);
            }
        }
    }
    out
}

/// The file a module path names: the longest prefix that is a file of the crate.
fn resolve(path: &[String], files: &BTreeMap<Vec<String>, PathBuf>) -> Option<Vec<String>> {
    (1..=path.len()).rev().map(|n| path[..n].to_vec()).find(|p| files.contains_key(p))
}

fn circles_of(src: &Path) -> Vec<Vec<String>> {
    let mut list = Vec::new();
    sources(src, &mut list);
    let files: BTreeMap<Vec<String>, PathBuf> = list.iter().map(|f| (module_of(src, f), f.clone())).collect();
    // Edges between module files; a module root (lib.rs, mod.rs) hands names on to its
    // children and declares them, so edges into and out of roots are not layering.
    let is_root = |m: &Vec<String>| {
        let f = &files[m];
        matches!(f.file_name().and_then(|n| n.to_str()), Some("lib.rs" | "main.rs" | "mod.rs"))
    };
    let mut edges: BTreeMap<Vec<String>, BTreeSet<Vec<String>>> = BTreeMap::new();
    for (m, f) in &files {
        if is_root(m) {
            continue;
        }
        let text = std::fs::read_to_string(f).unwrap();
        // Tests inside a file may reach anywhere.
        let text = text.split("#[cfg(test)]").next().unwrap_or_default();
        for r in references(text, m) {
            if let Some(to) = resolve(&r, &files).filter(|t| t != m && !is_root(t)) {
                edges.entry(m.clone()).or_default().insert(to);
            }
        }
    }
    // Every cycle's smallest member path, found by depth-first search.
    let mut found = BTreeSet::new();
    for start in edges.keys() {
        let mut stack = vec![(start.clone(), vec![start.clone()])];
        while let Some((at, path)) = stack.pop() {
            for next in edges.get(&at).into_iter().flatten() {
                if next == start {
                    let mut c: Vec<String> = path.iter().map(|p| p.join("::")).collect();
                    c.sort();
                    found.insert(c);
                } else if !path.contains(next) && path.len() < 8 {
                    let mut p = path.clone();
                    p.push(next.clone());
                    stack.push((next.clone(), p));
                }
            }
        }
    }
    found.into_iter().collect()
}

#[test]
fn no_file_imports_a_file_that_imports_it_back() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    for krate in ["sim/src", "eval/src", "model/src", "exec/src", "experiment/src", "src"] {
        let circles = circles_of(&root.join(krate));
        assert!(circles.is_empty(), "{krate}: import circles {circles:?} (move what both need into a file below both)");
    }
}

#[test]
fn the_reader_sees_a_circle_when_there_is_one() {
    let dir = tempfile::tempdir().unwrap();
    let src = dir.path();
    std::fs::write(src.join("lib.rs"), "pub mod a;\npub mod b;\npub mod c;\n").unwrap();
    std::fs::write(src.join("a.rs"), "use crate::b::B;\npub struct A;\n").unwrap();
    std::fs::write(src.join("b.rs"), "use crate::{c::C, a};\npub struct B;\n").unwrap();
    std::fs::write(src.join("c.rs"), "pub struct C(crate::a::A); // crate::b is not named here\n").unwrap();
    assert_eq!(circles_of(src), vec![vec!["a".to_string(), "b".to_string()], vec!["a".into(), "b".into(), "c".into()]]);
    std::fs::write(src.join("b.rs"), "use crate::c::C;\npub struct B;\n").unwrap();
    std::fs::write(src.join("c.rs"), "pub struct C;\n").unwrap();
    assert!(circles_of(src).is_empty(), "a -> b -> c, no way back");
}
