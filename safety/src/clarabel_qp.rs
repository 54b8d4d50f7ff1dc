//! The full QP in Clarabel: built once (setup), its data updated each cycle
//! (q, b and the J and barrier blocks of A), then solved. The filter calls it
//! only when the exact solves refuse a cycle.
//!
//! Variables x = [q̇ (n), ẋ (2)]; rows, in order: J·q̇ − ẋ = 0 (2), q̇ ≤ hi (n),
//! −q̇ ≤ −lo (n), ±ẋ ≤ s (4), −c_r·q̇ ≤ −lower_r (K).

use clarabel::algebra::CscMatrix;
use clarabel::solver::{DefaultSettings, DefaultSolver, IPSolver, SolverStatus, SupportedConeT};

use crate::rows::{BarrierRows, BoxQp, TIP_ROWS};
use crate::settings::{FilterError, FilterSettings};

/// b of a row whose coefficients are all zero (an unused barrier row, or any
/// row before the first update): any positive value leaves it slack, and one
/// of the order of the other data keeps the problem well scaled.
const SLACK_ROW_BOUND: f64 = 1e3;

/// Clarabel with the QP's structure fixed at `new`.
pub struct ClarabelQp {
    links: usize,
    barrier_rows: usize,
    solver: DefaultSolver<f64>,
    a_values: Vec<f64>,
    q: Vec<f64>,
    b: Vec<f64>,
}

impl ClarabelQp {
    /// # Errors
    /// [`FilterError::Solver`] when Clarabel refuses the structure.
    pub fn new(velocity_limits: &[f64], settings: &FilterSettings) -> Result<Self, FilterError> {
        let n = velocity_limits.len();
        let w = settings.tip_weight.max(0.0);
        // P = diag(1…1, w, w); zero w still needs a structural entry for updates.
        let p = CscMatrix::new(
            n + 2,
            n + 2,
            (0..=n + 2).collect(),
            (0..n + 2).collect(),
            (0..n + 2).map(|i| if i < n { 1.0 } else { w }).collect(),
        );
        // A, column-major: joint column j holds [Jx_j, Jy_j, +1 (row 2+j),
        // −1 (row 2+n+j), then its coefficient in each of the K barrier rows].
        let k = settings.barrier_rows;
        let barrier = 2 + 2 * n + TIP_ROWS;
        let mut colptr = Vec::with_capacity(n + 3);
        let mut rowval = Vec::with_capacity((4 + k) * n + 6);
        let mut a_values = Vec::with_capacity((4 + k) * n + 6);
        for j in 0..n {
            colptr.push(rowval.len());
            rowval.extend_from_slice(&[0, 1, 2 + j, 2 + n + j]);
            a_values.extend_from_slice(&[1.0, 1.0, 1.0, -1.0]);
            for r in 0..k {
                rowval.push(barrier + r);
                a_values.push(0.0);
            }
        }
        // ẋ columns: the equality row, then ±ẋ ≤ s.
        let tip = 2 + 2 * n;
        colptr.push(rowval.len());
        rowval.extend_from_slice(&[0, tip, tip + 1]);
        a_values.extend_from_slice(&[-1.0, 1.0, -1.0]);
        colptr.push(rowval.len());
        rowval.extend_from_slice(&[1, tip + 2, tip + 3]);
        a_values.extend_from_slice(&[-1.0, 1.0, -1.0]);
        colptr.push(rowval.len());
        let rows = tip + TIP_ROWS + k;
        let a = CscMatrix::new(rows, n + 2, colptr, rowval, a_values.clone());
        let q = vec![0.0; n + 2];
        let mut b = vec![SLACK_ROW_BOUND; rows];
        b[0] = 0.0;
        b[1] = 0.0;
        for j in 0..n {
            b[2 + j] = velocity_limits[j];
            b[2 + n + j] = velocity_limits[j];
        }
        let cones = [
            SupportedConeT::ZeroConeT(2),
            SupportedConeT::NonnegativeConeT(2 * n + TIP_ROWS + k),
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
            barrier_rows: k,
            solver,
            a_values,
            q,
            b,
        })
    }

    /// Updates the data and solves. On success `out` holds the solution
    /// projected onto the box (solver tolerance must never leave a box row
    /// violated); otherwise the status that made it unusable.
    pub fn solve(
        &mut self,
        qp: &BoxQp<'_>,
        barriers: &BarrierRows<'_>,
        tip_bound: f64,
        out: &mut [f64],
    ) -> Result<(), SolverStatus> {
        let (n, k) = (self.links, self.barrier_rows);
        let stride = 4 + k;
        let barrier = 2 + 2 * n + TIP_ROWS;
        for j in 0..n {
            self.a_values[stride * j] = qp.jx[j];
            self.a_values[stride * j + 1] = qp.jy[j];
            for r in 0..k {
                // c·q̇ ≥ lower as −c·q̇ + s = −lower, s ≥ 0; unused rows are all zero.
                let used = barriers.lower[r] > f64::NEG_INFINITY;
                self.a_values[stride * j + 4 + r] = if used {
                    -barriers.coeffs[r * n + j]
                } else {
                    0.0
                };
            }
            self.q[j] = -qp.u[j];
            self.b[2 + j] = qp.hi[j];
            self.b[2 + n + j] = -qp.lo[j];
        }
        for r in 0..k {
            let lower = barriers.lower[r];
            self.b[barrier + r] = if lower > f64::NEG_INFINITY {
                -lower
            } else {
                SLACK_ROW_BOUND
            };
        }
        self.q[n] = -qp.weight * qp.target.0;
        self.q[n + 1] = -qp.weight * qp.target.1;
        for r in 0..TIP_ROWS {
            self.b[2 + 2 * n + r] = tip_bound;
        }
        let updated = self
            .solver
            .update_A(&self.a_values)
            .and_then(|_| self.solver.update_q(&self.q))
            .and_then(|_| self.solver.update_b(&self.b));
        if updated.is_err() {
            return Err(SolverStatus::Unsolved);
        }
        self.solver.solve();
        let status = self.solver.solution.status;
        let x = &self.solver.solution.x;
        // Any finite iterate is a candidate, whatever the status (an iteration
        // cap often stops next to the optimum): the filter re-checks every row
        // of it, and the certificate after that.
        let usable = !matches!(
            status,
            SolverStatus::PrimalInfeasible | SolverStatus::AlmostPrimalInfeasible
        ) && x[..n].iter().all(|v| v.is_finite());
        if !usable {
            return Err(status);
        }
        for i in 0..n {
            out[i] = x[i].clamp(qp.lo[i], qp.hi[i]);
        }
        Ok(())
    }

    /// The last solve's duals z and slacks s, one per inequality row.
    pub fn duals(&self) -> (&[f64], &[f64]) {
        (&self.solver.solution.z, &self.solver.solution.s)
    }

    /// Status and iteration count of the last solve.
    pub fn last_status(&self) -> (SolverStatus, u32) {
        (self.solver.solution.status, self.solver.solution.iterations)
    }
}
