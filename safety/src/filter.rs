//! The safety QP, with no transport.
//!
//! ```text
//! minimise   ½‖q̇ − q̇_nom‖² + ½·w·‖ẋ − ẋ_ref‖²,   ẋ_ref = J·q̇_nom
//! subject to J·q̇ − ẋ = 0                              (2 equality rows)
//!            lo_i ≤ q̇_i ≤ hi_i                         (2n box rows)
//!            |ẋ_x|, |ẋ_y| ≤ s(σ_min(J))                (4 singularity rows)
//!            c_r·q̇ ≥ −γ·(d_r − d_safe)                 (K barrier rows)
//! lo_i = max(−v_i, q̇_prev,i − a_i·dt, (q_min,i + m − q_i)/dt)
//! hi_i = min( v_i, q̇_prev,i + a_i·dt, (q_max,i − m − q_i)/dt)
//! s(σ) = ∞ for σ ≥ σ_s, else S·max(0.1, (σ/σ_s)²), S = Σ_j (|Jx_j| + |Jy_j|)·max(|lo_j|, |hi_j|)
//! (S: the largest tip speed per axis the joint box allows; an optional absolute cap applies too)
//! ```
//!
//! ẋ is an auxiliary variable, so P stays diagonal and A has (4 + K)n + 6
//! non-zeros: no dense JᵀJ, and the cost grows linearly with n. A barrier row
//! (a control-barrier function) is `nᵀ·J_j·q̇ ≥ −γ·(d − d_safe)` for a joint point
//! p_j at distance d from an obstacle, n the outward normal; the caller fills it
//! each cycle ([`SafetyFilter::set_barrier`]), unused rows stay slack. The box merges the velocity
//! rows (eqs 30–32), the acceleration rows and the joint-position rows. Where the
//! position rows cannot be met inside the acceleration window (a joint heading
//! for its bound too fast), the window's nearest edge wins: the velocity and
//! acceleration rows always hold. One Clarabel solver is built in `new` and
//! updated each cycle (q, b and the J block of A).
//!
//! Clarabel runs only when it must. When the nominal command leaves the box, the
//! box-only QP is first solved exactly by the active-set loop of the polish
//! (closed form per active set, O(n) per iteration); if that optimum also meets
//! the tip and barrier rows, it is the full QP's optimum too, since the full
//! feasible set lies inside the box. If it does not, [`crate::dual`] solves the
//! QP with those rows through their multipliers. Clarabel runs when both
//! refuse: at n = 100 an interior-point solve costs about a millisecond, the
//! cycle period at 1 kHz.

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
    /// The QP ran in Clarabel and its (box-projected) solution was sent.
    Qp,
    /// The QP was solved exactly without Clarabel: by the O(n) active-set
    /// method when only box rows shaped the optimum, else through the dual with
    /// the binding tip and barrier rows ([`crate::dual`]); its solution was sent.
    ActiveSet,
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
}

/// Rows of the tip-speed (singularity) block, after the 2 + 2n others.
const TIP_ROWS: usize = 4;
/// Placeholder bound in b before the first solve sets real ones.
const FREE: f64 = 1e3;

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
    position_min: Vec<f64>,
    position_max: Vec<f64>,
    position_margin: f64,
    /// Tip speed bound of the last cycle, m/s per axis.
    tip_bound: f64,
    misses: FastPathMisses,
    /// K×n barrier coefficients (row-major) and lower bounds; −∞: row unused.
    barrier_coeffs: Vec<f64>,
    barrier_lower: Vec<f64>,
    /// Active bound per joint in the polish: 1 upper, −1 lower, 0 free.
    active: Vec<i8>,
    polished: bool,
    /// λ of the last active-set solve: the next cycle's warm start.
    lambda: [f64; 2],
    /// Workspace of the dual solve with barrier and tip-speed rows.
    rows: crate::dual::RowDual,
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
        let mut b = vec![FREE; rows];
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
            settings,
            velocity_limits: velocity_limits.to_vec(),
            acceleration_limits: acceleration_limits.to_vec(),
            solver,
            a_values,
            q,
            b,
            lo: vec![0.0; n],
            hi: vec![0.0; n],
            position_min: vec![f64::NEG_INFINITY; n],
            position_max: vec![f64::INFINITY; n],
            position_margin: 0.0,
            tip_bound: f64::INFINITY,
            misses: FastPathMisses::default(),
            barrier_coeffs: vec![0.0; k * n],
            barrier_lower: vec![f64::NEG_INFINITY; k],
            active: vec![0; n],
            polished: false,
            lambda: [0.0; 2],
            rows: crate::dual::RowDual::new(n, k + TIP_ROWS),
        })
    }

    pub fn links(&self) -> usize {
        self.links
    }

    /// Sets barrier row `row` to `coeffs·q̇ ≥ lower` for the next `filter_into`.
    /// Out-of-range rows or wrong lengths are ignored (the row stays as it was).
    pub fn set_barrier(&mut self, row: usize, coeffs: &[f64], lower: f64) {
        let n = self.links;
        if row < self.barrier_lower.len() && coeffs.len() == n {
            self.barrier_coeffs[row * n..(row + 1) * n].copy_from_slice(coeffs);
            self.barrier_lower[row] = lower;
        }
    }

    /// Why the fast path was refused, counted since `new`.
    pub fn fast_path_misses(&self) -> FastPathMisses {
        self.misses
    }

    /// Marks every barrier row unused.
    pub fn clear_barriers(&mut self) {
        self.barrier_lower.fill(f64::NEG_INFINITY);
    }

    /// Barrier rows the filter holds (K).
    pub fn barrier_capacity(&self) -> usize {
        self.barrier_lower.len()
    }

    /// Adds joint-position rows `q_min + margin ≤ q + q̇·dt ≤ q_max − margin`
    /// (±∞ entries: no bound).
    ///
    /// # Errors
    /// [`FilterError`] for wrong lengths, NaN, or a range without room for the margin.
    pub fn with_position_limits(
        mut self,
        min: &[f64],
        max: &[f64],
        margin: f64,
    ) -> Result<Self, FilterError> {
        if min.len() != self.links || max.len() != self.links {
            return Err(FilterError::WrongLength {
                got: min.len().min(max.len()),
                links: self.links,
            });
        }
        if !(margin.is_finite() && margin >= 0.0) {
            return Err(FilterError::BadLimit {
                what: "position margin",
                joint: 0,
                value: margin,
            });
        }
        for j in 0..self.links {
            if min[j].is_nan() || max[j].is_nan() || min[j] + 2.0 * margin >= max[j] {
                return Err(FilterError::BadLimit {
                    what: "position",
                    joint: j,
                    value: max[j] - min[j],
                });
            }
        }
        self.position_min = min.to_vec();
        self.position_max = max.to_vec();
        self.position_margin = margin;
        Ok(self)
    }

    /// Per-joint bounds of this cycle: velocity ∩ acceleration window around
    /// `previous` ∩ position rows at `joints`. Where velocity and acceleration do
    /// not meet (a limit lowered under a moving joint), the window's edge nearest
    /// zero wins: braking as hard as allowed. Where the position rows cannot be
    /// met inside that, the nearest point of it wins.
    fn bounds(&mut self, previous: &[f64], joints: &[f64]) {
        let dt = self.settings.period;
        let m = self.position_margin;
        for i in 0..self.links {
            let v = self.velocity_limits[i];
            let da = self.acceleration_limits[i] * dt;
            let (mut lo, mut hi) = ((-v).max(previous[i] - da), v.min(previous[i] + da));
            if lo > hi {
                let brake = previous[i] - da * previous[i].signum();
                (lo, hi) = (brake, brake);
            }
            let (low_room, high_room) = (
                joints[i] - (self.position_min[i] + m),
                self.position_max[i] - m - joints[i],
            );
            let plo = (-low_room / dt).max(
                -self
                    .settings
                    .stopping_speed(low_room, self.acceleration_limits[i]),
            );
            let phi = (high_room / dt).min(
                self.settings
                    .stopping_speed(high_room, self.acceleration_limits[i]),
            );
            if phi < lo {
                hi = lo;
            } else if plo > hi {
                lo = hi;
            } else {
                lo = lo.max(plo);
                hi = hi.min(phi);
            }
            self.lo[i] = lo;
            self.hi[i] = hi;
        }
    }

    /// The fastest a point may approach an obstacle `room` beyond d_safe along
    /// a barrier row `coeffs` (c·q̇ is its separation speed) and still stop
    /// short of it: held for `hold_cycles` + 1 periods, then braked by half the
    /// deceleration the joint limits could give the row (Σ|c_j|·a_j; half,
    /// because other rows and the tip term share the joints).
    pub fn approach_cap(&self, coeffs: &[f64], room: f64) -> f64 {
        let a_row: f64 = coeffs
            .iter()
            .zip(&self.acceleration_limits)
            .map(|(c, a)| c.abs() * a)
            .sum::<f64>()
            * 0.5;
        if !(a_row > 0.0 && a_row.is_finite()) {
            return f64::INFINITY;
        }
        self.settings.stopping_speed(room, a_row)
    }

    /// Brake toward zero: the point nearest zero inside every box row (velocity,
    /// acceleration, position) at `joints` and `previous`. With non-finite
    /// `joints`, inside the acceleration window alone (a NaN velocity counts as 0).
    pub fn brake_into(&mut self, joints: &[f64], previous: &[f64], out: &mut [f64]) {
        let n = self.links;
        let finite = |v: &[f64]| v.len() == n && v.iter().all(|x| x.is_finite());
        if finite(joints) && finite(previous) && out.len() == n {
            self.bounds(previous, joints);
            for i in 0..n {
                out[i] = 0.0f64.clamp(self.lo[i], self.hi[i]);
            }
            return;
        }
        self.brake_in_window(previous, out);
    }

    /// Toward zero by at most a_i·dt per joint.
    fn brake_in_window(&self, previous: &[f64], out: &mut [f64]) {
        let dt = self.settings.period;
        for i in 0..self.links.min(out.len()).min(previous.len()) {
            out[i] = kinematics::braked(previous[i], self.acceleration_limits[i] * dt);
        }
    }

    /// Filters `nominal` at Jacobian rows `jac_x`, `jac_y`, given the joint angles
    /// `joints` and velocity `previous` the arm has now. `out` is always finite and
    /// inside the velocity and acceleration rows, and inside the position rows
    /// wherever those can be met within the acceleration window.
    pub fn filter_into(
        &mut self,
        nominal: &[f64],
        jac_x: &[f64],
        jac_y: &[f64],
        joints: &[f64],
        previous: &[f64],
        out: &mut [f64],
    ) -> Outcome {
        let n = self.links;
        let sizes_ok = [
            nominal.len(),
            jac_x.len(),
            jac_y.len(),
            joints.len(),
            previous.len(),
            out.len(),
        ]
        .iter()
        .all(|&l| l == n);
        if !sizes_ok {
            if out.len() == n && previous.len() == n {
                self.brake_in_window(previous, out);
            } else {
                out.fill(0.0);
            }
            return Outcome::BadInput;
        }
        let finite = |v: &[f64]| v.iter().all(|x| x.is_finite());
        if !(finite(nominal)
            && finite(jac_x)
            && finite(jac_y)
            && finite(joints)
            && finite(previous))
        {
            self.brake_into(joints, previous, out);
            return Outcome::BadInput;
        }
        let k = self.barrier_lower.len();
        let barriers_ok = (0..k).all(|r| {
            let l = self.barrier_lower[r];
            l == f64::NEG_INFINITY
                || (l.is_finite() && finite(&self.barrier_coeffs[r * n..(r + 1) * n]))
        });
        if !barriers_ok {
            self.brake_into(joints, previous, out);
            return Outcome::BadInput;
        }
        self.bounds(previous, joints);
        let (mut tx, mut ty) = (0.0, 0.0);
        let (mut a, mut b, mut c) = (0.0, 0.0, 0.0);
        for j in 0..n {
            tx += jac_x[j] * nominal[j];
            ty += jac_y[j] * nominal[j];
            a += jac_x[j] * jac_x[j];
            b += jac_x[j] * jac_y[j];
            c += jac_y[j] * jac_y[j];
        }
        // σ_min² is the smaller eigenvalue of J·Jᵀ = [[a, b], [b, c]].
        let sigma_min = (0.5 * (a + c) - (0.25 * (a - c) * (a - c) + b * b).sqrt())
            .max(0.0)
            .sqrt();
        let reachable: f64 = (0..n)
            .map(|j| (jac_x[j].abs() + jac_y[j].abs()) * self.lo[j].abs().max(self.hi[j].abs()))
            .sum();
        self.tip_bound = self.settings.tip_speed_bound(sigma_min, reachable);
        let tip_ok = tx.abs() <= self.tip_bound && ty.abs() <= self.tip_bound;
        let barrier_ok = (0..k).all(|r| {
            let row = &self.barrier_coeffs[r * n..(r + 1) * n];
            row.iter().zip(nominal).map(|(c, u)| c * u).sum::<f64>() >= self.barrier_lower[r]
        });
        let box_ok = (0..n).all(|i| nominal[i] >= self.lo[i] && nominal[i] <= self.hi[i]);
        if tip_ok && barrier_ok && box_ok {
            out.copy_from_slice(nominal);
            return Outcome::FastPath;
        }
        self.misses.joint_box += u64::from(!box_ok);
        self.misses.tip_speed += u64::from(!tip_ok);
        self.misses.barrier += u64::from(!barrier_ok);
        self.polished = false;
        if self.settings.active_set {
            self.guess_active_set(nominal, jac_x, jac_y, (tx, ty));
            if self.solve_active_set(nominal, jac_x, jac_y, (tx, ty), out)
                || self.solve_with_rows(nominal, jac_x, jac_y, (tx, ty), out)
            {
                return Outcome::ActiveSet;
            }
        }
        let w = self.settings.tip_weight.max(0.0);
        let stride = 4 + k;
        let barrier = 2 + 2 * n + TIP_ROWS;
        for j in 0..n {
            self.a_values[stride * j] = jac_x[j];
            self.a_values[stride * j + 1] = jac_y[j];
            for r in 0..k {
                // c·q̇ ≥ lower as −c·q̇ + s = −lower, s ≥ 0; unused rows are all zero.
                let used = self.barrier_lower[r] > f64::NEG_INFINITY;
                self.a_values[stride * j + 4 + r] = if used {
                    -self.barrier_coeffs[r * n + j]
                } else {
                    0.0
                };
            }
            self.q[j] = -nominal[j];
            self.b[2 + j] = self.hi[j];
            self.b[2 + n + j] = -self.lo[j];
        }
        for r in 0..k {
            let lower = self.barrier_lower[r];
            self.b[barrier + r] = if lower > f64::NEG_INFINITY {
                -lower
            } else {
                FREE
            };
        }
        self.q[n] = -w * tx;
        self.q[n + 1] = -w * ty;
        // A bound the box cannot reach keeps the rows slack without huge data.
        let bound = self.tip_bound.min(reachable + 1.0);
        for r in 0..TIP_ROWS {
            self.b[2 + 2 * n + r] = bound;
        }
        let updated = self
            .solver
            .update_A(&self.a_values)
            .and_then(|_| self.solver.update_q(&self.q))
            .and_then(|_| self.solver.update_b(&self.b));
        if updated.is_err() {
            self.brake_into(joints, previous, out);
            return Outcome::Fallback(SolverStatus::Unsolved);
        }
        self.solver.solve();
        let status = self.solver.solution.status;
        let x = &self.solver.solution.x;
        let usable = matches!(status, SolverStatus::Solved | SolverStatus::AlmostSolved)
            && x[..n].iter().all(|v| v.is_finite());
        if !usable {
            self.brake_into(joints, previous, out);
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
        {
            let z = &self.solver.solution.z;
            let s = &self.solver.solution.s;
            let k = self.barrier_lower.len();
            if z.len() != 2 + 2 * n + TIP_ROWS + k || s.len() != z.len() {
                return;
            }
            // The closed form knows only the joint box: skip it when a tip or a
            // barrier row binds.
            if (0..TIP_ROWS + k).any(|r| z[2 + 2 * n + r] > s[2 + 2 * n + r]) {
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
        self.polished = self.solve_active_set(u, jx, jy, target, out);
    }

    /// Active set of the box-only QP, from its two-dimensional dual. With
    /// λ = w·(J·q̇ − ẋ_ref), the optimum is q̇(λ) = clamp(u − Jᵀλ, lo, hi), and λ
    /// maximises a concave, piecewise-quadratic function: [`crate::dual`] with
    /// no rows finds it (warm: last cycle's λ), and the closed form of
    /// [`Self::solve_active_set`] then confirms the active set it implies.
    /// w = 0 gives λ = 0: the clamp.
    fn guess_active_set(&mut self, u: &[f64], jx: &[f64], jy: &[f64], target: (f64, f64)) {
        let n = self.links;
        let w = self.settings.tip_weight.max(0.0);
        self.rows.clear();
        let qp = crate::dual::BoxQp {
            u,
            jx,
            jy,
            target,
            lo: &self.lo,
            hi: &self.hi,
            weight: w,
        };
        // self.q is scratch here; the closed form overwrites it.
        if w == 0.0 || !self.rows.solve(&qp, &mut self.lambda, &mut self.q[..n]) {
            self.lambda = [0.0; 2];
        }
        let lambda = self.lambda;
        for j in 0..n {
            let free = u[j] - (jx[j] * lambda[0] + jy[j] * lambda[1]);
            self.active[j] = if free >= self.hi[j] {
                1
            } else if free <= self.lo[j] {
                -1
            } else {
                0
            };
        }
    }

    /// The QP with the barrier and tip-speed rows too, through their dual
    /// ([`crate::dual`]): for cycles where one of those rows binds.
    fn solve_with_rows(
        &mut self,
        u: &[f64],
        jx: &[f64],
        jy: &[f64],
        target: (f64, f64),
        out: &mut [f64],
    ) -> bool {
        let n = self.links;
        self.rows.clear();
        for r in 0..self.barrier_lower.len() {
            let lower = self.barrier_lower[r];
            if lower > f64::NEG_INFINITY {
                self.rows.push(
                    self.barrier_coeffs[r * n..(r + 1) * n].iter().copied(),
                    lower,
                );
            }
        }
        if self.tip_bound.is_finite() {
            // |J_x·q̇| ≤ s and |J_y·q̇| ≤ s as four rows G·q̇ ≥ −s.
            let s = self.tip_bound;
            self.rows.push(jx.iter().map(|v| -v), -s);
            self.rows.push(jx.iter().copied(), -s);
            self.rows.push(jy.iter().map(|v| -v), -s);
            self.rows.push(jy.iter().copied(), -s);
        }
        let qp = crate::dual::BoxQp {
            u,
            jx,
            jy,
            target,
            lo: &self.lo,
            hi: &self.hi,
            weight: self.settings.tip_weight.max(0.0),
        };
        self.rows.solve(&qp, &mut self.lambda, out)
    }

    /// The primal-dual active-set loop of [`Self::polish`], from the active set
    /// in `self.active`: on convergence to the box-only optimum that also meets
    /// the tip and barrier rows (so it is the full QP's optimum), writes it to
    /// `out` and returns true; otherwise leaves `out` alone.
    fn solve_active_set(
        &mut self,
        u: &[f64],
        jx: &[f64],
        jy: &[f64],
        target: (f64, f64),
        out: &mut [f64],
    ) -> bool {
        let n = self.links;
        let w = self.settings.tip_weight.max(0.0);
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
                return false;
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
                    return false;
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
                // The closed form ignored the tip and barrier rows: keep it only if
                // it meets them.
                let k = self.barrier_lower.len();
                let meets_barriers = (0..k).all(|r| {
                    let row = &self.barrier_coeffs[r * n..(r + 1) * n];
                    self.barrier_lower[r] == f64::NEG_INFINITY
                        || row
                            .iter()
                            .zip(&self.q[..n])
                            .map(|(c, v)| c * v)
                            .sum::<f64>()
                            >= self.barrier_lower[r] - tol
                });
                let meets_tip = (vx + target.0).abs() <= self.tip_bound + tol
                    && (vy + target.1).abs() <= self.tip_bound + tol;
                if !(meets_barriers && meets_tip) {
                    return false;
                }
                for j in 0..n {
                    out[j] = self.q[j].clamp(self.lo[j], self.hi[j]);
                }
                return true;
            }
        }
        false
    }

    /// Whether the last QP solution was replaced by its exact active-set polish.
    pub fn polished(&self) -> bool {
        self.polished
    }

    /// The tip-speed bound per axis of the last cycle, m/s (∞: no row).
    pub fn tip_bound(&self) -> f64 {
        self.tip_bound
    }

    /// The joint box lo of the last cycle (velocity ∩ acceleration ∩ position rows).
    pub fn bounds_lo(&self) -> &[f64] {
        &self.lo
    }

    /// The joint box hi of the last cycle.
    pub fn bounds_hi(&self) -> &[f64] {
        &self.hi
    }

    /// Status and iteration count of the last QP solve.
    pub fn last_status(&self) -> (SolverStatus, u32) {
        (self.solver.solution.status, self.solver.solution.iterations)
    }
}
