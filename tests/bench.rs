//! A few seconds of `polyarm bench`: the report is produced and consistent
//! (lockstep and pipelined side by side, each with its floor, and with a
//! lead the raw two-hop ring; percentiles monotone, cycles = delivered +
//! superseded + lost, every histogram file readable, CPU per process). No
//! timing is asserted.

mod common;

use common::*;
use serde_json::Value;

fn monotone(p: &Value, what: &str) {
    let q: Vec<u64> = ["p50", "p90", "p99", "p999", "max"]
        .iter()
        .map(|k| {
            p[k].as_u64()
                .unwrap_or_else(|| panic!("{what}: no {k} in {p}"))
        })
        .collect();
    assert!(q[0] > 0, "{what}: p50 = 0");
    assert!(q.windows(2).all(|w| w[0] <= w[1]), "{what}: {q:?}");
}

#[test]
fn short_bench_report_is_self_consistent() {
    let _guard = serial();
    let ns = namespace("bench");
    let dir = scratch(&ns);
    let json = dir.join("report.json");
    let out = std::process::Command::new(POLYARM)
        .args([
            "bench",
            "--rates",
            "500",
            "--links",
            "6",
            "--ik",
            "polygon",
            "--duration",
            "2",
            "--lead",
            // Lockstep, and 2 ms: one period at 500 Hz.
            "0,2ms",
        ])
        .args([
            "--set",
            &format!("namespace=\"{ns}\""),
            "--set",
            // 50 cycles at 500 Hz.
            "deadline_ms=100",
        ])
        .arg("--out")
        .arg(&dir)
        .arg("--json")
        .arg(&json)
        .output()
        .unwrap();
    assert_eq!(
        out.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let report: Value = serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    let all = report["runs"].as_array().unwrap();
    assert_eq!(all.len(), 5);
    // The raw two-hop ring: its two ends, the same counts as the stack's.
    let ring = all
        .iter()
        .find(|r| r["kind"] == "ring")
        .expect("a ring run for the lead");
    assert_eq!(ring["lead_cycles"], 1);
    assert_eq!(ring["ok"], true, "{ring:#}");
    let ring_cycles = ring["cycles"].as_u64().unwrap();
    // 2 s at 500 Hz once the ring closed; ticks the machine missed at the
    // end go out together, so up to that many more.
    let missed = ring["missed_ticks"].as_u64().unwrap();
    assert!(
        (1000..=1000 + missed).contains(&ring_cycles),
        "{ring_cycles} cycles, {missed} missed ticks"
    );
    let answered: u64 = [
        "on_time_cycles",
        "late_cycles",
        "superseded_cycles",
        "lost_cycles",
    ]
    .iter()
    .map(|k| ring[*k].as_u64().unwrap())
    .sum();
    assert_eq!(answered, ring_cycles, "{ring:#}");
    monotone(&ring["latency_ns"]["end_to_end"], "ring end_to_end");
    monotone(&ring["latency_ns_raw"]["end_to_end"], "ring raw end_to_end");
    assert_eq!(
        ring["latency_ns_raw"]["end_to_end"]["count"]
            .as_u64()
            .unwrap(),
        ring["on_time_cycles"].as_u64().unwrap() + ring["late_cycles"].as_u64().unwrap()
    );
    let ring_cpu = ring["cpu_share"].as_object().unwrap();
    assert_eq!(ring_cpu.len(), 2, "{ring_cpu:?}");
    assert!(ring_cpu
        .values()
        .all(|v| (0.0..=1.5).contains(&v.as_f64().unwrap())));
    assert!(ring["realtime"]["arm_sim"].is_object() && ring["realtime"]["safety"].is_object());
    let runs: Vec<Value> = all
        .iter()
        .filter(|r| r["kind"] != "ring")
        .cloned()
        .collect();
    assert_eq!(runs.len(), 4);
    let kinds: Vec<(&str, u64)> = runs
        .iter()
        .map(|r| {
            (
                r["kind"].as_str().unwrap(),
                r["lead_cycles"].as_u64().unwrap(),
            )
        })
        .collect();
    assert_eq!(
        kinds,
        [("floor", 0), ("stack", 0), ("floor", 1), ("stack", 1)]
    );
    let bench_dir = std::fs::read_dir(&dir)
        .unwrap()
        .flatten()
        .map(|e| e.path())
        .find(|p| {
            p.is_dir()
                && p.file_name()
                    .unwrap()
                    .to_string_lossy()
                    .starts_with("bench-")
        })
        .expect("bench folder");
    for r in &runs {
        let what = r["kind"].as_str().unwrap();
        assert_eq!(r["rate_hz"], 500.0);
        assert_eq!(r["links"], 6);
        assert_eq!(r["wait"], "hybrid");
        let lead = r["lead_cycles"].as_u64().unwrap();
        let cycles = r["cycles"].as_u64().unwrap();
        assert!(cycles >= 900, "{what}: {cycles} cycles in 2 s at 500 Hz");
        let delivered = r["delivered_cycles"].as_u64().unwrap();
        let lost = r["lost_cycles"].as_u64().unwrap();
        let superseded = r["superseded_cycles"].as_u64().unwrap();
        assert_eq!(cycles, delivered + superseded + lost, "{what}");
        assert_eq!(
            delivered,
            r["on_time_cycles"].as_u64().unwrap() + r["late_cycles"].as_u64().unwrap()
        );
        monotone(
            &r["latency_ns"]["end_to_end"],
            &format!("{what} end_to_end"),
        );
        let hops = r["latency_ns"]["hops"].as_object().unwrap();
        assert_eq!(hops.len(), 5);
        if lead > 0 {
            let margin = &r["lead_margin_ns"];
            assert!(margin["count"].as_u64().unwrap() > 0, "{what}: {margin}");
            assert!(
                margin["p1"].as_u64().unwrap() <= margin["p50"].as_u64().unwrap()
                    && margin["p50"].as_u64().unwrap() <= margin["p99"].as_u64().unwrap(),
                "{what}: {margin}"
            );
            assert!(r["lead_misses"].as_u64().is_some(), "{what}");
        }
        for (name, h) in hops {
            monotone(h, &format!("{what} {name}"));
        }
        // Correction for coordinated omission only adds samples: never lowers a percentile.
        let (raw, fixed) = (
            &r["latency_ns_raw"]["end_to_end"],
            &r["latency_ns"]["end_to_end"],
        );
        assert!(
            fixed["p99"].as_u64() >= raw["p99"].as_u64(),
            "{raw} vs {fixed}"
        );
        let cpu = r["cpu_share"].as_object().unwrap();
        assert_eq!(cpu.len(), 4, "{cpu:?}");
        assert!(
            cpu.values()
                .all(|v| (0.0..=1.5).contains(&v.as_f64().unwrap())),
            "{cpu:?}"
        );
        let files = r["hgrm"].as_array().unwrap();
        assert_eq!(files.len(), 6, "{files:?}");
        for f in files {
            let text = std::fs::read_to_string(bench_dir.join(f.as_str().unwrap())).unwrap();
            assert!(text.contains("Percentile") && text.contains("#[Max"), "{f}");
        }
    }
    // With the lead, the floor and the stack over the ring; in lockstep, none.
    for r in [&runs[2], &runs[3]] {
        assert!(r["vs_ring"]["p50"].as_f64().unwrap() > 0.0, "{r:#}");
    }
    assert!(runs[1]["vs_ring"]["p50"].is_null());
    for stack in [&runs[1], &runs[3]] {
        assert!(stack["vs_floor"]["p50"].as_f64().unwrap() > 0.0);
        monotone(&stack["compute_ns"]["ik"], "ik compute");
        monotone(&stack["compute_ns"]["planner"], "planner compute");
    }
    assert_eq!(report["max_rate_held"].as_array().unwrap().len(), 5);
    let md = std::fs::read_to_string(bench_dir.join("report.md")).unwrap();
    for row in [
        "| floor | hybrid | 0 | 500 | 6 |",
        "| stack | hybrid | 0 | 500 | 6 | polygon |",
        "| floor | hybrid | 1 | 500 | 6 |",
        "| stack | hybrid | 1 | 500 | 6 | polygon |",
        "| ring | hybrid | 1 | 500 | 6 | none |",
    ] {
        assert!(md.contains(row), "{row} missing in {md}");
    }
    assert!(md.contains("\n- stack: arm_sim "), "the scheduling: {md}");
    assert!(md.contains("\n- ring: arm_sim "), "the scheduling: {md}");
    let png = std::fs::read(bench_dir.join("percentiles.png")).unwrap();
    assert!(png.starts_with(b"\x89PNG\r\n\x1a\n") && png.len() > 1000);
    assert_no_leftovers(&ns);
    assert_no_leftovers(&format!("{ns}ring"));
}

/// The other wait strategies run the same stack to the same end: ok, no lost
/// cycle, every process reporting the CPU it used.
#[test]
fn event_and_spin_waits_complete_the_task() {
    let _guard = serial();
    for wait in ["event", "spin"] {
        let ns = namespace(wait);
        let (code, s, _) = run_stack(
            &ns,
            &[
                "--task",
                "point",
                "--duration",
                "2",
                "--no-figures",
                "--set",
                "deadline_ms=50",
                "--set",
                &format!("node.wait=\"{wait}\""),
            ],
        );
        assert_eq!(code, 0, "{wait}: {s:#}");
        assert_eq!(s["ok"], true, "{wait}: {:?}", s["problems"]);
        assert_eq!(s["wait"], wait);
        assert_eq!(s["lost_cycles"], 0, "{wait}");
        assert!(s["cycles"].as_u64().unwrap() >= 2000, "{wait}");
        assert_eq!(s["cpu_share"].as_object().unwrap().len(), 4, "{wait}");
        assert_no_leftovers(&ns);
    }
}
