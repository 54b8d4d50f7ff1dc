//! `polyarm chaos`: a fault matrix against a real stack. Each trial is one
//! `polyarm run` in a namespace of its own; at a random moment one process is
//! stopped for a while (SIGSTOP, then SIGCONT) or killed (SIGKILL), with or
//! without `--respawn`. The table says what held: completion, limit and
//! clearance violations, the smallest clearance, time to rest, cycles to
//! recover, crashed survivors, files left. `--load` runs busy processes beside
//! every trial's stack, `--lag` gives the simulated arm an actuator lag.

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
    /// Busy processes (`sh -c 'while :; do :; done'`) beside every trial's
    /// stack, for the whole trial; ended by PID when the trial ends.
    #[arg(long, default_value_t = 0, value_name = "N")]
    pub load: usize,
    /// Actuator lag of the simulated arm in every trial, seconds (`--set
    /// arm.actuator_lag_s=S`; overrides the config's).
    #[arg(
        long,
        default_value_t = 0.0,
        value_name = "S",
        allow_negative_numbers = true
    )]
    pub lag: f64,
}

/// The config key `--lag` sets.
const LAG_KEY: &str = "arm.actuator_lag_s";

use config::Role;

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
        if Role::from_name(p).is_none() {
            bail!("--processes: '{p}' is not one of {}", Role::names(", "));
        }
    }
    if !(args.lag.is_finite() && args.lag >= 0.0) {
        bail!(
            "--lag must be a finite number of seconds >= 0, not {}",
            args.lag
        );
    }
    if args
        .set
        .iter()
        .any(|s| s.split_once('=').is_some_and(|(k, _)| k.trim() == LAG_KEY))
    {
        bail!("--set {LAG_KEY}: give the lag as --lag (the report records it)");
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
        "polyarm chaos: {} trials of {} ({} s each, load {}, lag {} s) into {}",
        trials.len(),
        args.task,
        duration,
        args.load,
        args.lag,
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
        "load": args.load,
        "lag_s": args.lag,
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
        set: trial_sets(args),
        ..<crate::run_cmd::RunArgs as clap::Parser>::parse_from(["polyarm run"])
    })?;
    Ok(prepared.plan.duration_s())
}

/// The `--set`s of every trial: the user's, then the lag (`{:?}` keeps a
/// TOML float: `0.0`, not the integer `0`).
fn trial_sets(args: &ChaosArgs) -> Vec<String> {
    let mut sets = args.set.clone();
    sets.push(format!("{LAG_KEY}={:?}", args.lag));
    sets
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
    for s in trial_sets(args) {
        cmd.arg("--set").arg(s);
    }
    if t.fault == Fault::KillRespawn {
        cmd.arg("--respawn");
    }
    cmd.stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::null());
    // The load runs from before the stack starts until the trial is over.
    let load = Load::start(args.load)?;
    let load_pids = load.pids();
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
                    // The time before the signal: a SCHED_FIFO stage woken by
                    // it preempts this process at once, and the arm may apply
                    // its next command before a clock read after the signal.
                    cont_ns = bus::time::now_ns();
                    signal(pid, libc::SIGCONT);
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
            for role in Role::ALL {
                if let Some(p) = pids[role.name()].as_u64() {
                    signal(p as u32, libc::SIGKILL);
                }
            }
        }
        let _ = launcher.kill();
        let _ = launcher.wait();
    }
    // The stack is gone: so goes the load.
    drop(load);
    let summary = read_json(&summary_path).unwrap_or(Value::Null);
    let run_dir = summary["run_dir"]
        .as_str()
        .map(PathBuf::from)
        .or(folder)
        .or_else(|| run_folder(&out));
    let arm = arm_report(run_dir.as_deref(), &summary);
    let left = crate::footprint::namespace_files(&bus::Namespace::local(&ns));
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

/// Limit violations of every row kind, by arm_sim's monitor (None: not in the report).
fn limit_violations(arm: &Value) -> Option<u64> {
    ["velocity", "acceleration", "position"]
        .iter()
        .map(|k| arm["limit_violations"][k]["count"].as_u64())
        .sum()
}

/// Clearance violations, obstacles and self (None: not in the report).
fn clearance_violations(arm: &Value) -> Option<u64> {
    ["obstacles", "self_links"]
        .iter()
        .map(|k| arm["clearance_violations"][k]["count"].as_u64())
        .sum()
}

/// What happened around one trial besides its summary.
struct Injection {
    injected: bool,
    finished: bool,
    fault_ns: u64,
    cont_ns: u64,
    files_left: usize,
}

/// One trial's outcome against the targets.
fn judge(t: &Trial, s: &Value, arm: &Value, how: &Injection) -> Value {
    let Injection {
        injected,
        finished,
        fault_ns,
        cont_ns,
        files_left,
    } = *how;
    let rate = s["rate_hz"].as_f64().unwrap_or(1000.0);
    let clock_killed = t.process == "arm_sim" && t.fault != Fault::Stall;
    // Counts from arm_sim's report, None without one: a killed arm_sim writes
    // none, and that is not "0 violations".
    let arm_reported = arm.is_object();
    let violations = limit_violations(arm);
    let clearance = clearance_violations(arm);
    let cv = &arm["clearance_violations"];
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
    // After a stall, the braking episode open at SIGCONT: the one the stall
    // caused (no stage behind a stopped one can answer before it runs again).
    // Null when the report has no episodes, or kept only the first ones
    // (`EPISODES_KEPT`) and not this one: unknown, not "never braked".
    let stall_episode = (t.fault == Fault::Stall)
        .then(|| {
            let eps = s["disturbance"]["episodes"].as_array()?;
            let found = eps.iter().find(|e| {
                matches!(
                    (e["start_ns"].as_u64(), e["end_ns"].as_u64()),
                    (Some(start), Some(end)) if start <= cont_ns && end >= cont_ns
                )
            });
            let truncated = s["disturbance"]["stalls"]
                .as_u64()
                .is_some_and(|n| n > eps.len() as u64);
            (found.is_some() || !truncated).then_some(found)
        })
        .flatten();
    // From SIGCONT to the first tick that applied a pipeline command again,
    // in cycles; 0 if the arm never had to brake.
    let recover_cycles = stall_episode.map(|e| {
        e.and_then(|e| e["end_ns"].as_u64())
            .map_or(0.0, |end| (end - cont_ns) as f64 * 1e-9 * rate)
    });
    // That episode's length in ticks (first braking tick to the first that
    // applied a pipeline command again); 0 if the arm never braked across it.
    let stall_gap_cycles =
        stall_episode.map(|e| e.and_then(|e| e["gap_cycles"].as_u64()).unwrap_or(0));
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
    if !arm_reported {
        // Expected of a killed arm_sim (its counts stay unknown, not 0); of
        // any other trial a finding.
        if !clock_killed {
            misses.push("no report from arm_sim: limit and clearance violations unknown".into());
        }
    } else {
        match violations {
            Some(0) => {}
            Some(v) => misses.push(format!("{v} limit violations")),
            None => misses.push("limit violations unknown: not in arm_sim's report".into()),
        }
        match clearance {
            Some(0) => {}
            Some(c) => misses.push(format!(
                "{c} clearance violations (obstacles {} under {} m, worst {} m; self {} under {} m, worst {} m)",
                cv["obstacles"]["count"],
                cv["margin_m"],
                cv["obstacles"]["worst_m"],
                cv["self_links"]["count"],
                cv["self_margin_m"],
                cv["self_links"]["worst_m"]
            )),
            None => misses.push("clearance violations unknown: not in arm_sim's report".into()),
        }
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
        "arm_reported": arm_reported,
        "violations": violations,
        "worst_accel_ratio": arm["limit_violations"]["acceleration"]["worst_ratio"],
        "clearance_violations": clearance,
        "min_clearance_m": arm["min_clearance_m"],
        "min_self_clearance_m": arm["min_self_clearance_m"],
        "margin_m": cv["margin_m"],
        "self_margin_m": cv["self_margin_m"],
        "time_to_rest_s": rest_s,
        "rest_bound_s": bound,
        "rate_hz": rate,
        "recover_cycles": recover_cycles,
        "stall_gap_cycles": stall_gap_cycles,
        "longest_gap_cycles": s["disturbance"]["longest_gap_cycles"],
        "braking_cycles": s["disturbance"]["braking_cycles"],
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
        // Counts summed over the trials that know theirs (null if none
        // does), and how many did not (arm_sim left no report).
        let known_sum = |key: &str| {
            let known: Vec<u64> = cell.iter().filter_map(|r| r[key].as_u64()).collect();
            (
                (!known.is_empty()).then(|| known.iter().sum::<u64>()),
                cell.len() - known.len(),
            )
        };
        let (violations, violations_unknown) = known_sum("violations");
        let (clearance, clearance_unknown) = known_sum("clearance_violations");
        let min_clearance = cell
            .iter()
            .filter_map(|r| r["min_clearance_m"].as_f64())
            .fold(None, |m: Option<f64>, x| Some(m.map_or(x, |m| m.min(x))));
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
            "violations": violations,
            "violations_unknown": violations_unknown,
            "clearance_violations": clearance,
            "clearance_violations_unknown": clearance_unknown,
            "min_clearance_m": min_clearance,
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
        "chaos on `{}` ({} s per trial, seed {}, load {}, lag {} s)\n\n",
        report["task"].as_str().unwrap_or("?"),
        report["duration_s"],
        report["seed"],
        report["load"],
        report["lag_s"]
    );
    out += "| process | fault | trials | stall ms | completed | violations | clearance violations | min clearance m | worst time to rest (bound) | max cycles to recover | survivors crashed | files left | targets |\n";
    out +=
        "| --- | --- | ---: | --- | ---: | ---: | ---: | ---: | --- | ---: | ---: | ---: | --- |\n";
    let f3 = |v: &Value| v.as_f64().map_or("-".into(), |x| format!("{x:.3}"));
    // A count some trials could not know: "unknown" if none did.
    let counted = |sum: &Value, unknown: &Value| match (sum.as_u64(), unknown.as_u64().unwrap_or(0))
    {
        (Some(n), 0) => n.to_string(),
        (Some(n), u) => format!("{n} (+{u} unknown)"),
        (None, _) => "unknown".to_string(),
    };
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
            "| {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} |\n",
            r["process"].as_str().unwrap_or("?"),
            r["fault"].as_str().unwrap_or("?"),
            r["trials"],
            stall,
            r["completed"],
            counted(&r["violations"], &r["violations_unknown"]),
            counted(
                &r["clearance_violations"],
                &r["clearance_violations_unknown"]
            ),
            // "—": no obstacles (the reports say null); "unknown": no report.
            match r["min_clearance_m"].as_f64() {
                Some(m) => format!("{m:.4}"),
                None if r["clearance_violations"].is_null() => "unknown".into(),
                None => "—".into(),
            },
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
