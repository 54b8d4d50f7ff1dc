//! `docs/configuration.md` holds the output of `polyarm --show-default-config`
//! verbatim, in its one ```toml block, and describes every section and key
//! that output has. `POLYARM_BLESS=1 cargo test --test config_doc` rewrites
//! the block from the binary; the descriptions stay a person's job.

use std::path::Path;
use std::process::Command;

const PAGE: &str = "docs/configuration.md";
const FENCE_OPEN: &str = "```toml\n";
const FENCE_CLOSE: &str = "\n```";
const REGENERATE: &str = "regenerate it with `POLYARM_BLESS=1 cargo test --test config_doc`";

/// What the binary prints, without its trailing newline.
fn printed_defaults() -> String {
    let out = Command::new(env!("CARGO_BIN_EXE_polyarm"))
        .arg("--show-default-config")
        .output()
        .expect("polyarm --show-default-config runs");
    assert!(
        out.status.success(),
        "polyarm --show-default-config failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let text = String::from_utf8(out.stdout).expect("the defaults are UTF-8");
    text.trim_end_matches('\n').to_string()
}

/// The byte range of the one ```toml block's contents, fences excluded.
fn toml_block(page: &str) -> std::ops::Range<usize> {
    let starts: Vec<usize> = page.match_indices(FENCE_OPEN).map(|(i, _)| i).collect();
    assert_eq!(
        starts.len(),
        1,
        "{PAGE} must have exactly one ```toml block, found {}",
        starts.len()
    );
    let start = starts[0] + FENCE_OPEN.len();
    let end = page[start - 1..]
        .find(FENCE_CLOSE)
        .map(|i| start - 1 + i)
        .unwrap_or_else(|| panic!("{PAGE}: the ```toml block is not closed"));
    start..end.max(start)
}

/// The page without its ```toml block: where keys must be described.
fn prose(page: &str) -> String {
    let block = toml_block(page);
    format!("{}{}", &page[..block.start], &page[block.end..])
}

/// `section` for a table, `section.key` for each of its keys, and the bare
/// name of each top-level key, as `printed` has them.
fn sections_and_keys(printed: &str) -> (Vec<String>, Vec<String>) {
    let table: toml::Table = toml::from_str(printed).expect("the defaults parse as TOML");
    let mut sections = Vec::new();
    let mut keys = Vec::new();
    for (name, value) in &table {
        match value {
            toml::Value::Table(inner) => {
                sections.push(name.clone());
                keys.extend(inner.keys().map(|k| format!("{name}.{k}")));
            }
            _ => keys.push(name.clone()),
        }
    }
    (sections, keys)
}

#[test]
fn the_configuration_page_holds_the_default_config_verbatim() {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join(PAGE);
    let page = std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{PAGE}: {e}"));
    let printed = printed_defaults();
    let block = toml_block(&page);
    let documented = page[block.clone()].trim_end_matches('\n');
    if documented == printed {
        return;
    }
    if std::env::var("POLYARM_BLESS").is_ok_and(|v| v == "1") {
        let blessed = format!("{}{printed}{}", &page[..block.start], &page[block.end..]);
        std::fs::write(&path, blessed).unwrap_or_else(|e| panic!("{PAGE}: {e}"));
        eprintln!("config_doc: rewrote the ```toml block of {PAGE} from the binary");
        return;
    }
    let first_difference = documented
        .lines()
        .zip(printed.lines())
        .position(|(a, b)| a != b)
        .unwrap_or_else(|| documented.lines().count().min(printed.lines().count()));
    panic!(
        "{PAGE}'s ```toml block differs from `polyarm --show-default-config` (first at block line {}): {REGENERATE}",
        first_difference + 1
    );
}

#[test]
fn the_configuration_page_describes_every_section_and_key() {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join(PAGE);
    let page = std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{PAGE}: {e}"));
    let text = prose(&page);
    let (sections, keys) = sections_and_keys(&printed_defaults());
    assert!(
        sections.len() >= 5 && keys.len() >= 20,
        "only {} sections and {} keys found: the parser is off",
        sections.len(),
        keys.len()
    );
    let mut missing: Vec<String> = sections
        .iter()
        .filter(|s| !text.contains(&format!("`[{s}]`")))
        .map(|s| format!("section `[{s}]`"))
        .collect();
    missing.extend(
        keys.iter()
            .filter(|k| !text.contains(&format!("`{k}`")))
            .map(|k| format!("key `{k}`")),
    );
    assert!(
        missing.is_empty(),
        "{PAGE} does not describe {} (name each in backticks, outside the ```toml block)",
        missing.join(", ")
    );
}

#[test]
fn the_key_check_reads_sections_and_keys_and_skips_the_block() {
    let printed = "links = 6\n\n[ik]\nsolver = \"polygon\"\n";
    let (sections, mut keys) = sections_and_keys(printed);
    keys.sort();
    assert_eq!(sections, vec!["ik"]);
    assert_eq!(keys, vec!["ik.solver", "links"]);
    let page = format!("intro\n{FENCE_OPEN}{printed}```\n`links` and `ik.solver`\n");
    assert_eq!(&page[toml_block(&page)], printed.trim_end_matches('\n'));
    let text = prose(&page);
    assert!(!text.contains("polygon") && text.contains("`ik.solver`"));
}
