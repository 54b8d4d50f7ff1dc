//! The cycles the fast path turns down: the QP solved exactly where it can
//! be (the box-only active set, the dual with the binding rows, the elastic
//! QP), by Clarabel otherwise, and the relaxed answer when neither has one.

use crate::active_set::BoxActiveSet;
use crate::rows::{BarrierRows, BoxQp, JointBox};

use super::{FilterSettings, Outcome, SafetyFilter, TipTerms};

/// κ of the elastic QP ([`crate::dual::RowDual::solve_elastic`]): a row falls short by
/// κ·scale²·μ. Large enough that its dual converges in a few dozen steps;
/// its rows then fall short by about 1 % of 1 + |h| at the median in the
/// certified bench at n = 100 (they steer; the certificate decides).
const ELASTIC_SOFTNESS: f64 = 1e-6;
/// An elastic answer whose rows all hold to this share of 1 + |h| (the
/// tolerance Clarabel's answers are re-checked with) solved the QP itself.
const ROWS_MET: f64 = 1e-9;

impl SafetyFilter {
    /// The QP solved without Clarabel: the box-only active set, then the
    /// dual with the binding rows, then (rows proved infeasible) the relaxed
    /// answer or (multipliers that ran away) the elastic QP. None: Clarabel
    /// must decide.
    pub(super) fn solve_exactly(
        &mut self,
        nominal: &[f64],
        jac_x: &[f64],
        jac_y: &[f64],
        target: (f64, f64),
        out: &mut [f64],
    ) -> Option<Outcome> {
        let qp = box_qp(
            &self.joint_box,
            &self.settings,
            nominal,
            jac_x,
            jac_y,
            target,
        );
        let barriers = BarrierRows {
            coeffs: &self.barrier_coeffs,
            lower: &self.barrier_lower,
        };
        // λ of the box-only dual (warm: last cycle's) names the active set.
        self.row_dual.clear();
        if qp.weight == 0.0
            || !self
                .row_dual
                .solve(&qp, &mut self.lambda, &mut self.dual_scratch)
        {
            self.lambda = [0.0; 2];
        }
        self.box_active_set.start_from_lambda(&qp, self.lambda);
        if self
            .box_active_set
            .solve(&qp, &barriers, self.tip_bound, out)
        {
            return Some(Outcome::BoxActiveSet);
        }
        let hard_steps = if self.went_elastic {
            crate::dual::HARD_STEPS_AFTER_ELASTIC
        } else {
            u32::MAX
        };
        self.went_elastic = false;
        self.row_dual.set_hard_steps(hard_steps);
        if self
            .row_dual
            .solve_with_rows(&qp, &barriers, self.tip_bound, &mut self.lambda, out)
        {
            return Some(Outcome::RowDual);
        }
        if self.row_dual.proved_infeasible() {
            // No command meets the rows: Clarabel would only say so, slowly.
            return Some(relaxed_into(
                &mut self.box_active_set,
                &qp,
                self.tip_bound,
                out,
            ));
        }
        // Multipliers that ran away without a proof: rows met only at a
        // corner of the box, or not at all. The elastic QP is bounded
        // either way, and its answer keeps as much of each row as the
        // box allows; the certificate judges it like any other.
        let mut lambda = [0.0; 2];
        if self.settings.elastic
            && self
                .row_dual
                .solve_elastic(&qp, ELASTIC_SOFTNESS, &mut lambda, out)
        {
            let shortfall = self.row_dual.worst_shortfall(out);
            self.misses.elastic += 1;
            self.went_elastic = true;
            return Some(if shortfall <= ROWS_MET {
                Outcome::RowDual
            } else {
                Outcome::Relaxed
            });
        }
        None
    }

    /// The QP solved by Clarabel, its answer polished from the active set
    /// its duals suggest and re-checked against every row; the relaxed
    /// answer when it fails or its answer does not hold.
    pub(super) fn solve_by_clarabel(
        &mut self,
        nominal: &[f64],
        jac_x: &[f64],
        jac_y: &[f64],
        tip: &TipTerms,
        out: &mut [f64],
    ) -> Outcome {
        let qp = box_qp(
            &self.joint_box,
            &self.settings,
            nominal,
            jac_x,
            jac_y,
            tip.target,
        );
        let barriers = BarrierRows {
            coeffs: &self.barrier_coeffs,
            lower: &self.barrier_lower,
        };
        // A bound the box cannot reach keeps the rows slack without huge data.
        let clarabel_tip_bound = self.tip_bound.min(tip.reachable + 1.0);
        if self
            .clarabel
            .solve(&qp, &barriers, clarabel_tip_bound, out)
            .is_err()
        {
            return relaxed_into(&mut self.box_active_set, &qp, self.tip_bound, out);
        }
        // An interior-point iterate stops short of a binding bound by μ/z,
        // which is large where the reference only just crosses it (small dual
        // z): polish it exactly from the active set its duals suggest.
        let (z, s) = self.clarabel.duals();
        if self.box_active_set.start_from_duals(z, s, barriers.len()) {
            self.polished = self
                .box_active_set
                .solve(&qp, &barriers, self.tip_bound, out);
        }
        // Whatever Clarabel said, its answer must meet every row.
        let rows_hold = answer_meets_every_row(
            &barriers,
            &self.joint_box,
            jac_x,
            jac_y,
            self.tip_bound,
            tip.reachable,
            out,
        );
        if !rows_hold {
            self.misses.row_recheck += 1;
            return relaxed_into(&mut self.box_active_set, &qp, self.tip_bound, out);
        }
        Outcome::Qp
    }
}

/// The QP of one cycle over this cycle's joint box.
fn box_qp<'a>(
    joint_box: &'a JointBox,
    settings: &FilterSettings,
    nominal: &'a [f64],
    jac_x: &'a [f64],
    jac_y: &'a [f64],
    target: (f64, f64),
) -> BoxQp<'a> {
    BoxQp {
        u: nominal,
        jx: jac_x,
        jy: jac_y,
        target,
        lo: &joint_box.lo,
        hi: &joint_box.hi,
        weight: settings.tip_weight.max(0.0),
    }
}

/// Whether `out` meets every barrier row, the joint box and the tip-speed
/// bound, each to a tolerance of 1e-9 of its size: the re-check of
/// Clarabel's answers.
fn answer_meets_every_row(
    barriers: &BarrierRows<'_>,
    joint_box: &JointBox,
    jac_x: &[f64],
    jac_y: &[f64],
    tip_bound: f64,
    reachable: f64,
    out: &[f64],
) -> bool {
    let tip = |jr: &[f64]| jr.iter().zip(out.iter()).map(|(j, u)| j * u).sum::<f64>();
    let tip_slack = 1e-9 * (1.0 + tip_bound.min(reachable));
    (0..barriers.len()).all(|r| {
        let row = barriers.row(r);
        let lower = barriers.lower[r];
        row.iter().zip(out.iter()).map(|(c, u)| c * u).sum::<f64>()
            >= lower - 1e-9 * (1.0 + lower.abs())
    }) && joint_box.contains(out)
        && tip(jac_x).abs() <= tip_bound + tip_slack
        && tip(jac_y).abs() <= tip_bound + tip_slack
}

/// The QP without its barrier rows, when with them it has no answer
/// (rows that ask more slowing than the acceleration window gives): the
/// box-only optimum, or the nominal clamped into the box. The
/// certificate judges it like any answer; the rows only steer.
fn relaxed_into(
    active_set: &mut BoxActiveSet,
    qp: &BoxQp<'_>,
    tip_bound: f64,
    out: &mut [f64],
) -> Outcome {
    let none = BarrierRows {
        coeffs: &[],
        lower: &[],
    };
    active_set.start_from_lambda(qp, [0.0; 2]);
    if !active_set.solve(qp, &none, tip_bound, out) {
        for j in 0..out.len() {
            out[j] = qp.u[j].clamp(qp.lo[j], qp.hi[j]);
        }
    }
    Outcome::Relaxed
}
