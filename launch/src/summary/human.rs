//! The summary for a person: a headline, then the arm's, the tracking's,
//! the filter's and the run's lines, each only where this half runs it.

use config::Role;
use serde_json::Value;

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
    let runs = |role: Role| {
        s["roles"]
            .as_array()
            .is_none_or(|r| r.iter().any(|x| x == role.name()))
    };
    if runs(Role::ArmSim) {
        arm_lines(s, &mut out);
    }
    fault_lines(s, &mut out);
    if runs(Role::Planner) {
        out += &format!(
            "  tip error max {} m  rms {} m  undisturbed max {} m over {} cycles\n",
            e(&s["max_tip_error_m"]),
            e(&s["rms_tip_error_m"]),
            e(&s["max_tip_error_undisturbed_m"]),
            s["undisturbed_cycles"]
        );
    }
    if runs(Role::Safety) {
        filter_lines(s, &mut out);
    }
    finish_human(s, out)
}

/// The processes that died and the arm's stop.
fn fault_lines(s: &Value, out: &mut String) {
    if let Some(faults) = s["faults"].as_array().filter(|f| !f.is_empty()) {
        for f in faults {
            *out += &format!(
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
        *out += &format!(
            "  arm at rest {:.3} s after the stop request (bound {:.3} s)\n",
            t,
            s["rest_bound_s"].as_f64().unwrap_or(f64::NAN)
        );
    }
}

/// The filter's lines: QP, lead, end-to-end latency and its hops.
fn filter_lines(s: &Value, out: &mut String) {
    let lat = &s["latency_ns"];
    let e2e = &lat["end_to_end"];
    *out += &format!(
        "  max |q̇|/limit {:.3}  QP active {} cycles ({} by box active set, {} by row dual)  fallbacks {}  stale stops {}  α̇_max {:.3} /s (set by {})\n",
        s["max_joint_speed_ratio"].as_f64().unwrap_or(f64::NAN),
        s["qp_active_cycles"], s["box_active_set_cycles"], s["row_dual_cycles"], s["fallback_cycles"], s["stale_stops"],
        s["alpha_rate_max_per_s"].as_f64().unwrap_or(f64::NAN),
        s["alpha_rate_bound_by"].as_str().unwrap_or("-")
    );
    if s["lead_cycles"].as_u64().is_some_and(|l| l > 0) {
        let m = &s["lead_margin_ns"];
        *out += &format!(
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
    *out += &format!(
        "  latency end-to-end µs  p50 {}  p90 {}  p99 {}  p99.9 {}  max {}\n",
        us(&e2e["p50"]),
        us(&e2e["p90"]),
        us(&e2e["p99"]),
        us(&e2e["p999"]),
        us(&e2e["max"])
    );
    if let Some(hops) = lat["hops"].as_object() {
        for (name, h) in hops {
            *out += &format!(
                "    {name:<17} p50 {}  p99 {}  max {}\n",
                us(&h["p50"]),
                us(&h["p99"]),
                us(&h["max"])
            );
        }
    }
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

/// `  scheduling: arm_sim SCHED_FIFO 90 on CPU 0, …`: what each process got.
pub fn scheduling_line(s: &Value) -> Option<String> {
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

/// The lines every half has: scheduling, memory, geometry, recording, link, run folder.
fn finish_human(s: &Value, mut out: String) -> String {
    out += &scheduling_line(s).unwrap_or_default();
    out += &crate::rt_load::rt_load_line(s).unwrap_or_default();
    memory_lines(s, &mut out);
    clearance_lines(s, &mut out);
    recording_and_link_lines(s, &mut out);
    folder_lines(s, &mut out);
    out
}

/// Peak RSS, shared memory and the endurance samples.
fn memory_lines(s: &Value, out: &mut String) {
    let mem = &s["memory"];
    if let Some(rss) = mem["peak_rss_kib"].as_object() {
        let parts: Vec<String> = rss
            .iter()
            .map(|(k, v)| format!("{k} {:.1}", v.as_f64().unwrap_or(0.0) / 1024.0))
            .collect();
        *out += &format!(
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
        *out += &format!(
            "  endurance: {samples} samples, RSS growth after the first KiB: {} (bound {}), /dev/shm files added: {}\n",
            growth.join(", "),
            s["rss_growth_bound_kib"],
            mem["shm_files_added"].as_array().map_or(0, Vec::len)
        );
    }
}

/// Clearance from obstacles and between links, and the inspection points.
fn clearance_lines(s: &Value, out: &mut String) {
    if let Some(c) = s["min_clearance_m"].as_f64() {
        let cv = &s["clearance_violations"];
        *out += &format!(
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
            *out += &format!(
                "  inspection point {} ({}, {}): tip came within {} m\n",
                i + 1,
                p["point"][0],
                p["point"][1],
                e(&p["nearest_m"])
            );
        }
    }
}

/// What the recorder wrote and what the link to another half carried.
fn recording_and_link_lines(s: &Value, out: &mut String) {
    let rec = &s["recording"];
    if rec.is_object() {
        *out += &format!(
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
        if rec["history_depth"].is_u64() {
            *out += &format!(
                "    recorder: the writer at most {} of {} records behind (full {} times); a tap at most {} of {} samples full\n",
                rec["history_peak"],
                rec["history_depth"],
                rec["history_full"],
                rec["tap_peak"],
                bus::topics::BUFFER,
            );
        }
    }
    let link = &s["link"];
    if link.is_object() {
        *out += &format!(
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
                *out += &format!(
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
}

/// The run folder, its files, and why figures were not drawn.
fn folder_lines(s: &Value, out: &mut String) {
    *out += &format!("  run folder {}\n", s["run_dir"].as_str().unwrap_or("?"));
    if let Some(files) = s["files"].as_array() {
        let names: Vec<&str> = files.iter().filter_map(|f| f.as_str()).collect();
        *out += &format!("    {}\n", names.join("  "));
    }
    if let Some(f) = s["figure_error"].as_str() {
        *out += &format!("  figures not drawn: {f}\n");
    }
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
