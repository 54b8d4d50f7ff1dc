//! The live view against a client the project did not write: `polyarm run
//! --task circle --live ADDR` while `tools/ws-client` (node, with
//! `@foxglove/ws-protocol`, `ws` and `protobufjs`, pinned) connects,
//! subscribes to the scene and to `/arm/state`, decodes every message with
//! the schema its channel advertised, and reports what it saw; this test
//! holds that against the run's summary.
//!
//! Network: only inside a network namespace this test makes (root and
//! iproute2's `ip`, as in tests/zenoh_cross_host.rs); the server listens on
//! that namespace's own loopback. Where one cannot be made, or node or the
//! client's packages are missing, the test says so and skips (with CI=true a
//! missing client install, which `.ci/run` does, fails it instead).

mod common;

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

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

fn find_tool(tool: &str) -> Option<PathBuf> {
    let path = std::env::var("PATH").unwrap_or_default();
    let found = path
        .split(':')
        .chain(["/usr/local/sbin", "/usr/sbin", "/sbin", "/usr/bin", "/bin"])
        .map(|d| Path::new(d).join(tool))
        .find(|p| p.is_file());
    found
}

fn client_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tools/ws-client")
}

/// A network namespace of this test's own, deleted when dropped.
struct NetNs {
    ip: PathBuf,
    name: String,
}

impl NetNs {
    /// Makes one with its loopback up, or says why it cannot.
    fn new(tag: &str) -> Result<Self, String> {
        // SAFETY: geteuid has no preconditions.
        if unsafe { libc::geteuid() } != 0 {
            return Err("a network namespace needs root".into());
        }
        let ip = find_tool("ip").ok_or("ip (iproute2) is not installed")?;
        let name = format!("pa{}{tag}", std::process::id() % 100_000);
        let ns = NetNs { ip, name };
        ns.ip(&["netns", "add", &ns.name])?;
        ns.ip(&["-n", &ns.name, "link", "set", "lo", "up"])?;
        Ok(ns)
    }

    fn ip(&self, args: &[&str]) -> Result<(), String> {
        let out = Command::new(&self.ip)
            .args(args)
            .output()
            .map_err(|e| e.to_string())?;
        if out.status.success() {
            Ok(())
        } else {
            Err(format!(
                "ip {args:?}: {}",
                String::from_utf8_lossy(&out.stderr).trim()
            ))
        }
    }

    /// `program args` inside the namespace (`ip netns exec` execs it: the
    /// child's PID is the program's).
    fn command(&self, program: &str) -> Command {
        let mut c = Command::new(&self.ip);
        c.args(["netns", "exec", &self.name, program]);
        c
    }
}

impl Drop for NetNs {
    fn drop(&mut self) {
        let _ = self.ip(&["netns", "del", &self.name]);
    }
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

/// Waits for `child` up to the deadline; kills it by PID past it.
fn wait(child: &mut Child, what: &str, deadline: Instant) -> i32 {
    loop {
        if let Ok(Some(status)) = child.try_wait() {
            return status.code().unwrap_or(-1);
        }
        if Instant::now() > deadline {
            let _ = child.kill();
            let _ = child.wait();
            panic!("{what} did not end within {} s", LIMIT.as_secs());
        }
        std::thread::sleep(Duration::from_millis(50));
    }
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

/// The run, with the client connected during it; the summary and what the client saw.
fn run_with_client(net: &NetNs, ns: &str) -> (i32, Value, Value) {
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
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(std::fs::File::create(dir.join("client.log")).unwrap())
        .spawn()
        .unwrap();
    let deadline = Instant::now() + LIMIT;
    let code = wait(&mut run, "polyarm run --live", deadline);
    let client_code = wait(&mut client, "the ws-client", deadline);
    let log = std::fs::read_to_string(dir.join("client.log")).unwrap_or_default();
    assert_eq!(client_code, 0, "the client: {log} {}", read(&client_out));
    (code, read(&summary), read(&client_out))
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
    let (code, s, c) = run_with_client(&net, &ns);
    assert_eq!(code, 0, "run not ok: {}", s["problems"]);
    // Every channel the client decoded was advertised with a protobuf schema.
    for topic in ["/arm/state", "/scene/arm", "/scene/world", "/tf"] {
        let a = &c["advertised"][topic];
        assert_eq!(a["encoding"], "protobuf", "{topic}: {a}");
        assert_eq!(a["schema_encoding"], "protobuf", "{topic}: {a}");
    }
    assert_eq!(
        c["advertised"]["/scene/arm"]["schema_name"],
        "foxglove.SceneUpdate"
    );
    assert_eq!(c["decode_errors"], 0, "{}", c["error"]);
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
    // The last state it decoded is from the hold at the end (the DONE one
    // unless the viewer was starved then), at the run's final joints.
    let run_cycle = last["run_cycle"].as_u64().unwrap_or(0);
    assert!(
        run_cycle >= HOLD_FROM,
        "the last state the client saw is of task cycle {run_cycle}, before the hold at the end: {}",
        s["live"]
    );
    let final_joints: Vec<f64> = s["final_joints"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_f64().unwrap())
        .collect();
    let want = tip(&final_joints, 1.0);
    let got = [
        last["tip"][0].as_f64().unwrap(),
        last["tip"][1].as_f64().unwrap(),
    ];
    let off = ((got[0] - want[0]).powi(2) + (got[1] - want[1]).powi(2)).sqrt();
    assert!(
        off <= TIP_TOLERANCE_M,
        "tip {got:?} vs the final joints' {want:?}: {off} m"
    );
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
