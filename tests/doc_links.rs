//! Every relative link in the README and the docs points at a file that
//! exists, and its `#anchor`, if any, at a heading of that file (GitHub's
//! anchors: lower case, punctuation dropped, spaces as hyphens). Links in
//! code blocks and inline code are not links; web links are not checked.

use std::path::{Path, PathBuf};

/// The Markdown files a reader follows links in.
fn documents(root: &Path) -> Vec<PathBuf> {
    let mut files = vec![root.join("README.md")];
    for dir in ["docs", "docs/results", "examples/python-ik"] {
        let mut found: Vec<PathBuf> = std::fs::read_dir(root.join(dir))
            .unwrap_or_else(|e| panic!("{dir}: {e}"))
            .flatten()
            .map(|e| e.path())
            .filter(|p| p.extension().is_some_and(|x| x == "md"))
            .collect();
        found.sort();
        files.extend(found);
    }
    files
}

/// The text outside fenced code blocks and inline code.
fn prose(text: &str) -> String {
    let mut out = String::new();
    let mut fenced = false;
    for line in text.lines() {
        if line.trim_start().starts_with("```") {
            fenced = !fenced;
            continue;
        }
        if fenced {
            continue;
        }
        let mut in_code = false;
        for c in line.chars() {
            if c == '`' {
                in_code = !in_code;
            } else if !in_code {
                out.push(c);
            }
        }
        out.push('\n');
    }
    out
}

/// The targets of `[text](target)` links.
fn link_targets(text: &str) -> Vec<String> {
    let mut targets = Vec::new();
    let mut rest = text;
    while let Some(i) = rest.find("](") {
        let after = &rest[i + 2..];
        match after.find(')') {
            Some(j) => {
                targets.push(after[..j].trim().to_string());
                rest = &after[j..];
            }
            None => break,
        }
    }
    targets
}

/// GitHub's anchor of a heading.
fn slug(heading: &str) -> String {
    heading
        .trim()
        .to_lowercase()
        .chars()
        .filter(|c| c.is_alphanumeric() || *c == ' ' || *c == '-' || *c == '_')
        .map(|c| if c == ' ' { '-' } else { c })
        .collect()
}

fn anchors(text: &str) -> Vec<String> {
    prose_headings(text).iter().map(|h| slug(h)).collect()
}

/// Headings outside code blocks, with inline code kept (GitHub keeps its text).
fn prose_headings(text: &str) -> Vec<String> {
    let mut fenced = false;
    let mut headings = Vec::new();
    for line in text.lines() {
        if line.trim_start().starts_with("```") {
            fenced = !fenced;
            continue;
        }
        if !fenced && line.starts_with('#') {
            headings.push(line.trim_start_matches('#').replace('`', ""));
        }
    }
    headings
}

#[test]
fn every_relative_link_in_the_docs_resolves() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let mut broken = Vec::new();
    let mut checked = 0;
    for doc in documents(root) {
        let text = std::fs::read_to_string(&doc).unwrap();
        for target in link_targets(&prose(&text)) {
            if target.contains("://") || target.starts_with("mailto:") || target.is_empty() {
                continue;
            }
            checked += 1;
            let (path, anchor) = match target.split_once('#') {
                Some((p, a)) => (p, Some(a)),
                None => (target.as_str(), None),
            };
            let file = if path.is_empty() {
                doc.clone()
            } else {
                doc.parent().unwrap().join(path)
            };
            let name = format!("{} → {target}", doc.strip_prefix(root).unwrap().display());
            if !file.exists() {
                broken.push(format!("{name}: no such file"));
                continue;
            }
            if let Some(anchor) = anchor {
                let heads = std::fs::read_to_string(&file).map(|t| anchors(&t));
                if !heads.is_ok_and(|h| h.iter().any(|s| s == anchor)) {
                    broken.push(format!("{name}: no heading with that anchor"));
                }
            }
        }
    }
    assert!(
        checked >= 20,
        "only {checked} links found: the parser is off"
    );
    assert!(broken.is_empty(), "broken links:\n{}", broken.join("\n"));
}

#[test]
fn the_link_check_finds_a_missing_file_and_a_missing_heading() {
    let text = "See [a](missing.md), [b](#nowhere) and `[c](code.md)`.\n# A heading\n";
    assert_eq!(link_targets(&prose(text)), vec!["missing.md", "#nowhere"]);
    assert_eq!(anchors(text), vec!["a-heading"]);
    assert_eq!(
        slug("The `polyarm chaos` matrix: faults"),
        "the-polyarm-chaos-matrix-faults"
    );
}
