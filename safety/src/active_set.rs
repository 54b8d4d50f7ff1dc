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

/// Which bound each joint is held at, and the loop's candidate.
#[derive(Debug, Clone)]
pub struct BoxActiveSet {
    /// Per joint: 1 at hi, −1 at lo, 0 free.
    active: Vec<i8>,
    candidate: Vec<f64>,
}

impl BoxActiveSet {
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
        let (u, jx, jy, target) = (qp.u, qp.jx, qp.jy, qp.target);
        let w = qp.weight;
        let tol = 1e-12;
        let grad_tol = 1e-10 * (1.0 + w);
        for _ in 0..(8 + n) {
            let (mut rx, mut ry) = target;
            let (mut a, mut b, mut c) = (0.0, 0.0, 0.0);
            let (mut jux, mut juy) = (0.0, 0.0);
            for j in 0..n {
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
                return false;
            }
            let (ex, ey) = (jux - rx, juy - ry);
            let mx = (m22 * ex - m12 * ey) / det;
            let my = (m11 * ey - m12 * ex) / det;
            let mut changed = false;
            for j in 0..n {
                self.candidate[j] = match self.active[j] {
                    1 => qp.hi[j],
                    -1 => qp.lo[j],
                    _ => u[j] - w * (jx[j] * mx + jy[j] * my),
                };
                if !self.candidate[j].is_finite() {
                    return false;
                }
                if self.active[j] == 0 {
                    if self.candidate[j] > qp.hi[j] + tol {
                        self.active[j] = 1;
                        changed = true;
                    } else if self.candidate[j] < qp.lo[j] - tol {
                        self.active[j] = -1;
                        changed = true;
                    }
                }
            }
            if changed {
                continue;
            }
            // Gradient at the candidate: a fixed joint must push outward, else release it.
            let (mut vx, mut vy) = (-target.0, -target.1);
            for j in 0..n {
                vx += jx[j] * self.candidate[j];
                vy += jy[j] * self.candidate[j];
            }
            for j in 0..n {
                let g = (self.candidate[j] - u[j]) + w * (jx[j] * vx + jy[j] * vy);
                if (self.active[j] == 1 && g > grad_tol) || (self.active[j] == -1 && g < -grad_tol)
                {
                    self.active[j] = 0;
                    changed = true;
                }
            }
            if !changed {
                // The closed form ignored the tip and barrier rows: keep it only if
                // it meets them.
                let meets_barriers = barriers.lower.iter().enumerate().all(|(r, &lower)| {
                    let row = &barriers.coeffs[r * n..(r + 1) * n];
                    lower == f64::NEG_INFINITY
                        || row
                            .iter()
                            .zip(&self.candidate)
                            .map(|(c, v)| c * v)
                            .sum::<f64>()
                            >= lower - tol
                });
                let meets_tip = (vx + target.0).abs() <= tip_bound + tol
                    && (vy + target.1).abs() <= tip_bound + tol;
                if !(meets_barriers && meets_tip) {
                    return false;
                }
                for j in 0..n {
                    out[j] = self.candidate[j].clamp(qp.lo[j], qp.hi[j]);
                }
                return true;
            }
        }
        false
    }
}
