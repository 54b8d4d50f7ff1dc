//! Helpers of the multi-process tests: namespaces, launching, leftovers, cleanup.

#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::Mutex;
use std::time::{Duration, Instant};

use serde_json::Value;

pub mod channels;
pub mod netns;

pub const POLYARM: &str = env!("CARGO_BIN_EXE_polyarm");

/// The stack tests of one test binary run one at a time. Each needs four
/// processes woken 1000 times a second; on a 2-core machine two stacks at once
/// turn scheduling stalls into late cycles, and "0 lost cycles" would then test
/// the machine. Namespaces keep them apart anyway (see `parallel_namespaces`).
pub static SERIAL: Mutex<()> = Mutex::new(());

pub fn serial() -> std::sync::MutexGuard<'static, ()> {
    SERIAL.lock().unwrap_or_else(|e| e.into_inner())
}

/// A namespace unique to this test and process.
pub fn namespace(tag: &str) -> String {
    format!("t{}{}", std::process::id(), tag)
}

/// A fresh folder for the test's run folders and logs, under
/// `$TMPDIR/polyarm-tests`. The first call of a test binary removes the
/// folders of test processes that are gone (`t<pid>…`), so that runs do not
/// pile up there (about 1 GiB a suite); a failed test's folder stays, to be
/// read, until the next test binary starts.
pub fn scratch(ns: &str) -> PathBuf {
    let root = std::env::temp_dir().join("polyarm-tests");
    static SWEPT: std::sync::Once = std::sync::Once::new();
    SWEPT.call_once(|| {
        for e in std::fs::read_dir(&root).into_iter().flatten().flatten() {
            let name = e.file_name().to_string_lossy().into_owned();
            let pid: Option<u32> = name
                .strip_prefix('t')
                .map(|rest| {
                    rest.chars()
                        .take_while(char::is_ascii_digit)
                        .collect::<String>()
                })
                .and_then(|digits| digits.parse().ok());
            if pid.is_some_and(|p| p != std::process::id() && !alive(p)) {
                let _ = std::fs::remove_dir_all(e.path());
            }
        }
    });
    let dir = root.join(ns);
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// Runs `polyarm <args>`, which must succeed; its output.
pub fn polyarm_ok<S: AsRef<std::ffi::OsStr>>(args: &[S]) -> std::process::Output {
    let out = Command::new(POLYARM).args(args).output().unwrap();
    assert!(
        out.status.success(),
        "polyarm {:?}: {}",
        args.iter()
            .map(|a| a.as_ref().to_string_lossy().into_owned())
            .collect::<Vec<_>>(),
        String::from_utf8_lossy(&out.stderr)
    );
    out
}

/// The python of `target/<venv>`, with `requirements` (relative to the
/// repository) installed; made if missing or stale, as `.ci/run` makes it.
/// Fails, saying what to install, when python3 or its venv module is missing.
pub fn venv_python(venv: &str, requirements: &str) -> PathBuf {
    // Two tests of one file may ask at once: one makes it, the other waits.
    static MAKING: std::sync::Mutex<()> = std::sync::Mutex::new(());
    let _making = MAKING
        .lock()
        .unwrap_or_else(std::sync::PoisonError::into_inner);
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let venv = root.join("target").join(venv);
    let py = venv.join("bin/python");
    let requirements = root.join(requirements);
    let wanted = std::fs::read_to_string(&requirements).unwrap();
    let stamp = venv.join("requirements.installed");
    if py.exists() && std::fs::read_to_string(&stamp).ok().as_deref() == Some(wanted.as_str()) {
        return py;
    }
    let found = Command::new("python3").arg("--version").output();
    assert!(
        found.is_ok_and(|o| o.status.success()),
        "python3 is needed for the Python tests: install python3 and its venv module (Debian: apt install python3 python3-venv), then run .ci/run"
    );
    let made = Command::new("python3")
        .args(["-m", "venv"])
        .arg(&venv)
        .status()
        .unwrap();
    assert!(
        made.success(),
        "python3 -m venv failed: install python3-venv (Debian: apt install python3-venv)"
    );
    let pip = Command::new(venv.join("bin/pip"))
        .args(["install", "--quiet", "-r"])
        .arg(&requirements)
        .stdin(Stdio::null())
        .output()
        .unwrap();
    assert!(
        pip.status.success(),
        "pip install -r {}: {}",
        requirements.display(),
        String::from_utf8_lossy(&pip.stderr)
    );
    std::fs::write(&stamp, wanted).unwrap();
    py
}

/// Every file of `ns` in /dev/shm and /tmp/iceoryx2.
pub fn leftovers(ns: &str) -> Vec<String> {
    let prefix = format!("iox2_{ns}_");
    let mut found = Vec::new();
    if let Ok(rd) = std::fs::read_dir("/dev/shm") {
        for e in rd.flatten() {
            let name = e.file_name().to_string_lossy().into_owned();
            if name.starts_with(&prefix) {
                found.push(format!("/dev/shm/{name}"));
            }
        }
    }
    fn walk(dir: &Path, prefix: &str, found: &mut Vec<String>) {
        if let Ok(rd) = std::fs::read_dir(dir) {
            for e in rd.flatten() {
                let p = e.path();
                if p.is_dir() {
                    walk(&p, prefix, found);
                } else if e.file_name().to_string_lossy().starts_with(prefix) {
                    found.push(p.display().to_string());
                }
            }
        }
    }
    walk(Path::new("/tmp/iceoryx2"), &prefix, &mut found);
    found
}

/// `polyarm clean --namespace ns`, which must succeed (no node of it alive).
pub fn clean(ns: &str) {
    let out = Command::new(POLYARM)
        .args(["clean", "--namespace", ns])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "clean {ns}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
}

pub fn assert_no_leftovers(ns: &str) {
    let left = leftovers(ns);
    assert!(
        left.is_empty(),
        "namespace {ns} left {} files, e.g. {:?}",
        left.len(),
        &left[..left.len().min(3)]
    );
}

pub fn alive(pid: u32) -> bool {
    // SAFETY: signal 0 only checks for existence.
    unsafe { libc::kill(pid as i32, 0) == 0 }
}

/// `polyarm run` with the test's namespace; returns the exit code and the summary.
pub fn run_stack(ns: &str, args: &[&str]) -> (i32, Value, PathBuf) {
    let dir = scratch(ns);
    let summary = dir.join("summary.json");
    let out = Command::new(POLYARM)
        .arg("run")
        .args(["--set", &format!("namespace=\"{ns}\"")])
        .args(args)
        .arg("--out")
        .arg(&dir)
        .arg("--summary")
        .arg(&summary)
        .output()
        .expect("start polyarm run");
    let code = out.status.code().unwrap_or(-1);
    let value = std::fs::read_to_string(&summary)
        .ok()
        .and_then(|t| serde_json::from_str(&t).ok())
        .unwrap_or(Value::Null);
    if value.is_null() {
        panic!(
            "no summary; stderr: {}",
            String::from_utf8_lossy(&out.stderr)
        );
    }
    // The launcher's children must all be gone.
    let run_dir = PathBuf::from(value["run_dir"].as_str().unwrap());
    let pids: Value =
        serde_json::from_str(&std::fs::read_to_string(run_dir.join("pids.json")).unwrap()).unwrap();
    for (role, pid) in pids.as_object().unwrap() {
        assert!(
            !alive(pid.as_u64().unwrap() as u32),
            "{role} (pid {pid}) outlived polyarm run"
        );
    }
    (code, value, run_dir)
}

/// Processes started by a test, by role; killed by PID (never by name) if the
/// test ends early, and the namespace cleaned.
pub struct Procs {
    pub ns: String,
    pub dir: PathBuf,
    pub children: Vec<(String, Child)>,
}

impl Procs {
    pub fn new(ns: &str) -> Self {
        Self {
            ns: ns.to_string(),
            dir: scratch(ns),
            children: Vec::new(),
        }
    }

    /// `polyarm node <role> --namespace ns --report dir/<name>.json <args>`.
    pub fn start(&mut self, name: &str, role: &str, args: &[&str]) {
        let log = std::fs::File::create(self.dir.join(format!("{name}.log"))).unwrap();
        let child = Command::new(POLYARM)
            .args(["node", role, "--namespace", &self.ns])
            .arg("--report")
            .arg(self.dir.join(format!("{name}.json")))
            .args(args)
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(log)
            .spawn()
            .expect("start node");
        self.children.push((name.to_string(), child));
    }

    /// Any program (the Python IK), logged and killed like the nodes.
    pub fn start_program(
        &mut self,
        name: &str,
        program: &Path,
        args: &[impl AsRef<std::ffi::OsStr>],
    ) {
        let log = std::fs::File::create(self.dir.join(format!("{name}.log"))).unwrap();
        let child = Command::new(program)
            .args(args)
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(log)
            .spawn()
            .unwrap_or_else(|e| panic!("start {}: {e}", program.display()));
        self.children.push((name.to_string(), child));
    }

    pub fn pid(&self, name: &str) -> u32 {
        self.children
            .iter()
            .find(|(n, _)| n == name)
            .map(|(_, c)| c.id())
            .unwrap()
    }

    pub fn signal(&self, name: &str, sig: i32) {
        // SAFETY: a PID this test started and has not reaped.
        unsafe { libc::kill(self.pid(name) as i32, sig) };
    }

    /// Waits for `name` to exit, up to `limit`; returns its exit status.
    pub fn wait(&mut self, name: &str, limit: Duration) -> std::process::ExitStatus {
        let start = Instant::now();
        let child = &mut self.children.iter_mut().find(|(n, _)| n == name).unwrap().1;
        loop {
            if let Some(s) = child.try_wait().unwrap() {
                return s;
            }
            assert!(
                start.elapsed() < limit,
                "{name} still running after {limit:?}"
            );
            std::thread::sleep(Duration::from_millis(10));
        }
    }

    pub fn report(&self, name: &str) -> Value {
        let text = std::fs::read_to_string(self.dir.join(format!("{name}.json")))
            .unwrap_or_else(|_| panic!("{name} wrote no report; log: {}", self.log(name)));
        serde_json::from_str(&text).unwrap()
    }

    pub fn log(&self, name: &str) -> String {
        std::fs::read_to_string(self.dir.join(format!("{name}.log"))).unwrap_or_default()
    }

    pub fn clean(&self) {
        clean(&self.ns);
    }
}

impl Drop for Procs {
    fn drop(&mut self) {
        for (_, child) in &mut self.children {
            if child.try_wait().ok().flatten().is_none() {
                let _ = child.kill();
                let _ = child.wait();
            }
        }
        let _ = Command::new(POLYARM)
            .args(["clean", "--namespace", &self.ns])
            .output();
    }
}

/// The four processes on the circle, the IK as `ik_name` with `ik_args`.
pub fn start_circle(p: &mut Procs, common: &[&str], ik_name: &str, ik_args: &[&str]) {
    let on_circle = [common, &["--task", "circle"]].concat();
    p.start("arm_sim", "arm_sim", &on_circle);
    p.start("safety", "safety", &on_circle);
    p.start(ik_name, "ik", &[common, ik_args].concat());
    p.start("planner", "planner", &on_circle);
}

/// Zero limit violations of every kind, by arm_sim's own monitor.
pub fn assert_no_violations(a: &serde_json::Value, what: &str) {
    for kind in ["velocity", "acceleration", "position"] {
        assert_eq!(
            a["limit_violations"][kind]["count"], 0,
            "{what}: {kind} violations {}",
            a["limit_violations"]
        );
    }
    assert!(a["max_joint_speed_ratio"].as_f64().unwrap() <= 1.0 + 1e-9);
    assert!(a["max_joint_accel_ratio"].as_f64().unwrap() <= 1.0 + 1e-9);
}

/// The recording of a run against its summary: every message of every tick,
/// indexed, the CSV export one row per running tick, and the tracking read
/// back from it consistent with what the planner measured live.
pub fn check_recording(s: &serde_json::Value, dir: &std::path::Path) {
    let rec = &s["recording"];
    assert_eq!(rec["state_gaps"], 0, "{rec:#}");
    assert_eq!(rec["trace_gaps"], 0, "{rec:#}");
    assert_eq!(rec["over_limit"], 0, "{rec:#}");
    assert!(rec["chunk_indexes"].as_u64().unwrap() >= 1, "{rec:#}");
    let file = &rec["file_messages"];
    let count = |t: &str| {
        file[t]
            .as_u64()
            .unwrap_or_else(|| panic!("no {t} in {file:#}"))
    };
    let cycles = s["cycles"].as_u64().unwrap();
    let traces = s["trace_rows"].as_u64().unwrap();
    // One trace per running tick, all of them in the file.
    assert_eq!(count("/arm/trace"), traces, "{file:#}");
    // Every counted cycle was a tick. The run's cycles end at the one whose
    // command said done; when that command came a tick late, arm_sim ticked
    // once more before it stopped (a clean-clone run had 18 102 traces for
    // 18 101 cycles), so a trace may follow the last counted cycle.
    assert!(traces >= cycles, "{traces} traces for {cycles} cycles");
    // One state per tick: the warm-up ones, the one the loop closed on (no
    // task tick made it, so it has no trace), then one per running tick.
    let running = &rec["running_messages"];
    assert_eq!(
        running["/arm/state"].as_u64().unwrap(),
        traces + 1,
        "{running:#}"
    );
    assert!(count("/arm/state") > cycles, "{file:#}");
    // A command for every cycle that was neither lost nor superseded.
    let answered =
        cycles - s["lost_cycles"].as_u64().unwrap() - s["superseded_cycles"].as_u64().unwrap();
    let commands = running["/safety/command"].as_u64().unwrap();
    assert!(
        commands >= answered,
        "{commands} running commands for {answered} answered cycles"
    );
    // Derived channels: a latency and a QP row per command, a margin per trace.
    assert_eq!(count("/derived/latency"), count("/safety/command"));
    assert_eq!(count("/derived/qp"), count("/safety/command"));
    assert_eq!(count("/derived/margins"), traces);
    // And a joint-velocity row per state; the scene is drawn (tests/record.rs
    // checks its rate).
    assert_eq!(count("/derived/joint_velocity"), count("/arm/state"));
    assert!(count("/scene/arm") >= 1 && count("/scene/world") >= 1 && count("/tf") >= 2);
    // The planner's tracking, state by state: read back, it gives the
    // summary's figures exactly (one message per state the planner tracked).
    let tip = &rec["tip"];
    assert_eq!(
        count("/planner/tracking"),
        s["tracked_cycles"].as_u64().unwrap()
    );
    assert_eq!(tip["cycles"], s["tracked_cycles"], "{tip:#}");
    assert_eq!(tip["max_m"], s["max_tip_error_m"], "{tip:#}");
    assert_eq!(
        tip["undisturbed_cycles"], s["undisturbed_cycles"],
        "{tip:#}"
    );
    assert_eq!(
        tip["undisturbed_max_m"], s["max_tip_error_undisturbed_m"],
        "{tip:#}"
    );
    let (rms, live_rms) = (
        tip["rms_m"].as_f64().unwrap(),
        s["rms_tip_error_m"].as_f64().unwrap(),
    );
    assert!(
        (rms - live_rms).abs() <= 1e-12 * live_rms.max(1e-300),
        "{rms} vs {live_rms}"
    );
    // The CSV export: one row per trace, every row as wide as the header.
    let mcap = dir.join("run.mcap");
    polyarm_ok(&["export".as_ref(), "--csv".as_ref(), mcap.as_os_str()]);
    let csv = std::fs::read_to_string(dir.join("joints.csv")).unwrap();
    let mut lines = csv.lines();
    let n = s["links"].as_u64().unwrap() as usize;
    let width = lines.next().unwrap().split(',').count();
    assert_eq!(width, 1 + 3 * n + 2 + n + 4);
    let rows = lines
        .inspect(|l| assert_eq!(l.split(',').count(), width))
        .count() as u64;
    assert_eq!(rows, traces);
}
