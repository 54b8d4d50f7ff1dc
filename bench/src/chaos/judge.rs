//! What held in one trial: its row of the fault matrix, with the verdict
//! "ok" or every target it missed.

use serde_json::{json, Value};

use super::{Fault, Trial};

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
pub(super) struct Injection {
    pub injected: bool,
    pub finished: bool,
    pub fault_ns: u64,
    pub cont_ns: u64,
    pub files_left: usize,
}

/// What one trial did, as its row reports it.
struct Outcome {
    /// arm_sim itself was killed (it leaves no report, and the run ends).
    clock_killed: bool,
    completed: bool,
    /// Counts from arm_sim's report, None without one: a killed arm_sim
    /// writes none, and that is not "0 violations".
    arm_reported: bool,
    violations: Option<u64>,
    clearance: Option<u64>,
    /// Processes that should have ended well and did not.
    crashed: Vec<String>,
    /// After a kill that is not respawned: from the kill to the arm at rest, s.
    rest_s: Option<f64>,
    at_rest: bool,
    rest_bound_s: f64,
    rate: f64,
    /// After a stall: cycles from SIGCONT to a pipeline command applied again.
    recover_cycles: Option<f64>,
    /// After a stall: the length of its braking episode, ticks.
    stall_gap_cycles: Option<u64>,
}

/// One trial's outcome against the targets.
pub(super) fn judge(t: &Trial, s: &Value, arm: &Value, how: &Injection) -> Value {
    let o = outcome(t, s, arm, how.fault_ns, how.cont_ns);
    let misses = misses(t, s, arm, how, &o);
    let cv = &arm["clearance_violations"];
    json!({
        "process": t.process,
        "fault": t.fault.name(),
        "stall_ms": (t.fault == Fault::Stall).then_some(t.stall_ms),
        "completed": o.completed,
        "arm_reported": o.arm_reported,
        "violations": o.violations,
        "worst_accel_ratio": arm["limit_violations"]["acceleration"]["worst_ratio"],
        "clearance_violations": o.clearance,
        "min_clearance_m": arm["min_clearance_m"],
        "min_self_clearance_m": arm["min_self_clearance_m"],
        "margin_m": cv["margin_m"],
        "self_margin_m": cv["self_margin_m"],
        "time_to_rest_s": o.rest_s,
        "rest_bound_s": o.rest_bound_s,
        "rate_hz": o.rate,
        "recover_cycles": o.recover_cycles,
        "stall_gap_cycles": o.stall_gap_cycles,
        "longest_gap_cycles": s["disturbance"]["longest_gap_cycles"],
        "braking_cycles": s["disturbance"]["braking_cycles"],
        "survivors_crashed": o.crashed,
        "files_left": how.files_left,
        "lost_cycles": s["lost_cycles"],
        "superseded_cycles": s["superseded_cycles"],
        "run_dir": s["run_dir"],
        "verdict": if misses.is_empty() { "ok".to_string() } else { misses.join("; ") },
    })
}

/// What the trial's summary `s` and arm_sim's report say happened.
fn outcome(t: &Trial, s: &Value, arm: &Value, fault_ns: u64, cont_ns: u64) -> Outcome {
    let rate = s["rate_hz"].as_f64().unwrap_or(1000.0);
    let clock_killed = t.process == "arm_sim" && t.fault != Fault::Stall;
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
    let (recover_cycles, stall_gap_cycles) = stall_recovery(t, s, cont_ns, rate);
    Outcome {
        clock_killed,
        completed: s["ok"] == true,
        arm_reported: arm.is_object(),
        violations: limit_violations(arm),
        clearance: clearance_violations(arm),
        crashed: crashed(t, s, clock_killed),
        rest_s,
        at_rest,
        rest_bound_s: s["rest_bound_s"].as_f64().unwrap_or(0.0),
        rate,
        recover_cycles,
        stall_gap_cycles,
    }
}

/// Every process but the one hit (and, respawned, that one too) must end well.
fn crashed(t: &Trial, s: &Value, clock_killed: bool) -> Vec<String> {
    s["exits"]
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
        .unwrap_or_default()
}

/// After a stall: cycles to recover and the braking episode's length (both
/// None for other faults, or when the episode is unknown).
fn stall_recovery(t: &Trial, s: &Value, cont_ns: u64, rate: f64) -> (Option<f64>, Option<u64>) {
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
    (recover_cycles, stall_gap_cycles)
}

/// The targets the trial missed; none means it is ok.
fn misses(t: &Trial, s: &Value, arm: &Value, how: &Injection, o: &Outcome) -> Vec<String> {
    let Injection {
        injected,
        finished,
        files_left,
        ..
    } = *how;
    let Outcome {
        clock_killed,
        completed,
        arm_reported,
        violations,
        clearance,
        rest_s,
        at_rest,
        rest_bound_s: bound,
        ..
    } = *o;
    let cv = &arm["clearance_violations"];
    let crashed = &o.crashed;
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
            launch::summary::problems_text(s).unwrap_or_else(|| "no summary".into())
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
    misses
}
