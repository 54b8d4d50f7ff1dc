//! The recorder on the runtime's clock check: it waits for a clock that has
//! not come yet, ends once that clock's node is gone, and closes a valid
//! file with its report (scheduling in the envelope's `realtime`).

use std::path::PathBuf;
use std::time::{Duration, Instant};

use bus::messages::{phase, StateHeader};
use bus::node::CommonArgs;
use serde_json::Value;

fn wait_until(what: &str, limit: Duration, mut done: impl FnMut() -> bool) {
    let since = Instant::now();
    while !done() {
        assert!(since.elapsed() < limit, "{what} within {limit:?}");
        std::thread::sleep(Duration::from_millis(10));
    }
}

/// The test's namespace files and folder, removed when it ends, passed or not.
struct Cleanup {
    ns: bus::Namespace,
    dir: PathBuf,
}

impl Cleanup {
    fn new(name: &str) -> Self {
        let dir = std::env::temp_dir().join(name);
        std::fs::create_dir_all(&dir).unwrap();
        Cleanup {
            ns: bus::Namespace::local(name),
            dir,
        }
    }
}

impl Drop for Cleanup {
    fn drop(&mut self) {
        let _ = self.ns.clean();
        let _ = std::fs::remove_dir_all(&self.dir);
    }
}

fn args(name: &str, dir: &std::path::Path) -> record::node::Args {
    record::node::Args {
        common: CommonArgs {
            namespace: Some(name.to_string()),
            report: Some(dir.join("recorder.json")),
            ..CommonArgs::default()
        },
        out: dir.join("run.mcap"),
        attach: Vec::new(),
        ready: Some(dir.join("ready")),
        limit_mib: 16,
        task: None,
        history_s: record::node::HISTORY_S,
        history_mib: record::node::HISTORY_MIB,
    }
}

#[test]
fn the_recorder_waits_for_the_clock_and_ends_once_it_is_gone() {
    let name = format!("rec_clock_{}", std::process::id());
    let cleanup = Cleanup::new(&name);
    let dir = cleanup.dir.clone();
    let path = |f: &str| -> PathBuf { dir.join(f) };
    let args = args(&name, &dir);
    let recorder = std::thread::spawn(move || record::node::run(args));
    wait_until("the recorder ready", Duration::from_secs(10), || {
        path("ready").exists()
    });
    // No clock yet: it keeps recording (it never saw one go).
    std::thread::sleep(Duration::from_millis(500));
    assert!(!recorder.is_finished(), "stopped before the clock came");

    let clock = cleanup.ns.create_node("arm_sim").unwrap();
    std::thread::sleep(Duration::from_millis(500));
    assert!(!recorder.is_finished(), "stopped while the clock ran");
    drop(clock);
    // It ends because the clock's node is gone (its report says so below),
    // not on any timeout of its own.
    wait_until("the recorder's end", Duration::from_secs(30), || {
        recorder.is_finished()
    });
    recorder.join().unwrap().unwrap();

    let report: Value =
        serde_json::from_str(&std::fs::read_to_string(path("recorder.json")).unwrap()).unwrap();
    assert_eq!(report["runtime"]["clock_gone"], true, "{report:#}");
    assert_eq!(report["done_seen"], false, "{report:#}");
    assert_eq!(report["file"], path("run.mcap").display().to_string());
    assert!(report["elapsed_s"].as_f64().unwrap() > 1.0, "{report:#}");
    assert!(report.get("sched_idle").is_none(), "{report:#}");
    // Below every stage: beside SCHED_FIFO stages (this machine permits
    // them) on the normal scheduler, else SCHED_IDLE or nice 19.
    let realtime = &report["realtime"];
    let fifo = bus::sched::fifo_permitted(bus::sched::TOP_PRIORITY).is_ok();
    if fifo {
        assert_eq!(realtime["below_fifo_stages"], true, "{report:#}");
    } else {
        assert!(
            realtime["sched_idle"] == true || realtime["niceness"] == 19,
            "{report:#}"
        );
    }
    let rec = record::Recording::open(&path("run.mcap")).unwrap();
    assert!(rec.counts().unwrap().values().all(|n| *n == 0));
}

#[test]
fn the_recorder_drains_on_its_ticks_and_ends_after_the_done_state() {
    let name = format!("rec_done_{}", std::process::id());
    let cleanup = Cleanup::new(&name);
    let dir = cleanup.dir.clone();
    let args = args(&name, &dir);
    let recorder = std::thread::spawn(move || record::node::run(args));
    wait_until("the recorder ready", Duration::from_secs(10), || {
        dir.join("ready").exists()
    });
    let ns = &cleanup.ns;
    let clock = ns.create_node("arm_sim").unwrap();
    let links = config::StackConfig::default().links;
    let state = bus::open::state_outlet(&clock, ns, links).unwrap();
    for cycle in 0..=100u64 {
        let phase = if cycle == 100 {
            phase::DONE
        } else {
            phase::RUNNING
        };
        state
            .send(2 * links, |p| {
                p.fill(0.0);
                StateHeader {
                    cycle,
                    phase,
                    ..StateHeader::default()
                }
            })
            .unwrap();
        std::thread::sleep(Duration::from_millis(1));
    }
    let done = Instant::now();
    wait_until("the recorder's end", Duration::from_secs(30), || {
        recorder.is_finished()
    });
    // The linger after DONE, with the clock still there.
    assert!(
        done.elapsed() >= Duration::from_millis(300),
        "{:?}",
        done.elapsed()
    );
    recorder.join().unwrap().unwrap();
    let report: Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("recorder.json")).unwrap()).unwrap();
    assert_eq!(report["done_seen"], true, "{report:#}");
    assert_eq!(report["state_gaps"], 0, "{report:#}");
    assert_eq!(report["runtime"]["clock_gone"], false, "{report:#}");
    let rec = record::Recording::open(&dir.join("run.mcap")).unwrap();
    let counts = rec.counts().unwrap();
    assert_eq!(counts["/arm/state"], 101, "{counts:?}");
    assert_eq!(counts["/derived/joint_velocity"], 101, "{counts:?}");
    // Every state stamped 0 and of no links: the world once, no arm.
    assert_eq!(counts["/scene/world"], 1, "{counts:?}");
    assert_eq!(counts["/scene/arm"], 0, "{counts:?}");
    drop((state, clock));
}
