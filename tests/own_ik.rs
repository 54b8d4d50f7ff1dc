//! IKs of your own as the IK of a real stack. The Rust plugin example
//! (`examples/custom_ik.rs`) and the Python IK (`examples/python-ik/ik.py`,
//! iceoryx2 0.10.0 from PyPI and numpy) each drive a whole circle behind
//! `polyarm run --ik external`; the Python IK is also swapped in live for
//! the polygon IK and out again. The venv comes from the pinned
//! requirements; `.ci/run` makes it, and the first test here that needs it
//! makes it if it is missing.

mod common;

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::Duration;

use common::*;

/// Tip error on undisturbed cycles, m. The Python IK solves each target by
/// two damped Newton steps (λ² = 1e-8 m²) from the last one and takes q̈_ref
/// as a difference (measured: 3.7e-9 m on the circle); 1e-6 m is the bound
/// the built-in IKs meet too (tests/stack.rs).
const TIP_BOUND_M: f64 = 1e-6;
const TEST_DEADLINE: &str = "deadline_ms=50";

fn root() -> &'static Path {
    Path::new(env!("CARGO_MANIFEST_DIR"))
}

/// The venv's python, with `examples/python-ik/requirements.txt` installed.
fn python() -> PathBuf {
    venv_python("python-ik-venv", "examples/python-ik/requirements.txt")
}

fn script() -> String {
    root()
        .join("examples/python-ik/ik.py")
        .display()
        .to_string()
}

/// `ik.py` in namespace `ns`, with the tests' 50-cycle deadline as its gap
/// and its counts written to `report`.
fn python_args(ns: &str, report: &str) -> Vec<String> {
    let script = script();
    [
        script.as_str(),
        "--namespace",
        ns,
        "--gap-cycles",
        "50",
        "--report",
        report,
    ]
    .map(String::from)
    .to_vec()
}

/// `polyarm run --task circle --ik external` with `program args` as the IK;
/// returns the run's summary after checking that both ended well.
fn circle_behind_ik_external(
    ns: &str,
    program: &Path,
    args: &[impl AsRef<std::ffi::OsStr>],
) -> serde_json::Value {
    let dir = scratch(ns);
    let summary = dir.join("summary.json");
    let mut p = Procs::new(ns);
    let run = Command::new(POLYARM)
        .args([
            "run",
            "--task",
            "circle",
            "--ik",
            "external",
            "--ik-timeout",
            "30",
        ])
        .args([
            "--set",
            &format!("namespace=\"{ns}\""),
            "--set",
            TEST_DEADLINE,
        ])
        .arg("--out")
        .arg(&dir)
        .arg("--summary")
        .arg(&summary)
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(std::fs::File::create(dir.join("run.log")).unwrap())
        .spawn()
        .unwrap();
    p.children.push(("run".into(), run));
    p.start_program("ik_own", program, args);
    let status = p.wait("run", Duration::from_secs(60));
    assert!(
        status.success(),
        "run: {}\nik: {}",
        p.log("run"),
        p.log("ik_own")
    );
    assert!(
        p.wait("ik_own", Duration::from_secs(10)).success(),
        "{}",
        p.log("ik_own")
    );
    let s: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&summary).unwrap()).unwrap();
    assert_eq!(s["ok"], true, "{:?}", s["problems"]);
    assert_eq!(s["ik"], "external");
    assert_eq!(s["lost_cycles"], 0);
    assert!(s["max_joint_speed_ratio"].as_f64().unwrap() <= 1.0 + 1e-9);
    let cycles = s["cycles"].as_u64().unwrap();
    assert!(cycles >= 3100, "ran {cycles} cycles");
    let undisturbed = s["undisturbed_cycles"].as_u64().unwrap();
    assert!(
        undisturbed * 4 >= cycles,
        "only {undisturbed} of {cycles} undisturbed"
    );
    drop(p);
    assert_no_leftovers(ns);
    s
}

#[test]
fn python_ik_drives_the_circle_behind_ik_external() {
    let _guard = serial();
    let py = python();
    let ns = namespace("pyik");
    let report = scratch(&ns).join("ik_python.json").display().to_string();
    let s = circle_behind_ik_external(&ns, &py, &python_args(&ns, &report));
    let err = s["max_tip_error_undisturbed_m"].as_f64().unwrap();
    assert!(
        err <= TIP_BOUND_M,
        "tip error {err:e} m on undisturbed cycles"
    );
    let ik: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&report).unwrap()).unwrap();
    // Every task cycle of the 3 s circle at 1 kHz. Not the hold after it: the
    // IK exits on the DONE state, which may come before the lead window's
    // last setpoints (3096 to 3101 solved in runs of one build).
    assert!(ik["cycles"].as_u64().unwrap() >= 3000, "{ik}");
    assert_eq!(ik["failed"], 0, "{ik}");
}

/// The plugin example takes one Newton step per setpoint where the Python IK
/// takes two: its tip error is the step's second-order remainder, measured
/// 1.5e-6 m at most on the circle; bounded at 1e-5 m.
const ONE_STEP_TIP_BOUND_M: f64 = 1e-5;

#[test]
fn rust_plugin_example_drives_the_circle_behind_ik_external() {
    let _guard = serial();
    // `cargo test` builds the examples beside the binary.
    let example = Path::new(POLYARM)
        .parent()
        .unwrap()
        .join("examples/custom_ik");
    assert!(
        example.exists(),
        "{} is missing: build it with cargo test or cargo build --examples",
        example.display()
    );
    let ns = namespace("rsik");
    let s = circle_behind_ik_external(
        &ns,
        &example,
        &[
            "--namespace",
            &ns,
            "--set",
            "links=3",
            "--set",
            TEST_DEADLINE,
        ],
    );
    let err = s["max_tip_error_undisturbed_m"].as_f64().unwrap();
    assert!(
        err <= ONE_STEP_TIP_BOUND_M,
        "tip error {err:e} m on undisturbed cycles"
    );
}

#[test]
fn ik_external_without_an_ik_stops_with_a_message() {
    let _guard = serial();
    let ns = namespace("pynoik");
    let (code, s, _) = run_stack(
        &ns,
        &["--task", "circle", "--ik", "external", "--ik-timeout", "2"],
    );
    assert_ne!(code, 0);
    let problems = s["problems"].to_string();
    assert!(
        problems.contains("no external IK connected within 2 s"),
        "{problems}"
    );
    assert_no_leftovers(&ns);
}

#[test]
fn live_swap_polygon_to_python_and_back() {
    let _guard = serial();
    let py = python();
    let ns = namespace("pyswap");
    let mut p = Procs::new(&ns);
    let common = ["--set", "links=3", "--set", TEST_DEADLINE];
    start_circle(&mut p, &common, "ik_polygon", &["--solver", "polygon"]);
    std::thread::sleep(Duration::from_millis(400));
    p.signal("ik_polygon", libc::SIGTERM);
    assert!(
        p.wait("ik_polygon", Duration::from_secs(5)).success(),
        "{}",
        p.log("ik_polygon")
    );
    let report = p.dir.join("ik_python.json").display().to_string();
    p.start_program("ik_python", &py, &python_args(&ns, &report));
    // Until the Python IK is up (its interpreter and imports take a second
    // or more), then while it drives the arm.
    let up = std::time::Instant::now();
    while !p.log("ik_python").contains(" links, namespace ") {
        assert!(
            up.elapsed() < Duration::from_secs(30),
            "ik.py never came up: {}",
            p.log("ik_python")
        );
        std::thread::sleep(Duration::from_millis(20));
    }
    std::thread::sleep(Duration::from_millis(600));
    p.signal("ik_python", libc::SIGTERM);
    assert!(
        p.wait("ik_python", Duration::from_secs(5)).success(),
        "{}",
        p.log("ik_python")
    );
    std::thread::sleep(Duration::from_millis(200));
    p.start(
        "ik_polygon2",
        "ik",
        &[&common[..], &["--solver", "polygon"]].concat(),
    );
    let arm = p.wait("arm_sim", Duration::from_secs(30));
    assert!(arm.success(), "{}", p.log("arm_sim"));
    for name in ["planner", "safety", "ik_polygon2"] {
        assert!(
            p.wait(name, Duration::from_secs(10)).success(),
            "{name}: {}",
            p.log(name)
        );
    }
    let a = p.report("arm_sim");
    assert_eq!(a["completed"], true);
    assert_no_violations(&a, "swap to Python and back");
    assert_eq!(a["lost_cycles"], 0);
    let python: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&report).unwrap()).unwrap();
    assert!(
        python["cycles"].as_u64().unwrap() > 300,
        "the Python IK drove the arm: {python}"
    );
    assert!(
        p.report("ik_polygon2")["cycles"].as_u64().unwrap() > 100,
        "and the polygon IK again"
    );
    assert!(
        p.report("safety")["stale_stops"].as_u64().unwrap() >= 2,
        "safety held the arm in both gaps"
    );
    // The tip error is asserted on the whole circle above, not here: the
    // Python IK resolves the redundancy by the minimum-norm step, the polygon
    // IK by the regular polygon, so the swap back asks for a jump in joint
    // space at the same tip, which the tracking closes under the
    // acceleration limits by a decaying swing that can outlast the circle.
    let end = p.report("planner")["final_tip_error_m"].as_f64().unwrap();
    assert!(end.is_finite(), "final tip error {end}");
    p.clean();
    drop(p);
    assert_no_leftovers(&ns);
}
