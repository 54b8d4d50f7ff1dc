//! Real-time load per CPU, against the kernel's RT throttling.
//!
//! The kernel lets SCHED_FIFO work use at most `sched_rt_runtime_us` of each
//! `sched_rt_period_us` on a CPU (0.95 of each second by default); past it,
//! every real-time process on that CPU stops for the rest of the second. The
//! stack's own work can come near that at high rates (the 10-kHz circle put
//! 0.89–0.96 of a core on safety's CPU), and then safety stops for up to
//! 50 ms each second while the arm brakes. This sums, per CPU, the CPU share
//! of the processes that ran SCHED_FIFO there, so that a run shows how near
//! its CPUs came. Reads the summary only; no effect on the run.

use serde_json::{json, Value};

/// A CPU is "near" the throttle when its real-time load is within this much
/// of the kernel's budget: the load is an average over the run, and a busier
/// second than the average trips the throttle.
pub const NEAR_BUDGET: f64 = 0.10;

/// `{"throttling": "on" | "off" | "unknown", "budget": 0.95 | null,
/// "period_s": 1.0 | null, "cpus": [{"cpu": 1, "load": 0.91, "roles":
/// ["planner", "safety"], "near_budget": true}]}` from a summary's
/// `realtime` and `cpu_share`, with the kernel's throttling
/// (`bus::sched::rt_throttling`: runtime, period in µs; runtime −1: off;
/// `None`: not readable).
pub fn rt_load(summary: &Value, throttling: Option<(i64, i64)>) -> Value {
    let (state, budget, period_s) = match throttling {
        Some((run, period)) if run >= 0 && period > 0 => (
            "on",
            Some(run as f64 / period as f64),
            Some(period as f64 * 1e-6),
        ),
        Some((-1, _)) => ("off", None, None),
        _ => ("unknown", None, None),
    };
    let mut cpus: Vec<(u64, f64, Vec<String>)> = Vec::new();
    let roles = summary["realtime"].as_object();
    for (role, r) in roles.into_iter().flatten() {
        let (Some(cpu), Some(_)) = (r["cpu"].as_u64(), r["fifo_priority"].as_i64()) else {
            continue;
        };
        let Some(share) = summary["cpu_share"][role.as_str()].as_f64() else {
            continue;
        };
        match cpus.iter_mut().find(|(c, _, _)| *c == cpu) {
            Some((_, load, names)) => {
                *load += share;
                names.push(role.clone());
            }
            None => cpus.push((cpu, share, vec![role.clone()])),
        }
    }
    cpus.sort_by_key(|(c, _, _)| *c);
    let cpus: Vec<Value> = cpus
        .into_iter()
        .map(|(cpu, load, roles)| {
            let near = budget.is_some_and(|b| load >= b - NEAR_BUDGET);
            json!({"cpu": cpu, "load": load, "roles": roles, "near_budget": near})
        })
        .collect();
    json!({"throttling": state, "budget": budget, "period_s": period_s, "cpus": cpus})
}

/// `  real-time load: CPU 0 0.66 (arm_sim, ik), CPU 1 0.91 (planner, safety)
/// of the kernel's 0.95 of each 1 s`, and what a CPU near it costs.
pub fn rt_load_line(summary: &Value) -> Option<String> {
    let load = &summary["rt_load"];
    let cpus = load["cpus"].as_array().filter(|c| !c.is_empty())?;
    let parts: Vec<String> = cpus
        .iter()
        .map(|c| {
            let roles: Vec<&str> = c["roles"]
                .as_array()
                .map(|r| r.iter().filter_map(Value::as_str).collect())
                .unwrap_or_default();
            format!(
                "CPU {} {:.2} ({})",
                c["cpu"],
                c["load"].as_f64().unwrap_or(f64::NAN),
                roles.join(", ")
            )
        })
        .collect();
    let budget = match (load["budget"].as_f64(), load["throttling"].as_str()) {
        (Some(b), _) => format!(
            " of the kernel's {b:.2} of each {} s",
            load["period_s"].as_f64().unwrap_or(f64::NAN)
        ),
        (None, Some("off")) => " (the kernel's RT throttling is off)".to_string(),
        _ => " (the kernel's RT throttling could not be read)".to_string(),
    };
    let near: Vec<String> = cpus
        .iter()
        .filter(|c| c["near_budget"].as_bool() == Some(true))
        .map(|c| c["cpu"].to_string())
        .collect();
    let warning = if near.is_empty() {
        String::new()
    } else {
        format!(
            "; CPU {} near it: past it the kernel stops their real-time work for the rest of that period (the arm brakes); a lower rate leaves room",
            near.join(", ")
        )
    };
    Some(format!(
        "  real-time load: {}{budget}{warning}\n",
        parts.join(", ")
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn summary() -> Value {
        json!({
            "realtime": {
                "arm_sim": {"cpu": 0, "fifo_priority": 90},
                "ik": {"cpu": 0, "fifo_priority": 80},
                "planner": {"cpu": 1, "fifo_priority": 80},
                "safety": {"cpu": 1, "fifo_priority": 85},
                "record": {"cpu": 1, "fifo_priority": null},
            },
            "cpu_share": {"arm_sim": 0.45, "ik": 0.25, "planner": 0.2, "safety": 0.7, "record": 0.3},
        })
    }

    #[test]
    fn the_load_of_each_cpu_sums_its_fifo_processes_only() {
        let l = rt_load(&summary(), Some((950_000, 1_000_000)));
        assert_eq!(l["budget"].as_f64(), Some(0.95));
        assert_eq!(l["throttling"], json!("on"));
        let cpus = l["cpus"].as_array().unwrap();
        assert_eq!(cpus.len(), 2);
        assert!((cpus[0]["load"].as_f64().unwrap() - 0.70).abs() < 1e-12);
        assert!(
            (cpus[1]["load"].as_f64().unwrap() - 0.90).abs() < 1e-12,
            "record is not FIFO"
        );
        assert_eq!(cpus[0]["near_budget"], json!(false));
        assert_eq!(cpus[1]["near_budget"], json!(true));
        let mut s = summary();
        s["rt_load"] = l;
        let line = rt_load_line(&s).unwrap();
        assert!(line.contains("CPU 1 0.90 (planner, safety)"), "{line}");
        assert!(line.contains("CPU 1 near it"), "{line}");
        assert!(line.contains("of the kernel's 0.95 of each 1 s"), "{line}");
    }

    #[test]
    fn without_throttling_or_fifo_there_is_no_warning() {
        let l = rt_load(&summary(), Some((-1, 1_000_000)));
        assert_eq!(l["budget"], Value::Null);
        assert_eq!(l["throttling"], json!("off"));
        assert_eq!(rt_load(&summary(), None)["throttling"], json!("unknown"));
        assert!(l["cpus"]
            .as_array()
            .unwrap()
            .iter()
            .all(|c| c["near_budget"] == json!(false)));
        let normal = json!({"realtime": {"safety": {"cpu": null, "fifo_priority": null}}, "cpu_share": {"safety": 1.0}});
        let mut s = normal.clone();
        s["rt_load"] = rt_load(&normal, Some((950_000, 1_000_000)));
        assert_eq!(rt_load_line(&s), None);
    }
}
