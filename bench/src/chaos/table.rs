//! The fault matrix summed up: one row per process and fault kind, and the
//! report as a Markdown table with its shortfalls.

use serde_json::{json, Value};

/// One row per process and fault kind.
pub(super) fn aggregate(results: &[Value]) -> Value {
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

/// The report as Markdown: the table, then every shortfall.
pub(super) fn markdown(report: &Value) -> String {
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
