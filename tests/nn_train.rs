//! The training script as a user runs it: `tools/nn-train/train.py` from its
//! pinned requirements trains the n = 3 network, the IK accepts the file (its
//! hash), and the network it makes is as precise as the committed one.
//!
//! Adam over 300 epochs is exactly repeatable on one machine (the committed
//! file came out bit for bit again here) but a different CPU may round BLAS
//! sums differently, so the test compares precision, not bits.

mod common;

use std::process::Command;

use common::*;

fn alpha_rms(file: &str) -> f64 {
    let out = polyarm_ok(&[
        "claims",
        "--links",
        "3",
        "--repeats",
        "1",
        "--pinv-every",
        "100",
        "--json",
        "--nn-weights",
        file,
    ]);
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    v[0]["methods"][0]["alpha_error"]["rms"].as_f64().unwrap()
}

#[test]
fn training_script_makes_a_network_the_ik_accepts() {
    let py = venv_python("nn-train-venv", "tools/nn-train/requirements.txt");
    let root = env!("CARGO_MANIFEST_DIR");
    let dir = scratch("nntrain");
    let out_file = dir.join("vsrp-nn-n3.json");
    let run = Command::new(&py)
        .arg(format!("{root}/tools/nn-train/train.py"))
        .args(["--links", "3", "--hidden", "64", "--out"])
        .arg(&out_file)
        .output()
        .unwrap();
    assert!(
        run.status.success(),
        "{}",
        String::from_utf8_lossy(&run.stderr)
    );
    let text = std::fs::read_to_string(&out_file).unwrap();
    let net = ik::Network::parse(&text).expect("the IK accepts the trained file");
    assert_eq!(net.arc_links(), (2, 3));
    assert_eq!(net.parameters(), 451);
    let committed = ik::Network::parse(include_str!("../ik/nn/vsrp-nn-n3.json")).unwrap();
    eprintln!(
        "retrained sha256 {} (committed {}): {}",
        net.sha256(),
        committed.sha256(),
        if net.sha256() == committed.sha256() {
            "identical"
        } else {
            "differs"
        }
    );
    let fresh = alpha_rms(out_file.to_str().unwrap());
    let shipped = alpha_rms(&format!("{root}/ik/nn/vsrp-nn-n3.json"));
    assert!(
        (fresh - shipped).abs() <= 0.25 * shipped,
        "α rms {fresh} retrained vs {shipped} committed"
    );
    std::fs::remove_dir_all(&dir).ok();
}
