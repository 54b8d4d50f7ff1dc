//! The default demo, the paper's Fig. 8, through the four real processes: the
//! arm crawls into the bottle with the paper's and the cycloid profile, and
//! with the pseudo-inverse IK following the planned tip path; the run folder
//! holds the record and valid figures; a bottle too narrow fails before start.

mod common;

use std::path::Path;

use common::*;
use serde_json::Value;

const TEST_DEADLINE: &str = "deadline_ms=50";
/// How near the tip must come to the inspection point, m (the summary's own bound).
const REACH_M: f64 = 1e-3;

fn check_bottle(s: &Value) {
    assert_eq!(s["task"], "bottle");
    assert_eq!(s["ok"], true, "{:?}", s["problems"]);
    assert_eq!(s["lost_cycles"], 0);
    check_margins(s);
    let ratio = s["max_joint_speed_ratio"].as_f64().unwrap();
    assert!(ratio <= 1.0 + 1e-9, "max_joint_speed_ratio {ratio}");
    let inspection = s["inspection"].as_array().unwrap();
    assert_eq!(inspection.len(), 1);
    let nearest = inspection[0]["nearest_m"].as_f64().unwrap();
    assert!(nearest <= REACH_M, "tip stayed {nearest} m from the point");
    // 6 stages of 3 s: the whole plan ran.
    assert!(s["cycles"].as_u64().unwrap() >= 18_000, "{}", s["cycles"]);
}

/// Every tick kept d_safe from the glass (to 1 mm) and the self margin, by
/// arm_sim's clearance monitor, and no limit of any kind was crossed.
fn check_margins(s: &Value) {
    let cv = &s["clearance_violations"];
    let d_safe = cv["margin_m"].as_f64().unwrap();
    let clearance = s["min_clearance_m"].as_f64().unwrap();
    assert!(
        clearance >= d_safe - 1e-3,
        "min clearance {clearance} m, d_safe {d_safe} m: {cv}"
    );
    assert_eq!(cv["obstacles"]["count"], 0, "{cv}");
    assert_eq!(cv["self_links"]["count"], 0, "{cv}");
    let own = s["min_self_clearance_m"].as_f64().unwrap();
    assert!(
        own >= cv["self_margin_m"].as_f64().unwrap(),
        "min self clearance {own}"
    );
    for kind in ["velocity", "acceleration", "position", "hold"] {
        assert_eq!(
            s["limit_violations"][kind]["count"], 0,
            "{kind}: {}",
            s["limit_violations"]
        );
    }
}

/// Two busy loops beside the stack, ended by PID when dropped.
struct BusyLoops(Vec<std::process::Child>);

impl BusyLoops {
    fn start(n: usize) -> Self {
        BusyLoops(
            (0..n)
                .map(|_| {
                    std::process::Command::new("sh")
                        .args(["-c", "while :; do :; done"])
                        .spawn()
                        .expect("start a busy loop")
                })
                .collect(),
        )
    }
}

impl Drop for BusyLoops {
    fn drop(&mut self) {
        for c in &mut self.0 {
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}

/// The bottle with each IK beside two busy loops, with the default
/// configuration: the run finishes, and every tick keeps d_safe to 1 mm and
/// every limit. The network may miss its inspection point; it must keep
/// d_safe all the same. The pinv IK runs its reference through the neck and
/// leans on the certificate most. Where this user may use SCHED_FIFO (CI runs
/// as root), the default (`node.realtime = auto`) must have given it to every
/// stage.
#[test]
fn the_default_bottle_beside_two_busy_loops_finishes_and_keeps_d_safe_with_every_ik() {
    let _guard = serial();
    for ik in ["polygon", "pinv", "nn"] {
        let ns = namespace(&format!("botload{ik}"));
        let load = BusyLoops::start(2);
        let (_, s, _) = run_stack(
            &ns,
            &[
                "--task",
                "bottle",
                "--ik",
                ik,
                "--no-record",
                "--no-figures",
            ],
        );
        drop(load);
        if bus::sched::fifo_permitted(bus::sched::TOP_PRIORITY).is_ok() {
            for role in ["arm_sim", "safety", "planner", "ik"] {
                assert!(
                    s["realtime"][role]["fifo_priority"].as_i64().is_some(),
                    "{ik}: {role} got no SCHED_FIFO by default: {}",
                    s["realtime"][role]
                );
            }
        }
        eprintln!(
            "bottle with {ik} beside two busy loops: min clearance {} m, {} refused, {} relaxed, {} missed ticks, problems {}",
            s["min_clearance_m"], s["refused_cycles"], s["fallback_cycles"], s["missed_ticks"], s["problems"]
        );
        assert_eq!(s["lost_cycles"], 0, "{ik}: {}", s["problems"]);
        check_margins(&s);
        // The run finished; the network's only allowed problem is its miss.
        let problems = s["problems"].as_array().unwrap();
        let allowed =
            |p: &Value| ik == "nn" && p.as_str().unwrap().contains("from inspection point");
        assert!(problems.iter().all(allowed), "{ik}: {problems:?}");
        assert_no_leftovers(&ns);
    }
}

/// A PNG: signature, an IHDR with a non-zero size, and the IEND chunk last.
fn png_size(path: &Path) -> (u32, u32) {
    let b = std::fs::read(path).unwrap();
    assert!(
        b.starts_with(b"\x89PNG\r\n\x1a\n"),
        "{} is no PNG",
        path.display()
    );
    assert_eq!(&b[12..16], b"IHDR");
    let w = u32::from_be_bytes(b[16..20].try_into().unwrap());
    let h = u32::from_be_bytes(b[20..24].try_into().unwrap());
    assert_eq!(
        &b[b.len() - 8..b.len() - 4],
        b"IEND",
        "{} is cut short",
        path.display()
    );
    (w, h)
}

/// A GIF: header, size, more than one image block, and the trailer.
fn gif_frames(path: &Path) -> usize {
    let b = std::fs::read(path).unwrap();
    assert!(b.starts_with(b"GIF89a"), "{} is no GIF", path.display());
    assert!(u16::from_le_bytes([b[6], b[7]]) > 0 && u16::from_le_bytes([b[8], b[9]]) > 0);
    assert_eq!(*b.last().unwrap(), 0x3B, "no GIF trailer");
    // Graphic control extensions, one per frame.
    b.windows(3).filter(|w| w == &[0x21, 0xF9, 0x04]).count()
}

/// `polyarm run` with no task is the bottle: ok, clear, on the point, and a
/// run folder with a full record and the figures the summary names.
#[test]
fn default_run_is_the_bottle_with_figures() {
    let _guard = serial();
    let ns = namespace("bottle");
    let (code, s, dir) = run_stack(&ns, &["--set", TEST_DEADLINE]);
    assert_eq!(code, 0, "{s:#}");
    check_bottle(&s);
    assert_eq!(
        s["search"]["stages"].as_u64().unwrap(),
        s["stages"].as_array().unwrap().len() as u64
    );
    let files: Vec<&str> = s["files"]
        .as_array()
        .unwrap()
        .iter()
        .map(|f| f.as_str().unwrap())
        .collect();
    for f in [
        "summary.json",
        "task.toml",
        "run.mcap",
        "snapshots.png",
        "joints.png",
        "tip.png",
        "motion.gif",
    ] {
        assert!(files.contains(&f), "{f} missing from {files:?}");
        assert!(
            std::fs::metadata(dir.join(f)).unwrap().len() > 0,
            "{f} is empty"
        );
    }
    for png in ["snapshots.png", "joints.png", "tip.png"] {
        let (w, h) = png_size(&dir.join(png));
        assert!(w >= 400 && h >= 300, "{png}: {w}×{h}");
    }
    let frames = gif_frames(&dir.join("motion.gif"));
    assert!(frames >= 50, "{frames} frames");
    // The shared memory the launcher budgets for holds what the stack took.
    let shm = s["memory"]["shm_bytes"].as_u64().unwrap();
    assert!(
        shm > 0 && shm <= s["shm_bound_bytes"].as_u64().unwrap(),
        "{shm} B in /dev/shm"
    );
    check_recording(&s, &dir);
    // The written task replays the found stages: it has them.
    let task = std::fs::read_to_string(dir.join("task.toml")).unwrap();
    assert!(task.contains("kind = \"shrink\""), "{task}");
    assert_no_leftovers(&ns);
}

/// The commands in the recording say which barrier rows bound: some did
/// on the pinv IK's way through the neck; a command with rows has their links (each
/// one of the arm's), had the QP run and is not a brake; none has more rows
/// than the filter builds.
fn check_binding_rows(s: &Value, dir: &Path) {
    use bus::messages::flags;
    let rec = record::Recording::open(&dir.join("run.mcap")).unwrap();
    let commands: Vec<record::channels::CommandJson> =
        rec.messages(record::channels::Channel::Command).unwrap();
    let links = s["links"].as_u64().unwrap() as u32;
    let rows = config::SafetyConfig::default().barrier_rows as u32;
    let mut bound = 0;
    for c in &commands {
        assert_eq!(
            c.binding_rows > 0,
            !c.binding_links.is_empty(),
            "cycle {}",
            c.cycle
        );
        assert!(
            c.binding_rows <= rows,
            "cycle {}: {} rows",
            c.cycle,
            c.binding_rows
        );
        assert!(
            c.binding_links.iter().all(|&l| l < links),
            "cycle {}: {:?}",
            c.cycle,
            c.binding_links
        );
        if c.binding_rows > 0 {
            assert_ne!(c.flags & flags::QP_ACTIVE, 0, "cycle {}", c.cycle);
            assert_eq!(c.flags & flags::BRAKE, 0, "cycle {}", c.cycle);
            bound += 1;
        }
    }
    eprintln!(
        "bottle: {bound} of {} commands with a binding barrier row",
        commands.len()
    );
    assert!(bound > 0, "no binding row in {} commands", commands.len());
}

#[test]
fn bottle_with_the_cycloid_profile() {
    let _guard = serial();
    let ns = namespace("bottlecyc");
    let (code, s, _) = run_stack(
        &ns,
        &[
            "--task",
            "bottle",
            "--profile",
            "cycloid",
            "--no-figures",
            "--set",
            TEST_DEADLINE,
        ],
    );
    assert_eq!(code, 0, "{s:#}");
    check_bottle(&s);
    assert_eq!(s["profile"], "cycloid");
    assert_no_leftovers(&ns);
}

/// The pseudo-inverse follows the planned tip path but not the planned shape,
/// so it leans on the safety filter's barrier rows to stay off the neck.
#[test]
fn bottle_with_the_pinv_ik_from_the_planned_path() {
    let _guard = serial();
    let ns = namespace("bottlepinv");
    let (code, s, dir) = run_stack(
        &ns,
        &[
            "--task",
            "bottle",
            "--ik",
            "pinv",
            "--no-figures",
            "--set",
            TEST_DEADLINE,
        ],
    );
    assert_eq!(code, 0, "{s:#}");
    check_bottle(&s);
    assert_eq!(s["ik"], "pinv");
    check_binding_rows(&s, &dir);
    assert_no_leftovers(&ns);
}

#[test]
fn too_narrow_a_neck_is_refused_before_any_process_starts() {
    let ns = namespace("narrow");
    let dir = scratch(&ns);
    let fixture = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/tests/fixtures/narrow-bottle.toml"
    );
    let out = std::process::Command::new(POLYARM)
        .args([
            "run",
            "--task",
            fixture,
            "--set",
            &format!("namespace=\"{ns}\""),
        ])
        .arg("--out")
        .arg(&dir)
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(err.lines().count(), 1, "{err}");
    assert!(
        err.contains("no structure from P6 (P5L1 … P2L4, L1P5 … L4P2) holds the tip there"),
        "{err}"
    );
    assert_eq!(
        std::fs::read_dir(&dir).unwrap().count(),
        0,
        "a run folder was made"
    );
    assert!(leftovers(&ns).is_empty());
}
