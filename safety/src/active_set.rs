//! The box-only QP solved exactly by a primal-dual active-set loop: with the
//! active joints fixed at their bounds, the free joints F have the closed form
//! `q̇_F = u_F − w·J_Fᵀ·(I + w·J_F·J_Fᵀ)⁻¹·(J_F·u_F − r)`, `r = ẋ_ref − J_A·q̇_A`
//! (a 2×2 solve, O(n) per iteration). Free joints that leave their box are
//! fixed, fixed joints whose gradient points inward are released, and the loop
//! stops when the KKT conditions hold.
//!
//! The full QP's feasible set lies inside the box, so a box-only optimum that
//! also meets the tip-speed and barrier rows is the full QP's optimum.

use crate::rows::{BarrierRows, BoxQp, TIP_ROWS};

/// How far a candidate may cross a bound, or fall short of a row, and still
/// count as meeting it.
const TOL: f64 = 1e-12;

/// Which bound each joint is held at, and the loop's candidate.
#[derive(Debug, Clone)]
pub struct BoxActiveSet {
    /// Per joint: 1 at hi, −1 at lo, 0 free.
    active: Vec<i8>,
    candidate: Vec<f64>,
}

impl BoxActiveSet {
    /// Every joint free, for an arm of `links` joints.
    pub fn new(links: usize) -> Self {
        Self {
            active: vec![0; links],
            candidate: vec![0.0; links],
        }
    }

    /// The active set q̇(λ) = clamp(u − Jᵀλ, lo, hi) implies, λ = w·(J·q̇ − ẋ_ref)
    /// being the box-only QP's two-dimensional dual.
    pub fn start_from_lambda(&mut self, qp: &BoxQp<'_>, lambda: [f64; 2]) {
        for j in 0..self.active.len() {
            let free = qp.u[j] - (qp.jx[j] * lambda[0] + qp.jy[j] * lambda[1]);
            self.active[j] = if free >= qp.hi[j] {
                1
            } else if free <= qp.lo[j] {
                -1
            } else {
                0
            };
        }
    }

    /// The active set an interior-point solve's duals z and slacks s suggest
    /// (z > s). False, leaving the set alone, when the duals do not fit the
    /// problem or a tip-speed or barrier row binds: the closed form knows only
    /// the joint box.
    pub fn start_from_duals(&mut self, z: &[f64], s: &[f64], barrier_rows: usize) -> bool {
        let n = self.active.len();
        if z.len() != 2 + 2 * n + TIP_ROWS + barrier_rows || s.len() != z.len() {
            return false;
        }
        if (0..TIP_ROWS + barrier_rows).any(|r| z[2 + 2 * n + r] > s[2 + 2 * n + r]) {
            return false;
        }
        for j in 0..n {
            self.active[j] = if z[2 + j] > s[2 + j] {
                1
            } else if z[2 + n + j] > s[2 + n + j] {
                -1
            } else {
                0
            };
        }
        true
    }

    /// Runs the loop from the present active set. On convergence to a box-only
    /// optimum that also meets the tip-speed and barrier rows, writes it to
    /// `out` and returns true; otherwise leaves `out` alone.
    pub fn solve(
        &mut self,
        qp: &BoxQp<'_>,
        barriers: &BarrierRows<'_>,
        tip_bound: f64,
        out: &mut [f64],
    ) -> bool {
        let n = self.active.len();
        for _ in 0..(8 + n) {
            let Some(multiplier) = self.free_joint_multiplier(qp) else {
                return false;
            };
            match self.set_candidate(qp, multiplier) {
                Candidate::NotFinite => return false,
                Candidate::FixedSome => continue,
                Candidate::InsideBox => {}
            }
            let residual = self.tip_residual(qp);
            if self.release_joints_pushing_inward(qp, residual) {
                continue;
            }
            // The closed form ignored the tip and barrier rows: keep it only if
            // it meets them.
            if !self.candidate_meets_rows(qp, barriers, tip_bound, residual) {
                return false;
            }
            for j in 0..n {
                out[j] = self.candidate[j].clamp(qp.lo[j], qp.hi[j]);
            }
            return true;
        }
        false
    }

    /// m = M⁻¹·(J_F·u_F − r) for the present active set, M = I + w·J_F·J_Fᵀ
    /// and r = ẋ_ref − J_A·q̇_A; None when M is not numerically positive
    /// definite.
    fn free_joint_multiplier(&self, qp: &BoxQp<'_>) -> Option<(f64, f64)> {
        let (u, jx, jy, w) = (qp.u, qp.jx, qp.jy, qp.weight);
        let (mut rx, mut ry) = qp.target;
        let (mut a, mut b, mut c) = (0.0, 0.0, 0.0);
        let (mut jux, mut juy) = (0.0, 0.0);
        for j in 0..self.active.len() {
            match self.active[j] {
                1 | -1 => {
                    let v = if self.active[j] == 1 {
                        qp.hi[j]
                    } else {
                        qp.lo[j]
                    };
                    rx -= jx[j] * v;
                    ry -= jy[j] * v;
                }
                _ => {
                    a += jx[j] * jx[j];
                    b += jx[j] * jy[j];
                    c += jy[j] * jy[j];
                    jux += jx[j] * u[j];
                    juy += jy[j] * u[j];
                }
            }
        }
        // M = I + w·J_F·J_Fᵀ is symmetric positive definite; solve M·m = J_F·u_F − r.
        let (m11, m12, m22) = (1.0 + w * a, w * b, 1.0 + w * c);
        let det = m11 * m22 - m12 * m12;
        if !(det.is_finite() && det > 0.0) {
            return None;
        }
        let (ex, ey) = (jux - rx, juy - ry);
        let mx = (m22 * ex - m12 * ey) / det;
        let my = (m11 * ey - m12 * ex) / det;
        Some((mx, my))
    }

    /// The candidate of the present active set: fixed joints at their
    /// bound, free ones `u − w·Jᵀ·m`; a free joint that leaves its box (by
    /// more than `TOL`) is fixed at the bound it crossed.
    fn set_candidate(&mut self, qp: &BoxQp<'_>, (mx, my): (f64, f64)) -> Candidate {
        let (u, jx, jy, w) = (qp.u, qp.jx, qp.jy, qp.weight);
        let mut fixed = false;
        for j in 0..self.active.len() {
            self.candidate[j] = match self.active[j] {
                1 => qp.hi[j],
                -1 => qp.lo[j],
                _ => u[j] - w * (jx[j] * mx + jy[j] * my),
            };
            if !self.candidate[j].is_finite() {
                return Candidate::NotFinite;
            }
            if self.active[j] == 0 {
                if self.candidate[j] > qp.hi[j] + TOL {
                    self.active[j] = 1;
                    fixed = true;
                } else if self.candidate[j] < qp.lo[j] - TOL {
                    self.active[j] = -1;
                    fixed = true;
                }
            }
        }
        if fixed {
            Candidate::FixedSome
        } else {
            Candidate::InsideBox
        }
    }

    /// J·candidate − ẋ_ref: the tip velocity's miss, which the gradient and
    /// the tip-speed rows read.
    fn tip_residual(&self, qp: &BoxQp<'_>) -> (f64, f64) {
        let (mut vx, mut vy) = (-qp.target.0, -qp.target.1);
        for j in 0..self.active.len() {
            vx += qp.jx[j] * self.candidate[j];
            vy += qp.jy[j] * self.candidate[j];
        }
        (vx, vy)
    }

    /// Gradient at the candidate: a fixed joint must push outward, else it is
    /// released. Whether any was.
    fn release_joints_pushing_inward(&mut self, qp: &BoxQp<'_>, (vx, vy): (f64, f64)) -> bool {
        let (u, jx, jy, w) = (qp.u, qp.jx, qp.jy, qp.weight);
        let grad_tol = 1e-10 * (1.0 + w);
        let mut released = false;
        for j in 0..self.active.len() {
            let g = (self.candidate[j] - u[j]) + w * (jx[j] * vx + jy[j] * vy);
            if (self.active[j] == 1 && g > grad_tol) || (self.active[j] == -1 && g < -grad_tol) {
                self.active[j] = 0;
                released = true;
            }
        }
        released
    }

    /// Whether the candidate meets every barrier row in use and the
    /// tip-speed bound, to `TOL`; `residual` is its [`Self::tip_residual`].
    fn candidate_meets_rows(
        &self,
        qp: &BoxQp<'_>,
        barriers: &BarrierRows<'_>,
        tip_bound: f64,
        (vx, vy): (f64, f64),
    ) -> bool {
        let n = self.active.len();
        let meets_barriers = barriers.lower.iter().enumerate().all(|(r, &lower)| {
            let row = &barriers.coeffs[r * n..(r + 1) * n];
            lower == f64::NEG_INFINITY
                || row
                    .iter()
                    .zip(&self.candidate)
                    .map(|(c, v)| c * v)
                    .sum::<f64>()
                    >= lower - TOL
        });
        let meets_tip = (vx + qp.target.0).abs() <= tip_bound + TOL
            && (vy + qp.target.1).abs() <= tip_bound + TOL;
        meets_barriers && meets_tip
    }
}

/// What one candidate step of the loop found.
enum Candidate {
    /// A candidate joint is not finite: the loop gives up.
    NotFinite,
    /// Free joints left the box and were fixed: solve again.
    FixedSome,
    /// Every free joint is inside its box.
    InsideBox,
}
