//! One trial of the fault matrix: `polyarm run` in a namespace of its own,
//! the fault injected by PID once the loop closed, and what the run left.

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use anyhow::Context;
use config::Role;
use serde_json::{json, Value};

use super::judge::{judge, Injection};
use super::{trial_sets, ChaosArgs, Fault, Trial};

pub(super) fn read_json(path: &Path) -> Option<Value> {
    serde_json::from_str(&std::fs::read_to_string(path).ok()?).ok()
}

/// The one run folder `polyarm run` made below `out`.
fn run_folder(out: &Path) -> Option<PathBuf> {
    std::fs::read_dir(out)
        .ok()?
        .flatten()
        .map(|e| e.path())
        .find(|p| p.is_dir())
}

fn wait_for(deadline: Instant, mut ready: impl FnMut() -> bool) -> bool {
    while Instant::now() < deadline {
        if ready() {
            return true;
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    false
}

fn signal(pid: u32, sig: libc::c_int) {
    // SAFETY: the PID comes from the run folder of a launcher this command started.
    unsafe { libc::kill(pid as i32, sig) };
}

/// The busy processes of one trial (`--load`). Dropping it ends each by its
/// PID (SIGKILL) and reaps it, on every path out of the trial; nothing else
/// is ever signalled.
struct Load {
    children: Vec<Child>,
}

impl Load {
    fn start(n: usize) -> anyhow::Result<Load> {
        use std::os::unix::process::CommandExt;
        let mut load = Load {
            children: Vec::with_capacity(n),
        };
        let parent = std::process::id();
        for _ in 0..n {
            let mut cmd = Command::new("sh");
            cmd.args(["-c", "while :; do :; done"])
                .stdin(Stdio::null())
                .stdout(Stdio::null())
                .stderr(Stdio::null());
            // SAFETY: prctl and getppid are async-signal-safe. Should chaos
            // itself die without unwinding (SIGKILL, an uncaught SIGINT),
            // the kernel ends the loop with it instead of leaving it spinning.
            unsafe {
                cmd.pre_exec(move || {
                    if libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGKILL) != 0 {
                        return Err(std::io::Error::last_os_error());
                    }
                    if libc::getppid() as u32 != parent {
                        return Err(std::io::Error::other("chaos ended before its load started"));
                    }
                    Ok(())
                })
            };
            // On an error the ones already started are ended by the drop.
            load.children
                .push(cmd.spawn().context("starting a --load process (sh)")?);
        }
        Ok(load)
    }

    fn pids(&self) -> Vec<u32> {
        self.children.iter().map(Child::id).collect()
    }
}

impl Drop for Load {
    fn drop(&mut self) {
        for child in &mut self.children {
            // Child::kill signals this child's own PID, which stays ours
            // (unreaped) until the wait below.
            let _ = child.kill();
            let _ = child.wait();
        }
    }
}

pub(super) fn run_trial(
    args: &ChaosArgs,
    duration: f64,
    t: &Trial,
    index: usize,
    dir: &Path,
) -> anyhow::Result<Value> {
    let label = format!(
        "{index:03}-{}-{}",
        t.fault.name().replace('+', "-"),
        t.process
    );
    let out = dir.join("trials").join(&label);
    std::fs::create_dir_all(&out)?;
    let ns = format!("chaos{}x{index}", std::process::id());
    let summary_path = out.join("summary.json");
    let mut cmd = launcher_command(args, t, &out, &ns, &summary_path)?;
    // The load runs from before the stack starts until the trial is over.
    let load = Load::start(args.load)?;
    let load_pids = load.pids();
    let mut launcher: Child = cmd.spawn().context("starting polyarm run")?;
    let started = Instant::now();

    // The fault comes a random part of the task after the loop closed.
    let mut folder = None;
    let closed = wait_for(started + Duration::from_secs(60), || {
        folder = run_folder(&out);
        folder.as_ref().is_some_and(|f| {
            std::fs::read_to_string(f.join("arm_sim.log")).is_ok_and(|l| l.contains("loop closed"))
        })
    });
    let (injected, fault_ns, cont_ns) = match (closed, &folder) {
        (true, Some(f)) => inject(t, f, duration, &mut launcher),
        _ => (false, 0, 0),
    };
    let finished = await_launcher(&mut launcher, started, folder.as_deref());
    // The stack is gone: so goes the load.
    drop(load);
    let summary = read_json(&summary_path).unwrap_or(Value::Null);
    let run_dir = summary["run_dir"]
        .as_str()
        .map(PathBuf::from)
        .or(folder)
        .or_else(|| run_folder(&out));
    let arm = arm_report(run_dir.as_deref(), &summary);
    let left = launch::footprint::namespace_files(&bus::Namespace::local(&ns));
    // Whatever a hung or failed trial left is removed, after it was counted.
    let _ = bus::Namespace::local(&ns).clean();
    let mut r = judge(
        t,
        &summary,
        &arm,
        &Injection {
            injected,
            finished,
            fault_ns,
            cont_ns,
            files_left: left,
        },
    );
    r["load_pids"] = json!(load_pids);
    Ok(r)
}

/// `polyarm run` for one trial: quiet, unrecorded, in namespace `ns`, its
/// summary to `summary_path`.
fn launcher_command(
    args: &ChaosArgs,
    t: &Trial,
    out: &Path,
    ns: &str,
    summary_path: &Path,
) -> anyhow::Result<Command> {
    let exe = std::env::current_exe().context("locating the polyarm binary")?;
    let mut cmd = Command::new(exe);
    cmd.arg("run").arg("--task").arg(&args.task);
    if let Some(d) = args.duration {
        cmd.arg("--duration").arg(d.to_string());
    }
    cmd.arg("--out")
        .arg(out)
        .arg("--summary")
        .arg(summary_path)
        .arg("--no-figures")
        .arg("--no-record")
        .arg("--json")
        .arg("--set")
        .arg(format!("namespace=\"{ns}\""));
    if let Some(n) = args.links {
        cmd.arg("--links").arg(n.to_string());
    }
    if let Some(c) = &args.config {
        cmd.arg("--config").arg(c);
    }
    for s in trial_sets(args) {
        cmd.arg("--set").arg(s);
    }
    if t.fault == Fault::KillRespawn {
        cmd.arg("--respawn");
    }
    cmd.stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::null());
    Ok(cmd)
}

/// Waits the trial's moment, then stalls or kills `t.process` (its PID from
/// the run folder `f`) while the launcher runs: whether it did, when the
/// fault came and when a stalled process was let go on, ns.
fn inject(t: &Trial, f: &Path, duration: f64, launcher: &mut Child) -> (bool, u64, u64) {
    let (mut fault_ns, mut cont_ns) = (0u64, 0u64);
    std::thread::sleep(Duration::from_secs_f64(t.at_fraction * duration));
    let pid = read_json(&f.join("pids.json"))
        .and_then(|p| p[&t.process].as_u64())
        .map(|p| p as u32);
    let (Some(pid), Ok(None)) = (pid, launcher.try_wait()) else {
        return (false, fault_ns, cont_ns);
    };
    fault_ns = bus::time::now_ns();
    match t.fault {
        Fault::Stall => {
            signal(pid, libc::SIGSTOP);
            std::thread::sleep(Duration::from_millis(t.stall_ms));
            // The time before the signal: a SCHED_FIFO stage woken by
            // it preempts this process at once, and the arm may apply
            // its next command before a clock read after the signal.
            cont_ns = bus::time::now_ns();
            signal(pid, libc::SIGCONT);
        }
        Fault::Kill | Fault::KillRespawn => signal(pid, libc::SIGKILL),
    }
    (true, fault_ns, cont_ns)
}

/// Waits up to 180 s after the start for the launcher to end; one that
/// hangs is a finding: it and whatever it started (by the PIDs in its run
/// folder) are killed. True if it ended on its own.
fn await_launcher(launcher: &mut Child, started: Instant, folder: Option<&Path>) -> bool {
    let finished = wait_for(started + Duration::from_secs(180), || {
        matches!(launcher.try_wait(), Ok(Some(_)))
    });
    if !finished {
        if let Some(pids) = folder.and_then(|f| read_json(&f.join("pids.json"))) {
            for role in Role::ALL {
                if let Some(p) = pids[role.name()].as_u64() {
                    signal(p as u32, libc::SIGKILL);
                }
            }
        }
        let _ = launcher.kill();
        let _ = launcher.wait();
    }
    finished
}

/// arm_sim's own report (`arm_sim.json` in the run folder), else what the
/// summary copied of it; null when arm_sim left none (it was killed, or the
/// run never got that far).
fn arm_report(run_dir: Option<&Path>, s: &Value) -> Value {
    if let Some(a) = run_dir
        .and_then(|d| read_json(&d.join("arm_sim.json")))
        .filter(Value::is_object)
    {
        return a;
    }
    if s["limit_violations"].is_object() {
        return json!({
            "limit_violations": s["limit_violations"],
            "clearance_violations": s["clearance_violations"],
            "min_clearance_m": s["min_clearance_m"],
            "min_self_clearance_m": s["min_self_clearance_m"],
        });
    }
    Value::Null
}
