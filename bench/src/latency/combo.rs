//! The runs of the bench: one [`Combo`] per kind (stack, floor, ring),
//! build, round, wait strategy, lead, rate, n and IK, and its entry in the
//! report.

use config::{IkSolver, WaitStrategy};
use serde_json::{json, Value};

use super::BenchArgs;

/// Which build a run used.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum Build {
    This,
    Baseline,
}

impl Build {
    pub(super) fn name(self) -> &'static str {
        match self {
            Build::This => "this",
            Build::Baseline => "baseline",
        }
    }
}

pub(super) struct Combo {
    pub kind: &'static str,
    pub build: Build,
    pub round: u32,
    pub wait: WaitStrategy,
    pub lead: u32,
    pub rate: f64,
    pub links: usize,
    pub ik: IkSolver,
}

impl Combo {
    pub(super) fn label(&self) -> String {
        let ik = if self.kind == "floor" {
            "copy".to_string()
        } else if self.kind == "ring" {
            "none".to_string()
        } else {
            self.ik.name().to_string()
        };
        let build = match self.build {
            Build::This => String::new(),
            Build::Baseline => "-baseline".into(),
        };
        let round = if self.round > 0 {
            format!("-r{}", self.round + 1)
        } else {
            String::new()
        };
        format!(
            "{}{build}-{}-lead{}-{}hz-n{}-{ik}{round}",
            self.kind,
            self.wait.name(),
            self.lead,
            self.rate,
            self.links
        )
    }
}

/// The leads of `--lead` in periods of `rate`, each once (`2,2ms` at
/// 1 kHz is one lead), in the order given.
fn leads_at(args: &BenchArgs, rate: f64) -> Vec<u32> {
    let mut leads: Vec<u32> = Vec::with_capacity(args.lead.len());
    for l in args.lead.iter().map(|l| l.cycles_at(rate)) {
        if !leads.contains(&l) {
            leads.push(l);
        }
    }
    leads
}

/// Every run of the bench, round by round: per rate, n, wait strategy and
/// lead the floor, the ring (with a lead), and the stack per IK (and build).
pub(super) fn plan_combos(args: &BenchArgs) -> Vec<Combo> {
    let mut combos = Vec::new();
    for round in 0..args.rounds {
        // Stack combinations of this round so far.
        let mut pairs = 0u32;
        for &rate in &args.rates {
            for &links in &args.links {
                for &wait in &args.wait {
                    for lead in leads_at(args, rate) {
                        let combo = |kind, build, ik| Combo {
                            kind,
                            build,
                            round,
                            wait,
                            lead,
                            rate,
                            links,
                            ik,
                        };
                        combos.push(combo("floor", Build::This, IkSolver::Polygon));
                        // The second floor: the raw two-hop ring, with a lead
                        // only (in lockstep the stack's path is four hops).
                        if lead > 0 {
                            combos.push(combo("ring", Build::This, IkSolver::Polygon));
                        }
                        for &ik in &args.ik {
                            // Alternate which build goes first, so that a
                            // drift of the machine falls on both alike.
                            let mut pair = vec![combo("stack", Build::This, ik)];
                            if args.baseline.is_some()
                                || args.recorder_cost
                                || args.live_cost.is_some()
                            {
                                pair.push(combo("stack", Build::Baseline, ik));
                                // Per combination, round by round; and between
                                // neighbouring combinations of one round.
                                if (pairs + round) % 2 == 1 {
                                    pair.reverse();
                                }
                            }
                            pairs += 1;
                            combos.extend(pair);
                        }
                    }
                }
            }
        }
    }
    combos
}

/// The ring's entry, with the fields every entry has.
pub(super) fn ring_entry(c: &Combo, mut ring: Value) -> Value {
    let common = json!({
        "kind": c.kind,
        "build": c.build.name(),
        "round": c.round + 1,
        "rate_hz": c.rate,
        "links": c.links,
        "ik": "none",
        "wait": c.wait.name(),
        "lead_cycles": c.lead,
    });
    if let (Some(r), Some(m)) = (ring.as_object_mut(), common.as_object()) {
        r.extend(m.clone());
    }
    ring
}

pub(super) fn entry(c: &Combo, s: &Value, hgrm: Vec<String>) -> Value {
    let num = |k: &str| s.get(k).cloned().unwrap_or(Value::Null);
    let on_time = s["on_time_cycles"].as_u64().unwrap_or(0);
    let late = s["late_cycles"].as_u64().unwrap_or(0);
    json!({
        "kind": c.kind,
        "build": c.build.name(),
        "round": c.round + 1,
        "rate_hz": c.rate,
        "links": c.links,
        "ik": if c.kind == "floor" { "copy" } else { c.ik.name() },
        "wait": c.wait.name(),
        "lead_cycles": c.lead,
        "lead_misses": num("lead_misses"),
        "lead_miss_causes": num("lead_miss_causes"),
        "lead_misses_after_clock_stall": num("lead_misses_after_clock_stall"),
        "lead_margin_ns": num("lead_margin_ns"),
        "rt_load": num("rt_load"),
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
        "recording": num("recording"),
        "live": num("live"),
        "hgrm": hgrm,
    })
}
