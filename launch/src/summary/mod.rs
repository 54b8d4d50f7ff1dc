//! The run summary: the four processes' reports merged into one JSON object
//! ([`merge`]), judged ([`problems`]) and written for a person ([`human`]).

use std::path::Path;

use config::Role;
use planner::ProfileName;
use serde_json::{json, Value};

use crate::reports::Reports;

mod human;
mod problems;

pub use human::{human, problems_text, scheduling_line};
pub use problems::INSPECTION_TOLERANCE_M;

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
    /// What each stage process reported at its exit.
    pub reports: &'a Reports,
    /// The roles this launcher ran: all four, or one half of a split stack,
    /// which judges only what it runs (the other half judges the rest).
    pub roles: &'a [String],
    /// `polyarm-link`'s report (null: no link).
    pub link: &'a Value,
}

/// A report's `key`, null where it has none.
fn num(v: &Value, k: &str) -> Value {
    v.get(k).cloned().unwrap_or(Value::Null)
}

/// The summary of a run: what the launcher knows of it, each process's
/// figures, the verdict (`ok`, `problems`) and the real-time load.
pub fn merge(info: &RunInfo<'_>) -> Value {
    let problems = problems::problems(info);
    let ok = problems.is_empty();
    let r = info.reports;
    let (a, p, ik, s) = (
        r.of(Role::ArmSim),
        r.of(Role::Planner),
        r.of(Role::Ik),
        r.of(Role::Safety),
    );
    let mut summary = run_fields(info, ok, problems);
    for part in [
        arm_fields(a),
        planner_fields(p),
        safety_fields(s),
        side_by_side(a, p, ik, s),
    ] {
        if let (Some(into), Value::Object(from)) = (summary.as_object_mut(), part) {
            into.extend(from);
        }
    }
    summary["rt_load"] = crate::rt_load::rt_load(&summary, bus::sched::rt_throttling());
    summary
}

/// What the launcher knows of the run: its set-up, files, faults, exits,
/// footprint and verdict.
fn run_fields(info: &RunInfo<'_>, ok: bool, problems: Vec<String>) -> Value {
    json!({
        "task": info.task,
        "ik": info.ik,
        "links": info.links,
        "rate_hz": info.rate_hz,
        "namespace": info.namespace.name(),
        "profile": info.profile.map(|p| format!("{p:?}").to_lowercase()),
        "faults": info.faults,
        "exits": info.exits,
        "search": serde_json::to_value(info.search).unwrap_or(Value::Null),
        "plan_ms": info.plan_ms,
        "recording": info.recording,
        "files": info
            .files
            .iter()
            .filter_map(|f| f.file_name().map(|n| n.to_string_lossy().into_owned()))
            .collect::<Vec<_>>(),
        "figure_error": info.figure_error,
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
        "run_dir": info.run_dir.display().to_string(),
        "roles": info.roles,
        "link": info.link,
        "ok": ok,
        "problems": problems,
    })
}

/// The figures of the arm and the clock (arm_sim's report).
fn arm_fields(a: &Value) -> Value {
    json!({
        "cycles": num(a, "cycles"),
        "late_cycles": num(a, "late_cycles"),
        "lost_cycles": num(a, "lost_cycles"),
        "missed_ticks": num(a, "missed_ticks"),
        "achieved_rate_hz": num(a, "achieved_rate_hz"),
        "disturbed_cycles": num(a, "disturbed_cycles"),
        "max_joint_speed_ratio": num(a, "max_joint_speed_ratio"),
        "max_joint_accel_ratio": num(a, "max_joint_accel_ratio"),
        "latency_ns": num(a, "latency_ns"),
        "clearance_violations": num(a, "clearance_violations"),
        "held_ticks": num(a, "held_ticks"),
        "command_timeouts": num(a, "command_timeouts"),
        "superseded_cycles": num(a, "superseded_cycles"),
        "limit_violations": num(a, "limit_violations"),
        "stop_requested": num(a, "stop_requested"),
        "time_to_rest_s": num(a, "time_to_rest_s"),
        "rest_at_ns": num(a, "rest_at_ns"),
        "rest_bound_s": num(a, "rest_bound_s"),
        "final_velocities": num(a, "final_velocities"),
        "min_clearance_m": num(a, "min_clearance_m"),
        "min_self_clearance_m": num(a, "min_self_clearance_m"),
        "trace_rows": num(a, "trace_rows"),
        "trace_send_errors": num(a, "trace_send_errors"),
        "startup_ms": num(a, "startup_ms"),
        "latency_ns_corrected": num(a, "latency_ns_corrected"),
        "on_time_cycles": num(a, "on_time_cycles"),
        "final_joints": num(a, "final_joints"),
    })
}

/// The planner's tracking and plan figures.
fn planner_fields(p: &Value) -> Value {
    json!({
        "max_tip_error_m": num(p, "max_tip_error_m"),
        "rms_tip_error_m": num(p, "rms_tip_error_m"),
        "max_tip_error_undisturbed_m": num(p, "max_tip_error_undisturbed_m"),
        "undisturbed_cycles": num(p, "undisturbed_cycles"),
        "tracked_cycles": num(p, "tracked_cycles"),
        "tracked_task_cycles": num(p, "tracked_task_cycles"),
        "planner_superseded_states": num(p, "superseded_states"),
        "final_tip_error_m": num(p, "final_tip_error_m"),
        "planned_max_joint_speed_ratio": num(p, "planned_max_joint_speed_ratio"),
        "inspection": num(p, "inspection"),
        "stages": num(p, "stages"),
    })
}

/// The safety filter's figures: QP, certificate, lead.
fn safety_fields(s: &Value) -> Value {
    json!({
        "alpha_rate_max_per_s": num(s, "alpha_rate_max_per_s"),
        "alpha_rate_bound_by": num(s, "alpha_rate_bound_by"),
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
        "stale_stops": num(s, "stale_stops"),
        "lead_cycles": num(s, "lead_cycles"),
        "lead_misses": num(s, "lead_misses"),
        "lead_miss_causes": num(s, "lead_miss_causes"),
        "lead_misses_after_clock_stall": num(s, "lead_misses_after_clock_stall"),
        "lead_margin_ns": num(s, "lead_margin_ns"),
        "filter_time_ns": num(s, "filter_time_ns"),
    })
}

/// What every process reports, side by side: disturbance, compute time, scheduling.
fn side_by_side(a: &Value, p: &Value, ik: &Value, s: &Value) -> Value {
    json!({
        "disturbance": json!({
            "stalls": num(a, "stalls"),
            "longest_gap_cycles": num(a, "longest_gap_cycles"),
            "braking_cycles": num(a, "braking_cycles"),
            "outdated_command_ticks": num(a, "outdated_command_ticks"),
            "episodes": num(a, "episodes"),
            "interrupted_waits": {
                "arm_sim": num(&a["runtime"], "interrupted_waits"),
                "planner": num(&p["runtime"], "interrupted_waits"),
                "ik": num(&ik["runtime"], "interrupted_waits"),
                "safety": num(&s["runtime"], "interrupted_waits"),
            },
            "stranded_inputs": {
                "arm_sim": num(&a["runtime"], "stranded_inputs"),
                "planner": num(&p["runtime"], "stranded_inputs"),
                "ik": num(&ik["runtime"], "stranded_inputs"),
                "safety": num(&s["runtime"], "stranded_inputs"),
            },
            "dropped_malformed": {
                "arm_sim": num(a, "bad_commands"),
                "planner": num(p, "bad_states"),
                "ik": num(ik, "bad_inputs"),
                "safety": num(s, "bad_states"),
            },
        }),
        "ik_max_compute_ns": num(ik, "max_compute_ns"),
        "compute_ns": json!({
            "planner": num(p, "compute_ns"),
            "ik": num(ik, "compute_ns"),
            "safety": num(s, "filter_time_ns"),
        }),
        "realtime": json!({
            "arm_sim": num(a, "realtime"),
            "planner": num(p, "realtime"),
            "ik": num(ik, "realtime"),
            "safety": num(s, "realtime"),
        }),
    })
}
