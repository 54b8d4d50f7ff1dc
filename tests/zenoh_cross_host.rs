//! The stack split over two hosts joined by Zenoh: safety and arm_sim on
//! host A, the planner and the IK on host B, `polyarm-link` on each.
//!
//! The two hosts are two network namespaces this test makes, joined by a
//! veth pair with addresses it picks, and each half runs in a mount
//! namespace of its own with a fresh tmpfs on /dev/shm and /tmp/iceoryx2:
//! the two iceoryx2 domains share no file, only the Zenoh session. That
//! needs root (CI runs as root), `ip` (iproute2) and `unshare` (util-linux);
//! without them the halves are two iceoryx2 domains (`link.domain`) over
//! loopback, and the test says so ([`hosts`]).
//!
//! `polyarm-link` comes from the workspace's `polyarm-link` package, which
//! `cargo test --workspace` builds beside `polyarm` (its own integration
//! test makes cargo build the binary).

mod common;
#[path = "zenoh_cross_host/hosts.rs"]
mod hosts;

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant};

use common::*;
use hosts::Hosts;
use serde_json::Value;

/// A lead that covers two link crossings and the two stages on the other
/// host with room for this VM's stalls (the README's table: measured need).
const LEAD: &str = "lead_ms=8";

/// `polyarm-link` beside `polyarm`, and no older than its sources: a test
/// run of this package alone does not rebuild another package's binary.
fn check_link_binary() {
    let link = Path::new(POLYARM).with_file_name("polyarm-link");
    let built = std::fs::metadata(&link)
        .and_then(|m| m.modified())
        .unwrap_or_else(|_| {
            panic!(
                "{} is missing: cargo test --workspace (or cargo build -p polyarm-link) builds it",
                link.display()
            )
        });
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    for dir in ["link/src", "bus/src"] {
        for e in std::fs::read_dir(root.join(dir)).unwrap().flatten() {
            let changed = e.metadata().and_then(|m| m.modified()).unwrap();
            assert!(
                changed <= built,
                "{} is older than {}: cargo test --workspace (or cargo build -p polyarm-link) rebuilds it",
                link.display(),
                e.path().display()
            );
        }
    }
}

/// Checks the link binary and says how the two hosts are made (see [`hosts`]).
fn hosts_ready() {
    check_link_binary();
    hosts::mode();
}

fn summary(path: &Path) -> Value {
    std::fs::read_to_string(path)
        .ok()
        .and_then(|t| serde_json::from_str(&t).ok())
        .unwrap_or(Value::Null)
}

/// The arguments of one half of the circle across the two hosts.
fn half(ns: &str, dir: &Path, host: usize, hosts: &Hosts) -> (Vec<String>, PathBuf) {
    let summary = dir.join(format!("{}.json", ["a", "b"][host]));
    let mut args: Vec<String> = [
        "run",
        "--task",
        "circle",
        "--no-record",
        "--set",
        &format!("namespace=\"{ns}\""),
        "--set",
        LEAD,
        "--link",
        "zenoh",
    ]
    .iter()
    .map(|s| s.to_string())
    .collect();
    if host == 0 {
        args.extend(["--only", "arm_sim,safety", "--listen", &hosts.listen].map(String::from));
    } else {
        args.extend(["--only", "planner,ik", "--connect", &hosts.connect].map(String::from));
    }
    args.extend([
        "--out".to_string(),
        dir.join("runs").display().to_string(),
        "--summary".to_string(),
        summary.display().to_string(),
    ]);
    (args, summary)
}

/// Checks one run's two summaries: both halves ok, the arm within its limits
/// with 0 lost cycles, and the other host's stages tracking every task cycle.
fn check_halves(a: &Value, b: &Value) {
    assert_eq!(a["ok"], true, "host A: {:?}", a["problems"]);
    assert_eq!(b["ok"], true, "host B: {:?}", b["problems"]);
    assert_eq!(a["lost_cycles"], 0, "host A");
    assert_no_violations(a, "host A");
    assert!(a["max_joint_speed_ratio"].as_f64().unwrap() <= 1.0 + 1e-9);
    // The circle is 3 s at 1 kHz: every state reached the planner on B, which
    // tracks the newest of those that came together (the rest are superseded).
    let planner = b["tracked_cycles"].as_u64().unwrap_or(0)
        + b["planner_superseded_states"].as_u64().unwrap_or(0);
    assert!(planner >= 3000, "host B's planner saw {planner} states");
    // Where nothing disturbed the loop, the tip is where the plan says (as on one host).
    let err = b["max_tip_error_undisturbed_m"].as_f64().unwrap();
    assert!(err <= 1e-6, "undisturbed tip error {err:e} m");
    let state_in = &b["link"]["inbound"]["arm/state"];
    let reference_in = &a["link"]["inbound"]["ik/reference"];
    assert!(
        state_in["received"].as_u64().unwrap_or(0) >= 3000,
        "{state_in}"
    );
    assert!(
        reference_in["received"].as_u64().unwrap_or(0) >= 3000,
        "{reference_in}"
    );
    // Host A timed each reference's round trip on its own clock alone.
    let round_trips = reference_in["round_trip_ns"]["count"].as_u64().unwrap_or(0);
    assert!(round_trips >= 3000, "{reference_in}");
    for s in [a, b] {
        assert_eq!(
            s["link"]["crossing"],
            serde_json::json!([
                format!("polyarm/{}/arm/state", s["namespace"].as_str().unwrap()),
                format!("polyarm/{}/ik/reference", s["namespace"].as_str().unwrap())
            ]),
            "only the two topics that cross are carried"
        );
    }
}

fn loop_closed(runs: &Path) -> bool {
    std::fs::read_dir(runs)
        .into_iter()
        .flatten()
        .flatten()
        .any(|d| {
            std::fs::read_to_string(d.path().join("arm_sim.log"))
                .is_ok_and(|t| t.contains("loop closed"))
        })
}

/// One circle split over two fresh hosts: A runs arm_sim + safety, B the
/// planner + IK, both started at once.
struct Split {
    dir: PathBuf,
    hosts: Hosts,
    summaries: [PathBuf; 2],
}

impl Split {
    fn start(tag: &str) -> Self {
        Self::start_with(tag, &[])
    }

    /// With `extra_b` on host B's command line, e.g. `--respawn`.
    fn start_with(tag: &str, extra_b: &[&str]) -> Self {
        let ns = namespace(&format!("z{tag}"));
        let dir = scratch(&ns);
        let mut hosts = Hosts::new(&ns, tag);
        let (args_a, sum_a) = half(&ns, &dir, 0, &hosts);
        let (mut args_b, sum_b) = half(&ns, &dir, 1, &hosts);
        args_b.extend(extra_b.iter().map(|a| a.to_string()));
        hosts.start(0, &dir.join("a.log"), &args_a);
        hosts.start(1, &dir.join("b.log"), &args_b);
        Split {
            dir,
            hosts,
            summaries: [sum_a, sum_b],
        }
    }

    /// Waits until host A's arm_sim closed the loop (the circle runs), then `then`.
    fn after_loop_closed(&self, then: Duration) {
        let runs = self.dir.join("runs");
        let deadline = Instant::now() + Duration::from_secs(60);
        while !loop_closed(&runs) && Instant::now() < deadline {
            std::thread::sleep(Duration::from_millis(20));
        }
        assert!(loop_closed(&runs), "the loop never closed");
        std::thread::sleep(then);
    }

    /// The PID of `role` on `host` (0: A, 1: B), from its launcher's pids.json.
    fn pid(&self, host: usize, role: &str) -> i32 {
        let suffix = ["-arm_sim+safety", "-planner+ik"][host];
        let runs = self.dir.join("runs");
        let deadline = Instant::now() + Duration::from_secs(10);
        loop {
            let found = std::fs::read_dir(&runs)
                .into_iter()
                .flatten()
                .flatten()
                .filter(|d| d.file_name().to_string_lossy().ends_with(suffix))
                .find_map(|d| {
                    let text = std::fs::read_to_string(d.path().join("pids.json")).ok()?;
                    serde_json::from_str::<Value>(&text).ok()?[role].as_i64()
                });
            if let Some(pid) = found {
                return pid as i32;
            }
            assert!(
                Instant::now() < deadline,
                "no {role} in host {host}'s pids.json"
            );
            std::thread::sleep(Duration::from_millis(20));
        }
    }

    /// Both halves' exit codes and summaries.
    fn finish(&mut self, limit: Duration) -> (Vec<i32>, Value, Value) {
        let codes = self.hosts.wait(limit);
        let logs: Vec<String> = ["a.log", "b.log"]
            .iter()
            .map(|l| std::fs::read_to_string(self.dir.join(l)).unwrap_or_default())
            .collect();
        eprintln!("host A:\n{}\nhost B:\n{}", logs[0], logs[1]);
        (
            codes,
            summary(&self.summaries[0]),
            summary(&self.summaries[1]),
        )
    }

    /// Ends the hosts, then checks that no shared-memory file of the test is
    /// left in this machine's /dev/shm or /tmp/iceoryx2 (see [`Hosts::close`]).
    fn close(self, killed: Option<usize>) {
        self.hosts.close(killed);
    }
}

#[test]
fn circle_across_two_hosts_over_zenoh() {
    hosts_ready();
    let _guard = serial();
    let mut split = Split::start("c");
    let (codes, a, b) = split.finish(Duration::from_secs(120));
    assert_eq!(codes, vec![0, 0], "A: {a:#}\nB: {b:#}");
    check_halves(&a, &b);
    assert_eq!(a["link"]["peer_losses"], 0);
    split.close(None);
}

/// A moment of the circle between 0.2 and 1.5 s after the loop closed, new
/// each run (said on stderr, so that a failure can be replayed).
fn random_moment() -> Duration {
    use rand::{RngExt, SeedableRng};
    let seed = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos() as u64);
    let ms = rand::rngs::StdRng::seed_from_u64(seed).random_range(200..1500);
    eprintln!("fault {ms} ms after the loop closed (seed {seed})");
    Duration::from_millis(ms)
}

/// One host's link stopped (SIGSTOP) for 500 ms at a random moment, then
/// continued: whatever waited crosses late, safety brakes if references
/// stop, and both halves end ok with 0 lost cycles and 0 limit violations.
fn link_stalled(host: usize, tag: &str) {
    hosts_ready();
    let _guard = serial();
    let mut split = Split::start(tag);
    split.after_loop_closed(random_moment());
    let link = split.pid(host, "link");
    // SAFETY: a link process this test's launcher started (pids.json).
    unsafe { libc::kill(link, libc::SIGSTOP) };
    std::thread::sleep(Duration::from_millis(500));
    // SAFETY: as above.
    unsafe { libc::kill(link, libc::SIGCONT) };
    let (codes, a, b) = split.finish(Duration::from_secs(120));
    assert_eq!(codes, vec![0, 0], "A: {a:#}\nB: {b:#}");
    check_halves(&a, &b);
    // The stall happened: nothing crossed for its 500 ms, and safety braked.
    let gap = |s: &Value, topic: &str| {
        s["link"]["inbound"][topic]["longest_gap_ms"]
            .as_f64()
            .unwrap_or(0.0)
    };
    let (to_b, to_a) = (gap(&b, "arm/state"), gap(&a, "ik/reference"));
    assert!(to_b >= 450.0 && to_a >= 450.0, "gaps {to_b} / {to_a} ms");
    assert!(a["stale_stops"].as_u64().unwrap_or(0) >= 1);
    split.close(None);
}

#[test]
fn host_a_link_stopped_for_half_a_second_both_halves_ok() {
    link_stalled(0, "sa");
}

#[test]
fn host_b_link_stopped_for_half_a_second_both_halves_ok() {
    link_stalled(1, "sb");
}

/// Host B's IK killed at a random moment under `--respawn`: host B starts
/// another, which gets the window the planner sends again; host A brakes
/// while no reference comes, and both halves end ok.
#[test]
fn host_b_ik_killed_and_respawned_both_halves_ok() {
    hosts_ready();
    let _guard = serial();
    let mut split = Split::start_with("r", &["--respawn"]);
    split.after_loop_closed(random_moment());
    let ik = split.pid(1, "ik");
    // SAFETY: the IK this test's launcher started (pids.json).
    unsafe { libc::kill(ik, libc::SIGKILL) };
    let (codes, a, b) = split.finish(Duration::from_secs(120));
    assert_eq!(codes, vec![0, 0], "A: {a:#}\nB: {b:#}");
    check_halves(&a, &b);
    let faults = b["faults"].to_string();
    assert!(
        faults.contains("\"process\":\"ik\"") && faults.contains("\"respawned\":true"),
        "{faults}"
    );
    split.close(None);
}

#[test]
fn zenoh_link_dropped_for_a_second_brakes_and_resumes() {
    hosts_ready();
    let _guard = serial();
    let mut split = Split::start("d");
    // A second into the circle, host A's end of the link goes down for 1 s.
    split.after_loop_closed(Duration::from_millis(1000));
    split.hosts.drop_link(Duration::from_millis(1000));
    let (codes, a, b) = split.finish(Duration::from_secs(120));
    assert_eq!(codes, vec![0, 0], "A: {a:#}\nB: {b:#}");
    check_halves(&a, &b);
    // Safety braked for lack of references while the link was down, and the
    // circle went on from where the arm stood once they came again.
    let stale = a["stale_stops"].as_u64().unwrap();
    assert!(stale >= 1, "stale stops {stale}");
    let gap = b["link"]["inbound"]["arm/state"]["longest_gap_ms"]
        .as_f64()
        .unwrap();
    assert!(gap >= 900.0, "the longest gap in states on B was {gap} ms");
    split.close(None);
}

/// A second into the circle every process of host `victim` dies at once; the
/// other host ends NOT ok (exit 1) once its link gives up on the peer. The
/// split (to close) and the survivor's summary.
fn survivor_of(victim: usize, tag: &str) -> (Split, Value) {
    hosts_ready();
    let mut split = Split::start(tag);
    split.after_loop_closed(Duration::from_millis(1000));
    split.hosts.kill_host(victim);
    let (codes, a, b) = split.finish(Duration::from_secs(60));
    let (code, survivor) = if victim == 0 {
        (codes[1], b)
    } else {
        (codes[0], a)
    };
    assert_eq!(code, 1, "survivor: {survivor:#}");
    let problems = survivor["problems"].to_string();
    assert!(
        problems.contains("the other half has been gone for 3.0 s"),
        "{problems}"
    );
    (split, survivor)
}

#[test]
fn host_a_brakes_the_arm_and_stops_when_host_b_dies() {
    let _guard = serial();
    let (split, a) = survivor_of(1, "k");
    // Safety braked the arm within its limits on its own. The cycles from
    // B's death on never got a command from the pipeline: they are the lost
    // ones, no more than the 3 s the link waits and the stop (1 kHz).
    assert_no_violations(&a, "host A");
    assert!(a["stale_stops"].as_u64().unwrap() >= 1);
    let lost = a["lost_cycles"].as_u64().unwrap();
    assert!(lost <= 5000, "{lost} lost cycles");
    let speeds = a["final_velocities"].as_array().unwrap();
    assert!(
        speeds.iter().all(|v| v.as_f64().unwrap().abs() < 1e-9),
        "the arm did not come to rest: {speeds:?}"
    );
    split.close(Some(1));
}

/// Needs no root: a split the launcher cannot run stops it in one line, with
/// exit code 2, before anything starts.
#[test]
fn a_split_that_cannot_run_is_refused_in_one_line() {
    let refused = |args: &[&str], says: &str| {
        let out = Command::new(POLYARM)
            .arg("run")
            .args(["--task", "circle", "--set", "namespace=\"zsplitargs\""])
            .args(args)
            .output()
            .unwrap();
        assert_eq!(out.status.code(), Some(2), "{args:?}");
        let err = String::from_utf8_lossy(&out.stderr);
        let lines: Vec<&str> = err.lines().collect();
        assert_eq!(lines.len(), 1, "{err}");
        assert!(
            lines[0].starts_with("error: ") && lines[0].contains(says),
            "{err}"
        );
    };
    refused(&["--only", "arm_sim,safety"], "--link zenoh");
    refused(&["--link", "zenoh"], "--only");
    refused(&["--domain", "zsplitargsA"], "--domain need --link zenoh");
    refused(
        &["--only", "arm_sim,safety", "--link", "zenoh"],
        "needs an endpoint",
    );
    // --only ROLES --link zenoh FLAG ENDPOINT, then `more`.
    let split =
        |roles: &'static str, flag: &'static str, endpoint: &'static str, more: &[&'static str]| {
            let mut args = vec!["--only", roles, "--link", "zenoh", flag, endpoint];
            args.extend_from_slice(more);
            args
        };
    let cases = [
        (
            split("arm_sim,planner", "--listen", "tcp/10.1.1.1:7447", &[]),
            "sense→act",
        ),
        (
            split(
                "arm_sim,safety,ik,planner",
                "--listen",
                "tcp/10.1.1.1:7447",
                &[],
            ),
            "not none or all",
        ),
        (
            split("planner,ik", "--connect", "10.1.1.1:7447", &[]),
            "not a Zenoh endpoint",
        ),
        (
            split(
                "planner,ik",
                "--connect",
                "tcp/10.1.1.1:7447",
                &["--domain", "a.b"],
            ),
            "link.domain",
        ),
    ];
    for (args, says) in &cases {
        refused(args, says);
    }
}

#[test]
fn host_b_stops_its_stages_when_host_a_dies() {
    let _guard = serial();
    let (split, b) = survivor_of(0, "j");
    // The planner and the IK ended cleanly: their clock (the link) was gone.
    for role in ["planner", "ik"] {
        assert_eq!(b["exits"][role], "exited with status 0", "{}", b["exits"]);
    }
    split.close(Some(0));
}
