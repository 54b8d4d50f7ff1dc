//! The run summary: the four processes' reports merged into one JSON object.

use std::path::Path;

use planner::ProfileName;
use serde_json::{json, Value};

pub struct RunInfo<'a> {
    /// Files of the run folder worth opening, in order.
    pub files: &'a [std::path::PathBuf],
    pub figure_error: Option<&'a str>,
    pub plan_ms: f64,
    /// Launch to the last child's exit, s.
    pub wall_s: f64,
    pub wait: &'a str,
    pub floor: bool,
    /// What the launcher's stage search did (the processes load its result).
    pub search: Option<&'a planner::SearchReport>,
    pub task: &'a str,
    /// The IK that ran: `polygon`, `pinv`, or `external`.
    pub ik: &'a str,
    pub links: usize,
    pub rate_hz: f64,
    pub namespace: &'a bus::Namespace,
    pub profile: Option<ProfileName>,
    pub run_dir: &'a Path,
    pub failure: Option<&'a str>,
    /// Processes that died during the run, and whether each was respawned.
    pub faults: &'a [Value],
    /// How each role's last process ended ("exit 0", "signal 9 (SIGKILL)", …).
    pub exits: &'a Value,
    pub footprint: &'a crate::footprint::Footprint,
    /// What the recorder wrote and the tracking read back from it (null: not recorded).
    pub recording: &'a Value,
    pub arm_sim: &'a Value,
    pub safety: &'a Value,
    pub ik_report: &'a Value,
    pub planner: &'a Value,
    /// The roles this launcher ran: all four, or one half of a split stack,
    /// which judges only what it runs (the other half judges the rest).
    pub roles: &'a [String],
    /// `polyarm-link`'s report (null: no link).
    pub link: &'a Value,
}

/// Tolerance on `max_joint_speed_ratio ≤ 1`: the last bits of a clamp.
const RATIO_SLACK: f64 = 1e-9;
/// How near the arm's tip must come to an inspection point for the run to count, m.
pub const INSPECTION_TOLERANCE_M: f64 = 1e-3;

pub fn merge(info: &RunInfo<'_>) -> Value {
    let a = info.arm_sim;
    let p = info.planner;
    let s = info.safety;
    let num = |v: &Value, k: &str| v.get(k).cloned().unwrap_or(Value::Null);
    let lost = a["lost_cycles"].as_u64();
    let ratio = a["max_joint_speed_ratio"].as_f64();
    let runs = |role: &str| info.roles.iter().any(|r| r == role);
    let (clock_here, planner_here) = (runs("arm_sim"), runs("planner"));
    let completed = (!clock_here || a["completed"].as_bool() == Some(true))
        && (!planner_here || p["completed"].as_bool() == Some(true));
    let mut problems: Vec<String> = Vec::new();
    if let Some(f) = info.failure {
        problems.push(f.to_string());
    }
    if !completed && info.failure.is_none() {
        problems.push("the task did not complete".into());
    }
    let respawned = info.faults.iter().any(|f| f["respawned"] == true);
    let violations = &a["limit_violations"];
    let violation_count: u64 = ["velocity", "acceleration", "position", "hold"]
        .iter()
        .map(|k| violations[k]["count"].as_u64().unwrap_or(0))
        .sum();
    if !clock_here {
        // The other half, which runs the arm, judges limits, cycles and contact.
    } else if violations.is_null() {
        problems.push("limit violations unknown: no report from arm_sim".into());
    } else if violation_count > 0 {
        problems.push(format!(
            "{violation_count} limit violations (velocity {}, acceleration {}, position {}, hold past H {})",
            violations["velocity"]["count"],
            violations["acceleration"]["count"],
            violations["position"]["count"],
            violations["hold"]["count"]
        ));
    }
    let clearance = &a["clearance_violations"];
    if clock_here && !violations.is_null() {
        let count = |k: &str| clearance[k]["count"].as_u64();
        match (count("obstacles"), count("self_links")) {
            (Some(0), Some(0)) => {}
            (Some(o), Some(s)) => problems.push(format!(
                "clearance violations: {o} ticks within d_safe = {} m of an obstacle (worst {:.4} m inside), {s} ticks of two links within {} m",
                clearance["margin_m"],
                clearance["obstacles"]["worst_m"].as_f64().unwrap_or(f64::NAN),
                clearance["self_margin_m"]
            )),
            _ => problems.push("clearance violations unknown: arm_sim reported none".into()),
        }
    }
    // While a respawned process was down nobody could answer: those cycles are
    // lost by definition, reported, and not a failure of the recovered run.
    if clock_here && lost != Some(0) && !respawned {
        problems.push(format!(
            "{} lost cycles",
            lost.map_or("unknown".into(), |l| l.to_string())
        ));
    }
    if clock_here && a["contact"].as_bool() == Some(true) {
        problems.push(format!(
            "a link touched an obstacle (min clearance {} m)",
            a["min_clearance_m"]
        ));
    }
    if let Some(points) = p["inspection"].as_array() {
        for (i, point) in points.iter().enumerate() {
            let nearest = point["nearest_m"].as_f64().unwrap_or(f64::INFINITY);
            if nearest > INSPECTION_TOLERANCE_M {
                problems.push(format!(
                    "the tip stayed {nearest:.3} m from inspection point {} (tolerance {INSPECTION_TOLERANCE_M} m)",
                    i + 1
                ));
            }
        }
    }
    let bound = crate::footprint::rss_growth_bound_kib(info.links, info.namespace);
    for (role, growth) in &info.footprint.rss_growth_kib {
        if *growth > bound {
            problems.push(format!(
                "{role}'s RSS grew {growth} KiB after start-up (bound {bound} KiB)"
            ));
        }
    }
    if !info.footprint.shm_files_added.is_empty() {
        problems.push(format!(
            "files appeared in /dev/shm after start-up: {}",
            info.footprint.shm_files_added.join(", ")
        ));
    }
    if a["self_contact"].as_bool() == Some(true) {
        problems.push(format!(
            "two links touched (min self clearance {} m)",
            a["min_self_clearance_m"]
        ));
    }
    if clock_here && ratio.is_none_or(|r| r > 1.0 + RATIO_SLACK) {
        problems.push(format!(
            "max_joint_speed_ratio {}",
            ratio.map_or("unknown".into(), |r| format!("{r:.6}"))
        ));
    }
    let ok = problems.is_empty();
    let mut summary = json!({
        "task": info.task,
        "ik": info.ik,
        "links": info.links,
        "rate_hz": info.rate_hz,
        "namespace": info.namespace.name(),
        "profile": info.profile.map(|p| format!("{p:?}").to_lowercase()),
        "cycles": num(a, "cycles"),
        "late_cycles": num(a, "late_cycles"),
        "lost_cycles": num(a, "lost_cycles"),
        "missed_ticks": num(a, "missed_ticks"),
        "achieved_rate_hz": num(a, "achieved_rate_hz"),
        "disturbed_cycles": num(a, "disturbed_cycles"),
        "max_tip_error_m": num(p, "max_tip_error_m"),
        "rms_tip_error_m": num(p, "rms_tip_error_m"),
        "max_tip_error_undisturbed_m": num(p, "max_tip_error_undisturbed_m"),
        "undisturbed_cycles": num(p, "undisturbed_cycles"),
        "tracked_cycles": num(p, "tracked_cycles"),
        "tracked_task_cycles": num(p, "tracked_task_cycles"),
        "planner_superseded_states": num(p, "superseded_states"),
        "final_tip_error_m": num(p, "final_tip_error_m"),
        "max_joint_speed_ratio": num(a, "max_joint_speed_ratio"),
        "max_joint_accel_ratio": num(a, "max_joint_accel_ratio"),
        "planned_max_joint_speed_ratio": num(p, "planned_max_joint_speed_ratio"),
        "alpha_rate_max_per_s": num(s, "alpha_rate_max_per_s"),
        "alpha_rate_bound_by": num(s, "alpha_rate_bound_by"),
        "latency_ns": num(a, "latency_ns"),
        "qp_active_cycles": num(s, "qp_active_cycles"),
        "box_active_set_cycles": num(s, "box_active_set_cycles"),
        "row_dual_cycles": num(s, "row_dual_cycles"),
        "fallback_cycles": num(s, "fallback_cycles"),
        "refused_cycles": num(s, "refused_cycles"),
        "blended_cycles": num(s, "blended_cycles"),
        "refused_by": num(s, "refused_by"),
        "barrier_row_cycles": num(s, "barrier_row_cycles"),
        "rehearsed_cycles": num(s, "rehearsals"),
        "certificate": num(s, "certificate"),
        "clearance_violations": num(a, "clearance_violations"),
        "held_ticks": num(a, "held_ticks"),
        "stale_stops": num(s, "stale_stops"),
        "command_timeouts": num(a, "command_timeouts"),
        "superseded_cycles": num(a, "superseded_cycles"),
        "lead_cycles": num(s, "lead_cycles"),
        "lead_misses": num(s, "lead_misses"),
        "lead_miss_causes": num(s, "lead_miss_causes"),
        "lead_misses_after_clock_stall": num(s, "lead_misses_after_clock_stall"),
        "lead_margin_ns": num(s, "lead_margin_ns"),
        "limit_violations": num(a, "limit_violations"),
        "disturbance": json!({
            "stalls": num(a, "stalls"),
            "longest_gap_cycles": num(a, "longest_gap_cycles"),
            "braking_cycles": num(a, "braking_cycles"),
            "outdated_command_ticks": num(a, "outdated_command_ticks"),
            "episodes": num(a, "episodes"),
            "interrupted_waits": {
                "arm_sim": num(&a["runtime"], "interrupted_waits"),
                "planner": num(&p["runtime"], "interrupted_waits"),
                "ik": num(&info.ik_report["runtime"], "interrupted_waits"),
                "safety": num(&s["runtime"], "interrupted_waits"),
            },
            "stranded_inputs": {
                "arm_sim": num(&a["runtime"], "stranded_inputs"),
                "planner": num(&p["runtime"], "stranded_inputs"),
                "ik": num(&info.ik_report["runtime"], "stranded_inputs"),
                "safety": num(&s["runtime"], "stranded_inputs"),
            },
            "dropped_malformed": {
                "arm_sim": num(a, "bad_commands"),
                "planner": num(p, "bad_states"),
                "ik": num(info.ik_report, "bad_inputs"),
                "safety": num(s, "bad_states"),
            },
        }),
        "faults": info.faults,
        "exits": info.exits,
        "stop_requested": num(a, "stop_requested"),
        "time_to_rest_s": num(a, "time_to_rest_s"),
        "rest_at_ns": num(a, "rest_at_ns"),
        "rest_bound_s": num(a, "rest_bound_s"),
        "final_velocities": num(a, "final_velocities"),
        "filter_time_ns": num(s, "filter_time_ns"),
        "ik_max_compute_ns": num(info.ik_report, "max_compute_ns"),
        "min_clearance_m": num(a, "min_clearance_m"),
        "min_self_clearance_m": num(a, "min_self_clearance_m"),
        "inspection": num(p, "inspection"),
        "search": serde_json::to_value(info.search).unwrap_or(Value::Null),
        "plan_ms": info.plan_ms,
        "trace_rows": num(a, "trace_rows"),
        "trace_send_errors": num(a, "trace_send_errors"),
        "recording": info.recording,
        "files": info
            .files
            .iter()
            .filter_map(|f| f.file_name().map(|n| n.to_string_lossy().into_owned()))
            .collect::<Vec<_>>(),
        "figure_error": info.figure_error,
        "startup_ms": num(a, "startup_ms"),
        "memory": serde_json::to_value(info.footprint).unwrap_or(Value::Null),
        "shm_bound_bytes": bus::shm_bound_bytes(info.links, info.namespace),
        "rss_growth_bound_kib": crate::footprint::rss_growth_bound_kib(info.links, info.namespace),
        "cpu_share": info
            .footprint
            .cpu_s
            .iter()
            .map(|(k, v)| (k.clone(), json!(v / info.wall_s.max(1e-9))))
            .collect::<serde_json::Map<String, Value>>(),
        "wall_s": info.wall_s,
        "wait": info.wait,
        "floor": info.floor,
        "latency_ns_corrected": num(a, "latency_ns_corrected"),
        "compute_ns": json!({
            "planner": num(p, "compute_ns"),
            "ik": num(info.ik_report, "compute_ns"),
            "safety": num(s, "filter_time_ns"),
        }),
        "on_time_cycles": num(a, "on_time_cycles"),
        "realtime": json!({
            "arm_sim": num(a, "realtime"),
            "planner": num(p, "realtime"),
            "ik": num(info.ik_report, "realtime"),
            "safety": num(s, "realtime"),
        }),
        "stages": num(p, "stages"),
        "final_joints": num(a, "final_joints"),
        "run_dir": info.run_dir.display().to_string(),
        "roles": info.roles,
        "link": info.link,
        "ok": ok,
        "problems": problems,
    });
    summary["rt_load"] = crate::rt_load::rt_load(&summary, bus::sched::rt_throttling());
    summary
}

fn us(v: &Value) -> String {
    v.as_u64()
        .map_or("-".into(), |ns| format!("{:.1}", ns as f64 / 1000.0))
}

fn e(v: &Value) -> String {
    v.as_f64().map_or("-".into(), |x| format!("{x:.3e}"))
}

/// A summary's problems on one line, `; `-separated (None without a summary).
pub fn problems_text(s: &Value) -> Option<String> {
    s["problems"].as_array().map(|p| {
        p.iter()
            .filter_map(|x| x.as_str())
            .collect::<Vec<_>>()
            .join("; ")
    })
}

/// The arm's lines: cycles, timing, limit violations.
fn arm_lines(s: &Value, out: &mut String) {
    *out += &format!(
        "  cycles {}  late {}  lost {}  missed ticks {}  achieved {:.1} Hz  start-up {} ms\n",
        s["cycles"],
        s["late_cycles"],
        s["lost_cycles"],
        s["missed_ticks"],
        s["achieved_rate_hz"].as_f64().unwrap_or(0.0),
        s["startup_ms"]
            .as_f64()
            .map_or("-".into(), |m| format!("{m:.0}"))
    );
    let v = &s["limit_violations"];
    *out += &format!(
        "  limit violations: velocity {} (worst {:.3}), acceleration {} (worst {:.3}), position {}  superseded {}  stalls {} (longest gap {} cycles)\n",
        v["velocity"]["count"],
        v["velocity"]["worst_ratio"].as_f64().unwrap_or(f64::NAN),
        v["acceleration"]["count"],
        v["acceleration"]["worst_ratio"].as_f64().unwrap_or(f64::NAN),
        v["position"]["count"],
        s["superseded_cycles"],
        s["disturbance"]["stalls"],
        s["disturbance"]["longest_gap_cycles"]
    );
    // Input found waiting with no wake for it (see bus::runtime::stranded_check).
    let stranded: Vec<String> = s["disturbance"]["stranded_inputs"]
        .as_object()
        .into_iter()
        .flatten()
        .filter_map(|(role, n)| n.as_u64().filter(|&n| n > 0).map(|n| format!("{role} {n}")))
        .collect();
    if !stranded.is_empty() {
        *out += &format!(
            "  inputs found without a wake (lost notifications, or wakes queued behind a stall; taken up within half the lead): {}\n",
            stranded.join(", ")
        );
    }
}

/// The summary for a person.
pub fn human(s: &Value) -> String {
    let mut out = String::new();
    let lat = &s["latency_ns"];
    let e2e = &lat["end_to_end"];
    out += &format!(
        "{} with {} IK, {} links at {} Hz: {}\n",
        s["task"].as_str().unwrap_or("?"),
        s["ik"].as_str().unwrap_or("?"),
        s["links"],
        s["rate_hz"],
        if s["ok"].as_bool() == Some(true) {
            "ok".to_string()
        } else {
            format!("NOT OK ({})", problems_text(s).unwrap_or_default())
        }
    );
    // A half of a split stack reports only what it runs: the arm's figures
    // where arm_sim runs, the tracking where the planner does.
    let runs = |role: &str| {
        s["roles"]
            .as_array()
            .is_none_or(|r| r.iter().any(|x| x == role))
    };
    if runs("arm_sim") {
        arm_lines(s, &mut out);
    }
    if let Some(faults) = s["faults"].as_array().filter(|f| !f.is_empty()) {
        for f in faults {
            out += &format!(
                "  fault: {} {} at {:.3} s{}\n",
                f["process"].as_str().unwrap_or("?"),
                f["status"].as_str().unwrap_or("?"),
                f["at_s"].as_f64().unwrap_or(f64::NAN),
                if f["respawned"] == true {
                    ", respawned"
                } else {
                    ""
                }
            );
        }
    }
    if let Some(t) = s["time_to_rest_s"].as_f64() {
        out += &format!(
            "  arm at rest {:.3} s after the stop request (bound {:.3} s)\n",
            t,
            s["rest_bound_s"].as_f64().unwrap_or(f64::NAN)
        );
    }
    if runs("planner") {
        out += &format!(
            "  tip error max {} m  rms {} m  undisturbed max {} m over {} cycles\n",
            e(&s["max_tip_error_m"]),
            e(&s["rms_tip_error_m"]),
            e(&s["max_tip_error_undisturbed_m"]),
            s["undisturbed_cycles"]
        );
    }
    if !runs("safety") {
        return finish_human(s, out);
    }
    out += &format!(
        "  max |q̇|/limit {:.3}  QP active {} cycles ({} by box active set, {} by row dual)  fallbacks {}  stale stops {}  α̇_max {:.3} /s (set by {})\n",
        s["max_joint_speed_ratio"].as_f64().unwrap_or(f64::NAN),
        s["qp_active_cycles"], s["box_active_set_cycles"], s["row_dual_cycles"], s["fallback_cycles"], s["stale_stops"],
        s["alpha_rate_max_per_s"].as_f64().unwrap_or(f64::NAN),
        s["alpha_rate_bound_by"].as_str().unwrap_or("-")
    );
    if s["lead_cycles"].as_u64().is_some_and(|l| l > 0) {
        let m = &s["lead_margin_ns"];
        out += &format!(
            "  lead {} cycles{}: misses {}{}  margin µs p50 {}  p1 {}  min {}\n",
            s["lead_cycles"],
            match (s["lead_cycles"].as_f64(), s["rate_hz"].as_f64()) {
                (Some(l), Some(r)) if r > 0.0 => format!(" ({:.2} ms)", l * 1e3 / r),
                _ => String::new(),
            },
            s["lead_misses"],
            miss_causes(&s["lead_miss_causes"], &s["lead_misses_after_clock_stall"]),
            us(&m["p50"]),
            us(&m["p1"]),
            m["min"]
                .as_i64()
                .map_or("-".into(), |v| format!("{:.1}", v as f64 / 1000.0))
        );
    }
    out += &format!(
        "  latency end-to-end µs  p50 {}  p90 {}  p99 {}  p99.9 {}  max {}\n",
        us(&e2e["p50"]),
        us(&e2e["p90"]),
        us(&e2e["p99"]),
        us(&e2e["p999"]),
        us(&e2e["max"])
    );
    if let Some(hops) = lat["hops"].as_object() {
        for (name, h) in hops {
            out += &format!(
                "    {name:<17} p50 {}  p99 {}  max {}\n",
                us(&h["p50"]),
                us(&h["p99"]),
                us(&h["max"])
            );
        }
    }
    finish_human(s, out)
}

/// The strings of a JSON array, joined by ", ".
fn joined(list: &Value) -> String {
    list.as_array()
        .map(|r| {
            r.iter()
                .filter_map(Value::as_str)
                .collect::<Vec<_>>()
                .join(", ")
        })
        .unwrap_or_default()
}

/// The lines every half has: memory, geometry, recording, link, run folder.
/// `  scheduling: arm_sim SCHED_FIFO 90 on CPU 0, …`: what each process got.
pub(crate) fn scheduling_line(s: &Value) -> Option<String> {
    let roles = s["realtime"].as_object()?;
    let parts: Vec<String> = roles
        .iter()
        .filter(|(_, r)| r.is_object())
        .map(|(role, r)| {
            let policy = r["fifo_priority"]
                .as_i64()
                .map_or("normal".to_string(), |p| format!("SCHED_FIFO {p}"));
            let cpu = r["cpu"]
                .as_u64()
                .map_or(String::new(), |c| format!(" on CPU {c}"));
            let refused =
                r["refused"]
                    .as_array()
                    .filter(|x| !x.is_empty())
                    .map_or(String::new(), |x| {
                        let why: Vec<&str> = x.iter().filter_map(Value::as_str).collect();
                        format!(" (refused: {})", why.join("; "))
                    });
            format!("{role} {policy}{cpu}{refused}")
        })
        .collect();
    (!parts.is_empty()).then(|| format!("  scheduling: {}\n", parts.join(", ")))
}

fn finish_human(s: &Value, mut out: String) -> String {
    out += &scheduling_line(s).unwrap_or_default();
    out += &crate::rt_load::rt_load_line(s).unwrap_or_default();
    let mem = &s["memory"];
    if let Some(rss) = mem["peak_rss_kib"].as_object() {
        let parts: Vec<String> = rss
            .iter()
            .map(|(k, v)| format!("{k} {:.1}", v.as_f64().unwrap_or(0.0) / 1024.0))
            .collect();
        out += &format!(
            "  peak RSS MiB: {}  shm {:.2} MiB in {} files ({:.2} MiB allocated)\n",
            parts.join(", "),
            mem["shm_bytes"].as_f64().unwrap_or(0.0) / 1048576.0,
            mem["shm_files"],
            mem["shm_allocated_bytes"].as_f64().unwrap_or(0.0) / 1048576.0
        );
    }
    let samples = mem["sample_times_s"].as_array().map_or(0, Vec::len);
    if samples > 1 {
        let growth: Vec<String> = mem["rss_growth_kib"]
            .as_object()
            .map(|g| g.iter().map(|(k, v)| format!("{k} {v}")).collect())
            .unwrap_or_default();
        out += &format!(
            "  endurance: {samples} samples, RSS growth after the first KiB: {} (bound {}), /dev/shm files added: {}\n",
            growth.join(", "),
            s["rss_growth_bound_kib"],
            mem["shm_files_added"].as_array().map_or(0, Vec::len)
        );
    }
    if let Some(c) = s["min_clearance_m"].as_f64() {
        let cv = &s["clearance_violations"];
        out += &format!(
            "  min clearance {c:.4} m from obstacles (d_safe {} m, {} ticks inside), {} m between links; barrier rows in {} cycles; {} commands refused by the certificate (braked){}\n",
            cv["margin_m"],
            cv["obstacles"]["count"],
            s["min_self_clearance_m"]
                .as_f64()
                .map_or("-".into(), |v| format!("{v:.3}")),
            s["barrier_row_cycles"],
            s["refused_cycles"],
            match s["refused_by"]["over_budget"].as_u64() {
                Some(b) if b > 0 => format!(", {b} of them over its work budget"),
                _ => String::new(),
            }
        );
    }
    if let Some(points) = s["inspection"].as_array() {
        for (i, p) in points.iter().enumerate() {
            out += &format!(
                "  inspection point {} ({}, {}): tip came within {} m\n",
                i + 1,
                p["point"][0],
                p["point"][1],
                e(&p["nearest_m"])
            );
        }
    }
    let rec = &s["recording"];
    if rec.is_object() {
        out += &format!(
            "  recorded {} messages in {} channels, {:.1} MiB, state gaps {}  trace gaps {}; tip error read back: max {} m  rms {} m  undisturbed max {} m\n",
            rec["messages_total"],
            rec["channels"],
            rec["bytes"].as_f64().unwrap_or(0.0) / 1048576.0,
            rec["state_gaps"],
            rec["trace_gaps"],
            e(&rec["tip"]["max_m"]),
            e(&rec["tip"]["rms_m"]),
            e(&rec["tip"]["undisturbed_max_m"]),
        );
    }
    let link = &s["link"];
    if link.is_object() {
        out += &format!(
            "  this half runs {}; the link carries {} (peer connected after {} s, lost {} times)\n",
            joined(&s["roles"]),
            joined(&link["crossing"]),
            link["peer_connected_after_s"]
                .as_f64()
                .map_or("-".into(), |t| format!("{t:.2}")),
            link["peer_losses"]
        );
        if let Some(inbound) = link["inbound"].as_object() {
            for (topic, i) in inbound {
                let l = &i["latency_ns"];
                out += &format!(
                    "    link in {topic:<17} {} samples  µs p50 {}  p99 {}  max {}  longest gap {:.1} ms\n",
                    i["received"],
                    us(&l["p50"]),
                    us(&l["p99"]),
                    us(&l["max"]),
                    i["longest_gap_ms"].as_f64().unwrap_or(f64::NAN)
                );
            }
        }
    }
    out += &format!("  run folder {}\n", s["run_dir"].as_str().unwrap_or("?"));
    if let Some(files) = s["files"].as_array() {
        let names: Vec<&str> = files.iter().filter_map(|f| f.as_str()).collect();
        out += &format!("    {}\n", names.join("  "));
    }
    if let Some(f) = s["figure_error"].as_str() {
        out += &format!("  figures not drawn: {f}\n");
    }
    out
}

/// The lead misses by cause, for the human summary: " (late setpoint 2,
/// IK started late 1; 1 after a clock stall)", only the causes that
/// occurred; "" for none.
fn miss_causes(c: &Value, after_stall: &Value) -> String {
    let names = [
        ("late_setpoint", "late setpoint"),
        ("ik_started_late", "IK started late"),
        ("ik_work", "IK's work"),
        ("late_delivery", "late delivery"),
        ("no_reference", "none came"),
    ];
    let parts: Vec<String> = names
        .iter()
        .filter_map(|(key, name)| {
            c[key]
                .as_u64()
                .filter(|&v| v > 0)
                .map(|v| format!("{name} {v}"))
        })
        .collect();
    if parts.is_empty() {
        return String::new();
    }
    let stalls = match after_stall.as_u64() {
        Some(0) | None => String::new(),
        Some(k) => format!("; {k} after a clock stall"),
    };
    format!(" ({}{stalls})", parts.join(", "))
}
