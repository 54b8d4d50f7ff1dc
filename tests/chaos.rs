//! The bounded chaos subset: `polyarm chaos` against the real binaries, with
//! every process stalled for 50 ms and for 500 ms (SIGSTOP, then SIGCONT),
//! killed (SIGKILL) and killed under `--respawn`. Each trial is one stack in
//! a namespace of its own, run one after another.

mod common;

use common::{scratch, serial, POLYARM};

#[test]
fn every_process_survives_stalls_and_kills() {
    let _guard = serial();
    let dir = scratch(&common::namespace("chaos"));
    let json = dir.join("chaos.json");
    let out = std::process::Command::new(POLYARM)
        .args([
            "chaos",
            "--task",
            "circle",
            "--links",
            "3",
            "--duration",
            "2",
            "--trials",
            "1",
            "--faults",
            "stall,kill,kill-respawn",
            "--stall-ms",
            "50,500",
            "--seed",
            "11",
        ])
        .arg("--out")
        .arg(&dir)
        .arg("--json")
        .arg(&json)
        .output()
        .unwrap();
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).expect("chaos.json written")).unwrap();
    let trials = report["trials"].as_array().unwrap();
    // 4 processes × (2 stalls + kill + kill with respawn).
    assert_eq!(trials.len(), 16, "{}", String::from_utf8_lossy(&out.stdout));
    for t in trials {
        let what = format!(
            "{} {} {:?}: {}",
            t["fault"], t["process"], t["stall_ms"], t["verdict"]
        );
        assert_eq!(t["violations"], 0, "{what}");
        assert_eq!(t["files_left"], 0, "{what}");
        assert_eq!(
            t["survivors_crashed"].as_array().unwrap().len(),
            0,
            "{what}"
        );
        let clock_killed = t["process"] == "arm_sim" && t["fault"] != "stall";
        match t["fault"].as_str().unwrap() {
            "stall" | "kill+respawn" if !clock_killed => {
                assert_eq!(t["completed"], true, "{what}");
            }
            "kill" if !clock_killed => {
                let rest = t["time_to_rest_s"].as_f64().expect(&what);
                let bound = t["rest_bound_s"].as_f64().unwrap();
                assert!(
                    rest <= bound,
                    "{what}: at rest after {rest} s, bound {bound} s"
                );
            }
            _ => {}
        }
        if t["fault"] == "stall" {
            // Measured (wall time from SIGCONT), reported in the table, not asserted.
            assert!(t["recover_cycles"].as_f64().is_some(), "{what}");
        }
        assert_eq!(t["verdict"], "ok", "{what}");
    }
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stdout)
    );
}
