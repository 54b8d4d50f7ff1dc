//! The bench's report from its runs: ratios to the floor, the highest rate
//! held, the comparison with a baseline build, and the markdown table.

use serde_json::{json, Value};

/// Late cycles a held rate may have, as a fraction of all cycles.
const HELD_LATE_FRACTION: f64 = 0.001;

/// For each stack entry, its p50 and p99 over the floor's of the same rate,
/// links, wait strategy, lead and round (`vs_floor`); for each stack and
/// floor entry with a lead, also over the raw two-hop ring's (`vs_ring`).
pub fn add_floor_ratios(runs: &mut [Value]) {
    add_ratios(runs, "floor", &["stack"], "vs_floor");
    add_ratios(runs, "ring", &["stack", "floor"], "vs_ring");
}

/// `key` of each entry of `kinds`: its p50 and p99 over those of the
/// `base` entry of the same rate, links, wait, lead and round (null without one).
fn add_ratios(runs: &mut [Value], base: &str, kinds: &[&str], key: &str) {
    let bases: Vec<Value> = runs.iter().filter(|r| r["kind"] == base).cloned().collect();
    let same = ["rate_hz", "links", "wait", "lead_cycles", "round"];
    for r in runs
        .iter_mut()
        .filter(|r| kinds.iter().any(|k| r["kind"] == *k))
    {
        let b = bases.iter().find(|b| same.iter().all(|k| b[k] == r[k]));
        let ratio = |q: &str| {
            let x = r["latency_ns"]["end_to_end"][q].as_f64()?;
            let y = b?["latency_ns"]["end_to_end"][q].as_f64()?;
            (y > 0.0).then_some(x / y)
        };
        r[key] = json!({"p50": ratio("p50"), "p99": ratio("p99")});
    }
}

/// Per (kind, links, ik, wait, lead): the highest rate with no lost cycle and
/// fewer than 0.1 % late cycles.
pub fn max_rate_held(runs: &[Value]) -> Vec<Value> {
    let mut groups: Vec<(Value, Value, Value, Value, Value, Value)> = Vec::new();
    for r in runs {
        let key = (
            r["kind"].clone(),
            r["links"].clone(),
            r["ik"].clone(),
            r["wait"].clone(),
            r["lead_cycles"].clone(),
            r["build"].clone(),
        );
        if !groups.contains(&key) {
            groups.push(key);
        }
    }
    groups
        .into_iter()
        .map(|(kind, links, ik, wait, lead, build)| {
            let held = runs
                .iter()
                .filter(|r| {
                    r["kind"] == kind
                        && r["links"] == links
                        && r["ik"] == ik
                        && r["wait"] == wait
                        && r["lead_cycles"] == lead
                        && r["build"] == build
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
            json!({"kind": kind, "build": build, "links": links, "ik": ik, "wait": wait, "lead_cycles": lead, "max_rate_hz": held})
        })
        .collect()
}

/// Reads one number of a run.
type Metric = fn(&Value) -> Option<f64>;

/// Per stack combination run by both builds: the medians over the rounds of
/// each build's e2e p50 and p99 (corrected), raw p99 and CPU share, and the
/// ratio this / baseline of each.
pub fn versus_baseline(runs: &[Value]) -> Vec<Value> {
    let key = |r: &Value| {
        (
            r["rate_hz"].clone(),
            r["links"].clone(),
            r["ik"].clone(),
            r["wait"].clone(),
            r["lead_cycles"].clone(),
        )
    };
    let mut keys = Vec::new();
    for r in runs
        .iter()
        .filter(|r| r["kind"] == "stack" && r["build"] == "baseline")
    {
        if !keys.contains(&key(r)) {
            keys.push(key(r));
        }
    }
    let median = |mut v: Vec<f64>| -> Option<f64> {
        v.retain(|x| x.is_finite());
        v.sort_by(f64::total_cmp);
        let n = v.len();
        match n {
            0 => None,
            _ if n % 2 == 1 => Some(v[n / 2]),
            _ => Some(0.5 * (v[n / 2 - 1] + v[n / 2])),
        }
    };
    let metrics: [(&str, Metric); 4] = [
        ("p50_ns", |r| r["latency_ns"]["end_to_end"]["p50"].as_f64()),
        ("p99_ns", |r| r["latency_ns"]["end_to_end"]["p99"].as_f64()),
        ("raw_p99_ns", |r| {
            r["latency_ns_raw"]["end_to_end"]["p99"].as_f64()
        }),
        ("cpu_share", |r| {
            r["cpu_share"]
                .as_object()
                .map(|c| c.values().filter_map(Value::as_f64).sum())
        }),
    ];
    keys.into_iter()
        .map(|k| {
            let of = |build: &str| {
                runs.iter()
                    .filter(|r| r["kind"] == "stack" && r["build"] == build && key(r) == k)
                    .collect::<Vec<_>>()
            };
            let (this, base) = (of("this"), of("baseline"));
            let mut row = json!({
                "rate_hz": k.0, "links": k.1, "ik": k.2, "wait": k.3, "lead_cycles": k.4,
                "runs": [this.len(), base.len()],
                "lost": [
                    this.iter().filter_map(|r| r["lost_cycles"].as_u64()).sum::<u64>(),
                    base.iter().filter_map(|r| r["lost_cycles"].as_u64()).sum::<u64>()
                ],
            });
            for (name, get) in metrics {
                let a = median(this.iter().filter_map(|r| get(r)).collect());
                let b = median(base.iter().filter_map(|r| get(r)).collect());
                row[name] = json!({
                    "this": a,
                    "baseline": b,
                    "ratio": a.zip(b).and_then(|(a, b)| (b > 0.0).then_some(a / b)),
                });
            }
            row
        })
        .collect()
}

fn us(v: &Value) -> String {
    v.as_f64()
        .map_or("-".into(), |ns| format!("{:.1}", ns / 1000.0))
}

fn ratio(v: &Value) -> String {
    v.as_f64().map_or("-".into(), |r| format!("{r:.2}"))
}

/// The bench's report as Markdown: a row per run, the scheduling each kind
/// got, the comparison with a baseline build, the highest rate held.
pub fn markdown(report: &Value) -> String {
    let m = &report["machine"];
    let mut out = format!(
        "Machine: {} CPUs, {}; {}; {} s per run; latency µs, corrected for coordinated omission.\n\n",
        m["cpus"], m["cpu_model"].as_str().unwrap_or("?"), m["date_utc"].as_str().unwrap_or("?"), report["duration_s"]
    );
    out += "| kind | wait | lead | rate Hz | n | ik | cycles | late % | lost | lead misses (setpoint / IK start / IK work / delivery / none) | lead margin p50 / p1 / min | e2e p50 | p99 | p99.9 | max | raw p50 | raw p99 | p50 ×floor | p99 ×floor | p50 ×ring | IK p50 | filter p50 | CPU % arm_sim / safety / planner / ik | CPU % all |\n";
    out += "| --- | --- | ---: | ---: | ---: | --- | ---: | ---: | ---: | ---: | --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | --- | ---: |\n";
    for r in report["runs"].as_array().into_iter().flatten() {
        out += &run_row(r);
    }
    // The scheduling each kind of run got (its first run), as the summary says it.
    let mut kinds_seen: Vec<&str> = Vec::new();
    for r in report["runs"].as_array().into_iter().flatten() {
        let kind = r["kind"].as_str().unwrap_or("?");
        if kinds_seen.contains(&kind) {
            continue;
        }
        kinds_seen.push(kind);
        if let Some(line) = launch::summary::scheduling_line(r) {
            if kinds_seen.len() == 1 {
                out += "\n";
            }
            out += &format!(
                "- {kind}: {}\n",
                line.trim().trim_start_matches("scheduling: ")
            );
        }
    }
    out += &versus_table(report);
    out += &held_lines(report);
    out
}

/// One run's row of the main table.
fn run_row(r: &Value) -> String {
    let e = &r["latency_ns"]["end_to_end"];
    let raw = &r["latency_ns_raw"]["end_to_end"];
    let cycles = r["cycles"].as_f64().unwrap_or(0.0);
    let late = r["late_cycles"].as_f64().unwrap_or(0.0);
    let share = |k: &str| r["cpu_share"][k].as_f64().unwrap_or(0.0) * 100.0;
    let lead = r["lead_cycles"].as_u64().unwrap_or(0) > 0;
    let cpu: f64 = r["cpu_share"]
        .as_object()
        .map_or(0.0, |c| c.values().filter_map(Value::as_f64).sum());
    format!(
        "| {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {:.0} / {:.0} / {:.0} / {:.0} | {:.0} |\n",
        match r["build"].as_str() {
            Some("baseline") => format!("{} (baseline)", r["kind"].as_str().unwrap_or("?")),
            _ => r["kind"].as_str().unwrap_or("?").to_string(),
        },
        r["wait"].as_str().unwrap_or("?"),
        r["lead_cycles"],
        r["rate_hz"].as_f64().map_or("?".into(), |r| r.to_string()),
        r["links"],
        r["ik"].as_str().unwrap_or("?"),
        r["cycles"],
        if cycles > 0.0 { format!("{:.2}", 100.0 * late / cycles) } else { "-".into() },
        r["lost_cycles"],
        if lead && r["kind"] != "ring" { lead_misses(r) } else { "-".into() },
        if lead && r["kind"] != "ring" {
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
        ratio(&r["vs_ring"]["p50"]),
        us(&r["compute_ns"]["ik"]["p50"]),
        us(&r["compute_ns"]["safety"]["p50"]),
        share("arm_sim"),
        share("safety"),
        share("planner"),
        share("ik"),
        100.0 * cpu
    )
}

/// This build against the baseline, median of the rounds ("" without one).
fn versus_table(report: &Value) -> String {
    let mut out = String::new();
    let versus = report["versus_baseline"]
        .as_array()
        .cloned()
        .unwrap_or_default();
    if !versus.is_empty() {
        out += &format!(
            "\nThis build against the baseline `{}`, alternating, median of {} round(s) each; ratio this / baseline:\n\n",
            report["baseline"].as_str().unwrap_or("?"),
            report["rounds"]
        );
        out += "| wait | lead | rate Hz | n | ik | runs | lost | e2e p50 | p50 ratio | e2e p99 | p99 ratio | raw p99 | raw p99 ratio | CPU % | CPU ratio |\n";
        out += "| --- | ---: | ---: | ---: | --- | --- | --- | --- | ---: | --- | ---: | --- | ---: | --- | ---: |\n";
        let pair = |m: &Value, scale: f64| {
            let f = |v: &Value| {
                v.as_f64()
                    .map_or("-".into(), |x| format!("{:.1}", x * scale))
            };
            format!("{} / {}", f(&m["this"]), f(&m["baseline"]))
        };
        for v in &versus {
            out += &format!(
                "| {} | {} | {} | {} | {} | {} / {} | {} / {} | {} | {} | {} | {} | {} | {} | {} | {} |\n",
                v["wait"].as_str().unwrap_or("?"),
                v["lead_cycles"],
                v["rate_hz"],
                v["links"],
                v["ik"].as_str().unwrap_or("?"),
                v["runs"][0],
                v["runs"][1],
                v["lost"][0],
                v["lost"][1],
                pair(&v["p50_ns"], 1e-3),
                ratio(&v["p50_ns"]["ratio"]),
                pair(&v["p99_ns"], 1e-3),
                ratio(&v["p99_ns"]["ratio"]),
                pair(&v["raw_p99_ns"], 1e-3),
                ratio(&v["raw_p99_ns"]["ratio"]),
                pair(&v["cpu_share"], 100.0),
                ratio(&v["cpu_share"]["ratio"]),
            );
        }
    }
    out
}

/// The highest rate each combination held.
fn held_lines(report: &Value) -> String {
    let mut out = String::new();
    out += "\nHighest rate held (no lost cycle, < 0.1 % late):\n\n";
    for h in report["max_rate_held"].as_array().into_iter().flatten() {
        out += &format!(
            "- {}{} {} lead {} n = {} {}: {}\n",
            h["kind"].as_str().unwrap_or("?"),
            if h["build"] == "baseline" {
                " (baseline)"
            } else {
                ""
            },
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

/// "3 (1 / 0 / 2 / 0 / 0, 2 after a stall)": the misses, then by cause in
/// the order of the column's name, and those within the lead after a clock
/// stall; just the count for a report without causes.
fn lead_misses(r: &Value) -> String {
    let c = &r["lead_miss_causes"];
    let keys = [
        "late_setpoint",
        "ik_started_late",
        "ik_work",
        "late_delivery",
        "no_reference",
    ];
    if c.is_object() {
        let parts: Vec<String> = keys.iter().map(|k| c[k].to_string()).collect();
        let stalls = match r["lead_misses_after_clock_stall"].as_u64() {
            Some(k) if k > 0 => format!(", {k} after a stall"),
            _ => String::new(),
        };
        format!("{} ({}{stalls})", r["lead_misses"], parts.join(" / "))
    } else {
        r["lead_misses"].to_string()
    }
}
