//! What the safety process reports when it ends: its cycles by outcome,
//! what the certificate refused and cost, and how early the references came.

use serde::Serialize;

use crate::certify::Breach;
use crate::lead::MissCauses;

/// How long before its state each reference was published, ns. `p1`: 99 %
/// of the references came at least this early; `min` may be negative (a miss).
#[derive(Debug, Default, Serialize, Clone, Copy)]
pub(super) struct LeadMargin {
    pub(super) p50: u64,
    pub(super) p99: u64,
    pub(super) p1: u64,
    pub(super) min: Option<i64>,
    pub(super) count: u64,
}

/// What the certificate refused, by the first breach it found.
#[derive(Debug, Default, Serialize, Clone, Copy)]
pub(super) struct RefusedBy {
    pub(super) obstacle: u64,
    pub(super) self_contact: u64,
    pub(super) position: u64,
    pub(super) unsettled: u64,
    pub(super) over_budget: u64,
}

impl RefusedBy {
    /// Counts one refusal by the first breach the certificate found.
    pub(super) fn count(&mut self, breach: Option<Breach>) {
        match breach {
            Some(Breach::Obstacle { .. }) => self.obstacle += 1,
            Some(Breach::SelfContact { .. }) => self.self_contact += 1,
            Some(Breach::Position { .. }) => self.position += 1,
            Some(Breach::OverBudget) => self.over_budget += 1,
            _ => self.unsettled += 1,
        }
    }
}

#[derive(Debug, Default, Serialize)]
pub struct Report {
    pub(super) cycles: u64,
    /// Cycles rehearsed by the second filter before their state came
    /// ([`bus::runtime::Stage::warm`]).
    pub(super) rehearsals: u64,
    pub(super) fast_path_cycles: u64,
    /// Cycles the filter changed the command (a row bound), and of those, the
    /// ones solved exactly without Clarabel: by the box-only active set, and
    /// by the dual with the binding tip-speed or barrier rows.
    pub(super) qp_active_cycles: u64,
    pub(super) box_active_set_cycles: u64,
    pub(super) row_dual_cycles: u64,
    pub(super) fallback_cycles: u64,
    pub(super) bad_input_cycles: u64,
    /// Cycles whose QP answer the certificate refused: the drive's brake
    /// went out instead (see `safety::certify`), the kind of the first breach
    /// of each, and what the checks cost.
    pub(super) refused_cycles: u64,
    /// Cycles whose QP answer was refused but a share of it beside the brake
    /// passed the certificate and was sent.
    pub(super) blended_cycles: u64,
    pub(super) refused_by: RefusedBy,
    pub(super) certificate: crate::certify::CertifyCounts,
    /// Cycles braked for lack of a fresh valid reference, and how many episodes.
    pub(super) stale_cycles: u64,
    pub(super) stale_stops: u64,
    pub(super) filter_time_ns: bus::stats::Percentiles,
    /// α̇_max of the arc P_n from the corrected eqs 30–31, and which joint sets it:
    /// "joint 1" (eq 30) or "joints 2..n" (eq 31).
    pub(super) alpha_rate_max_per_s: f64,
    pub(super) alpha_rate_bound_by: &'static str,
    /// Which rows turned the fast path down, in cycles.
    pub(super) fast_path_misses: crate::filter::FastPathMisses,
    /// States dropped as malformed (wrong length, non-finite): they never
    /// become the arm's state.
    pub(super) bad_states: u64,
    /// States not answered by a pipeline command: a newer state came first
    /// (its command answers for them).
    pub(super) superseded_states: u64,
    /// References for a task cycle the arm had already passed.
    pub(super) stale_references: u64,
    /// Cycles filtered with at least one barrier row.
    pub(super) barrier_row_cycles: u64,
    pub(super) lead_cycles: u32,
    /// States of the running task (the loop closed) whose reference was not
    /// there when they came (lead > 0), and how long before its state each
    /// reference was published. Warm-up states, which may come before any IK
    /// is up, do not count.
    pub(super) lead_misses: u64,
    /// The misses by cause ([`crate::lead`]): they sum to `lead_misses`.
    pub(super) lead_miss_causes: MissCauses,
    /// Of the misses, those within the lead window after a clock stall
    /// (a state a period or more after its announced tick): the machine's.
    pub(super) lead_misses_after_clock_stall: u64,
    pub(super) lead_margin_ns: LeadMargin,
}
