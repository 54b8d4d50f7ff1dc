//! The workspace's shape, checked from its sources: no file over 500 lines
//! and no function over 100 lines outside tests, no dependency a crate does
//! not name in its code, and no import loop between the modules of a crate.
//!
//! "Outside tests" means: not under a crate's `tests/`, `benches/` or
//! `examples/`, and above a file's first `#[cfg(test)]`. The sources are
//! `cargo fmt`-formatted (CI checks it), so a function ends at the first
//! line that closes a brace at the indentation of its `fn`.

use std::collections::{BTreeMap, BTreeSet};
use std::fs;
use std::path::{Path, PathBuf};

const MAX_FILE_LINES: usize = 500;
const MAX_FN_LINES: usize = 100;

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// Each workspace member's directory, from the root manifest.
fn members() -> Vec<PathBuf> {
    let text = fs::read_to_string(root().join("Cargo.toml")).expect("root Cargo.toml");
    let manifest: toml::Value = toml::from_str(&text).expect("root Cargo.toml parses");
    manifest["workspace"]["members"]
        .as_array()
        .expect("workspace.members")
        .iter()
        .map(|m| root().join(m.as_str().expect("member is a path")))
        .collect()
}

/// The `.rs` files under `dir`, recursively, skipping `target` and dot folders.
fn rust_files(dir: &Path) -> Vec<PathBuf> {
    let mut out = Vec::new();
    let Ok(entries) = fs::read_dir(dir) else {
        return out;
    };
    for entry in entries.flatten() {
        let path = entry.path();
        let name = entry.file_name().to_string_lossy().into_owned();
        if path.is_dir() {
            if name != "target" && !name.starts_with('.') {
                out.extend(rust_files(&path));
            }
        } else if name.ends_with(".rs") {
            out.push(path);
        }
    }
    out.sort();
    out
}

/// A crate's non-test source files: its `src/` (the root crate's `src/` too,
/// but none of another member's).
fn crate_sources(member: &Path) -> Vec<PathBuf> {
    let nested: Vec<PathBuf> = members()
        .into_iter()
        .filter(|m| m != member && m.starts_with(member))
        .collect();
    rust_files(&member.join("src"))
        .into_iter()
        .filter(|f| !nested.iter().any(|o| f.starts_with(o)))
        .collect()
}

/// The lines of `file` above its first `#[cfg(test)]`.
fn code_lines(file: &Path) -> Vec<String> {
    let text = fs::read_to_string(file).expect("source file reads");
    text.lines()
        .take_while(|l| l.trim() != "#[cfg(test)]")
        .map(str::to_owned)
        .collect()
}

fn indent(line: &str) -> usize {
    line.len() - line.trim_start().len()
}

/// The name of the function a line opens, if it opens one with a body.
fn fn_name(line: &str) -> Option<&str> {
    let mut rest = line.trim_start();
    for qualifier in [
        "pub(crate) ",
        "pub(super) ",
        "pub ",
        "const ",
        "async ",
        "unsafe ",
        "extern \"C\" ",
    ] {
        rest = rest.strip_prefix(qualifier).unwrap_or(rest);
    }
    let rest = rest.strip_prefix("fn ")?;
    if line.trim_end().ends_with(';') {
        return None;
    }
    let end = rest.find(|c: char| !(c.is_alphanumeric() || c == '_'))?;
    Some(&rest[..end])
}

/// Every function of `lines` longer than the limit: (name, first line, length).
fn long_functions(lines: &[String]) -> Vec<(String, usize, usize)> {
    let mut out = Vec::new();
    for (start, line) in lines.iter().enumerate() {
        let Some(name) = fn_name(line) else { continue };
        let depth = indent(line);
        let close = " ".repeat(depth) + "}";
        let end = lines[start + 1..]
            .iter()
            .position(|l| l.starts_with(&close) && indent(l) == depth)
            .map_or(lines.len(), |i| start + 1 + i);
        let length = end - start + 1;
        if length > MAX_FN_LINES {
            out.push((name.to_owned(), start + 1, length));
        }
    }
    out
}

fn relative(path: &Path) -> String {
    path.strip_prefix(root())
        .unwrap_or(path)
        .display()
        .to_string()
}

#[test]
fn no_file_over_500_lines_and_no_function_over_100_outside_tests() {
    let mut problems = Vec::new();
    for member in members() {
        for file in crate_sources(&member) {
            let lines = code_lines(&file);
            if lines.len() > MAX_FILE_LINES {
                problems.push(format!(
                    "{}: {} lines outside tests (at most {MAX_FILE_LINES})",
                    relative(&file),
                    lines.len()
                ));
            }
            for (name, line, length) in long_functions(&lines) {
                problems.push(format!(
                    "{}:{line}: fn {name} is {length} lines (at most {MAX_FN_LINES})",
                    relative(&file)
                ));
            }
        }
    }
    assert!(problems.is_empty(), "too long:\n{}", problems.join("\n"));
}

/// The measure itself: a function is counted from its `fn` line to its
/// closing brace, and a test module does not count.
#[test]
fn the_measure_counts_a_function_to_its_closing_brace() {
    let mut lines = vec!["pub fn long(x: u32) -> u32 {".to_owned()];
    lines.extend((0..MAX_FN_LINES - 2).map(|_| "    let _ = x;".to_owned()));
    lines.push("}".to_owned());
    assert!(
        long_functions(&lines).is_empty(),
        "exactly the limit passes"
    );
    lines.insert(1, "    let y = x;".to_owned());
    assert_eq!(
        long_functions(&lines),
        vec![("long".to_owned(), 1, MAX_FN_LINES + 1)]
    );
    assert_eq!(fn_name("    fn declared(&self) -> u32;"), None);
    assert_eq!(fn_name("    pub(crate) const fn k() -> u32 {"), Some("k"));
}

/// A dependency's name as code spells it.
fn code_name(dependency: &str) -> String {
    dependency.replace('-', "_")
}

/// Whether `text` names the crate `name` as a path or an import.
fn names_crate(text: &str, name: &str) -> bool {
    let bytes = text.as_bytes();
    let mut from = 0;
    while let Some(at) = text[from..].find(name) {
        let start = from + at;
        let end = start + name.len();
        from = end;
        let before_ok = start == 0
            || !(bytes[start - 1].is_ascii_alphanumeric()
                || bytes[start - 1] == b'_'
                || bytes[start - 1] == b':');
        if !before_ok {
            continue;
        }
        let after = &text[end..];
        let preceded_by_use = text[..start].trim_end().ends_with("use")
            || text[..start].trim_end().ends_with("crate");
        if after.starts_with("::")
            || after.starts_with('!')
            || (preceded_by_use
                && (after.starts_with(';') || after.starts_with(' ') || after.starts_with(',')))
        {
            return true;
        }
    }
    false
}

/// The dependency names of one table of a manifest (`dependencies`, ...),
/// with `package = "…"` renames resolved to the name code uses.
fn dependency_names(manifest: &toml::Value, table: &str) -> Vec<String> {
    manifest
        .get(table)
        .and_then(toml::Value::as_table)
        .map(|t| t.keys().cloned().collect())
        .unwrap_or_default()
}

fn read_all(files: &[PathBuf]) -> String {
    files
        .iter()
        .map(|f| fs::read_to_string(f).unwrap_or_default())
        .collect::<Vec<_>>()
        .join("\n")
}

#[test]
fn every_dependency_is_named_in_the_code_that_depends_on_it() {
    let mut problems = Vec::new();
    for member in members() {
        let text = fs::read_to_string(member.join("Cargo.toml")).expect("member manifest reads");
        let manifest: toml::Value = toml::from_str(&text).expect("member manifest parses");
        // The same escape hatch as `cargo machete`, with a reason beside it.
        let ignored: BTreeSet<String> = manifest
            .get("package")
            .and_then(|p| p.get("metadata"))
            .and_then(|m| m.get("cargo-machete"))
            .and_then(|m| m.get("ignored"))
            .and_then(toml::Value::as_array)
            .map(|a| {
                a.iter()
                    .filter_map(|v| v.as_str().map(str::to_owned))
                    .collect()
            })
            .unwrap_or_default();
        let src = read_all(&crate_sources(&member));
        let mut all_targets = crate_sources(&member);
        for dir in ["tests", "benches", "examples"] {
            all_targets.extend(rust_files(&member.join(dir)));
        }
        let everything = read_all(&all_targets);
        let build = fs::read_to_string(member.join("build.rs")).unwrap_or_default();
        for (table, code) in [
            ("dependencies", &src),
            ("dev-dependencies", &everything),
            ("build-dependencies", &build),
        ] {
            for dependency in dependency_names(&manifest, table) {
                if ignored.contains(&dependency) {
                    continue;
                }
                if !names_crate(code, &code_name(&dependency)) {
                    problems.push(format!(
                        "{}: [{table}] {dependency} is never named in its code",
                        relative(&member.join("Cargo.toml"))
                    ));
                }
            }
        }
    }
    assert!(
        problems.is_empty(),
        "unused dependencies:\n{}",
        problems.join("\n")
    );
}

#[test]
fn a_crate_is_named_by_path_use_or_macro_only() {
    assert!(names_crate("use clap::Parser;", "clap"));
    assert!(names_crate(
        "let x = serde_json::to_string(&y);",
        "serde_json"
    ));
    assert!(names_crate("tracing::info!(\"x\")", "tracing"));
    assert!(names_crate("use anyhow;", "anyhow"));
    assert!(!names_crate("let serde = 1; // serde", "serde"));
    assert!(!names_crate("use bus::config::X;", "config"));
    assert!(!names_crate("my_serde::x()", "serde"));
}

/// The top-level module of a crate that a source file belongs to (`None`
/// for the crate root, `lib.rs` or `main.rs`).
fn top_module(src: &Path, file: &Path) -> Option<String> {
    let rel = file.strip_prefix(src).ok()?;
    let first = rel
        .components()
        .next()?
        .as_os_str()
        .to_string_lossy()
        .into_owned();
    let name = first.trim_end_matches(".rs").to_owned();
    (!matches!(name.as_str(), "lib" | "main" | "bin")).then_some(name)
}

/// The crate root's `pub use module::{A, B}` re-exports: item → module.
fn reexports(root_text: &str, modules: &BTreeSet<String>) -> BTreeMap<String, String> {
    let mut out = BTreeMap::new();
    for statement in root_text.split(';') {
        let s = statement.trim();
        let Some(rest) = s
            .strip_prefix("pub use ")
            .or_else(|| s.strip_prefix("pub(crate) use "))
        else {
            continue;
        };
        let Some((module, items)) = rest.split_once("::") else {
            continue;
        };
        if !modules.contains(module) {
            continue;
        }
        let items = items.trim_start_matches('{').trim_end_matches('}');
        for item in items.split(',') {
            let item = item.trim();
            let name = item
                .rsplit(" as ")
                .next()
                .unwrap_or(item)
                .rsplit("::")
                .next()
                .unwrap_or(item)
                .trim();
            if !name.is_empty() && name != "*" {
                out.insert(name.to_owned(), module.to_owned());
            }
        }
    }
    out
}

/// The first identifier of a path (`b` of ` b::{X, Y}`).
fn first_identifier(path: &str) -> String {
    path.trim()
        .chars()
        .take_while(|c| c.is_alphanumeric() || *c == '_')
        .collect()
}

/// The first segment of each item of a `{…}` list that starts `text`, or of
/// the one path `text` starts with.
fn path_heads(text: &str) -> Vec<String> {
    let Some(list) = text.strip_prefix('{') else {
        return vec![first_identifier(text)];
    };
    let (mut heads, mut item, mut depth) = (Vec::new(), String::new(), 0usize);
    for c in list.chars() {
        match c {
            '{' => depth += 1,
            '}' if depth == 0 => break,
            '}' => depth -= 1,
            ',' if depth == 0 => {
                heads.push(first_identifier(&item));
                item.clear();
                continue;
            }
            _ => {}
        }
        item.push(c);
    }
    heads.push(first_identifier(&item));
    heads
}

/// The sibling modules one top-level module's text refers to, through
/// `crate::m`, a top-level file's `super::m`, or an item the root re-exports.
fn references(
    text: &str,
    top_level_file: bool,
    modules: &BTreeSet<String>,
    reexported: &BTreeMap<String, String>,
) -> BTreeSet<String> {
    let mut prefixes = vec!["crate::"];
    if top_level_file {
        prefixes.push("super::");
    }
    let mut out = BTreeSet::new();
    for prefix in prefixes {
        for (at, _) in text.match_indices(prefix) {
            let preceded_by_path = text[..at].ends_with("::")
                || text[..at].ends_with(|c: char| c.is_alphanumeric() || c == '_');
            if preceded_by_path {
                continue;
            }
            for head in path_heads(&text[at + prefix.len()..]) {
                if modules.contains(&head) {
                    out.insert(head);
                } else if let Some(module) = reexported.get(&head) {
                    out.insert(module.clone());
                }
            }
        }
    }
    out
}

/// The modules on a cycle of `edges`, if there is one.
fn find_cycle(edges: &BTreeMap<String, BTreeSet<String>>) -> Option<Vec<String>> {
    fn visit(
        node: &str,
        edges: &BTreeMap<String, BTreeSet<String>>,
        path: &mut Vec<String>,
        done: &mut BTreeSet<String>,
    ) -> Option<Vec<String>> {
        if let Some(at) = path.iter().position(|p| p == node) {
            let mut cycle = path[at..].to_vec();
            cycle.push(node.to_owned());
            return Some(cycle);
        }
        if done.contains(node) {
            return None;
        }
        path.push(node.to_owned());
        for next in edges.get(node).into_iter().flatten() {
            if let Some(cycle) = visit(next, edges, path, done) {
                return Some(cycle);
            }
        }
        path.pop();
        done.insert(node.to_owned());
        None
    }
    let mut done = BTreeSet::new();
    edges
        .keys()
        .find_map(|start| visit(start, edges, &mut Vec::new(), &mut done))
}

#[test]
fn no_import_loop_between_the_modules_of_a_crate() {
    let mut problems = Vec::new();
    for member in members() {
        let src = member.join("src");
        let files = crate_sources(&member);
        let modules: BTreeSet<String> = files.iter().filter_map(|f| top_module(&src, f)).collect();
        let root_text = read_all(
            &files
                .iter()
                .filter(|f| top_module(&src, f).is_none())
                .cloned()
                .collect::<Vec<_>>(),
        );
        let reexported = reexports(&root_text, &modules);
        let mut edges: BTreeMap<String, BTreeSet<String>> = BTreeMap::new();
        for file in &files {
            let Some(module) = top_module(&src, file) else {
                continue;
            };
            // Comments (doc links among them) are not imports.
            let text: Vec<String> = code_lines(file)
                .into_iter()
                .filter(|l| !l.trim_start().starts_with("//"))
                .collect();
            let text = text.join("\n");
            let top_level_file = file.parent() == Some(src.as_path());
            let refs = references(&text, top_level_file, &modules, &reexported);
            edges
                .entry(module.clone())
                .or_default()
                .extend(refs.into_iter().filter(|m| *m != module));
        }
        if let Some(cycle) = find_cycle(&edges) {
            problems.push(format!("{}: {}", relative(&member), cycle.join(" → ")));
        }
    }
    assert!(
        problems.is_empty(),
        "import loops:\n{}",
        problems.join("\n")
    );
}

#[test]
fn a_loop_through_a_reexport_is_found() {
    let modules: BTreeSet<String> = ["a", "b", "c"].map(String::from).into();
    let reexported = reexports("pub use c::{Thing, Other as O};", &modules);
    assert_eq!(reexported.get("Thing"), Some(&"c".to_owned()));
    let mut edges = BTreeMap::new();
    edges.insert(
        "a".to_owned(),
        references("use crate::{b::X, Thing};", true, &modules, &reexported),
    );
    edges.insert(
        "b".to_owned(),
        references("fn f() { crate::c::g() }", true, &modules, &reexported),
    );
    assert_eq!(edges["a"], ["b", "c"].map(String::from).into());
    assert_eq!(find_cycle(&edges), None);
    edges.insert(
        "c".to_owned(),
        references("use super::a::Y;", true, &modules, &reexported),
    );
    assert_eq!(
        find_cycle(&edges),
        Some(["a", "b", "c", "a"].map(String::from).to_vec())
    );
}
