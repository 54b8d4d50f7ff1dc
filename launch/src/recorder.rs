//! How `polyarm run` starts its recorder and reads the recording back for the summary.

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use anyhow::{bail, Context};
use record::channels::{Channel, TrackingJson};
use record::Recording;
use serde_json::{json, Value};

/// How long the recorder may take to tap every topic.
const READY_TIMEOUT: Duration = Duration::from_secs(10);
/// After the stack is gone, how long the recorder may take to close its file.
const CLOSE_GRACE: Duration = Duration::from_secs(10);

/// Starts `polyarm node recorder` for a run and waits until it taps every
/// topic; `task` is the task file its scene channels draw.
///
/// # Errors
/// The recorder cannot start, or exits or stalls before it is ready.
pub fn start_recorder(
    exe: &Path,
    run_dir: &Path,
    config_path: &Path,
    task: &Path,
    attach: &[PathBuf],
    out: &Path,
) -> anyhow::Result<Child> {
    let ready = run_dir.join("recorder.ready");
    let mut cmd = Command::new(exe);
    cmd.arg("node")
        .arg("recorder")
        .arg("--config")
        .arg(config_path)
        .arg("--report")
        .arg(run_dir.join("recorder.json"))
        .arg("--out")
        .arg(out)
        .arg("--ready")
        .arg(&ready)
        .arg("--task")
        .arg(task);
    for a in attach {
        cmd.arg("--attach").arg(a);
    }
    let log = std::fs::File::create(run_dir.join("recorder.log"))?;
    cmd.stdin(Stdio::null()).stdout(Stdio::null()).stderr(log);
    {
        use std::os::unix::process::CommandExt;
        // Its own process group: the stack's ordered stop never reaches it.
        cmd.process_group(0);
    }
    let mut child = cmd.spawn().context("starting the recorder")?;
    let since = Instant::now();
    while !ready.exists() {
        if let Ok(Some(status)) = child.try_wait() {
            let why = crate::supervisor::last_error_line(&run_dir.join("recorder.log"))
                .unwrap_or_default();
            bail!(
                "the recorder {} before it was ready {why}",
                crate::supervisor::describe(status)
            );
        }
        if since.elapsed() > READY_TIMEOUT {
            let _ = child.kill();
            let _ = child.wait();
            bail!(
                "the recorder was not ready within {} s",
                READY_TIMEOUT.as_secs()
            );
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    let _ = std::fs::remove_file(&ready);
    Ok(child)
}

/// Waits for an observer (the recorder, the viewer) to end once the stack is
/// gone: SIGTERM after [`CLOSE_GRACE`], SIGKILL after twice that.
pub fn await_observer(child: &mut Child) {
    stop_observer(child, CLOSE_GRACE, 2 * CLOSE_GRACE);
}

/// Ends an observer the run will not use (a later start failed): SIGTERM
/// now, SIGKILL if it lingers past [`END_GRACE`].
pub fn end_observer(child: &mut Child) {
    stop_observer(child, Duration::ZERO, END_GRACE);
}

/// How long an observer ended by [`end_observer`] has to stop.
const END_GRACE: Duration = Duration::from_secs(2);

/// Waits for `child` to end: SIGTERM once `ask_after` has passed, SIGKILL
/// once `kill_after` has.
fn stop_observer(child: &mut Child, ask_after: Duration, kill_after: Duration) {
    let since = Instant::now();
    let mut asked = false;
    loop {
        if let Ok(Some(_)) = child.try_wait() {
            return;
        }
        if since.elapsed() >= ask_after && !asked {
            // SAFETY: the PID is this launcher's own child, not yet reaped.
            unsafe { libc::kill(child.id() as i32, libc::SIGTERM) };
            asked = true;
        }
        if since.elapsed() > kill_after {
            let _ = child.kill();
            let _ = child.wait();
            return;
        }
        std::thread::sleep(Duration::from_millis(10));
    }
}

/// Tracking read back from `/planner/tracking`: max and rms error over
/// every recorded state, and the max over undisturbed ones (the planner's
/// report sums up the same messages).
pub fn recorded_tracking(rec: &Recording) -> anyhow::Result<Value> {
    let tips = rec.decode::<TrackingJson>(Channel::Tracking)?;
    let (mut max, mut sum_sq, mut und_max, mut und) = (0.0f64, 0.0f64, 0.0f64, 0u64);
    for (_, t) in &tips {
        max = max.max(t.error_m);
        sum_sq += t.error_m * t.error_m;
        if t.undisturbed {
            und += 1;
            und_max = und_max.max(t.error_m);
        }
    }
    let n = tips.len();
    Ok(json!({
        "cycles": n,
        "max_m": max,
        "rms_m": if n > 0 { (sum_sq / n as f64).sqrt() } else { 0.0 },
        "undisturbed_cycles": und,
        "undisturbed_max_m": und_max,
    }))
}

/// The recorder's report with the file's own counts and the tracking read back.
pub fn recording_summary(report: &Value, rec: Option<&Recording>) -> Value {
    let mut out = if report.is_object() {
        report.clone()
    } else {
        json!({})
    };
    if let Some(rec) = rec {
        if let Ok(counts) = rec.counts() {
            out["messages_total"] = json!(counts.values().sum::<u64>());
            out["channels"] = json!(counts.len());
            out["file_messages"] = json!(counts);
        }
        out["chunk_indexes"] = json!(rec.chunk_indexes());
        match recorded_tracking(rec) {
            Ok(t) => out["tip"] = t,
            Err(e) => out["tip_error"] = json!(format!("{e:#}")),
        }
    }
    out
}
