//! `polyarm bench`: the real four-process stack for each combination of rate,
//! links, IK and wait strategy, and in the same run a floor pipeline (the same
//! processes, hops, message sizes and wait strategy, each stage copying its
//! input forward). The stack's latency is reported absolutely and as a ratio
//! to the floor's, which is the figure that holds on a noisy machine.
//! Latencies are corrected for coordinated omission at the cycle period.

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::Context;
use bus::wait::WaitStrategy;
use ik::SolverKind;
use serde_json::{json, Value};

use crate::run_cmd::{self, RunArgs};

/// Late cycles a held rate may have, as a fraction of all cycles.
const HELD_LATE_FRACTION: f64 = 0.001;

#[derive(Debug, clap::Parser)]
#[command(name = "polyarm bench")]
pub struct BenchArgs {
    /// Control rates, Hz.
    #[arg(long, value_delimiter = ',', default_value = "500,1000,2000,4000")]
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
    pub ik: Vec<SolverKind>,
    /// Seconds of task time per run.
    #[arg(long, default_value_t = 10.0)]
    pub duration: f64,
    /// Wait strategies of the processes.
    #[arg(long, value_delimiter = ',', value_enum, default_value = "hybrid")]
    pub wait: Vec<WaitStrategy>,
    /// Leads (`lead_cycles`): 0 is lockstep, four hops per cycle; with a lead
    /// the planner and the IK work ahead and the sense→act path is two hops.
    /// The floor of each runs with the same lead.
    #[arg(long, value_delimiter = ',', default_value = "0,1")]
    pub lead: Vec<u32>,
    /// Best effort: pin each process to a CPU and ask for SCHED_FIFO (reported).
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
}

struct Combo {
    kind: &'static str,
    wait: WaitStrategy,
    lead: u32,
    rate: f64,
    links: usize,
    ik: SolverKind,
}

impl Combo {
    fn label(&self) -> String {
        let ik = if self.kind == "floor" {
            "copy".to_string()
        } else {
            self.ik.name().to_string()
        };
        format!(
            "{}-{}-lead{}-{}hz-n{}-{ik}",
            self.kind,
            self.wait.name(),
            self.lead,
            self.rate,
            self.links
        )
    }
}

/// Runs every combination; exit 0 if every run reported (lost cycles are data).
pub fn run(args: BenchArgs) -> anyhow::Result<ExitCode> {
    if let Some(dir) = &args.redraw {
        let path = dir.join("report.json");
        let report: Value = serde_json::from_str(
            &std::fs::read_to_string(&path)
                .with_context(|| format!("reading {}", path.display()))?,
        )
        .with_context(|| format!("parsing {}", path.display()))?;
        let md = markdown(&report);
        std::fs::write(dir.join("report.md"), &md)?;
        let runs = report["runs"].as_array().cloned().unwrap_or_default();
        crate::figures::draw_percentiles(&dir.join("percentiles.png"), &runs, dir)?;
        print!("{md}");
        return Ok(ExitCode::SUCCESS);
    }
    if args.rates.is_empty()
        || args.links.is_empty()
        || args.ik.is_empty()
        || args.wait.is_empty()
        || args.lead.is_empty()
    {
        eprintln!("error: --rates, --links, --ik, --wait and --lead each need at least one value");
        return Ok(ExitCode::from(2));
    }
    if let Some(l) = args
        .lead
        .iter()
        .find(|&&l| l > bus::config::MAX_LEAD_CYCLES)
    {
        eprintln!(
            "error: --lead {l} is above {}",
            bus::config::MAX_LEAD_CYCLES
        );
        return Ok(ExitCode::from(2));
    }
    if !(args.duration.is_finite() && args.duration > 0.0) {
        eprintln!("error: --duration {} must be > 0", args.duration);
        return Ok(ExitCode::from(2));
    }
    let dir = args.out.join(format!("bench-{}", run_cmd::timestamp()));
    std::fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
    let mut combos = Vec::new();
    for &rate in &args.rates {
        for &links in &args.links {
            for &wait in &args.wait {
                for &lead in &args.lead {
                    combos.push(Combo {
                        kind: "floor",
                        wait,
                        lead,
                        rate,
                        links,
                        ik: SolverKind::Polygon,
                    });
                    for &ik in &args.ik {
                        combos.push(Combo {
                            kind: "stack",
                            wait,
                            lead,
                            rate,
                            links,
                            ik,
                        });
                    }
                }
            }
        }
    }
    eprintln!(
        "polyarm bench: {} runs of {} s into {}",
        combos.len(),
        args.duration,
        dir.display()
    );
    let mut runs = Vec::new();
    for (i, c) in combos.iter().enumerate() {
        if run_cmd::interrupted() {
            break;
        }
        let label = c.label();
        eprintln!("  [{}/{}] {label}", i + 1, combos.len());
        let summary_path = dir.join(format!("{label}.json"));
        let mut set = args.set.clone();
        if !set.iter().any(|k| k.trim_start().starts_with("namespace")) {
            set.push(format!("namespace=\"bench{}\"", std::process::id()));
        }
        set.push(format!("node.wait=\"{}\"", c.wait.name()));
        set.push(format!("lead_cycles={}", c.lead));
        set.push(format!("node.realtime={}", args.pin));
        let run_args = RunArgs {
            config: None,
            task: "point".into(),
            ik: Some(c.ik),
            links: Some(c.links),
            rate: Some(c.rate),
            duration: Some(args.duration),
            profile: None,
            set,
            summary: Some(summary_path.clone()),
            out: dir.join("runs"),
            json: false,
            no_figures: true,
            sample_every: 60.0,
            quiet: true,
            respawn: false,
            floor: c.kind == "floor",
        };
        run_cmd::run(run_args)?;
        let s: Value = std::fs::read_to_string(&summary_path)
            .ok()
            .and_then(|t| serde_json::from_str(&t).ok())
            .unwrap_or(Value::Null);
        let hgrm = copy_hgrm(&s, &dir, &label);
        runs.push(entry(c, &s, hgrm));
    }
    add_floor_ratios(&mut runs);
    let report = json!({
        "machine": machine(),
        "duration_s": args.duration,
        "latency_note": "ns, corrected for coordinated omission at the cycle period; latency_ns_raw is uncorrected",
        "runs": runs,
        "max_rate_held": max_rate_held(&runs),
    });
    let text = serde_json::to_string_pretty(&report)?;
    std::fs::write(dir.join("report.json"), &text)?;
    if let Some(path) = &args.json {
        std::fs::write(path, &text).with_context(|| format!("writing {}", path.display()))?;
    }
    let md = markdown(&report);
    std::fs::write(dir.join("report.md"), &md)?;
    if let Err(e) = crate::figures::draw_percentiles(&dir.join("percentiles.png"), &runs, &dir) {
        eprintln!("warning: percentile plot not drawn: {e:#}");
    }
    print!("{md}");
    eprintln!("polyarm bench: report in {}", dir.display());
    let reported = runs.iter().all(|r| r["completed"] == true);
    Ok(if reported && runs.len() == combos.len() {
        ExitCode::SUCCESS
    } else {
        ExitCode::FAILURE
    })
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

fn entry(c: &Combo, s: &Value, hgrm: Vec<String>) -> Value {
    let num = |k: &str| s.get(k).cloned().unwrap_or(Value::Null);
    let on_time = s["on_time_cycles"].as_u64().unwrap_or(0);
    let late = s["late_cycles"].as_u64().unwrap_or(0);
    json!({
        "kind": c.kind,
        "rate_hz": c.rate,
        "links": c.links,
        "ik": if c.kind == "floor" { "copy" } else { c.ik.name() },
        "wait": c.wait.name(),
        "lead_cycles": c.lead,
        "lead_misses": num("lead_misses"),
        "lead_margin_ns": num("lead_margin_ns"),
        // It ran and reported; lost and late cycles are data, not a failure.
        "completed": s["cycles"].as_u64().is_some_and(|c| c > 0),
        "ok": num("ok"),
        "problems": num("problems"),
        "cycles": num("cycles"),
        "delivered_cycles": on_time + late,
        "on_time_cycles": on_time,
        "late_cycles": late,
        "superseded_cycles": num("superseded_cycles"),
        "lost_cycles": num("lost_cycles"),
        "missed_ticks": num("missed_ticks"),
        "achieved_rate_hz": num("achieved_rate_hz"),
        "latency_ns": num("latency_ns_corrected"),
        "latency_ns_raw": num("latency_ns"),
        "compute_ns": num("compute_ns"),
        "cpu_share": num("cpu_share"),
        "realtime": num("realtime"),
        "hgrm": hgrm,
    })
}

/// For each stack entry, its p50 and p99 over the floor's of the same rate,
/// links, wait strategy and lead.
fn add_floor_ratios(runs: &mut [Value]) {
    let floors: Vec<Value> = runs
        .iter()
        .filter(|r| r["kind"] == "floor")
        .cloned()
        .collect();
    for r in runs.iter_mut().filter(|r| r["kind"] == "stack") {
        let floor = floors.iter().find(|f| {
            f["rate_hz"] == r["rate_hz"]
                && f["links"] == r["links"]
                && f["wait"] == r["wait"]
                && f["lead_cycles"] == r["lead_cycles"]
        });
        let ratio = |q: &str| {
            let a = r["latency_ns"]["end_to_end"][q].as_f64()?;
            let b = floor?["latency_ns"]["end_to_end"][q].as_f64()?;
            (b > 0.0).then_some(a / b)
        };
        r["vs_floor"] = json!({"p50": ratio("p50"), "p99": ratio("p99")});
    }
}

/// Per (kind, links, ik, wait, lead): the highest rate with no lost cycle and
/// fewer than 0.1 % late cycles.
fn max_rate_held(runs: &[Value]) -> Vec<Value> {
    let mut groups: Vec<(Value, Value, Value, Value, Value)> = Vec::new();
    for r in runs {
        let key = (
            r["kind"].clone(),
            r["links"].clone(),
            r["ik"].clone(),
            r["wait"].clone(),
            r["lead_cycles"].clone(),
        );
        if !groups.contains(&key) {
            groups.push(key);
        }
    }
    groups
        .into_iter()
        .map(|(kind, links, ik, wait, lead)| {
            let held = runs
                .iter()
                .filter(|r| {
                    r["kind"] == kind
                        && r["links"] == links
                        && r["ik"] == ik
                        && r["wait"] == wait
                        && r["lead_cycles"] == lead
                })
                .filter(|r| {
                    let cycles = r["cycles"].as_u64().unwrap_or(0);
                    let late = r["late_cycles"].as_u64().unwrap_or(u64::MAX);
                    cycles > 0
                        && r["lost_cycles"] == 0
                        && (late as f64) < HELD_LATE_FRACTION * cycles as f64
                })
                .filter_map(|r| r["rate_hz"].as_f64())
                .fold(None, |m: Option<f64>, x| Some(m.map_or(x, |m| m.max(x))));
            json!({"kind": kind, "links": links, "ik": ik, "wait": wait, "lead_cycles": lead, "max_rate_hz": held})
        })
        .collect()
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
    json!({"cpus": cpus, "cpu_model": model, "date_utc": run_cmd::timestamp()})
}

fn us(v: &Value) -> String {
    v.as_f64()
        .map_or("-".into(), |ns| format!("{:.1}", ns / 1000.0))
}

fn ratio(v: &Value) -> String {
    v.as_f64().map_or("-".into(), |r| format!("{r:.2}"))
}

/// The report as a markdown table.
pub fn markdown(report: &Value) -> String {
    let m = &report["machine"];
    let mut out = format!(
        "Machine: {} CPUs, {}; {}; {} s per run; latency µs, corrected for coordinated omission.\n\n",
        m["cpus"], m["cpu_model"].as_str().unwrap_or("?"), m["date_utc"].as_str().unwrap_or("?"), report["duration_s"]
    );
    out += "| kind | wait | lead | rate Hz | n | ik | cycles | late % | lost | lead misses | lead margin p50 / p1 / min | e2e p50 | p99 | p99.9 | max | raw p50 | raw p99 | p50 ×floor | p99 ×floor | IK p50 | filter p50 | CPU % arm_sim / safety / planner / ik | CPU % all |\n";
    out += "| --- | --- | ---: | ---: | ---: | --- | ---: | ---: | ---: | ---: | --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | --- | ---: |\n";
    for r in report["runs"].as_array().into_iter().flatten() {
        let e = &r["latency_ns"]["end_to_end"];
        let raw = &r["latency_ns_raw"]["end_to_end"];
        let cycles = r["cycles"].as_f64().unwrap_or(0.0);
        let late = r["late_cycles"].as_f64().unwrap_or(0.0);
        let share = |k: &str| r["cpu_share"][k].as_f64().unwrap_or(0.0) * 100.0;
        let lead = r["lead_cycles"].as_u64().unwrap_or(0) > 0;
        let cpu: f64 = r["cpu_share"]
            .as_object()
            .map_or(0.0, |c| c.values().filter_map(Value::as_f64).sum());
        out += &format!(
            "| {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {:.0} / {:.0} / {:.0} / {:.0} | {:.0} |\n",
            r["kind"].as_str().unwrap_or("?"),
            r["wait"].as_str().unwrap_or("?"),
            r["lead_cycles"],
            r["rate_hz"].as_f64().map_or("?".into(), |r| r.to_string()),
            r["links"],
            r["ik"].as_str().unwrap_or("?"),
            r["cycles"],
            if cycles > 0.0 { format!("{:.2}", 100.0 * late / cycles) } else { "-".into() },
            r["lost_cycles"],
            if lead { r["lead_misses"].to_string() } else { "-".into() },
            if lead {
                let m = &r["lead_margin_ns"];
                format!(
                    "{} / {} / {}",
                    us(&m["p50"]),
                    us(&m["p1"]),
                    m["min"].as_f64().map_or("-".into(), |v| format!("{:.1}", v / 1000.0))
                )
            } else {
                "-".into()
            },
            us(&e["p50"]),
            us(&e["p99"]),
            us(&e["p999"]),
            us(&e["max"]),
            us(&raw["p50"]),
            us(&raw["p99"]),
            ratio(&r["vs_floor"]["p50"]),
            ratio(&r["vs_floor"]["p99"]),
            us(&r["compute_ns"]["ik"]["p50"]),
            us(&r["compute_ns"]["safety"]["p50"]),
            share("arm_sim"),
            share("safety"),
            share("planner"),
            share("ik"),
            100.0 * cpu
        );
    }
    out += "\nHighest rate held (no lost cycle, < 0.1 % late):\n\n";
    for h in report["max_rate_held"].as_array().into_iter().flatten() {
        out += &format!(
            "- {} {} lead {} n = {} {}: {}\n",
            h["kind"].as_str().unwrap_or("?"),
            h["wait"].as_str().unwrap_or("?"),
            h["lead_cycles"],
            h["links"],
            h["ik"].as_str().unwrap_or("?"),
            h["max_rate_hz"]
                .as_f64()
                .map_or("none of the rates tried".into(), |r| format!("{r} Hz"))
        );
    }
    out
}
