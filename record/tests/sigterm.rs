//! SIGTERM ends the recorder with its file closed and valid, and its report
//! written (alone in its test binary: the signal goes to the whole process).

use std::path::PathBuf;
use std::time::{Duration, Instant};

use bus::node::CommonArgs;
use serde_json::Value;

#[test]
fn sigterm_closes_the_recording() {
    let name = format!("rec_term_{}", std::process::id());
    let dir = std::env::temp_dir().join(&name);
    std::fs::create_dir_all(&dir).unwrap();
    let path = |f: &str| -> PathBuf { dir.join(f) };
    let args = record::node::Args {
        common: CommonArgs {
            namespace: Some(name.clone()),
            report: Some(path("recorder.json")),
            ..CommonArgs::default()
        },
        out: path("run.mcap"),
        attach: Vec::new(),
        ready: Some(path("ready")),
        limit_mib: 16,
        task: None,
        history_s: record::node::HISTORY_S,
        history_mib: record::node::HISTORY_MIB,
    };
    let recorder = std::thread::spawn(move || record::node::run(args));
    let since = Instant::now();
    while !path("ready").exists() {
        assert!(since.elapsed() < Duration::from_secs(10), "not ready");
        std::thread::sleep(Duration::from_millis(10));
    }
    // The runtime's WaitSet handles SIGTERM from its creation on, before `--ready`.
    let status = std::process::Command::new("kill")
        .args(["-TERM", &std::process::id().to_string()])
        .status()
        .unwrap();
    assert!(status.success());
    let asked = Instant::now();
    while !recorder.is_finished() {
        assert!(asked.elapsed() < Duration::from_secs(2), "SIGTERM ignored");
        std::thread::sleep(Duration::from_millis(10));
    }
    recorder.join().unwrap().unwrap();
    let report: Value =
        serde_json::from_str(&std::fs::read_to_string(path("recorder.json")).unwrap()).unwrap();
    assert_eq!(report["runtime"]["termination_requests"], 1, "{report:#}");
    assert_eq!(report["runtime"]["clock_gone"], false, "{report:#}");
    record::Recording::open(&path("run.mcap")).unwrap();
    let _ = bus::Namespace::local(&name).clean();
    let _ = std::fs::remove_dir_all(&dir);
}
