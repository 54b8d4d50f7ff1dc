//! What arm_sim reports when it exits: the cycle accounting, the latency
//! percentiles and histograms, the limit monitor's findings and the
//! disturbance episodes.

use std::path::Path;

use serde::Serialize;

use crate::cycle_book::{CycleBook, Percentiles, HOPS};
use crate::monitor::LimitViolations;

#[derive(Debug, Default, Serialize)]
pub struct LatencyReport {
    pub end_to_end: Percentiles,
    pub hops: std::collections::BTreeMap<String, Percentiles>,
}

#[derive(Debug, Default, Serialize)]
pub(crate) struct Report {
    pub(crate) rate_hz: f64,
    pub(crate) links: usize,
    pub(crate) cycles: u64,
    pub(crate) on_time_cycles: u64,
    pub(crate) late_cycles: u64,
    /// Cycles a stage dropped for a newer input of the same wake (after a stall).
    pub(crate) superseded_cycles: u64,
    pub(crate) lost_cycles: u64,
    pub(crate) warmup_cycles: u64,
    pub(crate) achieved_rate_hz: f64,
    pub(crate) max_joint_speed_ratio: f64,
    /// Largest commanded step |u − q̇| / (a·dt) against the arm's velocity at that tick.
    pub(crate) max_joint_accel_ratio: f64,
    /// What the independent monitor saw, per row kind.
    pub(crate) limit_violations: LimitViolations,
    /// Commands dropped as malformed (wrong length, non-finite, from the future).
    pub(crate) bad_commands: u64,
    /// Ticks the drive held the applied command for want of one built for
    /// its present state (at most H in a row; then it brakes), and of those,
    /// the ticks on which a command had come but was built for another state.
    pub(crate) held_ticks: u64,
    pub(crate) outdated_command_ticks: u64,
    /// Ticks that braked (task time held), and the disturbance episodes they form.
    pub(crate) braking_cycles: u64,
    pub(crate) stalls: u64,
    pub(crate) longest_gap_cycles: u64,
    pub(crate) episodes: Vec<Episode>,
    /// A termination request arrived, and the time the arm then took to rest.
    pub(crate) stop_requested: bool,
    pub(crate) time_to_rest_s: Option<f64>,
    /// CLOCK_MONOTONIC ns at which the arm was at rest after the request.
    pub(crate) rest_at_ns: Option<u64>,
    /// v/a of the slowest-stopping joint plus the deadline: the bound on that time.
    pub(crate) rest_bound_s: f64,
    /// Times the arm stopped itself for lack of a fresh command.
    pub(crate) command_timeouts: u64,
    /// Timer periods that passed while arm_sim itself was not scheduled: the
    /// simulated world ran them as the drive would (hold, then brake), judged
    /// by the monitors, and published their states late.
    pub(crate) missed_ticks: u64,
    /// Smallest distance between a link and an obstacle over the run, every
    /// tick (simulated stalls too), m (null without obstacles).
    pub(crate) min_clearance_m: Option<f64>,
    /// The clearance monitor's findings: every link against every obstacle
    /// segment (≥ d_safe) and every two links that share no joint (≥ the self
    /// margin), with its own geometry code. Any violation fails the run.
    pub(crate) clearance_violations: crate::clearance_monitor::ClearanceReport,
    /// A link touched an obstacle (clearance ≤ 0): the run fails.
    pub(crate) contact: bool,
    /// Smallest distance between two links that share no joint, m (null for n < 3).
    pub(crate) min_self_clearance_m: Option<f64>,
    /// Two non-adjacent links touched: the run fails.
    pub(crate) self_contact: bool,
    /// Traces sent on `arm/trace` (one per running tick), and sends that failed.
    pub(crate) trace_rows: u64,
    pub(crate) trace_send_errors: u64,
    /// Cycles whose state was flagged as disturbed (a late, missing or stale
    /// command within the last `SETTLE_CYCLES`).
    pub(crate) disturbed_cycles: u64,
    pub(crate) stale_command_cycles: u64,
    pub(crate) latency_ns: LatencyReport,
    /// The same, corrected for coordinated omission at the cycle period.
    pub(crate) latency_ns_corrected: LatencyReport,
    pub(crate) startup_ms: Option<f64>,
    pub(crate) final_joints: Vec<f64>,
    pub(crate) final_velocities: Vec<f64>,
    pub(crate) completed: bool,
}

/// What a disturbance episode was: ticks in which the arm braked (on its own
/// deadline, on a stale brake from `safety`, or in a controlled stop).
#[derive(Debug, Default, Serialize, Clone, Copy)]
pub struct Episode {
    /// CLOCK_MONOTONIC ns of the first braking tick and of the first tick that
    /// applied a pipeline command again (0: never did).
    pub start_ns: u64,
    pub end_ns: u64,
    pub gap_cycles: u64,
}

/// Episodes kept in the report, the first ones of the run: room for every
/// VM stall of a long run, so `polyarm chaos` finds the one it caused.
pub(crate) const EPISODES_KEPT: usize = 1024;

impl Report {
    /// Books the cycles of a loop that closed at `run_start_ns` and ended at
    /// `end_cycle`, and writes the corrected histograms to `hgrm_dir`.
    pub(crate) fn close_cycles(
        &mut self,
        book: &mut CycleBook,
        end_cycle: u64,
        run_start_ns: u64,
        hgrm_dir: Option<&Path>,
    ) {
        book.close(end_cycle);
        let elapsed = bus::time::now_ns().saturating_sub(run_start_ns) as f64 * 1e-9;
        self.cycles = book.cycles();
        self.on_time_cycles = book.on_time;
        self.late_cycles = book.late;
        self.superseded_cycles = book.superseded;
        self.lost_cycles = book.lost;
        self.achieved_rate_hz = if elapsed > 0.0 {
            self.cycles as f64 / elapsed
        } else {
            0.0
        };
        self.latency_ns.end_to_end = Percentiles::of(&book.end_to_end);
        self.latency_ns_corrected.end_to_end = Percentiles::of(&book.end_to_end_corrected);
        for ((name, h), c) in HOPS.iter().zip(&book.hops).zip(&book.hops_corrected) {
            self.latency_ns
                .hops
                .insert(name.to_string(), Percentiles::of(h));
            self.latency_ns_corrected
                .hops
                .insert(name.to_string(), Percentiles::of(c));
        }
        if let Some(dir) = hgrm_dir {
            let files = std::iter::once(("end_to_end".to_string(), &book.end_to_end_corrected))
                .chain(
                    HOPS.iter()
                        .map(|h| h.replace("->", "-"))
                        .zip(&book.hops_corrected),
                );
            for (name, h) in files {
                let path = dir.join(format!("{name}.hgrm"));
                if let Err(e) = bus::stats::write_hgrm(h, &path) {
                    tracing::warn!("writing {}: {e}", path.display());
                }
            }
        }
    }
}
