//! The bounded chaos subset: `polyarm chaos` against the real binaries, with
//! every process stalled for 50 ms and for 500 ms (SIGSTOP, then SIGCONT),
//! killed (SIGKILL) and killed under `--respawn`. Each trial is one stack in
//! a namespace of its own, run one after another. And the bottle, whose
//! obstacles the arm must keep its margin from, under two busy processes.

mod common;

use common::{scratch, serial, POLYARM};

/// Most cycles from SIGCONT to the first tick that applied a pipeline command
/// again. After SIGCONT the resumed stage drains its whole input and answers
/// the newest state (the others are superseded), so the loop closes after one
/// pass through the stages behind it: the lead (2 cycles by default), the
/// deadline (3) and a few hops. The README's 240-trial matrix on a 2-core VM
/// measured 0–4. A stage that worked off its backlog state by state would take
/// about the stall itself, 500 cycles for the 500-ms stall at 1 kHz; 100 (0.1 s
/// at 1 kHz) leaves the CI machine room for its own scheduling stalls and
/// still catches that.
const RECOVER_CYCLES_MAX: f64 = 100.0;

/// The report of `polyarm chaos <args>` (into a scratch folder of `tag`),
/// whether it exited 0 (every target met), and its output.
fn chaos(tag: &str, args: &[&str]) -> (serde_json::Value, bool, String) {
    let dir = scratch(&common::namespace(tag));
    let json = dir.join("chaos.json");
    let out = std::process::Command::new(POLYARM)
        .arg("chaos")
        .args(args)
        .arg("--out")
        .arg(&dir)
        .arg("--json")
        .arg(&json)
        .output()
        .unwrap();
    let stdout = format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    let report: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(&json).unwrap_or_else(|_| panic!("no chaos.json: {stdout}")),
    )
    .unwrap();
    (report, out.status.success(), stdout)
}

fn what(t: &serde_json::Value) -> String {
    format!(
        "{} {} {:?}: {}",
        t["fault"], t["process"], t["stall_ms"], t["verdict"]
    )
}

#[test]
fn every_process_survives_stalls_and_kills() {
    let _guard = serial();
    let (report, success, stdout) = chaos(
        "chaos",
        &[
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
        ],
    );
    assert_eq!(report["load"], 0);
    assert_eq!(report["lag_s"].as_f64(), Some(0.0));
    let trials = report["trials"].as_array().unwrap();
    // 4 processes × (2 stalls + kill + kill with respawn).
    assert_eq!(trials.len(), 16, "{stdout}");
    for t in trials {
        let what = what(t);
        let clock_killed = t["process"] == "arm_sim" && t["fault"] != "stall";
        if clock_killed {
            // A SIGKILLed arm_sim writes no report: its counts are unknown,
            // which the report must say (null), not 0.
            assert!(t["violations"].is_null(), "{what}: {}", t["violations"]);
            assert!(t["clearance_violations"].is_null(), "{what}");
        } else {
            assert_eq!(t["violations"], 0, "{what}");
            // The circle has no obstacles; the 3 links are checked against
            // each other (arm_sim checks 3..=64 links every cycle).
            assert_eq!(t["clearance_violations"], 0, "{what}");
        }
        assert_eq!(t["files_left"], 0, "{what}");
        assert_eq!(
            t["survivors_crashed"].as_array().unwrap().len(),
            0,
            "{what}"
        );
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
            // Null when arm_sim's report had no episodes (unknown, not 0).
            let recover = t["recover_cycles"].as_f64().expect(&what);
            assert!(
                recover.is_finite() && (0.0..=RECOVER_CYCLES_MAX).contains(&recover),
                "{what}: {recover} cycles from SIGCONT to the loop closed again"
            );
            if t["process"] != "arm_sim" {
                stall_shows_in_the_arm(t, &what);
            }
        }
        assert_eq!(t["verdict"], "ok", "{what}");
    }
    assert!(success, "{stdout}");
}

/// A stall of safety, the IK or the planner, as the arm saw it.
fn stall_shows_in_the_arm(t: &serde_json::Value, what: &str) {
    let ms = t["stall_ms"].as_u64().unwrap();
    let rate = t["rate_hz"].as_f64().unwrap();
    // The braking episode open at SIGCONT, in ticks. With safety stopped no
    // command comes and arm_sim brakes on its own after `deadline_cycles`
    // (3); with the IK or planner stopped, safety runs out of references
    // after the lead (2) and sends stale brakes. Either way, from about 6
    // cycles into the stall every tick brakes until the stopped stage runs
    // again, after SIGCONT, so a 50-ms stall must show an episode across it.
    let gap = t["stall_gap_cycles"].as_u64().expect(what);
    assert!(gap >= 1, "{what}: the arm never braked across the stall");
    // Every tick of an episode brakes (it ends at the first that does not),
    // and the longest gap is the longest episode.
    let braking = t["braking_cycles"].as_u64().expect(what);
    let longest = t["longest_gap_cycles"].as_u64().expect(what);
    assert!(
        braking >= gap,
        "{what}: {braking} braking cycles, gap {gap}"
    );
    assert!(longest >= gap, "{what}: longest gap {longest}, gap {gap}");
    if ms >= 500 {
        // The stall's ticks less the few before braking (at most lead +
        // deadline + 1 = 6): ≥ 494 at 1 kHz, fewer by the ticks arm_sim
        // itself missed (not simulated: 9 % on the 2-core VM). Half the
        // stall allows for far more than that.
        let half = ms as f64 * 1e-3 * rate / 2.0;
        assert!(
            gap as f64 >= half,
            "{what}: braked {gap} cycles in a {ms}-ms stall (want ≥ {half})"
        );
    }
}

/// The bottle's obstacles under load: two busy processes beside each stack
/// (on a 2-core machine, as many as cores), the safety filter and the IK
/// stalled 200 ms or killed and respawned. The arm keeps its clearance margin
/// from the bottle (to 1 mm) and stays within its limits.
#[test]
fn bottle_under_load_keeps_its_margin() {
    let _guard = serial();
    let (report, _, stdout) = chaos(
        "chaosbottle",
        &[
            "--task",
            "bottle",
            "--trials",
            "1",
            "--processes",
            "safety,ik",
            "--faults",
            "stall,kill-respawn",
            "--stall-ms",
            "200",
            "--load",
            "2",
            "--seed",
            "5",
            "--set",
            "node.realtime=true",
        ],
    );
    assert_eq!(report["load"], 2);
    let trials = report["trials"].as_array().unwrap();
    // 2 processes × (one stall length + kill with respawn).
    assert_eq!(trials.len(), 4, "{stdout}");
    for t in trials {
        let what = what(t);
        let margin = t["margin_m"].as_f64().expect(&what);
        let min = t["min_clearance_m"].as_f64().expect(&what);
        assert!(
            min >= margin - 0.001,
            "{what}: min clearance {min} m, margin {margin} m"
        );
        assert_eq!(t["clearance_violations"], 0, "{what}");
        assert_eq!(t["violations"], 0, "{what}");
        assert_eq!(t["files_left"], 0, "{what}");
        // The load ended with its trial: none of its loops still spins.
        for pid in t["load_pids"].as_array().unwrap() {
            let cmdline = std::fs::read(format!("/proc/{pid}/cmdline")).unwrap_or_default();
            assert!(
                !String::from_utf8_lossy(&cmdline).contains("while :; do :; done"),
                "{what}: load process {pid} outlived its trial"
            );
        }
    }
}
