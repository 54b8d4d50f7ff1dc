//! The live view against a client the project did not write: `polyarm run
//! --task circle --live ADDR` while `tools/ws-client` (node, with
//! `@foxglove/ws-protocol`, `ws` and `protobufjs`, pinned) connects,
//! subscribes to every channel, decodes every message with the schema its
//! channel advertised, and reports what it saw; this test holds that
//! against the run's summary and its recording: the schema names are the
//! ones expected, and each channel the file holds too has the file's schema.
//!
//! Network: only inside a network namespace this test makes (root and
//! iproute2's `ip`, as in tests/zenoh_cross_host.rs); the server listens on
//! that namespace's own loopback. Where one cannot be made, or node or the
//! client's packages are missing, the test says so and skips (with CI=true a
//! missing client install, which `.ci/run` does, fails it instead).

mod common;

use std::path::{Path, PathBuf};
use std::process::Stdio;
use std::time::{Duration, Instant};

use common::netns::{find_tool, wait_until, NetNs};
use common::*;
use serde_json::Value;

/// The address inside the test's network namespace.
const ADDR: &str = "127.0.0.1:8765";
/// A run and a client that take longer than this are killed (by PID) and fail.
const LIMIT: Duration = Duration::from_secs(240);
/// Task time: the circle's 3 s and 0.1 s of settling, then the arm holds
/// still at its end for 1.9 s, so that the last state a client sees is at
/// the end even when the viewer (below every stage) was starved for a while there.
const DURATION_S: &str = "5";
/// Task cycles from which the arm holds still (3.2 s at 1 kHz).
const HOLD_FROM: u64 = 3200;
/// The tip the client decoded against the one of the run's final joints:
/// the same joints (the arm at rest, its error halved every cycle for over
/// a thousand cycles) through two implementations of the same sum of sines
/// and cosines: far below any drawing's resolution.
const TIP_TOLERANCE_M: f64 = 1e-6;
/// The last state's joints against the run's final ones: the same numbers
/// (the arm at rest), through protobuf and JSON; 1e-6 rad is 1e-6 m at a
/// 1-m link's end.
const JOINT_TOLERANCE_RAD: f64 = 1e-6;

fn client_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tools/ws-client")
}

/// Why this machine cannot run the test, if it cannot.
fn unavailable() -> Option<String> {
    if find_tool("node").is_none() {
        return Some("node is not installed".into());
    }
    if !client_dir()
        .join("node_modules/@foxglove/ws-protocol")
        .is_dir()
    {
        let why = "tools/ws-client is not installed (npm ci --prefix tools/ws-client)";
        assert!(std::env::var("CI").is_err(), "{why}: .ci/run installs it");
        return Some(why.into());
    }
    None
}

fn read(path: &Path) -> Value {
    std::fs::read_to_string(path)
        .ok()
        .and_then(|t| serde_json::from_str(&t).ok())
        .unwrap_or(Value::Null)
}

/// The tip of `joints` (relative angles) with links of `l` metres.
fn tip(joints: &[f64], l: f64) -> [f64; 2] {
    let (mut psi, mut x, mut y) = (0.0, 0.0, 0.0);
    for q in joints {
        psi += q;
        x += l * f64::cos(psi);
        y += l * f64::sin(psi);
    }
    [x, y]
}

/// The run, with the client (and its `client_args`) connected during it;
/// the summary and what the client saw.
fn run_with_client(net: &NetNs, ns: &str, client_args: &[&str]) -> (i32, Value, Value) {
    let dir = scratch(ns);
    let summary = dir.join("summary.json");
    let client_out = dir.join("client.json");
    let mut run = net
        .command(POLYARM)
        .args(["run", "--task", "circle", "--live", ADDR, "--no-figures"])
        .args(["--duration", DURATION_S])
        .args(["--set", &format!("namespace=\"{ns}\"")])
        .arg("--out")
        .arg(&dir)
        .arg("--summary")
        .arg(&summary)
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(std::fs::File::create(dir.join("run.log")).unwrap())
        .spawn()
        .unwrap();
    let mut client = net
        .command("node")
        .arg(client_dir().join("client.mjs"))
        .args(["--url", &format!("ws://{ADDR}"), "--out"])
        .arg(&client_out)
        .args(["--connect-timeout-s", "120", "--max-s", "200"])
        .args(client_args)
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(std::fs::File::create(dir.join("client.log")).unwrap())
        .spawn()
        .unwrap();
    let deadline = Instant::now() + LIMIT;
    let code = wait_until(&mut run, "polyarm run --live", deadline);
    let client_code = wait_until(&mut client, "the ws-client", deadline);
    let log = std::fs::read_to_string(dir.join("client.log")).unwrap_or_default();
    assert_eq!(client_code, 0, "the client: {log} {}", read(&client_out));
    (code, read(&summary), read(&client_out))
}

/// Standard base64 (RFC 4648, padded), as the protocol carries a protobuf schema.
fn base64(bytes: &[u8]) -> String {
    const ABC: &[u8; 64] = b"ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";
    let mut out = String::new();
    for chunk in bytes.chunks(3) {
        let b = [
            chunk[0],
            *chunk.get(1).unwrap_or(&0),
            *chunk.get(2).unwrap_or(&0),
        ];
        let n = (u32::from(b[0]) << 16) | (u32::from(b[1]) << 8) | u32::from(b[2]);
        for i in 0..4 {
            if i <= chunk.len() {
                out.push(ABC[(n >> (18 - 6 * i) & 63) as usize] as char);
            } else {
                out.push('=');
            }
        }
    }
    out
}

/// Each channel the run's recording holds too was advertised live with the
/// file's schema name and bytes; the live view has all of the file's but
/// the four wire mirrors it only draws and plots from.
fn same_schemas_as_the_file(advertised: &serde_json::Map<String, Value>, s: &Value) {
    let file = s["recording"]["file"].as_str().expect("the run recorded");
    let rec = record::Recording::open(Path::new(file)).unwrap();
    let mut file_only = Vec::new();
    for ch in rec.channels().unwrap() {
        let Some(a) = advertised.get(&ch.topic) else {
            file_only.push(ch.topic);
            continue;
        };
        assert_eq!(a["schema_name"], ch.schema_name.as_str(), "{}", ch.topic);
        assert_eq!(a["schema_encoding"], ch.schema_encoding.as_str());
        assert_eq!(a["encoding"], ch.message_encoding.as_str());
        assert_eq!(a["schema"], base64(&ch.schema).as_str(), "{}", ch.topic);
    }
    file_only.sort();
    assert_eq!(file_only, common::channels::FILE_ONLY);
}

#[test]
fn an_independent_client_sees_the_circle_run_live() {
    if let Some(why) = unavailable() {
        eprintln!("live: skipped: {why}");
        return;
    }
    let net = match NetNs::new("lv") {
        Ok(n) => n,
        Err(why) => {
            eprintln!("live: skipped: no network namespace of the test's own ({why}); the host's loopback is not used");
            return;
        }
    };
    let _serial = serial();
    let ns = namespace("live");
    let (code, s, c) = run_with_client(&net, &ns, &[]);
    assert_eq!(code, 0, "run not ok: {}", s["problems"]);
    // Every channel advertised with a protobuf schema, under the name the
    // client expects (polyarm.v1.* or foxglove.*), and none other.
    assert_eq!(c["unexpected_schemas"], serde_json::json!([]), "{c}");
    let advertised = c["advertised"].as_object().unwrap();
    assert_eq!(advertised.len(), 10, "{c}");
    for (topic, a) in advertised {
        assert_eq!(a["encoding"], "protobuf", "{topic}: {a}");
        assert_eq!(a["schema_encoding"], "protobuf", "{topic}: {a}");
        assert!(
            c["messages"][topic].as_u64() > Some(0),
            "{topic}: none decoded"
        );
    }
    assert_eq!(c["decode_errors"], 0, "{}", c["error"]);
    same_schemas_as_the_file(advertised, &s);
    // The arm's joint count, in the state and as the scene drew it.
    let links = s["links"].as_u64().unwrap();
    assert_eq!(links, 3);
    let last = &c["last_state"];
    assert_eq!(last["links"].as_u64(), Some(links), "{c}");
    assert_eq!(last["q"].as_array().map(Vec::len), Some(links as usize));
    assert_eq!(c["arm_scene"]["links"].as_u64(), Some(links), "{c}");
    assert_eq!(c["arm_scene"]["frame_id"], "task");
    assert!(c["world_scene"]["entities"].as_array().is_some(), "{c}");
    let children: Vec<&str> = c["tf_children"]
        .as_array()
        .unwrap()
        .iter()
        .filter_map(Value::as_str)
        .collect();
    assert!(
        children.contains(&"task") && children.contains(&"tip"),
        "{children:?}"
    );
    // States: some, no more than the viewer drained, no more than were published.
    let states = c["states"].as_u64().unwrap();
    let drained = s["live"]["states"].as_u64().unwrap();
    let published = last["cycle"].as_u64().unwrap() + 1;
    assert!(
        states > 0 && states <= drained && drained <= published,
        "{states} {drained} {published}"
    );
    assert_eq!(c["messages"]["/arm/state"].as_u64(), Some(states));
    // Every state the viewer sent that the client did not get was dropped
    // by the server, and counted.
    let missed = c["state_cycle_gaps"].as_u64().unwrap();
    let viewer_gaps = s["live"]["state_gaps"].as_u64().unwrap();
    let drops = s["live"]["client_drops"].as_u64().unwrap();
    assert!(
        drops >= missed.saturating_sub(viewer_gaps),
        "{missed} states missed ({viewer_gaps} by the viewer), {drops} counted"
    );
    // The last state it decoded is from the hold at the end (the DONE one
    // unless the viewer was starved then), at the run's final joints.
    let run_cycle = last["run_cycle"].as_u64().unwrap_or(0);
    assert!(
        run_cycle >= HOLD_FROM,
        "the last state the client saw is of task cycle {run_cycle}, before the hold at the end: {}",
        s["live"]
    );
    let final_joints = final_joints(&s);
    for (i, q) in last["q"].as_array().unwrap().iter().enumerate() {
        let off = (q.as_f64().unwrap() - final_joints[i]).abs();
        assert!(
            off <= JOINT_TOLERANCE_RAD,
            "joint {i}: {q} vs {}",
            final_joints[i]
        );
    }
    // The last drawing of the arm (at the end the newest state is drawn)
    // has its tip at the final joints' tip.
    let want = tip(&final_joints, 1.0);
    let got = [
        c["arm_scene"]["tip"][0].as_f64().unwrap(),
        c["arm_scene"]["tip"][1].as_f64().unwrap(),
    ];
    let off = ((got[0] - want[0]).powi(2) + (got[1] - want[1]).powi(2)).sqrt();
    assert!(
        off <= TIP_TOLERANCE_M,
        "tip {got:?} vs the final joints' {want:?}: {off} m"
    );
    assert_no_leftovers(&ns);
}

/// The final joints of the run's summary.
fn final_joints(s: &Value) -> Vec<f64> {
    s["final_joints"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_f64().unwrap())
        .collect()
}

/// A client that stops reading for 2.5 s (its TCP buffers 16 KiB, in the
/// test's namespace): the server drops its oldest messages, so after the
/// pause it gets states with cycles missing, and still the newest, to the
/// end of the run at the final joints; the stack loses no cycle, and the
/// client is not disconnected. The server counts what it dropped
/// (`client_drops`, the vendored SDK's patch): at least every state the
/// client missed that the viewer had sent.
#[test]
fn a_slow_client_loses_its_oldest_messages_and_the_stack_none() {
    if let Some(why) = unavailable() {
        eprintln!("live: skipped: {why}");
        return;
    }
    let net = match NetNs::new("ls") {
        Ok(n) => n,
        Err(why) => {
            eprintln!("live: skipped: no network namespace of the test's own ({why}); the host's loopback is not used");
            return;
        }
    };
    net.small_tcp_buffers()
        .expect("the namespace's TCP buffers");
    let _serial = serial();
    let ns = namespace("liveslow");
    let (code, s, c) = run_with_client(&net, &ns, &["--pause-at-s", "0.5", "--pause-s", "2.5"]);
    assert_eq!(code, 0, "run not ok: {}", s["problems"]);
    assert_eq!(s["lost_cycles"], 0, "{}", s["problems"]);
    assert_eq!(c["decode_errors"], 0, "{}", c["error"]);
    assert_eq!(c["error"], Value::Null, "{c}");
    let pause = &c["pause"];
    assert_eq!(pause["resumed"], true, "{c}");
    let (before, after) = (
        pause["last_cycle_before"].as_u64().unwrap(),
        pause["first_cycle_after"].as_u64().unwrap(),
    );
    // 2.5 s at 1 kHz is 2500 states, and the backlog of 4096 messages of
    // every channel holds about 600 of them: most of the pause's states
    // were dropped by the server (the client's gaps less those the viewer
    // itself missed, starved, which no client could have had).
    let gaps = c["state_cycle_gaps"].as_u64().unwrap();
    let viewer_gaps = s["live"]["state_gaps"].as_u64().unwrap();
    assert!(
        gaps.saturating_sub(viewer_gaps) >= 1000,
        "{gaps} states missed over the pause ({before} → {after}), {viewer_gaps} by the viewer"
    );
    let drops = s["live"]["client_drops"].as_u64().unwrap();
    assert!(
        drops >= gaps - viewer_gaps,
        "the server counted {drops} dropped messages, the client missed {gaps} states ({viewer_gaps} by the viewer)"
    );
    eprintln!(
        "slow client: {} states, {gaps} missed ({viewer_gaps} by the viewer), last before the pause {before}, first after {after}; the server dropped {drops} messages",
        c["states"]
    );
    assert!(pause["states_after"].as_u64() > Some(0), "{c}");
    // The newest was kept: the last state is of the hold at the end.
    let last = &c["last_state"];
    assert!(
        last["run_cycle"].as_u64().unwrap_or(0) >= HOLD_FROM,
        "{last}"
    );
    let want = final_joints(&s);
    for (i, q) in last["q"].as_array().unwrap().iter().enumerate() {
        let off = (q.as_f64().unwrap() - want[i]).abs();
        assert!(off <= JOINT_TOLERANCE_RAD, "joint {i}: {q} vs {}", want[i]);
    }
    assert_no_leftovers(&ns);
}

#[test]
fn a_taken_port_is_a_one_line_error() {
    if let Some(why) = unavailable() {
        eprintln!("live: skipped: {why}");
        return;
    }
    let net = match NetNs::new("lp") {
        Ok(n) => n,
        Err(why) => {
            eprintln!("live: skipped: no network namespace of the test's own ({why}); the host's loopback is not used");
            return;
        }
    };
    let ns = namespace("taken");
    // A holder of the port: node, listening until the test kills it.
    let mut holder = net
        .command("node")
        .args([
            "-e",
            "require('net').createServer().listen(8765, '127.0.0.1', () => console.log('up'))",
        ])
        .stdout(Stdio::piped())
        .spawn()
        .unwrap();
    let mut line = String::new();
    use std::io::BufRead;
    let _ = std::io::BufReader::new(holder.stdout.take().unwrap()).read_line(&mut line);
    assert_eq!(line.trim(), "up");
    let view = net
        .command(POLYARM)
        .args(["view", "--namespace", &ns, "--live", ADDR])
        .output()
        .unwrap();
    // `polyarm run --live` on it: the viewer starts first, so nothing else does.
    let dir = scratch(&ns);
    let run = net
        .command(POLYARM)
        .args(["run", "--task", "circle", "--live", ADDR])
        .args(["--set", &format!("namespace=\"{ns}\"")])
        .arg("--out")
        .arg(&dir)
        .output()
        .unwrap();
    let _ = holder.kill();
    let _ = holder.wait();
    for out in [&view, &run] {
        let err = String::from_utf8_lossy(&out.stderr);
        let lines: Vec<&str> = err.lines().filter(|l| l.starts_with("error:")).collect();
        assert_eq!(out.status.code(), Some(1), "{err}");
        assert_eq!(lines.len(), 1, "{err}");
        assert!(
            lines[0].contains("cannot listen on 127.0.0.1:8765"),
            "{err}"
        );
    }
    let started: Vec<PathBuf> = std::fs::read_dir(&dir)
        .unwrap()
        .flatten()
        .flat_map(|run_dir| {
            std::fs::read_dir(run_dir.path())
                .into_iter()
                .flatten()
                .flatten()
        })
        .map(|e| e.path())
        .filter(|p| p.extension().is_some_and(|x| x == "log") && !p.ends_with("viewer.log"))
        .collect();
    assert!(started.is_empty(), "started beside the viewer: {started:?}");
    clean(&ns);
    assert_no_leftovers(&ns);
}
