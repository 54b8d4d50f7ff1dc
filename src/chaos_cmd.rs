//! `polyarm chaos`: a fault matrix against a real stack. Each trial is one
//! `polyarm run` in a namespace of its own; at a random moment one process is
//! stopped for a while (SIGSTOP, then SIGCONT) or killed (SIGKILL), with or
//! without `--respawn`. The table says what held: completion, limit
//! violations, time to rest, cycles to recover, crashed survivors, files left.

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use anyhow::{bail, Context};
use rand::rngs::StdRng;
use rand::{RngExt, SeedableRng};
use serde_json::{json, Value};

use crate::run_cmd::timestamp;

#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Fault {
    /// SIGSTOP for a while, then SIGCONT.
    Stall,
    /// SIGKILL; the run stops the arm and ends.
    Kill,
    /// SIGKILL under `polyarm run --respawn`.
    KillRespawn,
}

impl Fault {
    fn name(self) -> &'static str {
        match self {
            Fault::Stall => "stall",
            Fault::Kill => "kill",
            Fault::KillRespawn => "kill+respawn",
        }
    }
}

#[derive(Debug, clap::Parser)]
#[command(name = "polyarm chaos")]
pub struct ChaosArgs {
    /// Task of every trial (built-in name or task file).
    #[arg(long, default_value = "circle")]
    pub task: String,
    /// Links of the arm (default: the task's, else the config's).
    #[arg(long)]
    pub links: Option<usize>,
    /// Task seconds per trial (default: the task's own length; a repeating
    /// task such as the circle needs it).
    #[arg(long)]
    pub duration: Option<f64>,
    /// Trials per process and fault kind (and per stall length given).
    #[arg(long, default_value_t = 20)]
    pub trials: usize,
    /// Processes to hit.
    #[arg(
        long,
        value_delimiter = ',',
        default_value = "arm_sim,safety,ik,planner"
    )]
    pub processes: Vec<String>,
    /// Fault kinds.
    #[arg(
        long,
        value_enum,
        value_delimiter = ',',
        default_value = "stall,kill,kill-respawn"
    )]
    pub faults: Vec<Fault>,
    /// Fixed stall lengths, ms (default: random, log-uniform over 5–1000 ms).
    #[arg(long, value_delimiter = ',')]
    pub stall_ms: Vec<u64>,
    /// Seed of the fault schedule.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Stack configuration (TOML) of every trial.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Override a config key of every trial (repeatable).
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub set: Vec<String>,
    /// Parent folder of the chaos folder.
    #[arg(long, default_value = "runs")]
    pub out: PathBuf,
    /// Also write the JSON report here.
    #[arg(long)]
    pub json: Option<PathBuf>,
}

use bus::half::ROLES;

/// One trial's plan.
struct Trial {
    process: String,
    fault: Fault,
    stall_ms: u64,
    /// When the fault comes, as a fraction of the task's duration after the loop closed.
    at_fraction: f64,
}

pub fn run(args: ChaosArgs) -> anyhow::Result<std::process::ExitCode> {
    for p in &args.processes {
        if !ROLES.contains(&p.as_str()) {
            bail!("--processes: '{p}' is not one of {}", ROLES.join(", "));
        }
    }
    let duration = task_seconds(&args)?;
    let mut rng = StdRng::seed_from_u64(args.seed);
    let mut trials = Vec::new();
    for process in &args.processes {
        for &fault in &args.faults {
            let lengths: Vec<Option<u64>> = if fault == Fault::Stall && !args.stall_ms.is_empty() {
                args.stall_ms.iter().map(|&m| Some(m)).collect()
            } else {
                vec![None]
            };
            for fixed in lengths {
                for _ in 0..args.trials {
                    // Log-uniform: as many short stalls as long ones.
                    let random_ms = (5f64.ln() + rng.random::<f64>() * (1000f64 / 5.0).ln()).exp();
                    trials.push(Trial {
                        process: process.clone(),
                        fault,
                        stall_ms: fixed.unwrap_or(random_ms.round() as u64),
                        at_fraction: 0.1 + 0.6 * rng.random::<f64>(),
                    });
                }
            }
        }
    }
    let dir = args.out.join(format!("chaos-{}", timestamp()));
    std::fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
    eprintln!(
        "polyarm chaos: {} trials of {} ({} s each) into {}",
        trials.len(),
        args.task,
        duration,
        dir.display()
    );
    let mut results = Vec::new();
    for (i, t) in trials.iter().enumerate() {
        if crate::run_cmd::interrupted() {
            break;
        }
        let r = run_trial(&args, duration, t, i, &dir)?;
        eprintln!(
            "  [{}/{}] {} {}{}: {}",
            i + 1,
            trials.len(),
            t.fault.name(),
            t.process,
            if t.fault == Fault::Stall {
                format!(" {} ms", t.stall_ms)
            } else {
                String::new()
            },
            r["verdict"].as_str().unwrap_or("?")
        );
        results.push(r);
    }
    let table = aggregate(&results);
    let report = json!({
        "task": args.task,
        "duration_s": duration,
        "trials_per_cell": args.trials,
        "seed": args.seed,
        "table": table,
        "trials": results,
    });
    let text = serde_json::to_string_pretty(&report)?;
    std::fs::write(dir.join("chaos.json"), &text)?;
    if let Some(p) = &args.json {
        std::fs::write(p, &text).with_context(|| format!("writing {}", p.display()))?;
    }
    let md = markdown(&report);
    std::fs::write(dir.join("chaos.md"), &md)?;
    print!("{md}");
    eprintln!("polyarm chaos: report in {}", dir.display());
    let all_met = table
        .as_array()
        .is_some_and(|rows| rows.iter().all(|r| r["targets_met"] == true));
    Ok(if all_met {
        std::process::ExitCode::SUCCESS
    } else {
        std::process::ExitCode::FAILURE
    })
}

fn read_json(path: &Path) -> Option<Value> {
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

/// Task seconds of one trial: `--duration`, else the plan's length, found the
/// way `polyarm run` finds it (the same config, links and task).
fn task_seconds(args: &ChaosArgs) -> anyhow::Result<f64> {
    if let Some(d) = args.duration {
        if !(d.is_finite() && d > 0.0) {
            bail!("--duration must be > 0");
        }
        return Ok(d);
    }
    let prepared = crate::run_cmd::prepare(&crate::run_cmd::RunArgs {
        config: args.config.clone(),
        task: args.task.clone(),
        links: args.links,
        set: args.set.clone(),
        ..<crate::run_cmd::RunArgs as clap::Parser>::parse_from(["polyarm run"])
    })?;
    Ok(prepared.plan.duration_s())
}

fn run_trial(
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
    let exe = std::env::current_exe().context("locating the polyarm binary")?;
    let mut cmd = Command::new(exe);
    cmd.arg("run").arg("--task").arg(&args.task);
    if let Some(d) = args.duration {
        cmd.arg("--duration").arg(d.to_string());
    }
    cmd.arg("--out")
        .arg(&out)
        .arg("--summary")
        .arg(&summary_path)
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
    for s in &args.set {
        cmd.arg("--set").arg(s);
    }
    if t.fault == Fault::KillRespawn {
        cmd.arg("--respawn");
    }
    cmd.stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::null());
    let mut launcher: Child = cmd.spawn().context("starting polyarm run")?;
    let started = Instant::now();

    // The fault comes a random part of the task after the loop closed.
    let mut fault_ns = 0u64;
    let mut cont_ns = 0u64;
    let mut folder = None;
    let closed = wait_for(started + Duration::from_secs(60), || {
        folder = run_folder(&out);
        folder.as_ref().is_some_and(|f| {
            std::fs::read_to_string(f.join("arm_sim.log")).is_ok_and(|l| l.contains("loop closed"))
        })
    });
    let mut injected = false;
    if let (true, Some(f)) = (closed, &folder) {
        std::thread::sleep(Duration::from_secs_f64(t.at_fraction * duration));
        let pid = read_json(&f.join("pids.json"))
            .and_then(|p| p[&t.process].as_u64())
            .map(|p| p as u32);
        if let (Some(pid), Ok(None)) = (pid, launcher.try_wait()) {
            injected = true;
            fault_ns = bus::time::now_ns();
            match t.fault {
                Fault::Stall => {
                    signal(pid, libc::SIGSTOP);
                    std::thread::sleep(Duration::from_millis(t.stall_ms));
                    signal(pid, libc::SIGCONT);
                    cont_ns = bus::time::now_ns();
                }
                Fault::Kill | Fault::KillRespawn => signal(pid, libc::SIGKILL),
            }
        }
    }
    let finished = wait_for(started + Duration::from_secs(180), || {
        matches!(launcher.try_wait(), Ok(Some(_)))
    });
    if !finished {
        // A launcher that hangs is a finding; end it and whatever it started.
        if let Some(pids) = folder
            .as_ref()
            .and_then(|f| read_json(&f.join("pids.json")))
        {
            for role in ROLES {
                if let Some(p) = pids[role].as_u64() {
                    signal(p as u32, libc::SIGKILL);
                }
            }
        }
        let _ = launcher.kill();
        let _ = launcher.wait();
    }
    let summary = read_json(&summary_path).unwrap_or(Value::Null);
    let left = crate::footprint::namespace_files(&ns);
    // Whatever a hung or failed trial left is removed, after it was counted.
    let _ = bus::topics::clean_namespace(&ns);
    Ok(judge(
        t, &summary, injected, finished, fault_ns, cont_ns, left,
    ))
}

/// One trial's outcome against the targets.
fn judge(
    t: &Trial,
    s: &Value,
    injected: bool,
    finished: bool,
    fault_ns: u64,
    cont_ns: u64,
    files_left: usize,
) -> Value {
    let violations: u64 = ["velocity", "acceleration", "position"]
        .iter()
        .map(|k| s["limit_violations"][k]["count"].as_u64().unwrap_or(0))
        .sum();
    let rate = s["rate_hz"].as_f64().unwrap_or(1000.0);
    let clock_killed = t.process == "arm_sim" && t.fault != Fault::Stall;
    // Every process but the one hit (and, respawned, that one too) must end well.
    let crashed: Vec<String> = s["exits"]
        .as_object()
        .map(|e| {
            e.iter()
                .filter(|(role, how)| {
                    let hit = role.as_str() == t.process && t.fault != Fault::Stall;
                    let respawned = t.fault == Fault::KillRespawn && !clock_killed;
                    (!hit || respawned) && how.as_str() != Some("exited with status 0")
                })
                .map(|(role, how)| format!("{role} {}", how.as_str().unwrap_or("?")))
                .collect()
        })
        .unwrap_or_default();
    let completed = s["ok"] == true;
    // After a kill that is not respawned: from the kill to the arm at rest.
    let rest_s = match (t.fault, clock_killed) {
        (Fault::Kill, false) => s["rest_at_ns"]
            .as_u64()
            .map(|r| r.saturating_sub(fault_ns) as f64 * 1e-9),
        _ => None,
    };
    let at_rest = s["final_velocities"].as_array().is_some_and(|v| {
        v.iter().all(|x| {
            x.as_f64()
                .is_some_and(|x| x.abs() <= arm_sim::tick::REST_SPEED)
        })
    });
    let bound = s["rest_bound_s"].as_f64().unwrap_or(0.0);
    // After a stall: from SIGCONT to the first tick that applied a pipeline
    // command again, if the arm braked during the stall; 0 if it never had to.
    let recover_cycles = (t.fault == Fault::Stall).then(|| {
        s["disturbance"]["episodes"]
            .as_array()
            .and_then(|eps| {
                eps.iter().find_map(|e| {
                    let (start, end) = (e["start_ns"].as_u64()?, e["end_ns"].as_u64()?);
                    (start <= cont_ns && end >= cont_ns).then_some(end)
                })
            })
            .map_or(0.0, |end| (end - cont_ns) as f64 * 1e-9 * rate)
    });
    let expect_completion = !matches!(t.fault, Fault::Kill) && !clock_killed;
    let mut misses = Vec::new();
    if !injected {
        misses.push("fault not injected (the run ended or never closed its loop)".to_string());
    }
    if !finished {
        misses.push("the launcher did not end within 180 s".into());
    }
    if expect_completion && !completed {
        misses.push(format!(
            "not completed: {}",
            crate::summary::problems_text(s).unwrap_or_else(|| "no summary".into())
        ));
    }
    if violations > 0 {
        misses.push(format!("{violations} limit violations"));
    }
    if !crashed.is_empty() {
        misses.push(format!("survivors crashed: {}", crashed.join(", ")));
    }
    if files_left > 0 {
        misses.push(format!("{files_left} files left behind"));
    }
    if t.fault == Fault::Kill && !clock_killed {
        match rest_s {
            Some(r) if at_rest && r <= bound => {}
            _ => misses.push(format!(
                "arm not at rest within {bound:.3} s (at rest: {at_rest}, after {rest_s:?} s)"
            )),
        }
    }
    json!({
        "process": t.process,
        "fault": t.fault.name(),
        "stall_ms": (t.fault == Fault::Stall).then_some(t.stall_ms),
        "completed": completed,
        "violations": violations,
        "worst_accel_ratio": s["limit_violations"]["acceleration"]["worst_ratio"],
        "time_to_rest_s": rest_s,
        "rest_bound_s": bound,
        "recover_cycles": recover_cycles,
        "survivors_crashed": crashed,
        "files_left": files_left,
        "lost_cycles": s["lost_cycles"],
        "superseded_cycles": s["superseded_cycles"],
        "run_dir": s["run_dir"],
        "verdict": if misses.is_empty() { "ok".to_string() } else { misses.join("; ") },
    })
}

/// One row per process and fault kind.
fn aggregate(results: &[Value]) -> Value {
    let mut rows: Vec<Value> = Vec::new();
    let mut keys: Vec<(String, String)> = Vec::new();
    for r in results {
        let k = (
            r["process"].as_str().unwrap_or("").to_string(),
            r["fault"].as_str().unwrap_or("").to_string(),
        );
        if !keys.contains(&k) {
            keys.push(k);
        }
    }
    for (process, fault) in keys {
        let cell: Vec<&Value> = results
            .iter()
            .filter(|r| r["process"] == process.as_str() && r["fault"] == fault.as_str())
            .collect();
        let count = |f: &dyn Fn(&Value) -> bool| cell.iter().filter(|r| f(r)).count();
        let max = |key: &str| {
            cell.iter()
                .filter_map(|r| r[key].as_f64())
                .fold(None, |m: Option<f64>, x| Some(m.map_or(x, |m| m.max(x))))
        };
        let stall_range = {
            let ms: Vec<u64> = cell.iter().filter_map(|r| r["stall_ms"].as_u64()).collect();
            (!ms.is_empty()).then(|| json!([ms.iter().min(), ms.iter().max()]))
        };
        rows.push(json!({
            "process": process,
            "fault": fault,
            "trials": cell.len(),
            "stall_ms": stall_range,
            "completed": count(&|r| r["completed"] == true),
            "violations": cell.iter().map(|r| r["violations"].as_u64().unwrap_or(0)).sum::<u64>(),
            "worst_time_to_rest_s": max("time_to_rest_s"),
            "rest_bound_s": max("rest_bound_s"),
            "max_recover_cycles": max("recover_cycles"),
            "survivors_crashed": count(&|r| r["survivors_crashed"].as_array().is_some_and(|c| !c.is_empty())),
            "files_left": cell.iter().map(|r| r["files_left"].as_u64().unwrap_or(0)).sum::<u64>(),
            "trials_ok": count(&|r| r["verdict"] == "ok"),
            "targets_met": cell.iter().all(|r| r["verdict"] == "ok"),
            "shortfalls": cell.iter().filter(|r| r["verdict"] != "ok").map(|r| r["verdict"].clone()).collect::<Vec<_>>(),
        }));
    }
    Value::Array(rows)
}

fn markdown(report: &Value) -> String {
    let mut out = format!(
        "chaos on `{}` ({} s per trial, seed {})\n\n",
        report["task"].as_str().unwrap_or("?"),
        report["duration_s"],
        report["seed"]
    );
    out += "| process | fault | trials | stall ms | completed | violations | worst time to rest (bound) | max cycles to recover | survivors crashed | files left | targets |\n";
    out += "| --- | --- | ---: | --- | ---: | ---: | --- | ---: | ---: | ---: | --- |\n";
    let f3 = |v: &Value| v.as_f64().map_or("-".into(), |x| format!("{x:.3}"));
    for r in report["table"].as_array().into_iter().flatten() {
        let stall = r["stall_ms"]
            .as_array()
            .map_or("-".into(), |a| format!("{}–{}", a[0], a[1]));
        let rest = if r["worst_time_to_rest_s"].is_null() {
            "-".to_string()
        } else {
            format!(
                "{} s ({} s)",
                f3(&r["worst_time_to_rest_s"]),
                f3(&r["rest_bound_s"])
            )
        };
        out += &format!(
            "| {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} |\n",
            r["process"].as_str().unwrap_or("?"),
            r["fault"].as_str().unwrap_or("?"),
            r["trials"],
            stall,
            r["completed"],
            r["violations"],
            rest,
            r["max_recover_cycles"]
                .as_f64()
                .map_or("-".into(), |x| format!("{x:.0}")),
            r["survivors_crashed"],
            r["files_left"],
            if r["targets_met"] == true {
                "met".to_string()
            } else {
                format!(
                    "missed in {} of {}",
                    r["trials"].as_u64().unwrap_or(0) - r["trials_ok"].as_u64().unwrap_or(0),
                    r["trials"]
                )
            }
        );
    }
    let shortfalls: Vec<String> = report["table"]
        .as_array()
        .into_iter()
        .flatten()
        .flat_map(|r| {
            r["shortfalls"]
                .as_array()
                .into_iter()
                .flatten()
                .map(move |s| {
                    format!(
                        "- {} {}: {}",
                        r["fault"].as_str().unwrap_or("?"),
                        r["process"].as_str().unwrap_or("?"),
                        s.as_str().unwrap_or("?")
                    )
                })
        })
        .collect();
    if !shortfalls.is_empty() {
        out += "\nShortfalls:\n";
        out += &shortfalls.join("\n");
        out += "\n";
    }
    out
}
