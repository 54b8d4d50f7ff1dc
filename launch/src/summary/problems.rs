//! The verdict of a run: every problem found in what its processes report,
//! in the order they are listed. A half of a split stack judges only the
//! roles it runs; the other half judges the rest.

use serde_json::Value;

use config::Role;

use super::RunInfo;

/// Tolerance on `max_joint_speed_ratio ≤ 1`: the last bits of a clamp.
const RATIO_SLACK: f64 = 1e-9;
/// How near the arm's tip must come to an inspection point for the run to count, m.
pub const INSPECTION_TOLERANCE_M: f64 = 1e-3;

/// The run's problems; none means it is ok.
pub(super) fn problems(info: &RunInfo<'_>) -> Vec<String> {
    let a = info.reports.of(Role::ArmSim);
    let p = info.reports.of(Role::Planner);
    let runs = |role: Role| info.roles.iter().any(|r| r == role.name());
    let (clock_here, planner_here) = (runs(Role::ArmSim), runs(Role::Planner));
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
    if clock_here {
        // The other half, which runs the arm, judges limits, cycles and contact.
        limit_problems(a, &mut problems);
        cycle_and_contact_problems(a, respawned, &mut problems);
    }
    inspection_problems(p, &mut problems);
    footprint_problems(info, &mut problems);
    if a["self_contact"].as_bool() == Some(true) {
        problems.push(format!(
            "two links touched (min self clearance {} m)",
            a["min_self_clearance_m"]
        ));
    }
    let ratio = a["max_joint_speed_ratio"].as_f64();
    if clock_here && ratio.is_none_or(|r| r > 1.0 + RATIO_SLACK) {
        problems.push(format!(
            "max_joint_speed_ratio {}",
            ratio.map_or("unknown".into(), |r| format!("{r:.6}"))
        ));
    }
    problems
}

/// The arm's limit and clearance violations (`a`: arm_sim's report).
fn limit_problems(a: &Value, problems: &mut Vec<String>) {
    let violations = &a["limit_violations"];
    let violation_count: u64 = ["velocity", "acceleration", "position", "hold"]
        .iter()
        .map(|k| violations[k]["count"].as_u64().unwrap_or(0))
        .sum();
    if violations.is_null() {
        problems.push("limit violations unknown: no report from arm_sim".into());
        return;
    }
    if violation_count > 0 {
        problems.push(format!(
            "{violation_count} limit violations (velocity {}, acceleration {}, position {}, hold past H {})",
            violations["velocity"]["count"],
            violations["acceleration"]["count"],
            violations["position"]["count"],
            violations["hold"]["count"]
        ));
    }
    let clearance = &a["clearance_violations"];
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

/// Lost cycles and a link touching an obstacle (`a`: arm_sim's report).
fn cycle_and_contact_problems(a: &Value, respawned: bool, problems: &mut Vec<String>) {
    let lost = a["lost_cycles"].as_u64();
    // While a respawned process was down nobody could answer: those cycles are
    // lost by definition, reported, and not a failure of the recovered run.
    if lost != Some(0) && !respawned {
        problems.push(format!(
            "{} lost cycles",
            lost.map_or("unknown".into(), |l| l.to_string())
        ));
    }
    if a["contact"].as_bool() == Some(true) {
        problems.push(format!(
            "a link touched an obstacle (min clearance {} m)",
            a["min_clearance_m"]
        ));
    }
}

/// Inspection points the tip did not come near (`p`: the planner's report).
fn inspection_problems(p: &Value, problems: &mut Vec<String>) {
    let Some(points) = p["inspection"].as_array() else {
        return;
    };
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

/// Memory that grew past its bound and /dev/shm files that appeared after start-up.
fn footprint_problems(info: &RunInfo<'_>, problems: &mut Vec<String>) {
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
}
