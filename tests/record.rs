//! The recorder, replay and `polyarm top` on real runs: the circle recorded
//! by default and read back against its summary, replayed through both IKs,
//! a recording made before protobuf still read, and a `top` attached to a
//! running stack that leaves its counts alone.

mod common;

use std::process::{Command, Stdio};
use std::time::Duration;

use common::*;
use serde_json::Value;

/// What the reference MCAP reader (`tools/mcap-check`) says of `file`.
fn mcap_check(file: &std::path::Path) -> Value {
    let py = venv_python("mcap-check-venv", "tools/mcap-check/requirements.txt");
    let out = Command::new(py)
        .arg(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/tools/mcap-check/check.py"
        ))
        .arg(file)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).unwrap()
}

/// The scene's drawings in the file against the grid replayed over the
/// file's own states: the arm is drawn on the first state at or past each
/// step of a 20 ms grid (1/SCENE_HZ of the stack's clock) from the first
/// state, restarted after a stall longer than a step, and on the last state
/// if it was not; the world and the root frame on a 1 s grid the same way.
/// So the counts are exact. Each drawing has the tip's transform and, once
/// the planner tracks, the target's; each world the root's.
fn check_scene(check: &Value, file: &std::path::Path) {
    use observe::scene::{due, ARM_PERIOD_NS, WORLD_PERIOD_NS};
    let rec = record::Recording::open(file).unwrap();
    let states: Vec<record::channels::StateJson> =
        rec.messages(record::channels::Channel::State).unwrap();
    let (mut next_arm, mut next_world) = (None, None);
    let (mut arm, mut world, mut last_drawn) = (0u64, 0u64, false);
    for st in &states {
        let ns = st.stamps.state_ns;
        world += u64::from(due(&mut next_world, ns, WORLD_PERIOD_NS));
        last_drawn = due(&mut next_arm, ns, ARM_PERIOD_NS);
        arm += u64::from(last_drawn);
    }
    arm += u64::from(!states.is_empty() && !last_drawn);
    let count = |t: &str| check["counts"][t].as_u64().unwrap_or(0);
    assert_eq!(count("/scene/arm"), arm, "over {} states", states.len());
    assert_eq!(count("/scene/world"), world, "over {} states", states.len());
    let tf = count("/tf");
    assert!(
        tf >= arm + world && tf <= 2 * arm + world,
        "{tf} transforms for {arm} drawings and {world} worlds"
    );
}

fn replay(file: &std::path::Path, ik: &str, extra: &[&str]) -> Value {
    let mut args: Vec<std::ffi::OsString> = ["replay", "--json", "--ik", ik]
        .iter()
        .chain(extra)
        .map(Into::into)
        .collect();
    args.push(file.into());
    serde_json::from_slice(&polyarm_ok(&args).stdout).unwrap()
}

/// The circle's recording holds every tick, and replaying it through the IK
/// that drove it gives back the recorded references; the pseudo-inverse
/// gets the same setpoints and tracks them too.
#[test]
fn the_circle_recorded_read_back_and_replayed() {
    let _guard = serial();
    let ns = namespace("rec");
    let (code, s, dir) = run_stack(&ns, &["--task", "circle", "--no-figures"]);
    assert_eq!(code, 0, "{s:#}");
    assert_eq!(s["lost_cycles"], 0);
    check_recording(&s, &dir);
    let file = dir.join("run.mcap");

    // The reference MCAP reader (Python, not the crate that wrote the file)
    // decompresses every chunk and decodes every message with the protobuf
    // schema its channel holds.
    let check = mcap_check(&file);
    assert_eq!(check["invalid"], 0, "{check:#}");
    assert_eq!(
        check["counts"], s["recording"]["file_messages"],
        "{check:#}"
    );
    assert_eq!(check["counts"].as_object().unwrap().len(), 13, "{check:#}");
    assert_eq!(
        check["schemas"],
        common::channels::recording_schemas(),
        "{check:#}"
    );
    check_scene(&check, &file);
    for (topic, enc) in check["encodings"].as_object().unwrap() {
        assert_eq!(enc, &serde_json::json!(["protobuf", "protobuf"]), "{topic}");
    }
    assert_eq!(
        check["compression"],
        serde_json::json!(["zstd"]),
        "{check:#}"
    );
    let packed = check["chunk_bytes"].as_u64().unwrap();
    assert!(
        packed < check["chunk_bytes_uncompressed"].as_u64().unwrap(),
        "{check:#}"
    );
    let state_fields = &check["fields"]["/arm/state"];
    for f in ["cycle", "run_cycle", "phase", "stamps", "q", "qd"] {
        assert!(
            state_fields.as_array().unwrap().contains(&f.into()),
            "{check:#}"
        );
    }
    assert!(check["chunks"].as_u64().unwrap() >= 1, "{check:#}");
    // Every chunk holds messages, so the file's time range (the chunks'
    // first start) is the run's, as a viewer reads it.
    assert_eq!(check["chunks_without_messages"], 0, "{check:#}");
    let first = check["log_times"]
        .as_object()
        .unwrap()
        .values()
        .filter_map(|t| t[0].as_u64())
        .min();
    assert_eq!(check["first_chunk_start"].as_u64(), first, "{check:#}");
    assert_eq!(
        check["attachments"],
        serde_json::json!(["stack.toml", "task.toml"])
    );
    // The report's size is the file's.
    assert_eq!(
        s["recording"]["bytes"].as_u64().unwrap(),
        std::fs::metadata(&file).unwrap().len()
    );

    let same = replay(&file, "polygon", &[]);
    assert_eq!(same["recorded_ik"], "polygon");
    let cycles = same["cycles"].as_u64().unwrap();
    // One replayed row per task cycle the planner tracked (a hold or a
    // brake repeats a task cycle: the planner tracks that state too).
    assert!(
        cycles + 5 >= s["tracked_task_cycles"].as_u64().unwrap(),
        "{same:#}"
    );
    assert_eq!(same["unanswered_cycles"], 0);
    // The same IK on the same input: the same references, to rounding.
    let diff = same["joint_ref_diff_rad"]["max"].as_f64().unwrap();
    assert!(diff < 1e-9, "{same:#}");

    let pinv = replay(&file, "pinv", &[]);
    assert_eq!(pinv["cycles"].as_u64().unwrap(), cycles, "{pinv:#}");
    assert_eq!(pinv["unanswered_cycles"], 0);
    // Both references put the tip on the setpoint; the joints differ
    // (the redundancy is resolved differently) but not wildly.
    for ik in [&same, &pinv] {
        let e = ik["tip_error_m"]["replayed"]["max"].as_f64().unwrap();
        assert!(e < 1e-4, "{ik:#}");
    }
    assert!(pinv["joint_ref_diff_rad"]["max"].as_f64().unwrap() < std::f64::consts::PI);
    let csv = std::fs::read_to_string(dir.join("replay-pinv.csv")).unwrap();
    assert_eq!(csv.lines().count() as u64, cycles + 1);

    // Through live processes, at the recorded times: the polygon IK and
    // safety as real processes answer every task cycle, with the same references.
    let live = replay(&file, "polygon", &["--realtime"]);
    assert_eq!(live["mode"], "realtime");
    assert_eq!(live["cycles"].as_u64().unwrap(), cycles, "{live:#}");
    assert_eq!(live["unanswered_cycles"], 0, "{live:#}");
    assert!(
        live["joint_ref_diff_rad"]["max"].as_f64().unwrap() < 1e-9,
        "{live:#}"
    );
    let live_file = live["live_recording"].as_str().unwrap();
    assert!(std::path::Path::new(live_file).exists());
    assert_no_leftovers(&ns);
    assert_no_leftovers(live["live_namespace"].as_str().unwrap());
}

/// A process this test started, ended (by its PID) and reaped when dropped.
struct Spawned(std::process::Child);

impl Drop for Spawned {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

/// Beside two busy loops (as many as this machine's two cores) with the
/// stages on SCHED_FIFO, the recorder, on the normal scheduler below them,
/// still records every state and trace: as SCHED_IDLE it missed most of them.
#[test]
fn the_recording_is_complete_beside_two_busy_loops() {
    let _guard = serial();
    let ns = namespace("busy");
    let busy: Vec<Spawned> = (0..2)
        .map(|_| {
            Spawned(
                Command::new("sh")
                    .args(["-c", "while :; do :; done"])
                    .stdin(Stdio::null())
                    .spawn()
                    .unwrap(),
            )
        })
        .collect();
    let (code, s, _) = run_stack(
        &ns,
        &[
            "--task",
            "circle",
            "--no-figures",
            "--set",
            "node.realtime=true",
        ],
    );
    drop(busy);
    assert_eq!(code, 0, "{s:#}");
    if s["realtime"]["arm_sim"]["fifo_priority"].is_null() {
        eprintln!("SCHED_FIFO refused here: the recorder runs SCHED_IDLE, not checked");
        assert_no_leftovers(&ns);
        return;
    }
    let rec = &s["recording"];
    assert_eq!(rec["realtime"]["below_fifo_stages"], true, "{rec:#}");
    assert_eq!(rec["state_gaps"], 0, "{rec:#}");
    assert_eq!(rec["trace_gaps"], 0, "{rec:#}");
    assert_eq!(
        rec["file_messages"]["/arm/trace"], s["trace_rows"],
        "{rec:#}"
    );
    assert_eq!(s["lost_cycles"], 0, "{s:#}");
    assert_no_leftovers(&ns);
}

/// `polyarm top` attached for a whole run: it shows the stack at its rate,
/// and the stack still loses nothing and records every tick.
#[test]
fn top_attached_leaves_the_stack_alone() {
    let _guard = serial();
    let ns = namespace("top");
    let dir = scratch(&ns);
    let top = Command::new(POLYARM)
        .args(["top", "--plain", "--interval-ms", "250", "--namespace", &ns])
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let (code, s, run_dir) = run_stack(&ns, &["--task", "circle", "--no-figures"]);
    let out = top.wait_with_output().unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert_eq!(code, 0, "{s:#}");
    assert_eq!(s["lost_cycles"], 0, "{s:#}");
    check_recording(&s, &run_dir);
    let text = String::from_utf8_lossy(&out.stdout);
    // A frame while running shows the state topic near 1 kHz.
    let rates: Vec<u64> = text
        .lines()
        .filter(|l| l.starts_with("arm/state"))
        .filter_map(|l| l.split_whitespace().nth(1)?.parse().ok())
        .collect();
    assert!(rates.iter().any(|&r| r >= 500), "{text}");
    assert!(text.contains("planner->ik"), "{text}");
    assert!(text.contains("lost 0"), "{text}");
    let _ = std::fs::remove_dir_all(dir);
    std::thread::sleep(Duration::from_millis(10));
    assert_no_leftovers(&ns);
}

/// `polyarm record` started before a stack that does not record itself:
/// it waits for the stack, records it, and closes the file when it is done.
#[test]
fn polyarm_record_attaches_to_a_running_stack() {
    let _guard = serial();
    let ns = namespace("attach");
    // Apart from the run's folder, which run_stack makes anew.
    let dir = scratch(&format!("{ns}-recorder"));
    let file = dir.join("attached.mcap");
    let log_path = dir.join("record.log");
    let mut recorder = Command::new(POLYARM)
        .args(["record", "--namespace", &ns, "--out"])
        .arg(&file)
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(std::fs::File::create(&log_path).unwrap())
        .spawn()
        .unwrap();
    // It has tapped every topic once it says it is up.
    let since = std::time::Instant::now();
    while !std::fs::read_to_string(&log_path)
        .unwrap()
        .contains("recorder up")
    {
        assert!(
            since.elapsed() < Duration::from_secs(30),
            "the recorder did not come up"
        );
        std::thread::sleep(Duration::from_millis(10));
    }
    let (code, s, _) = run_stack(&ns, &["--task", "circle", "--no-record", "--no-figures"]);
    let status = recorder.wait().unwrap();
    let log = std::fs::read_to_string(&log_path).unwrap();
    assert!(status.success(), "{log}");
    assert_eq!(code, 0, "{s:#}");
    assert!(s["recording"].is_null(), "--no-record wrote a recording");
    assert!(log.contains("recorded"), "{log}");
    let report: Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("attached.recorder.json")).unwrap())
            .unwrap();
    assert_eq!(report["state_gaps"], 0, "{report:#}");
    assert_eq!(report["trace_gaps"], 0, "{report:#}");
    // Attached before the loop closed: every tick is in the file.
    let csv = dir.join("attached.csv");
    polyarm_ok(&[
        "export".as_ref(),
        "--csv".as_ref(),
        "--out".as_ref(),
        csv.as_os_str(),
        file.as_os_str(),
    ]);
    let rows = std::fs::read_to_string(dir.join("attached.csv"))
        .unwrap()
        .lines()
        .count() as u64
        - 1;
    assert_eq!(rows, s["trace_rows"].as_u64().unwrap());
    assert_no_leftovers(&ns);
}

/// A recording made before protobuf (JSON messages, uncompressed chunks: a
/// 50-cycle circle by commit 4574fa3) still exports and replays, and the
/// reference reader still validates it against its JSON Schemas.
#[test]
fn a_recording_made_before_protobuf_still_reads() {
    let (dir, file) = fixture("oldrec", "recording-json-v1-circle.mcap");
    let check = mcap_check(&file);
    assert_eq!(check["invalid"], 0, "{check:#}");
    assert_eq!(check["counts"]["/arm/trace"], 53, "{check:#}");
    for (topic, enc) in check["encodings"].as_object().unwrap() {
        assert_eq!(enc, &serde_json::json!(["json", "jsonschema"]), "{topic}");
    }
    assert_eq!(exported_rows(&dir, &file), 1 + 53);
    let same = replays_the_same(&file);
    assert_eq!(same["cycles"], 51, "{same:#}");
    let _ = std::fs::remove_dir_all(dir);
}

/// A copy of the fixture `name` in a scratch folder of its own.
fn fixture(tag: &str, name: &str) -> (std::path::PathBuf, std::path::PathBuf) {
    let dir = scratch(&namespace(tag));
    let file = dir.join("old.mcap");
    let from = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures")
        .join(name);
    std::fs::copy(from, &file).unwrap();
    (dir, file)
}

/// `polyarm export --csv` of `file`: its lines, the header's with them.
fn exported_rows(dir: &std::path::Path, file: &std::path::Path) -> u64 {
    let csv = dir.join("old.csv");
    polyarm_ok(&[
        "export".as_ref(),
        "--csv".as_ref(),
        "--out".as_ref(),
        csv.as_os_str(),
        file.as_os_str(),
    ]);
    std::fs::read_to_string(&csv).unwrap().lines().count() as u64
}

/// `file` replayed through the polygon IK, every cycle answered with the
/// recorded joint references (to 1e-9 rad); the replay's summary.
fn replays_the_same(file: &std::path::Path) -> Value {
    let same = replay(file, "polygon", &[]);
    assert_eq!(same["unanswered_cycles"], 0, "{same:#}");
    assert!(
        same["joint_ref_diff_rad"]["max"].as_f64().unwrap() < 1e-9,
        "{same:#}"
    );
    same
}

/// A protobuf recording made before the scene and the shared channels (a
/// 50-cycle circle by commit 31e6f44: nine channels, no scene) still
/// validates, exports and replays: export and replay read by topic, and the
/// topics they read kept their names and schemas.
#[test]
fn a_recording_made_before_the_shared_channels_still_reads() {
    let (dir, file) = fixture("pbrec", "recording-protobuf-31e6f44-circle.mcap");
    let check = mcap_check(&file);
    assert_eq!(check["invalid"], 0, "{check:#}");
    assert_eq!(check["counts"].as_object().unwrap().len(), 9, "{check:#}");
    assert!(check["counts"]["/scene/arm"].is_null(), "{check:#}");
    let traces = check["counts"]["/arm/trace"].as_u64().unwrap();
    assert_eq!(traces, 51, "{check:#}");
    // The derived channels and the command gained fields since (the brake,
    // the lead margin, d_safe, the binding rows): the file's messages read,
    // each new field at its default.
    use record::channels::{Channel, CommandJson, LatencyJson, MarginsJson, QpJson};
    let rec = record::Recording::open(&file).unwrap();
    let qp: Vec<QpJson> = rec.messages(Channel::Qp).unwrap();
    let latency: Vec<LatencyJson> = rec.messages(Channel::Latency).unwrap();
    let margins: Vec<MarginsJson> = rec.messages(Channel::Margins).unwrap();
    let commands: Vec<CommandJson> = rec.messages(Channel::Command).unwrap();
    assert_eq!((qp.len(), latency.len(), margins.len()), (78, 78, 51));
    assert_eq!(commands.len(), 78);
    assert!(qp.iter().all(|m| m.brake == 0 && m.binding_rows == 0));
    assert!(latency.iter().all(|m| m.lead_margin_us == 0.0));
    assert!(margins.iter().all(|m| m.d_safe_m == 0.0));
    assert!(commands
        .iter()
        .all(|c| c.binding_rows == 0 && c.binding_links.is_empty() && c.qd_cmd.len() == 3));
    assert_eq!(exported_rows(&dir, &file), 1 + traces);
    let same = replays_the_same(&file);
    assert!(same["cycles"].as_u64().unwrap() >= 45, "{same:#}");
    let _ = std::fs::remove_dir_all(dir);
}

/// A file that is not a recording, or an export without a format, ends with
/// one line that names what is wrong, and exit code 1.
#[test]
fn bad_recordings_are_refused_in_one_line() {
    let dir = scratch(&namespace("badrec"));
    let not_mcap = dir.join("not.mcap");
    std::fs::write(&not_mcap, b"this is not an MCAP file").unwrap();
    let missing = dir.join("missing.mcap");
    for (args, says) in [
        (
            vec![
                "replay".into(),
                "--ik".into(),
                "pinv".into(),
                not_mcap.clone().into_os_string(),
            ],
            "not.mcap",
        ),
        (
            vec!["export".into(), "--csv".into(), missing.into_os_string()],
            "missing.mcap",
        ),
        (vec!["export".into(), not_mcap.into_os_string()], "--csv"),
    ] as [(Vec<std::ffi::OsString>, &str); 3]
    {
        let out = Command::new(POLYARM).args(&args).output().unwrap();
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(1), "{args:?}: {stderr}");
        assert_eq!(stderr.lines().count(), 1, "{args:?}: {stderr}");
        assert!(stderr.contains(says), "{args:?}: {stderr}");
    }
}
