//! `polyarm bench`'s second floor: the raw two-hop ring ([`crate::ring`]).
//! It starts both ends as processes of this binary, in a namespace of its
//! own (the combination's, with "ring" after it), with the combination's config (rate, n, wait, lead, scheduling),
//! and turns the clock's report into a bench entry of kind `ring`. It
//! ends only the processes it started, and cleans its namespace after them.

use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use anyhow::Context;
use serde_json::{json, Value};

/// The ring's entry for one combination: `set` is the combination's config
/// overrides; the ring runs in their namespace with "ring" after it.
///
/// # Errors
/// When an end cannot be started; an end that fails is reported in the entry.
pub fn measure(
    set: &[String],
    rate: f64,
    links: usize,
    duration_s: f64,
    dir: &Path,
    label: &str,
) -> anyhow::Result<Value> {
    let exe = std::env::current_exe().context("the polyarm binary")?;
    // The combination's namespace with "ring" after it, of the ring alone.
    let stack_namespace = set
        .iter()
        .rev()
        .find_map(|kv| {
            let (k, v) = kv.split_once('=')?;
            (k.trim() == "namespace").then(|| v.trim().trim_matches('"').to_string())
        })
        .unwrap_or_else(|| format!("bench{}", std::process::id()));
    let namespace = format!("{stack_namespace}ring");
    let mut args: Vec<String> = set
        .iter()
        .filter(|k| !k.trim_start().starts_with("namespace"))
        .flat_map(|kv| ["--set".to_string(), kv.clone()])
        .collect();
    args.extend([
        "--set".into(),
        format!("namespace=\"{namespace}\""),
        "--set".into(),
        format!("rate_hz={rate}"),
        "--set".into(),
        format!("links={links}"),
    ]);
    let clock_report = dir.join(format!("{label}-clock.json"));
    let echo_report = dir.join(format!("{label}-echo.json"));
    let start = |role: &str, report: &Path| -> anyhow::Result<Child> {
        let log = std::fs::File::create(dir.join(format!("{label}-{role}.log")))?;
        Command::new(&exe)
            .arg("ring")
            .arg("--role")
            .arg(role)
            .arg("--duration")
            .arg(duration_s.to_string())
            .args(&args)
            .arg("--report")
            .arg(report)
            .stdout(Stdio::null())
            .stderr(log)
            .spawn()
            .with_context(|| format!("starting the ring's {role}"))
    };
    let log = |role: &str| dir.join(format!("{label}-{role}.log"));
    let echo = start("echo", &echo_report)?;
    // The clock ends on its own after the duration; the echo when the
    // clock's last state (or its absence) says so. The echo is ended, and
    // the namespace cleaned, whatever happens to the clock.
    let limit = Duration::from_secs_f64(duration_s + 60.0);
    let clock_out =
        start("clock", &clock_report).and_then(|c| wait_or_kill(c, limit, &log("clock")));
    let echo_out = wait_or_kill(echo, Duration::from_secs(10), &log("echo"));
    let _ = bus::Namespace::local(&namespace).clean();
    let (clock_out, echo_out) = (clock_out?, echo_out?);
    let read = |p: &Path| -> Value {
        std::fs::read_to_string(p)
            .ok()
            .and_then(|t| serde_json::from_str(&t).ok())
            .unwrap_or(Value::Null)
    };
    let (c, e) = (read(&clock_report), read(&echo_report));
    let share = |r: &Value| match (r["cpu_s"].as_f64(), r["wall_s"].as_f64()) {
        (Some(cpu), Some(wall)) if wall > 0.0 => json!(cpu / wall),
        _ => Value::Null,
    };
    let problems: Vec<String> = [("clock", &clock_out), ("echo", &echo_out)]
        .iter()
        .filter(|(_, o)| !o.0)
        .map(|(role, o)| format!("ring {role}: {}", o.1.trim()))
        .collect();
    Ok(json!({
        "cycles": c["cycles"],
        "on_time_cycles": c["on_time_cycles"],
        "late_cycles": c["late_cycles"],
        "superseded_cycles": c["superseded_cycles"],
        "lost_cycles": c["lost_cycles"],
        "missed_ticks": c["missed_ticks"],
        "completed": c["cycles"].as_u64().is_some_and(|n| n > 0),
        "ok": problems.is_empty() && c["lost_cycles"] == 0,
        "problems": problems,
        "latency_ns": {"end_to_end": c["latency_ns"]},
        "latency_ns_raw": {"end_to_end": c["latency_ns_raw"]},
        "cpu_share": {"arm_sim": share(&c), "safety": share(&e)},
        "realtime": {"arm_sim": c["realtime"], "safety": e["realtime"]},
    }))
}

/// Waits for `child` up to `limit`, then kills it (by its own PID). Returns
/// whether it exited 0, and the last line of its log.
fn wait_or_kill(mut child: Child, limit: Duration, log: &Path) -> anyhow::Result<(bool, String)> {
    let started = Instant::now();
    let status = loop {
        match child.try_wait() {
            Ok(Some(status)) => break Some(status),
            Ok(None) => {}
            Err(_) => {
                let _ = child.kill();
                let _ = child.wait();
                break None;
            }
        }
        if started.elapsed() > limit {
            let _ = child.kill();
            let _ = child.wait();
            break None;
        }
        std::thread::sleep(Duration::from_millis(20));
    };
    let text = std::fs::read_to_string(log).unwrap_or_default();
    let last = text.lines().last().unwrap_or("").to_string();
    Ok(match status {
        Some(s) => (s.success(), last),
        None => (false, format!("killed after {} s; {last}", limit.as_secs())),
    })
}
