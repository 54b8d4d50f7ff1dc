//! `polyarm-link` refuses what it cannot link, in one line, before it opens
//! anything. (Being an integration test of this package, it also makes
//! `cargo test --workspace` build the binary the cross-host test starts.)

use std::process::Command;

const LINK: &str = env!("CARGO_BIN_EXE_polyarm-link");

fn refused(args: &[&str]) -> String {
    let out = Command::new(LINK).args(args).output().unwrap();
    assert_eq!(out.status.code(), Some(1), "{args:?}");
    let err = String::from_utf8_lossy(&out.stderr).into_owned();
    let lines: Vec<&str> = err.lines().filter(|l| l.starts_with("error:")).collect();
    assert_eq!(lines.len(), 1, "{err}");
    lines[0].to_string()
}

#[test]
fn a_stack_without_a_carrier_has_nothing_to_link() {
    let e = refused(&["--namespace", "linkargs"]);
    assert!(e.contains("link.carrier is \"none\""), "{e}");
}

#[test]
fn a_half_without_an_endpoint_or_with_a_bad_one_is_refused() {
    let e = refused(&[
        "--set",
        "link.carrier=\"zenoh\"",
        "--set",
        "link.roles=[\"ik\"]",
    ]);
    assert!(e.contains("link.listen"), "{e}");
    let e = refused(&[
        "--set",
        "link.carrier=\"zenoh\"",
        "--set",
        "link.roles=[\"ik\"]",
        "--set",
        "link.connect=[\"10.1.2.3:7447\"]",
    ]);
    assert!(e.contains("not a Zenoh endpoint"), "{e}");
}
