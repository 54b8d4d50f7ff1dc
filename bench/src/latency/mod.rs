//! `polyarm bench`: the real four-process stack for each combination of rate,
//! links, IK and wait strategy, and in the same run a floor pipeline (the same
//! processes, hops, message sizes and wait strategy, each stage copying its
//! input forward), and with a lead a second floor, the raw two-hop ring
//! (`crate::ring`: two processes, the same ports, wait and scheduling, no
//! work). The stack's latency is reported absolutely and as a ratio to each
//! floor's, which is the figure that holds on a noisy machine.
//! Latencies are corrected for coordinated omission at the cycle period.

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::Context;
use config::IkSolver;
use config::WaitStrategy;
use serde_json::{json, Value};

use launch::RunArgs;

use crate::report::{add_floor_ratios, markdown, max_rate_held, versus_baseline};

mod combo;
mod lead;

pub use lead::Lead;

use combo::{entry, plan_combos, ring_entry, Build, Combo};

#[derive(Debug, clap::Parser)]
#[command(name = "polyarm bench")]
pub struct BenchArgs {
    /// Control rates, Hz.
    #[arg(long, value_delimiter = ',', default_value = "1000,4000,10000")]
    pub rates: Vec<f64>,
    /// Link counts.
    #[arg(long, value_delimiter = ',', default_value = "6,24,100")]
    pub links: Vec<usize>,
    /// IK processes.
    #[arg(
        long,
        value_delimiter = ',',
        value_enum,
        default_value = "polygon,pinv"
    )]
    pub ik: Vec<IkSolver>,
    /// Seconds of task time per run.
    #[arg(long, default_value_t = 10.0)]
    pub duration: f64,
    /// Wait strategies of the processes.
    #[arg(long, value_delimiter = ',', value_enum, default_value = "hybrid")]
    pub wait: Vec<WaitStrategy>,
    /// Leads, each in periods (`2`) or as a time (`2ms`, the stack's
    /// default at every rate), rounded up to whole periods per rate: 0 is
    /// lockstep, four hops per cycle; with a lead the planner and the IK
    /// work ahead and the sense→act path is two hops. The floor of each
    /// runs with the same lead.
    #[arg(long, value_delimiter = ',', default_value = "0,2ms")]
    pub lead: Vec<Lead>,
    /// Ask for SCHED_FIFO and a CPU per process whatever `auto` would
    /// choose (node.realtime = true; reported); without it, the config's
    /// node.realtime (default auto: where the machine permits it).
    #[arg(long)]
    pub pin: bool,
    /// Also write the JSON report here.
    #[arg(long)]
    pub json: Option<PathBuf>,
    /// Parent folder of the bench folder (`<out>/bench-<UTC time>/`).
    #[arg(long, default_value = "runs")]
    pub out: PathBuf,
    /// Override a config key in every run (repeatable).
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub set: Vec<String>,
    /// Run nothing: redraw `report.md` and `percentiles.png` of an earlier bench folder.
    #[arg(long, value_name = "BENCH_DIR")]
    pub redraw: Option<PathBuf>,
    /// Another build's `polyarm` binary: every stack run is made with it too,
    /// alternating with this build's, and the report compares the two
    /// (before and after a change, in one run on one machine).
    #[arg(long, value_name = "POLYARM")]
    pub baseline: Option<PathBuf>,
    /// Runs of every combination (with `--baseline`, of each build); the
    /// comparison quotes the median over them.
    #[arg(long, default_value_t = 1)]
    pub rounds: u32,
    /// The recorder's cost: every stack combination runs with the recorder
    /// and, as the baseline, without it, alternating. Without this flag no
    /// bench run records.
    #[arg(long, conflicts_with = "baseline")]
    pub recorder_cost: bool,
    /// The live viewer's cost: every stack combination runs with `--live
    /// ADDR` and, as the baseline, without it, alternating; no run records.
    /// Connect a client of your own to ADDR: each run serves anew.
    #[arg(long, value_name = "ADDR", conflicts_with_all = ["baseline", "recorder_cost"])]
    pub live_cost: Option<std::net::SocketAddr>,
}

/// Runs every combination; exit 0 if every run reported (lost cycles are data).
pub fn run(args: BenchArgs) -> anyhow::Result<ExitCode> {
    if let Some(dir) = &args.redraw {
        return redraw(dir);
    }
    if let Some(code) = refused(&args) {
        return Ok(code);
    }
    let dir = args.out.join(format!("bench-{}", launch::timestamp()));
    std::fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
    let combos = plan_combos(&args);
    eprintln!(
        "polyarm bench: {} runs of {} s into {}",
        combos.len(),
        args.duration,
        dir.display()
    );
    let mut runs = Vec::new();
    for (i, c) in combos.iter().enumerate() {
        if launch::interrupted() {
            break;
        }
        let label = c.label();
        eprintln!("  [{}/{}] {label}", i + 1, combos.len());
        runs.push(run_combo(&args, c, &label, &dir)?);
    }
    report(&args, runs, combos.len(), &dir)
}

/// `--redraw DIR`: the report and the chart again from `DIR/report.json`.
fn redraw(dir: &Path) -> anyhow::Result<ExitCode> {
    let path = dir.join("report.json");
    let report: Value = serde_json::from_str(
        &std::fs::read_to_string(&path).with_context(|| format!("reading {}", path.display()))?,
    )
    .with_context(|| format!("parsing {}", path.display()))?;
    let md = markdown(&report);
    std::fs::write(dir.join("report.md"), &md)?;
    let runs = report["runs"].as_array().cloned().unwrap_or_default();
    launch::figures::draw_percentiles(&dir.join("percentiles.png"), &runs, dir)?;
    print!("{md}");
    Ok(ExitCode::SUCCESS)
}

/// Exit code 2, with the reason on stderr, for arguments the bench cannot run.
fn refused(args: &BenchArgs) -> Option<ExitCode> {
    if args.rates.is_empty()
        || args.links.is_empty()
        || args.ik.is_empty()
        || args.wait.is_empty()
        || args.lead.is_empty()
    {
        eprintln!("error: --rates, --links, --ik, --wait and --lead each need at least one value");
        return Some(ExitCode::from(2));
    }
    for &rate in &args.rates {
        if let Some(l) = args
            .lead
            .iter()
            .find(|l| l.cycles_at(rate) > config::MAX_LEAD_CYCLES)
        {
            eprintln!(
                "error: --lead {l} is {} periods at {rate} Hz, above {}",
                l.cycles_at(rate),
                config::MAX_LEAD_CYCLES
            );
            return Some(ExitCode::from(2));
        }
    }
    if !(args.duration.is_finite() && args.duration > 0.0) {
        eprintln!("error: --duration {} must be > 0", args.duration);
        return Some(ExitCode::from(2));
    }
    if args.rounds == 0 {
        eprintln!("error: --rounds must be at least 1");
        return Some(ExitCode::from(2));
    }
    if let Some(b) = &args.baseline {
        if !b.is_file() {
            eprintln!("error: --baseline {}: no such binary", b.display());
            return Some(ExitCode::from(2));
        }
    }
    None
}

/// One run of the bench and its entry in the report.
fn run_combo(args: &BenchArgs, c: &Combo, label: &str, dir: &Path) -> anyhow::Result<Value> {
    let summary_path = dir.join(format!("{label}.json"));
    let mut set = args.set.clone();
    if !set.iter().any(|k| k.trim_start().starts_with("namespace")) {
        set.push(format!("namespace=\"bench{}\"", std::process::id()));
    }
    set.push(format!("node.wait=\"{}\"", c.wait.name()));
    // The lead in cycles of this combination's rate.
    set.push(format!("lead_ms={}", f64::from(c.lead) * 1e3 / c.rate));
    if args.pin {
        set.push("node.realtime=true".into());
    }
    if c.kind == "ring" {
        let ring = crate::ring_floor::measure(&set, c.rate, c.links, args.duration, dir, label)?;
        return Ok(ring_entry(c, ring));
    }
    let run_args = RunArgs {
        config: None,
        task: "point".into(),
        ik: Some(c.ik.into()),
        ik_timeout: 60.0,
        links: Some(c.links),
        rate: Some(c.rate),
        namespace: None,
        duration: Some(args.duration),
        profile: None,
        set,
        summary: Some(summary_path.clone()),
        out: dir.join("runs"),
        json: false,
        no_figures: true,
        no_record: !(args.recorder_cost && c.build == Build::This && c.kind == "stack"),
        live: args
            .live_cost
            .filter(|_| c.build == Build::This && c.kind == "stack"),
        sample_every: 60.0,
        quiet: true,
        respawn: false,
        split: launch::split_args::SplitArgs::default(),
        floor: c.kind == "floor",
    };
    match (c.build, &args.baseline) {
        (Build::Baseline, Some(exe)) => run_baseline(exe, &run_args)?,
        _ => {
            launch::run(run_args)?;
        }
    }
    let s: Value = std::fs::read_to_string(&summary_path)
        .ok()
        .and_then(|t| serde_json::from_str(&t).ok())
        .unwrap_or(Value::Null);
    let hgrm = copy_hgrm(&s, dir, label);
    Ok(entry(c, &s, hgrm))
}

/// The report: written (`report.json`, `report.md`, the chart) and printed;
/// exit code 0 if every planned run was made and completed.
fn report(
    args: &BenchArgs,
    mut runs: Vec<Value>,
    planned: usize,
    dir: &Path,
) -> anyhow::Result<ExitCode> {
    add_floor_ratios(&mut runs);
    let report = json!({
        "machine": machine(),
        "duration_s": args.duration,
        "latency_note": "ns, corrected for coordinated omission at the cycle period; latency_ns_raw is uncorrected",
        "runs": runs,
        "max_rate_held": max_rate_held(&runs),
        "baseline": match (&args.baseline, args.recorder_cost, args.live_cost) {
            (Some(b), _, _) => Some(b.display().to_string()),
            (None, true, _) => Some("this build without the recorder (this: with it)".to_string()),
            (None, false, Some(addr)) => Some(format!(
                "this build without the live viewer (this: with it, on {addr})"
            )),
            (None, false, None) => None,
        },
        "rounds": args.rounds,
        "versus_baseline": versus_baseline(&runs),
    });
    let text = serde_json::to_string_pretty(&report)?;
    std::fs::write(dir.join("report.json"), &text)?;
    if let Some(path) = &args.json {
        std::fs::write(path, &text).with_context(|| format!("writing {}", path.display()))?;
    }
    let md = markdown(&report);
    std::fs::write(dir.join("report.md"), &md)?;
    if let Err(e) = launch::figures::draw_percentiles(&dir.join("percentiles.png"), &runs, dir) {
        eprintln!("warning: percentile plot not drawn: {e:#}");
    }
    print!("{md}");
    eprintln!("polyarm bench: report in {}", dir.display());
    let reported = runs.iter().all(|r| r["completed"] == true);
    Ok(if reported && runs.len() == planned {
        ExitCode::SUCCESS
    } else {
        ExitCode::FAILURE
    })
}

/// Runs `polyarm run` of another build with the same arguments (that build
/// prints nothing here: its summary is read from `--summary`).
fn run_baseline(exe: &Path, a: &RunArgs) -> anyhow::Result<()> {
    let mut cmd = std::process::Command::new(exe);
    cmd.arg("run")
        .arg("--task")
        .arg(&a.task)
        .arg("--no-figures");
    if let Some(ik) = a.ik {
        cmd.arg("--ik").arg(ik.name());
    }
    for (flag, v) in [
        ("--links", a.links.map(|n| n as f64)),
        ("--rate", a.rate),
        ("--duration", a.duration),
    ] {
        if let Some(v) = v {
            cmd.arg(flag).arg(v.to_string());
        }
    }
    for kv in &a.set {
        cmd.arg("--set").arg(kv);
    }
    if let Some(p) = &a.summary {
        cmd.arg("--summary").arg(p);
    }
    cmd.arg("--out").arg(&a.out).arg("--json");
    let out = cmd
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::piped())
        .output()
        .with_context(|| format!("running the baseline {}", exe.display()))?;
    if !out.status.success() {
        let text = String::from_utf8_lossy(&out.stderr);
        eprintln!(
            "  baseline run failed ({}): {}",
            out.status,
            text.lines().last().unwrap_or("")
        );
    }
    Ok(())
}

/// Copies the run's corrected `.hgrm` files next to the report, prefixed by `label`.
fn copy_hgrm(s: &Value, dir: &Path, label: &str) -> Vec<String> {
    let Some(run_dir) = s["run_dir"].as_str() else {
        return Vec::new();
    };
    let mut names = Vec::new();
    for hop in [
        "end_to_end",
        "arm_sim-planner",
        "planner-ik",
        "ik-safety",
        "arm_sim-safety",
        "safety-arm_sim",
    ] {
        let from = Path::new(run_dir).join(format!("{hop}.hgrm"));
        let name = format!("{label}-{hop}.hgrm");
        if std::fs::copy(&from, dir.join(&name)).is_ok() {
            names.push(name);
        }
    }
    names
}

fn machine() -> Value {
    let cpus = std::thread::available_parallelism().map_or(0, |n| n.get());
    let model = std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|t| {
            t.lines()
                .find(|l| l.starts_with("model name"))
                .and_then(|l| l.split(':').nth(1))
                .map(|m| m.trim().to_string())
        })
        .unwrap_or_default();
    json!({"cpus": cpus, "cpu_model": model, "date_utc": launch::timestamp()})
}
