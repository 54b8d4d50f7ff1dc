//! What the filter is built with and what it reports: its settings, its
//! build errors, the outcome of a cycle and why the fast path was refused.

use thiserror::Error;

/// Why a filter could not be built.
#[derive(Debug, Clone, PartialEq, Error)]
#[non_exhaustive]
pub enum FilterError {
    #[error("limit vectors have {got} entries, the arm has {links} joints")]
    WrongLength { got: usize, links: usize },
    #[error("{what} limit of joint {joint} is {value}: must be finite and > 0")]
    BadLimit {
        what: &'static str,
        joint: usize,
        value: f64,
    },
    #[error("cycle period {period} s must be finite and > 0")]
    BadPeriod { period: f64 },
    #[error("clarabel refused the problem: {reason}")]
    Solver { reason: String },
}

/// What the filter did this cycle. An outcome, not an error: each has its action.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Outcome {
    /// The nominal command met every row and was sent unchanged.
    FastPath,
    /// The QP ran in Clarabel and its (box-projected) solution was sent.
    Qp,
    /// Only box rows shaped the optimum, and the O(n) closed-form active-set
    /// method ([`crate::active_set`]) solved it exactly; its solution was sent.
    BoxActiveSet,
    /// A tip-speed or barrier row bound, and the dual with the binding rows
    /// ([`crate::dual`]) solved the QP exactly; its solution was sent.
    RowDual,
    /// The QP had no answer with its barrier rows (infeasible, or Clarabel's
    /// answer broke a row): its box-only optimum was sent, if the certificate
    /// passed it.
    Relaxed,
    /// The input was not finite or had the wrong size; braking was sent.
    BadInput,
    /// The QP's answer failed the certificate ([`crate::certify`]): the
    /// drive's brake was sent instead.
    Refused,
    /// The QP's answer failed the certificate, but a share of it beside the
    /// brake passed, and was sent.
    Blended,
}

/// Settings of the filter. Structural settings are fixed at `new`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FilterSettings {
    /// Cycle period dt, seconds.
    pub period: f64,
    /// w, weight of the tip-velocity term, 1/m² (typical 1–100; 0 = per-joint clamp).
    pub tip_weight: f64,
    /// Clarabel iteration cap (typical 20–100).
    pub max_iterations: u32,
    /// σ_s: σ_min of J (m) below which the allowed tip speed shrinks; 0 disables.
    pub singular_sigma: f64,
    /// Optional absolute cap on the tip speed per axis, m/s (∞: none).
    pub max_tip_speed: f64,
    /// K: barrier (obstacle) rows the QP holds, fixed at `new` (typical 0–16).
    pub barrier_rows: usize,
    /// Try the exact solves (box-only active set, then the dual with the
    /// binding rows) before Clarabel (default true; false sends every active
    /// cycle through Clarabel, for comparison).
    pub active_set: bool,
    /// Where the exact dual gives up without a proof of infeasibility,
    /// answer with the elastic QP (each row's shortfall penalised; bounded
    /// cost) instead of Clarabel: for a filter whose every answer a
    /// certificate judges, as the stack's ([`crate::cycle::FilterCycle`]).
    /// Default false: Clarabel, and rows that hold or an honest `Relaxed`.
    pub elastic: bool,
    /// Cycles the arm may go on with a command before anything brakes it (the
    /// stack's `deadline_cycles`): position rows let a joint approach its
    /// bound only as fast as it can hold that long, then brake, and stay inside.
    pub hold_cycles: u32,
}

impl FilterSettings {
    /// The given period and weight, 50 iterations, no singularity row.
    pub fn new(period: f64, tip_weight: f64) -> Self {
        Self {
            period,
            tip_weight,
            max_iterations: 50,
            singular_sigma: 0.0,
            max_tip_speed: f64::INFINITY,
            barrier_rows: 0,
            active_set: true,
            elastic: false,
            hold_cycles: 0,
        }
    }

    /// The fastest a joint may move toward a bound `room` away (rad) and still
    /// stop inside it: held for `hold_cycles` + 1 periods, then braked at `a`,
    /// `(H+1)·dt·u + u²/(2a) ≤ room`. (Braking a·dt per tick covers less than
    /// u²/(2a), so the discrete arm stops sooner.)
    pub fn stopping_speed(&self, room: f64, acceleration: f64) -> f64 {
        if room <= 0.0 {
            return 0.0;
        }
        let h = f64::from(self.hold_cycles + 1) * self.period;
        acceleration * (-h + (h * h + 2.0 * room / acceleration).sqrt())
    }

    /// Allowed tip speed per axis at σ_min, given the largest tip speed per axis
    /// the joint box allows (`reachable`): unbounded away from singularities, a
    /// shrinking share of `reachable` near them, never above the absolute cap.
    pub fn tip_speed_bound(&self, sigma_min: f64, reachable: f64) -> f64 {
        let near = if self.singular_sigma > 0.0 && sigma_min < self.singular_sigma {
            let r = sigma_min / self.singular_sigma;
            reachable * (r * r).max(0.1)
        } else {
            f64::INFINITY
        };
        near.min(self.max_tip_speed)
    }
}

/// Cycles in which each group of rows turned the fast path down (a cycle may
/// count in several): which constraint shaped the commands.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize)]
pub struct FastPathMisses {
    /// Velocity, acceleration or position limits (eqs 30–32).
    pub joint_box: u64,
    /// Singularity rows: σ_min(J) below `singular_sigma`, or the tip-speed cap.
    pub tip_speed: u64,
    /// Obstacle barrier rows.
    pub barrier: u64,
    /// Clarabel answers that failed the re-check of every row (relaxed instead).
    pub row_recheck: u64,
    /// Cycles the elastic QP answered (the exact dual's multipliers ran away).
    pub elastic: u64,
}
