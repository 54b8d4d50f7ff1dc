//! `polyarm ik` as a user runs it: the JSON answer and the exit codes.

use std::process::Command;

fn polyarm(args: &[&str]) -> (i32, String, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_polyarm"))
        .args(args)
        .output()
        .expect("run polyarm");
    (
        out.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

fn json(args: &[&str]) -> serde_json::Value {
    let (code, stdout, stderr) = polyarm(args);
    assert_eq!(code, 0, "{stderr}");
    serde_json::from_str(&stdout).expect("one JSON object")
}

#[test]
fn polygon_answer_is_exact_and_complete() {
    let v = json(&["ik", "--links", "6", "--target", "2,3", "--json"]);
    assert_eq!(v["structure"], "P6");
    assert_eq!(v["joints"].as_array().unwrap().len(), 6);
    assert!(v["alpha"].as_f64().unwrap().abs() <= 1.0);
    assert!(v["theta_rm"].is_f64());
    assert!(v["error"].as_f64().unwrap() < 1e-12);
    let tip = v["tip"].as_array().unwrap();
    assert!((tip[0].as_f64().unwrap() - 2.0).abs() < 1e-12);
    assert!((tip[1].as_f64().unwrap() - 3.0).abs() < 1e-12);

    let v = json(&[
        "ik",
        "--links",
        "7",
        "--target",
        "-2,1.5",
        "--structure",
        "L2Pbar5",
        "--line-angle",
        "2.0",
        "--json",
    ]);
    assert_eq!(v["structure"], "L2Pbar5");
    assert_eq!(v["theta_rk"], 2.0);
    assert!(v["error"].as_f64().unwrap() < 1e-12);
}

#[test]
fn pinv_answer_has_null_shape() {
    let v = json(&[
        "ik", "--links", "24", "--target", "5,-3", "--solver", "pinv", "--json",
    ]);
    assert!(v["alpha"].is_null() && v["theta_rm"].is_null());
    assert_eq!(v["converged"], true);
    assert!(v["error"].as_f64().unwrap() < 1e-12);
}

#[test]
fn unreachable_and_bad_input_exit_2_with_one_line() {
    for args in [
        &["ik", "--links", "6", "--target", "6.5,0"][..],
        &[
            "ik", "--links", "6", "--target", "6.5,0", "--solver", "pinv",
        ],
        &[
            "ik",
            "--links",
            "6",
            "--target",
            "3,0",
            "--structure",
            "P3L3",
            "--line-angle",
            "3.14159",
        ],
    ] {
        let (code, stdout, stderr) = polyarm(args);
        assert_eq!(code, 2, "{args:?}");
        assert!(stdout.is_empty());
        assert_eq!(stderr.lines().count(), 1, "{stderr}");
        assert!(stderr.contains("reach"), "{stderr}");
    }
    for args in [
        &["ik", "--links", "6", "--target", "nan,0"][..],
        &["ik", "--links", "1", "--target", "0.5,0"],
        &[
            "ik",
            "--links",
            "6",
            "--target",
            "1,1",
            "--structure",
            "P3L2",
        ],
    ] {
        let (code, _, stderr) = polyarm(args);
        assert_eq!(code, 2, "{args:?}: {stderr}");
        assert_eq!(stderr.lines().count(), 1, "{stderr}");
    }
}

#[test]
fn nn_answer_is_the_networks_and_refuses_what_it_was_not_trained_for() {
    let v = json(&[
        "ik", "--links", "6", "--target", "2.5,2", "--solver", "nn", "--json",
    ]);
    assert_eq!(v["solver"], "nn");
    assert_eq!(v["structure"], "P6");
    // An approximation: near the exact answer, not at it.
    let exact = json(&["ik", "--links", "6", "--target", "2.5,2", "--json"]);
    let da = (v["alpha"].as_f64().unwrap() - exact["alpha"].as_f64().unwrap()).abs();
    assert!(da > 1e-9 && da < 0.2, "α differs by {da}");
    let e = v["error"].as_f64().unwrap();
    assert!(e > 1e-9 && e < 1.0, "tip error {e}");
    // n = 25 is beyond the largest built-in network (24): one line, exit 2.
    let (code, _, stderr) = polyarm(&["ik", "--links", "25", "--target", "3,3", "--solver", "nn"]);
    assert_eq!(code, 2);
    assert!(
        stderr.contains("no network covers an arc of 25 links"),
        "{stderr}"
    );
    assert_eq!(stderr.trim().lines().count(), 1, "{stderr}");
}

#[test]
fn claims_measure_the_network_against_the_exact_inverse() {
    let v = json(&[
        "claims",
        "--links",
        "3",
        "--repeats",
        "1",
        "--pinv-every",
        "20",
        "--json",
    ]);
    let c = &v[0];
    assert_eq!(c["links"], 3);
    // m = 2..3, 199 α by 72 θ_rm, none on the training grid.
    assert_eq!(c["grid_points"], 2 * 199 * 72);
    let m = |name: &str| {
        c["methods"]
            .as_array()
            .unwrap()
            .iter()
            .find(|m| m["method"] == name)
            .unwrap()
            .clone()
    };
    let (nn, exact, pinv) = (m("nn"), m("exact"), m("pinv"));
    let f = |v: &serde_json::Value| v.as_f64().unwrap();
    // The exact inverse: α to 1e-9 (it loses digits only near α = 1), tip to 1e-12.
    assert!(f(&exact["alpha_error"]["max"]) < 1e-9);
    assert!(f(&exact["tip_error_m"]["max"]) < 1e-12);
    // The network with its 7·64 + 3 weights: off by far more.
    assert_eq!(nn["stored_parameters"], 451);
    assert_eq!(nn["control_parameters"], 2);
    assert!(f(&nn["alpha_error"]["rms"]) > 1e3 * f(&exact["alpha_error"]["rms"]));
    assert!(f(&nn["tip_error_m"]["rms"]) > 1e-3);
    // The pseudo-inverse converges everywhere to its 1e-12 m tolerance.
    assert_eq!(pinv["not_converged"], 0);
    assert!(f(&pinv["tip_error_m"]["max"]) <= 1e-12 * 1.0001);
    assert_eq!(pinv["control_parameters"], 3);
    assert!(pinv["alpha_error"].is_null());
    for m in [&nn, &exact, &pinv] {
        assert!(f(&m["one_shot_ns"]) > 0.0 && f(&m["cycle_ns"]) > 0.0);
    }
}

#[test]
fn search_compares_with_the_arc_first_search() {
    let v = json(&[
        "search",
        "--task",
        "line-first",
        "--compare",
        "--repeats",
        "1",
        "--json",
    ]);
    assert_eq!(v[0]["found"], true, "{v}");
    assert!(v[0]["structures"]
        .as_array()
        .unwrap()
        .iter()
        .any(|s| s.as_str().unwrap().starts_with('L')));
    assert_eq!(v[1]["found"], false);
    assert!(v[1]["error"]
        .as_str()
        .unwrap()
        .contains("no structure from Pbar6"));
}

#[test]
fn a_bad_weights_file_stops_the_run_before_anything_starts() {
    let dir = std::env::temp_dir().join(format!("polyarm-badnn-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let file = dir.join("nn.json");
    // The committed n = 6 file with one weight changed: the hash no longer fits.
    let text = include_str!("../ik/nn/vsrp-nn-n6.json");
    let mut doc: serde_json::Value = serde_json::from_str(text).unwrap();
    doc["b2"][0] = serde_json::json!(doc["b2"][0].as_f64().unwrap() + 1e-9);
    std::fs::write(&file, doc.to_string()).unwrap();
    let set = format!("ik.nn_weights=\"{}\"", file.display());
    // A namespace of its own, though nothing should start.
    let ns = format!("namespace=\"badnn{}\"", std::process::id());
    let (code, _, stderr) = polyarm(&[
        "run",
        "--set",
        &ns,
        "--ik",
        "nn",
        "--task",
        "circle",
        "--no-record",
        "--set",
        &set,
        "--out",
        dir.join("run").to_str().unwrap(),
    ]);
    assert_ne!(code, 0);
    assert!(stderr.contains("hash to"), "{stderr}");
    assert_eq!(stderr.trim().lines().count(), 1, "{stderr}");
    // Nothing started, so no run folder was made.
    assert!(!dir.join("run").exists());
    std::fs::remove_dir_all(&dir).ok();
}
