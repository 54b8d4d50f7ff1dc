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
