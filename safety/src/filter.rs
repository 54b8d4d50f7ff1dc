//! The safety QP, with no transport.
//!
//! ```text
//! minimise   ½‖q̇ − q̇_nom‖² + ½·w·‖ẋ − ẋ_ref‖²,   ẋ_ref = J·q̇_nom
//! subject to J·q̇ − ẋ = 0                              (2 equality rows)
//!            lo_i ≤ q̇_i ≤ hi_i                         (2n box rows)
//! lo_i = max(−v_i, q̇_prev,i − a_i·dt),  hi_i = min(v_i, q̇_prev,i + a_i·dt)
//! ```
//!
//! ẋ is an auxiliary variable, so P stays diagonal and A has 4n + 2 non-zeros:
//! no dense JᵀJ, and the cost grows linearly with n. The box merges the velocity
//! rows (eqs 30–32) with the acceleration rows. One Clarabel solver is built in
//! `new` and updated each cycle (q, b and the J block of A).

use clarabel::algebra::CscMatrix;
use clarabel::solver::{DefaultSettings, DefaultSolver, IPSolver, SolverStatus, SupportedConeT};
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
    /// The QP ran and its (box-projected) solution was sent.
    Qp,
    /// The QP failed with this status; a braking command inside the rows was sent.
    Fallback(SolverStatus),
    /// The input was not finite or had the wrong size; braking was sent.
    BadInput,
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
}

/// The QP filter for one arm.
pub struct SafetyFilter {
    links: usize,
    settings: FilterSettings,
    velocity_limits: Vec<f64>,
    acceleration_limits: Vec<f64>,
    solver: DefaultSolver<f64>,
    a_values: Vec<f64>,
    q: Vec<f64>,
    b: Vec<f64>,
    lo: Vec<f64>,
    hi: Vec<f64>,
    /// Active bound per joint in the polish: 1 upper, −1 lower, 0 free.
    active: Vec<i8>,
    polished: bool,
}

impl SafetyFilter {
    /// # Errors
    /// [`FilterError`] for mismatched or non-positive limits, a bad period, or a solver refusal.
    pub fn new(
        velocity_limits: &[f64],
        acceleration_limits: &[f64],
        settings: FilterSettings,
    ) -> Result<Self, FilterError> {
        let n = velocity_limits.len();
        if acceleration_limits.len() != n {
            return Err(FilterError::WrongLength {
                got: acceleration_limits.len(),
                links: n,
            });
        }
        for (what, limits) in [
            ("velocity", velocity_limits),
            ("acceleration", acceleration_limits),
        ] {
            if let Some((joint, &value)) = limits
                .iter()
                .enumerate()
                .find(|(_, v)| !(v.is_finite() && **v > 0.0))
            {
                return Err(FilterError::BadLimit { what, joint, value });
            }
        }
        if !(settings.period.is_finite() && settings.period > 0.0) {
            return Err(FilterError::BadPeriod {
                period: settings.period,
            });
        }
        let w = settings.tip_weight.max(0.0);
        // P = diag(1…1, w, w); zero w still needs a structural entry for updates.
        let p = CscMatrix::new(
            n + 2,
            n + 2,
            (0..=n + 2).collect(),
            (0..n + 2).collect(),
            (0..n + 2).map(|i| if i < n { 1.0 } else { w }).collect(),
        );
        // A, column-major: joint column j holds [Jx_j, Jy_j, +1 (row 2+j), −1 (row 2+n+j)].
        let mut colptr = Vec::with_capacity(n + 3);
        let mut rowval = Vec::with_capacity(4 * n + 2);
        let mut a_values = Vec::with_capacity(4 * n + 2);
        for j in 0..n {
            colptr.push(rowval.len());
            rowval.extend_from_slice(&[0, 1, 2 + j, 2 + n + j]);
            a_values.extend_from_slice(&[1.0, 1.0, 1.0, -1.0]);
        }
        colptr.push(rowval.len());
        rowval.push(0);
        a_values.push(-1.0);
        colptr.push(rowval.len());
        rowval.push(1);
        a_values.push(-1.0);
        colptr.push(rowval.len());
        let a = CscMatrix::new(2 + 2 * n, n + 2, colptr, rowval, a_values.clone());
        let q = vec![0.0; n + 2];
        let mut b = vec![0.0; 2 + 2 * n];
        for j in 0..n {
            b[2 + j] = velocity_limits[j];
            b[2 + n + j] = velocity_limits[j];
        }
        let cones = [
            SupportedConeT::ZeroConeT(2),
            SupportedConeT::NonnegativeConeT(2 * n),
        ];
        // Interior-point iterates stop short of an active bound by about the gap
        // tolerance; 1e-10 puts a binding joint within ~1e-9 rad/s of its limit,
        // and the box projection then removes the rest.
        let clarabel_settings = DefaultSettings {
            verbose: false,
            presolve_enable: false,
            max_iter: settings.max_iterations,
            tol_gap_abs: 1e-10,
            tol_gap_rel: 1e-10,
            tol_feas: 1e-10,
            ..DefaultSettings::default()
        };
        let solver =
            DefaultSolver::new(&p, &q, &a, &b, &cones, clarabel_settings).map_err(|e| {
                FilterError::Solver {
                    reason: format!("{e:?}"),
                }
            })?;
        Ok(Self {
            links: n,
            settings,
            velocity_limits: velocity_limits.to_vec(),
            acceleration_limits: acceleration_limits.to_vec(),
            solver,
            a_values,
            q,
            b,
            lo: vec![0.0; n],
            hi: vec![0.0; n],
            active: vec![0; n],
            polished: false,
        })
    }

    pub fn links(&self) -> usize {
        self.links
    }

    /// Per-joint bounds of this cycle (velocity ∩ acceleration window around `previous`).
    /// Where the two do not meet (a limit lowered under a moving joint), the
    /// window's edge nearest zero wins: braking as hard as allowed.
    fn bounds(&mut self, previous: &[f64]) {
        let dt = self.settings.period;
        for i in 0..self.links {
            let v = self.velocity_limits[i];
            let da = self.acceleration_limits[i] * dt;
            let lo = (-v).max(previous[i] - da);
            let hi = v.min(previous[i] + da);
            if lo <= hi {
                self.lo[i] = lo;
                self.hi[i] = hi;
            } else {
                let brake = previous[i] - da * previous[i].signum();
                self.lo[i] = brake;
                self.hi[i] = brake;
            }
        }
    }

    /// Brake toward zero inside the acceleration window around `previous`.
    pub fn brake_into(&self, previous: &[f64], out: &mut [f64]) {
        let dt = self.settings.period;
        for i in 0..self.links.min(out.len()).min(previous.len()) {
            let p = if previous[i].is_finite() {
                previous[i]
            } else {
                0.0
            };
            let da = self.acceleration_limits[i] * dt;
            out[i] = p.clamp(-da, da).mul_add(-1.0, p);
        }
    }

    /// Filters `nominal` at Jacobian rows `jac_x`, `jac_y`, given the joint velocity
    /// `previous` the arm has now. `out` is always finite and inside the box rows.
    pub fn filter_into(
        &mut self,
        nominal: &[f64],
        jac_x: &[f64],
        jac_y: &[f64],
        previous: &[f64],
        out: &mut [f64],
    ) -> Outcome {
        let n = self.links;
        let sizes_ok = [
            nominal.len(),
            jac_x.len(),
            jac_y.len(),
            previous.len(),
            out.len(),
        ]
        .iter()
        .all(|&l| l == n);
        if !sizes_ok {
            if out.len() == n && previous.len() == n {
                self.brake_into(previous, out);
            } else {
                out.fill(0.0);
            }
            return Outcome::BadInput;
        }
        let finite = |v: &[f64]| v.iter().all(|x| x.is_finite());
        if !(finite(nominal) && finite(jac_x) && finite(jac_y) && finite(previous)) {
            self.brake_into(previous, out);
            return Outcome::BadInput;
        }
        self.bounds(previous);
        if (0..n).all(|i| nominal[i] >= self.lo[i] && nominal[i] <= self.hi[i]) {
            out.copy_from_slice(nominal);
            return Outcome::FastPath;
        }
        let w = self.settings.tip_weight.max(0.0);
        let (mut tx, mut ty) = (0.0, 0.0);
        for j in 0..n {
            tx += jac_x[j] * nominal[j];
            ty += jac_y[j] * nominal[j];
            self.a_values[4 * j] = jac_x[j];
            self.a_values[4 * j + 1] = jac_y[j];
            self.q[j] = -nominal[j];
            self.b[2 + j] = self.hi[j];
            self.b[2 + n + j] = -self.lo[j];
        }
        self.q[n] = -w * tx;
        self.q[n + 1] = -w * ty;
        let updated = self
            .solver
            .update_A(&self.a_values)
            .and_then(|_| self.solver.update_q(&self.q))
            .and_then(|_| self.solver.update_b(&self.b));
        if updated.is_err() {
            self.brake_into(previous, out);
            return Outcome::Fallback(SolverStatus::Unsolved);
        }
        self.polished = false;
        self.solver.solve();
        let status = self.solver.solution.status;
        let x = &self.solver.solution.x;
        let usable = matches!(status, SolverStatus::Solved | SolverStatus::AlmostSolved)
            && x[..n].iter().all(|v| v.is_finite());
        if !usable {
            self.brake_into(previous, out);
            return Outcome::Fallback(status);
        }
        // Exactness: solver tolerance must never leave a box row violated.
        for i in 0..n {
            out[i] = x[i].clamp(self.lo[i], self.hi[i]);
        }
        self.polish(nominal, jac_x, jac_y, (tx, ty), out);
        Outcome::Qp
    }

    /// Active-set polish. An interior-point iterate stops short of a binding
    /// bound by μ/z, which is large where the reference only just crosses it
    /// (small dual z). Starting from the active set the duals suggest (z > s),
    /// a primal-dual active-set loop solves the QP with the active joints fixed,
    /// in closed form for the free joints F,
    /// `q̇_F = u_F − w·J_Fᵀ·(I + w·J_F·J_Fᵀ)⁻¹·(J_F·u_F − r)`, `r = ẋ_ref − J_A·q̇_A`
    /// (a 2×2 solve, O(n)), fixes free joints that leave their box, releases fixed
    /// joints whose gradient points inward, and stops when the KKT conditions
    /// hold. `out` is replaced only then.
    fn polish(&mut self, u: &[f64], jx: &[f64], jy: &[f64], target: (f64, f64), out: &mut [f64]) {
        let n = self.links;
        let w = self.settings.tip_weight.max(0.0);
        {
            let z = &self.solver.solution.z;
            let s = &self.solver.solution.s;
            if z.len() != 2 + 2 * n || s.len() != 2 + 2 * n {
                return;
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
        }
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
                            self.hi[j]
                        } else {
                            self.lo[j]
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
                return;
            }
            let (ex, ey) = (jux - rx, juy - ry);
            let mx = (m22 * ex - m12 * ey) / det;
            let my = (m11 * ey - m12 * ex) / det;
            let mut changed = false;
            for j in 0..n {
                self.q[j] = match self.active[j] {
                    1 => self.hi[j],
                    -1 => self.lo[j],
                    _ => u[j] - w * (jx[j] * mx + jy[j] * my),
                };
                if !self.q[j].is_finite() {
                    return;
                }
                if self.active[j] == 0 {
                    if self.q[j] > self.hi[j] + tol {
                        self.active[j] = 1;
                        changed = true;
                    } else if self.q[j] < self.lo[j] - tol {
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
                vx += jx[j] * self.q[j];
                vy += jy[j] * self.q[j];
            }
            for j in 0..n {
                let g = (self.q[j] - u[j]) + w * (jx[j] * vx + jy[j] * vy);
                if (self.active[j] == 1 && g > grad_tol) || (self.active[j] == -1 && g < -grad_tol)
                {
                    self.active[j] = 0;
                    changed = true;
                }
            }
            if !changed {
                for j in 0..n {
                    out[j] = self.q[j].clamp(self.lo[j], self.hi[j]);
                }
                self.polished = true;
                return;
            }
        }
    }

    /// Whether the last QP solution was replaced by its exact active-set polish.
    pub fn polished(&self) -> bool {
        self.polished
    }

    /// Status and iteration count of the last QP solve.
    pub fn last_status(&self) -> (SolverStatus, u32) {
        (self.solver.solution.status, self.solver.solution.iterations)
    }

    /// The bounds used in the last `filter_into` call.
    pub fn last_bounds(&self) -> (&[f64], &[f64]) {
        (&self.lo, &self.hi)
    }
}
