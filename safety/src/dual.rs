//! The filter's QP with general rows binding, solved exactly through its dual.
//!
//! ```text
//! minimise   ½‖q̇ − u‖² + ½·w·‖J·q̇ − t‖²
//! subject to lo ≤ q̇ ≤ hi,   G_r·q̇ ≥ h_r  (r: barrier and tip-speed rows)
//! ```
//!
//! With B = [J; −G_A] for a working set A of rows held as equalities and
//! y = (λ, μ_A), the optimum is q̇(y) = clamp(u − Bᵀy, lo, hi), and y maximises
//! the concave, piecewise-quadratic dual
//! `g(y) = Σ_j [½(q̇_j − u_j)² + (Bᵀy)_j q̇_j] − λᵀt + μᵀh − ‖λ‖²/(2w)`,
//! gradient `B·q̇ − (t + λ/w, −h)`, Hessian `−(B_F·B_Fᵀ + diag(I/w, 0))` on the
//! free joints F. Newton steps with backtracking solve each working set; rows
//! whose μ turns negative leave A, the most violated row outside A joins it.
//! At the end every KKT condition holds (box rows exactly, by the clamp), or
//! the solver says no and the caller runs Clarabel. Never allocates after `new`.
//!
//! The parts: `newton` (the ascent over one working set: gradient, Hessian,
//! line search) and `farkas` (the proof that a working set cannot hold).
//! This module holds the rows and runs the working-set loop.

mod farkas;
mod newton;

pub use crate::rows::BoxQp;
use crate::rows::{BarrierRows, TIP_ROWS};

/// Rows the working set may hold (the Newton system is at most 2 + this).
pub const MAX_ACTIVE_ROWS: usize = 12;
const DIM: usize = 2 + MAX_ACTIVE_ROWS;
/// A row counts as met when short by at most this share of its terms' size.
const ROW_TOL: f64 = 1e-11;
/// Stationarity accepted when Newton stalls or runs out of steps: what
/// rounding in sums of n terms explains, and no more than ROW_TOL.
const LOOSE_TOL: f64 = 1e-11;
/// What rounding adds to a gradient part on top of the tolerances: z = u − Bᵀy
/// holds sums of up to DIM products, so each free joint's term is off by up to
/// about DIM·ε of its size (`RowDual::rounding`); with large multipliers
/// (nearly parallel rows) that exceeds any fixed share of the row's scale.
const ROUNDING: f64 = 4.0 * DIM as f64 * f64::EPSILON;
/// The most that rounding allowance may add, as a share of the part's scale:
/// a row held in the working set is never met less closely than this.
const ROUNDING_CAP: f64 = 1e-9;

/// Newton steps a solve of the exact dual, and of the elastic one, may take:
/// a bounded cost. In the certified bench at n = 100 the exact dual's
/// solves that succeed take p99 18 steps (4 at the median), the elastic
/// ones p99 about 40.
const HARD_STEPS: u32 = 24;
const ELASTIC_STEPS: u32 = 80;
/// Steps of the exact dual with no joint free before it gives up: its
/// successful solves have at most 4 such steps at p99 in that bench.
const STALLED_STEPS: u32 = 6;
/// The exact dual's steps in a cycle right after one the elastic QP
/// answered: the like of it likeliest needs the elastic QP again.
pub const HARD_STEPS_AFTER_ELASTIC: u32 = 8;

/// Workspace for one arm: `rows` general rows of `links` joints.
pub struct RowDual {
    links: usize,
    /// G, row-major, and h: `G_r·q̇ ≥ h_r`.
    g: Vec<f64>,
    h: Vec<f64>,
    /// Each row's [`RowDual::row_size`], computed once a solve.
    scale: Vec<f64>,
    used: usize,
    /// Row index of each working-set slot (its μ is y[dl + slot]).
    active: [usize; MAX_ACTIVE_ROWS],
    /// z = u − Bᵀy, per joint, and e = Bᵀ·dir along a Newton direction.
    z: Vec<f64>,
    e: Vec<f64>,
    /// Per component of y: Σ_j |B_ij|·(|u_j| + Σ_i |B_ij·y_i|) over the free
    /// joints, the size of the terms its gradient sums (its rounding scale).
    rounding: [f64; DIM],
    /// The last `solve` refused because its rows cannot all hold in the box
    /// (a Farkas certificate was found), not for want of convergence.
    infeasible: bool,
    /// 0: rows are hard. Else the elastic QP ([`RowDual::solve_elastic`]):
    /// row r's shortfall s_r costs ½·s_r²/(κ·scale_r²), κ = `softness`.
    softness: f64,
    /// Newton steps the present solve has taken, and how many of them had
    /// no joint free (bounded by `HARD_STEPS`/`ELASTIC_STEPS` and
    /// `STALLED_STEPS`).
    steps: u32,
    stalled: u32,
    /// Steps the exact dual may take (`HARD_STEPS`, or fewer: `set_hard_steps`).
    hard_steps: u32,
}

impl RowDual {
    /// Room for `rows` general rows over `links` joints.
    pub fn new(links: usize, rows: usize) -> Self {
        Self {
            links,
            g: vec![0.0; rows * links],
            h: vec![0.0; rows],
            scale: vec![1.0; rows],
            used: 0,
            active: [0; MAX_ACTIVE_ROWS],
            z: vec![0.0; links],
            e: vec![0.0; links],
            rounding: [0.0; DIM],
            infeasible: false,
            softness: 0.0,
            steps: 0,
            stalled: 0,
            hard_steps: HARD_STEPS,
        }
    }

    /// Room for the K barrier rows and the tip-speed rows of a filter.
    pub fn for_filter(links: usize, barrier_rows: usize) -> Self {
        Self::new(links, barrier_rows + TIP_ROWS)
    }

    /// Forgets every row.
    pub fn clear(&mut self) {
        self.used = 0;
    }

    /// Rows pushed since the last `clear`.
    pub fn len(&self) -> usize {
        self.used
    }

    pub fn is_empty(&self) -> bool {
        self.used == 0
    }

    /// Adds `coeffs·q̇ ≥ lower`; false when full or mis-sized.
    pub fn push(&mut self, coeffs: impl Iterator<Item = f64>, lower: f64) -> bool {
        let n = self.links;
        if self.used >= self.h.len() {
            return false;
        }
        let row = &mut self.g[self.used * n..(self.used + 1) * n];
        let mut count = 0;
        for (slot, c) in row.iter_mut().zip(coeffs) {
            *slot = c;
            count += 1;
        }
        if count != n {
            return false;
        }
        self.h[self.used] = lower;
        self.used += 1;
        true
    }

    fn row(&self, r: usize) -> &[f64] {
        &self.g[r * self.links..(r + 1) * self.links]
    }

    /// The size of row r's terms (as of the present solve's start).
    fn row_scale(&self, r: usize, _qp: &BoxQp<'_>) -> f64 {
        self.scale[r]
    }

    /// The size of row r's terms: 1 + |h_r| + Σ_j |G_rj|·max(|lo_j|, |hi_j|).
    fn row_size(&self, r: usize, qp: &BoxQp<'_>) -> f64 {
        1.0 + self.h[r].abs()
            + self
                .row(r)
                .iter()
                .enumerate()
                .map(|(j, c)| c.abs() * qp.lo[j].abs().max(qp.hi[j].abs()))
                .sum::<f64>()
    }

    /// Newton steps one solve may take.
    fn step_budget(&self) -> u32 {
        if self.softness == 0.0 {
            self.hard_steps
        } else {
            ELASTIC_STEPS
        }
    }

    /// κ·scale_r²: row r's shortfall per unit of its multiplier (0: a hard row).
    fn row_softness(&self, r: usize, qp: &BoxQp<'_>) -> f64 {
        if self.softness == 0.0 {
            return 0.0;
        }
        let scale = self.row_scale(r, qp);
        self.softness * scale * scale
    }

    /// The QP with the used barrier rows and, when the tip speed is bounded,
    /// its four rows (|J_x·q̇|, |J_y·q̇| ≤ s as G·q̇ ≥ −s): for cycles where
    /// one of those binds. As [`RowDual::solve`].
    pub fn solve_with_rows(
        &mut self,
        qp: &BoxQp<'_>,
        barriers: &BarrierRows<'_>,
        tip_bound: f64,
        lambda: &mut [f64; 2],
        out: &mut [f64],
    ) -> bool {
        self.clear();
        for r in 0..barriers.len() {
            let lower = barriers.lower[r];
            if lower > f64::NEG_INFINITY {
                self.push(barriers.row(r).iter().copied(), lower);
            }
        }
        if tip_bound.is_finite() {
            let s = tip_bound;
            self.push(qp.jx.iter().map(|v| -v), -s);
            self.push(qp.jx.iter().copied(), -s);
            self.push(qp.jy.iter().map(|v| -v), -s);
            self.push(qp.jy.iter().copied(), -s);
        }
        self.solve(qp, lambda, out)
    }

    /// Solves the QP with the rows pushed, from λ = `lambda` (updated). On
    /// success writes the optimum to `out` and returns true.
    pub fn solve(&mut self, qp: &BoxQp<'_>, lambda: &mut [f64; 2], out: &mut [f64]) -> bool {
        let n = self.links;
        let w = qp.weight;
        let dl = if w > 0.0 { 2 } else { 0 };
        let mut y = [0.0; DIM];
        if dl == 2 && lambda.iter().all(|l| l.is_finite()) {
            y[..2].copy_from_slice(lambda);
        }
        let mut size = 0usize;
        self.infeasible = false;
        (self.steps, self.stalled) = (0, 0);
        for r in 0..self.used {
            self.scale[r] = self.row_size(r, qp);
        }
        for _ in 0..(4 * MAX_ACTIVE_ROWS) {
            if !self.newton(qp, dl, size, &mut y) {
                // Multipliers that run away while no joint is free are
                // often a proof that the rows cannot hold together.
                self.infeasible = self.softness == 0.0 && self.rows_cannot_hold(qp, dl, size, &y);
                return false;
            }
            // A row held with a negative multiplier pulls: let it go.
            let (mut worst, mut at) = (0.0, None);
            for i in 0..size {
                if y[dl + i] < worst {
                    (worst, at) = (y[dl + i], Some(i));
                }
            }
            if let Some(i) = at {
                size -= 1;
                self.active[i] = self.active[size];
                y[dl + i] = y[dl + size];
                y[dl + size] = 0.0;
                continue;
            }
            // The most violated row outside the working set joins it; a row
            // inside it must hold (to rounding) or the answer is refused.
            let (mut worst, mut at) = (0.0, None);
            for r in 0..self.used {
                let lhs: f64 = self
                    .row(r)
                    .iter()
                    .zip(&self.z)
                    .enumerate()
                    .fold(0.0, |s, (j, (c, z))| s + c * z.clamp(qp.lo[j], qp.hi[j]));
                let violation = (self.h[r] - lhs) / self.row_scale(r, qp);
                if let Some(slot) = self.active[..size].iter().position(|&a| a == r) {
                    let floor = (ROUNDING * self.rounding[dl + slot] / self.row_scale(r, qp))
                        .min(ROUNDING_CAP);
                    // An elastic row held falls short by exactly κ·scale²·μ.
                    let give = self.row_softness(r, qp) * y[dl + slot] / self.row_scale(r, qp);
                    let violation = violation - give;
                    if violation.abs() > ROW_TOL + floor || violation.is_nan() {
                        return false;
                    }
                } else if violation > ROW_TOL && violation > worst {
                    (worst, at) = (violation, Some(r));
                } else if violation.is_nan() {
                    return false;
                }
            }
            match at {
                Some(r) if size < MAX_ACTIVE_ROWS => {
                    self.active[size] = r;
                    y[dl + size] = 0.0;
                    size += 1;
                }
                Some(_) => return false,
                None => {
                    for j in 0..n {
                        out[j] = self.z[j].clamp(qp.lo[j], qp.hi[j]);
                    }
                    if dl == 2 {
                        lambda.copy_from_slice(&y[..2]);
                    }
                    return out.iter().all(|v| v.is_finite());
                }
            }
        }
        false
    }

    /// Whether the last [`RowDual::solve`] proved its rows infeasible inside
    /// the box: no command meets them all, so no solver could either.
    pub fn proved_infeasible(&self) -> bool {
        self.infeasible
    }

    /// Lets the exact dual take at most `steps` Newton steps (at most
    /// `HARD_STEPS`) in the solves that follow.
    pub fn set_hard_steps(&mut self, steps: u32) {
        self.hard_steps = steps.min(HARD_STEPS);
    }

    /// The elastic QP with the rows pushed: each row's shortfall s_r =
    /// max(0, h_r − G_r·q̇) enters the cost as ½·s_r²/(κ·scale_r²), so the
    /// dual gains −½·κ·scale_r²·μ_r² and is strongly concave in μ: bounded
    /// whether or not the rows can hold together, where the hard dual's
    /// multipliers run away (rows met only at a corner of the box, or
    /// never). Its optimum is the box point nearest the nominal with the
    /// least-squares shortfall of the rows; as κ → 0, the hard optimum. On
    /// success writes it to `out`; [`RowDual::worst_shortfall`] says how
    /// far it falls short.
    pub fn solve_elastic(
        &mut self,
        qp: &BoxQp<'_>,
        softness: f64,
        lambda: &mut [f64; 2],
        out: &mut [f64],
    ) -> bool {
        self.softness = softness;
        let solved = self.solve(qp, lambda, out);
        self.softness = 0.0;
        solved
    }

    /// The largest shortfall of a pushed row at `out`, max_r (h_r − G_r·out)
    /// over 1 + |h_r|, the measure Clarabel's answers are re-checked by
    /// (≤ 0: every row holds).
    pub fn worst_shortfall(&self, out: &[f64]) -> f64 {
        (0..self.used)
            .map(|r| {
                let lhs: f64 = self.row(r).iter().zip(out).map(|(c, v)| c * v).sum();
                (self.h[r] - lhs) / (1.0 + self.h[r].abs())
            })
            .fold(f64::NEG_INFINITY, f64::max)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn solve(rows: &[([f64; 2], f64)]) -> (bool, bool, [f64; 2]) {
        let (lo, hi) = ([-1.0; 2], [1.0; 2]);
        let qp = BoxQp {
            u: &[0.2, -0.1],
            jx: &[1.0, 1.0],
            jy: &[0.0, 1.0],
            target: (0.1, -0.1),
            lo: &lo,
            hi: &hi,
            weight: 0.5,
        };
        let mut dual = RowDual::new(2, rows.len());
        for (c, h) in rows {
            assert!(dual.push(c.iter().copied(), *h));
        }
        let mut out = [0.0; 2];
        let solved = dual.solve(&qp, &mut [0.0; 2], &mut out);
        (solved, dual.proved_infeasible(), out)
    }

    fn elastic(rows: &[([f64; 2], f64)]) -> (bool, bool, RowDual, [f64; 2]) {
        let (lo, hi) = ([-1.0; 2], [1.0; 2]);
        let qp = BoxQp {
            u: &[0.2, -0.1],
            jx: &[1.0, 1.0],
            jy: &[0.0, 1.0],
            target: (0.1, -0.1),
            lo: &lo,
            hi: &hi,
            weight: 0.5,
        };
        let mut dual = RowDual::new(2, rows.len());
        for (c, h) in rows {
            assert!(dual.push(c.iter().copied(), *h));
        }
        let mut out = [0.0; 2];
        let hard = dual.solve(&qp, &mut [0.0; 2], &mut out);
        let proved = dual.proved_infeasible();
        assert!(dual.solve_elastic(&qp, 1e-6, &mut [0.0; 2], &mut out));
        assert!(out.iter().all(|v| (-1.0..=1.0).contains(v)), "{out:?}");
        (hard, proved, dual, out)
    }

    /// Two rows that hold together with room to spare, where the exact
    /// dual nonetheless gives up within its step budget, without a proof (a
    /// case a random search found: 2.6 % of its small QPs). The elastic QP
    /// answers, its rows short by a few 1e-5 at most.
    #[test]
    fn rows_the_exact_dual_gives_up_on_are_answered_by_the_elastic_qp() {
        let (lo, hi) = ([-1.0; 3], [1.0; 3]);
        let qp = BoxQp {
            u: &[
                -0.7866941427314447,
                -0.8254401794234001,
                -1.7195643695364566,
            ],
            jx: &[
                0.3553169612571756,
                -0.020695526139350662,
                -0.5082369007386793,
            ],
            jy: &[
                0.7705293133298456,
                -0.7934035691660397,
                -0.20760549014112284,
            ],
            target: (-0.07852953258432183, 0.8206412651800408),
            lo: &lo,
            hi: &hi,
            weight: 0.5,
        };
        let rows = [([1.0, 2.0, 0.0], 2.5), ([1.0, 3.0, 0.0], 3.0)];
        let mut dual = RowDual::new(3, rows.len());
        for (c, h) in rows {
            assert!(dual.push(c.iter().copied(), h));
        }
        let mut out = [0.0; 3];
        assert!(!dual.solve(&qp, &mut [0.0; 2], &mut out));
        assert!(!dual.proved_infeasible());
        assert!(dual.solve_elastic(&qp, 1e-6, &mut [0.0; 2], &mut out));
        assert!(dual.steps <= ELASTIC_STEPS);
        assert!(out.iter().all(|v| (-1.0..=1.0).contains(v)), "{out:?}");
        let short = dual.worst_shortfall(&out);
        assert!(short < 1e-4, "shortfall {short} at {out:?}");
        // (1, 1, ·) meets both rows: the elastic answer is near that edge.
        assert!(out[1] > 0.74, "{out:?}");
    }

    /// Rows that cannot hold together still get an answer inside the box
    /// from the elastic QP, between the two rows' wishes, each short.
    #[test]
    fn rows_that_cannot_hold_get_an_elastic_compromise() {
        let rows = [([1.0, 0.0], 0.8), ([-1.0, -1.0], 1.5)];
        let (hard, proved, dual, out) = elastic(&rows);
        assert!(!hard && proved);
        let short = dual.worst_shortfall(&out);
        assert!(short > 0.05 && short < 1.0, "shortfall {short} at {out:?}");
        for (c, h) in rows {
            assert!(
                c[0] * out[0] + c[1] * out[1] < h,
                "{out:?} meets {c:?} ≥ {h}"
            );
        }
    }

    /// q̇₁ ≥ 0.8 and q̇₁ + q̇₂ ≤ −1.5 each hold somewhere in the box [−1, 1]²,
    /// but not together: the dual says so, with a proof, so no Clarabel runs.
    /// Feasible rows are solved and never called infeasible.
    #[test]
    fn rows_that_cannot_hold_together_are_proved_so() {
        let (solved, infeasible, _) = solve(&[([1.0, 0.0], 0.8), ([-1.0, -1.0], 1.5)]);
        assert!(!solved && infeasible);
        let (solved, infeasible, out) = solve(&[([1.0, 0.0], 0.8), ([-1.0, -1.0], 0.1)]);
        assert!(solved && !infeasible, "{out:?}");
        assert!(
            out[0] >= 0.8 - 1e-12 && -out[0] - out[1] >= 0.1 - 1e-12,
            "{out:?}"
        );
    }
}
