//! `docs/paper-notes.md` stays true to the repository: every test it names
//! as checking an erratum exists, every section the code cites exists, and
//! nothing cites reading notes that live outside the repository.

use std::path::{Path, PathBuf};

const NOTES: &str = include_str!("../../docs/paper-notes.md");

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

/// Every `.rs` and `.md` file of the repository, outside `target/` and dot folders.
fn sources(dir: &Path, found: &mut Vec<PathBuf>) {
    for entry in std::fs::read_dir(dir).unwrap().flatten() {
        let path = entry.path();
        let name = entry.file_name().to_string_lossy().into_owned();
        if path.is_dir() {
            if name != "target" && !name.starts_with('.') && name != "runs" {
                sources(&path, found);
            }
        } else if name.ends_with(".rs") || name.ends_with(".md") {
            found.push(path);
        }
    }
}

fn all_sources() -> Vec<(PathBuf, String)> {
    let mut files = Vec::new();
    sources(&root(), &mut files);
    files
        .into_iter()
        .filter_map(|p| std::fs::read_to_string(&p).ok().map(|t| (p, t)))
        .collect()
}

#[test]
fn every_test_the_notes_name_exists() {
    let sources = all_sources();
    let mut named = 0;
    for line in NOTES.lines().filter(|l| l.starts_with("Checked by:")) {
        for name in line.split('`').skip(1).step_by(2) {
            named += 1;
            let decl = format!("fn {name}(");
            assert!(
                sources.iter().any(|(_, text)| text.contains(&decl)),
                "docs/paper-notes.md names `{name}`, which no test defines"
            );
        }
    }
    let sections = NOTES.lines().filter(|l| l.starts_with("## §")).count();
    assert_eq!(sections, 13, "thirteen notes");
    assert!(named >= sections, "each note names at least one test");
}

#[test]
fn every_citation_points_into_the_repository() {
    let sections: Vec<u32> = NOTES
        .lines()
        .filter_map(|l| l.strip_prefix("## §"))
        .filter_map(|l| l.split_whitespace().next()?.parse().ok())
        .collect();
    for (path, text) in all_sources() {
        let shown = path
            .strip_prefix(root())
            .unwrap_or(&path)
            .display()
            .to_string();
        assert!(
            !text.contains(concat!("NOTES", ".md")) && !text.contains(concat!("NOTES", " fact")),
            "{shown} cites reading notes outside the repository"
        );
        // "paper-notes §N" and "paper-notes §§N–M, K" must name notes that exist.
        for cite in text.split("paper-notes §").skip(1) {
            let digits: String = cite
                .trim_start_matches('§')
                .chars()
                .take_while(|c| c.is_ascii_digit())
                .collect();
            if let Ok(n) = digits.parse::<u32>() {
                assert!(
                    sections.contains(&n),
                    "{shown} cites paper-notes §{n}, which does not exist"
                );
            }
        }
    }
}
