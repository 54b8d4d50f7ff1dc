//! The Newton ascent of the dual over one working set: the gradient and the
//! free joints' Hessian at y, the stationarity test on each part's own
//! scale, the exact line search along a direction, and the small Cholesky
//! solve of the Newton system.

use super::{BoxQp, RowDual, DIM, LOOSE_TOL, ROUNDING, ROUNDING_CAP, STALLED_STEPS};

impl RowDual {
    /// Maximises g over y[..dl + size]; false if it cannot (singular or stalled).
    pub(super) fn newton(
        &mut self,
        qp: &BoxQp<'_>,
        dl: usize,
        size: usize,
        y: &mut [f64; DIM],
    ) -> bool {
        let d = dl + size;
        let (mut grad, mut hess) = ([0.0; DIM], [0.0; DIM * DIM]);
        self.eval(qp, dl, size, y, &mut grad, &mut hess);
        for _ in 0..60 {
            if self.stationary(qp, dl, size, &grad, 1e-14) {
                return true;
            }
            if self.steps >= self.step_budget() {
                break;
            }
            self.steps += 1;
            if self.softness == 0.0
                && (0..self.links).all(|j| !(self.z[j] > qp.lo[j] && self.z[j] < qp.hi[j]))
            {
                // With every joint at a bound, g is linear in μ: steps that
                // keep finding no joint free are multipliers running away.
                self.stalled += 1;
                if self.stalled > STALLED_STEPS {
                    break;
                }
            }
            let mut step_dir = [0.0; DIM];
            let saved = hess;
            if !cholesky_solve(&mut hess, d, &grad, &mut step_dir) {
                // A row whose joints are all at their bounds has no curvature:
                // g is linear along it until a joint comes free. A ridge keeps
                // the step an ascent direction; the line search sizes it.
                hess = saved;
                let ridge = 1e-3 * (0..d).map(|i| hess[i * DIM + i]).sum::<f64>() / d as f64;
                for i in 0..d {
                    hess[i * DIM + i] += ridge.max(1e-12);
                }
                if !cholesky_solve(&mut hess, d, &grad, &mut step_dir) {
                    return false;
                }
            }
            let Some(step) = self.line_max(qp, dl, size, y, &step_dir) else {
                return false;
            };
            let size_y = (0..d).fold(1.0f64, |m, i| m.max(y[i].abs()));
            let size_step = (0..d).fold(0.0f64, |m, i| m.max((step * step_dir[i]).abs()));
            if size_step.is_nan() || size_step <= 1e-12 * size_y {
                // y no longer moves at this precision: accept a gradient that
                // rounding explains (z = u − Bᵀy sums n products of size |y|).
                return self.stationary(qp, dl, size, &grad, LOOSE_TOL);
            }
            for i in 0..d {
                y[i] += step * step_dir[i];
            }
            self.eval(qp, dl, size, y, &mut grad, &mut hess);
        }
        self.stationary(qp, dl, size, &grad, LOOSE_TOL)
    }

    /// z = u − Bᵀy, then ∇g and the Hessian's free-joint part B_F·B_Fᵀ (g itself
    /// is never needed: the line search works on its slope).
    fn eval(
        &mut self,
        qp: &BoxQp<'_>,
        dl: usize,
        size: usize,
        y: &[f64; DIM],
        grad: &mut [f64; DIM],
        hess: &mut [f64; DIM * DIM],
    ) {
        let n = self.links;
        let d = dl + size;
        grad[..d].fill(0.0);
        hess[..DIM * DIM].fill(0.0);
        self.rounding = [0.0; DIM];
        let mut b = [0.0; DIM];
        for j in 0..n {
            if dl == 2 {
                b[0] = qp.jx[j];
                b[1] = qp.jy[j];
            }
            for i in 0..size {
                b[dl + i] = -self.g[self.active[i] * n + j];
            }
            let (bty, bty_size) = (0..d).fold((0.0, 0.0), |(v, a), i| {
                (v + b[i] * y[i], a + (b[i] * y[i]).abs())
            });
            let z = qp.u[j] - bty;
            self.z[j] = z;
            let v = z.clamp(qp.lo[j], qp.hi[j]);
            for i in 0..d {
                grad[i] += b[i] * v;
            }
            if z > qp.lo[j] && z < qp.hi[j] {
                let size_z = qp.u[j].abs() + bty_size;
                for i in 0..d {
                    self.rounding[i] += b[i].abs() * size_z;
                }
                // The lower triangle only; mirrored below.
                for r in 0..d {
                    for c in 0..=r {
                        hess[r * DIM + c] += b[r] * b[c];
                    }
                }
            }
        }
        for r in 0..d {
            for c in r + 1..d {
                hess[r * DIM + c] = hess[c * DIM + r];
            }
        }
        if dl == 2 {
            let w = qp.weight;
            grad[0] -= qp.target.0 + y[0] / w;
            grad[1] -= qp.target.1 + y[1] / w;
            hess[0] += 1.0 / w;
            hess[DIM + 1] += 1.0 / w;
        }
        for i in 0..size {
            let r = self.active[i];
            let soft = self.row_softness(r, qp);
            grad[dl + i] += self.h[r] - soft * y[dl + i];
            hess[(dl + i) * DIM + dl + i] += soft;
        }
    }

    /// Whether the gradient is zero to rounding, each part on its own scale:
    /// λ's (tip velocity) on the tip term's, each μ's (row residual) on its row's.
    fn stationary(
        &self,
        qp: &BoxQp<'_>,
        dl: usize,
        size: usize,
        grad: &[f64; DIM],
        tol: f64,
    ) -> bool {
        let n = self.links;
        if dl == 2 {
            let tip = 1.0
                + qp.target.0.abs()
                + qp.target.1.abs()
                + (0..n)
                    .map(|j| (qp.jx[j].abs() + qp.jy[j].abs()) * qp.lo[j].abs().max(qp.hi[j].abs()))
                    .sum::<f64>();
            let floor = (ROUNDING * (self.rounding[0] + self.rounding[1])).min(ROUNDING_CAP * tip);
            if grad[0].abs() + grad[1].abs() > tol * tip + floor {
                return false;
            }
        }
        (0..size).all(|i| {
            let scale = self.row_scale(self.active[i], qp);
            let floor = (ROUNDING * self.rounding[dl + i]).min(ROUNDING_CAP * scale);
            grad[dl + i].abs() <= tol * scale + floor
        })
    }

    /// The step s ≥ 0 that maximises g(y + s·dir) along an ascent direction:
    /// the root of φ'(s) = Σ_j e_j·clamp(z_j − s·e_j) − dir·c − dir_λ·(λ + s·dir_λ)/w,
    /// e = Bᵀ·dir, which is monotone and piecewise linear, so regula falsi
    /// (Illinois) lands on it exactly once both ends share a piece. `self.z` must
    /// be that of y. None: g grows without bound (the rows cannot all hold).
    fn line_max(
        &mut self,
        qp: &BoxQp<'_>,
        dl: usize,
        size: usize,
        y: &[f64; DIM],
        dir: &[f64; DIM],
    ) -> Option<f64> {
        let n = self.links;
        let w = qp.weight;
        let (mut fixed, mut along, mut grows) = (0.0, 0.0, 0.0);
        if dl == 2 {
            fixed += dir[0] * (qp.target.0 + y[0] / w) + dir[1] * (qp.target.1 + y[1] / w);
            along = (dir[0] * dir[0] + dir[1] * dir[1]) / w;
        }
        for i in 0..size {
            let r = self.active[i];
            let soft = self.row_softness(r, qp);
            fixed -= dir[dl + i] * (self.h[r] - soft * y[dl + i]);
            along += soft * dir[dl + i] * dir[dl + i];
        }
        for j in 0..n {
            let mut e = if dl == 2 {
                qp.jx[j] * dir[0] + qp.jy[j] * dir[1]
            } else {
                0.0
            };
            for i in 0..size {
                e -= self.g[self.active[i] * n + j] * dir[dl + i];
            }
            self.e[j] = e;
            grows += e.abs() * qp.lo[j].abs().max(qp.hi[j].abs());
        }
        let dphi = |this: &Self, s: f64| {
            let mut v = -fixed - s * along;
            for j in 0..n {
                let e = this.e[j];
                v += e * (this.z[j] - s * e).clamp(qp.lo[j], qp.hi[j]);
            }
            v
        };
        let f0 = dphi(self, 0.0);
        let tol = 1e-14 * (grows + fixed.abs() + 1e-300);
        if f0 <= tol {
            return Some(0.0);
        }
        let (mut a, mut fa) = (0.0, f0);
        let (mut b, mut fb) = (1.0, dphi(self, 1.0));
        let mut doublings = 0;
        while fb > 0.0 {
            (a, fa) = (b, fb);
            b *= 4.0;
            fb = dphi(self, b);
            doublings += 1;
            if doublings > 40 || !fb.is_finite() {
                return None;
            }
        }
        if fb >= -tol {
            return Some(b);
        }
        // fa and fb below are φ' at a and b, the Illinois method halving one
        // of them when the same end moves twice.
        let mut side = 0i8;
        for _ in 0..64 {
            let s = (a * fb - b * fa) / (fb - fa);
            let fs = dphi(self, s);
            if fs.abs() <= tol || b - a <= 1e-15 * b {
                return Some(s);
            }
            if fs > 0.0 {
                (a, fa) = (s, fs);
                if side == 1 {
                    fb *= 0.5;
                }
                side = 1;
            } else {
                (b, fb) = (s, fs);
                if side == -1 {
                    fa *= 0.5;
                }
                side = -1;
            }
        }
        Some(0.5 * (a + b))
    }
}

/// Solves H·x = b for the leading d×d block of a symmetric positive definite
/// H (row stride DIM, overwritten by its factor); false if H is not
/// numerically positive definite.
fn cholesky_solve(h: &mut [f64; DIM * DIM], d: usize, b: &[f64; DIM], x: &mut [f64; DIM]) -> bool {
    let trace: f64 = (0..d).map(|i| h[i * DIM + i]).sum();
    for c in 0..d {
        let mut diag = h[c * DIM + c];
        for k in 0..c {
            diag -= h[c * DIM + k] * h[c * DIM + k];
        }
        if diag.is_nan() || diag <= 1e-13 * trace.max(1e-300) {
            return false;
        }
        let diag = diag.sqrt();
        h[c * DIM + c] = diag;
        for r in c + 1..d {
            let mut v = h[r * DIM + c];
            for k in 0..c {
                v -= h[r * DIM + k] * h[c * DIM + k];
            }
            h[r * DIM + c] = v / diag;
        }
    }
    for r in 0..d {
        let mut v = b[r];
        for k in 0..r {
            v -= h[r * DIM + k] * x[k];
        }
        x[r] = v / h[r * DIM + r];
    }
    for r in (0..d).rev() {
        let mut v = x[r];
        for k in r + 1..d {
            v -= h[k * DIM + r] * x[k];
        }
        x[r] = v / h[r * DIM + r];
    }
    x.iter().all(|v| v.is_finite())
}
