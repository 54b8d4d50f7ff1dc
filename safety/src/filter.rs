//! The safety QP, with no transport: one cycle, orchestrated.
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
//! The parts: [`crate::rows`] (the box, the brake and the other rows),
//! [`crate::active_set`] (the box-only closed form), [`crate::dual`] (the dual
//! with binding rows), [`crate::clarabel_qp`] (the interior-point backend) and
//! [`crate::settings`]. This module decides, per cycle, which of them runs:
//! the fast path here, the rest in `solve`.
//!
//! Clarabel runs only when it must. When the nominal command leaves the box, the
//! box-only QP is first solved exactly by the active-set loop
//! (closed form per active set, O(n) per iteration); if that optimum also meets
//! the tip and barrier rows, it is the full QP's optimum too, since the full
//! feasible set lies inside the box. If it does not, [`crate::dual`] solves the
//! QP with those rows through their multipliers. Clarabel runs when both
//! refuse: at n = 100 an interior-point solve costs about a millisecond, the
//! cycle period at 1 kHz.

mod solve;

use clarabel::solver::SolverStatus;

use crate::active_set::BoxActiveSet;
use crate::clarabel_qp::ClarabelQp;
use crate::dual::RowDual;
use crate::rows::{BarrierRows, JointBox};
pub use crate::settings::{FastPathMisses, FilterError, FilterSettings, Outcome};

/// The QP filter for one arm.
pub struct SafetyFilter {
    links: usize,
    settings: FilterSettings,
    joint_box: JointBox,
    clarabel: ClarabelQp,
    /// Tip speed bound of the last cycle, m/s per axis.
    tip_bound: f64,
    misses: FastPathMisses,
    /// K×n barrier coefficients (row-major) and lower bounds; −∞: row unused.
    barrier_coeffs: Vec<f64>,
    barrier_lower: Vec<f64>,
    box_active_set: BoxActiveSet,
    polished: bool,
    /// λ of the last exact solve: the next cycle's warm start.
    lambda: [f64; 2],
    /// Workspace of the dual solves (box-only, and with barrier and tip-speed rows).
    row_dual: RowDual,
    /// The last cycle's QP was answered by the elastic QP.
    went_elastic: bool,
    /// q̇(λ) of the box-only dual; only its λ is kept.
    dual_scratch: Vec<f64>,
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
        let k = settings.barrier_rows;
        Ok(Self {
            links: n,
            settings,
            joint_box: JointBox::new(velocity_limits, acceleration_limits),
            clarabel: ClarabelQp::new(velocity_limits, &settings)?,
            tip_bound: f64::INFINITY,
            misses: FastPathMisses::default(),
            barrier_coeffs: vec![0.0; k * n],
            barrier_lower: vec![f64::NEG_INFINITY; k],
            box_active_set: BoxActiveSet::new(n),
            polished: false,
            lambda: [0.0; 2],
            row_dual: RowDual::for_filter(n, k),
            went_elastic: false,
            dual_scratch: vec![0.0; n],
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

    /// Barrier rows set for the next `filter_into` (links near an obstacle).
    pub fn barrier_rows_in_use(&self) -> usize {
        self.barrier_lower.iter().filter(|l| l.is_finite()).count()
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
        self.joint_box.set_position_limits(min, max, margin)?;
        Ok(self)
    }

    /// The fastest a point may approach an obstacle `room` beyond d_safe along
    /// a barrier row `coeffs` (c·q̇ is its separation speed) and still stop
    /// short of it: held for `hold_cycles` + 1 periods, then braked by half the
    /// deceleration the joint limits could give the row (Σ|c_j|·a_j; half,
    /// because other rows and the tip term share the joints). A steer, not a
    /// guarantee: the drive brakes joint by joint, not along the row, and the
    /// certificate ([`crate::certify`]) judges the command against that.
    pub fn approach_cap(&self, coeffs: &[f64], room: f64) -> f64 {
        let a_row: f64 = coeffs
            .iter()
            .zip(&self.joint_box.acceleration_limits)
            .map(|(c, a)| c.abs() * a)
            .sum::<f64>()
            * 0.5;
        if !(a_row > 0.0 && a_row.is_finite()) {
            return f64::INFINITY;
        }
        self.settings.stopping_speed(room, a_row)
    }

    /// The drive's brake ([`kinematics::drive`]): each joint toward rest by
    /// a_i·dt from the measured `arm_velocity` (a NaN velocity counts as 0).
    /// The stack has this one brake, and the certificate of every command
    /// covers it.
    pub fn brake_into(&self, arm_velocity: &[f64], out: &mut [f64]) {
        self.joint_box
            .brake_in_window(&self.settings, arm_velocity, out);
    }

    /// Filters `nominal` at Jacobian rows `jac_x`, `jac_y`, given the joint
    /// angles `joints` and the velocity `arm_velocity` the arm has now. `out`
    /// is always finite and inside the velocity and acceleration rows, and
    /// inside the position rows wherever those can be met within the
    /// acceleration window.
    pub fn filter_into(
        &mut self,
        nominal: &[f64],
        jac_x: &[f64],
        jac_y: &[f64],
        joints: &[f64],
        arm_velocity: &[f64],
        out: &mut [f64],
    ) -> Outcome {
        if self.brakes_on_bad_input(nominal, jac_x, jac_y, joints, arm_velocity, out) {
            return Outcome::BadInput;
        }
        self.joint_box.update(&self.settings, arm_velocity, joints);
        self.clip_barriers_to_box();
        let tip = TipTerms::of(nominal, jac_x, jac_y, &self.joint_box);
        self.tip_bound = self.settings.tip_speed_bound(tip.sigma_min, tip.reachable);
        if self.fast_path_holds(nominal, tip.target) {
            out.copy_from_slice(nominal);
            return Outcome::FastPath;
        }
        self.polished = false;
        if self.settings.active_set {
            if let Some(outcome) = self.solve_exactly(nominal, jac_x, jac_y, tip.target, out) {
                return outcome;
            }
        }
        self.solve_by_clarabel(nominal, jac_x, jac_y, &tip, out)
    }

    /// Whether the input cannot be filtered (a slice of the wrong length, or
    /// a non-finite value in it or in a barrier row in use); then `out` holds
    /// the brake, or zeros when even `out` or `arm_velocity` is mis-sized.
    fn brakes_on_bad_input(
        &self,
        nominal: &[f64],
        jac_x: &[f64],
        jac_y: &[f64],
        joints: &[f64],
        arm_velocity: &[f64],
        out: &mut [f64],
    ) -> bool {
        let n = self.links;
        let sizes_ok = [
            nominal.len(),
            jac_x.len(),
            jac_y.len(),
            joints.len(),
            arm_velocity.len(),
            out.len(),
        ]
        .iter()
        .all(|&l| l == n);
        if !sizes_ok {
            if out.len() == n && arm_velocity.len() == n {
                self.joint_box
                    .brake_in_window(&self.settings, arm_velocity, out);
            } else {
                out.fill(0.0);
            }
            return true;
        }
        let finite = |v: &[f64]| v.iter().all(|x| x.is_finite());
        let barriers_ok = (0..self.barrier_lower.len()).all(|r| {
            let l = self.barrier_lower[r];
            l == f64::NEG_INFINITY
                || (l.is_finite() && finite(&self.barrier_coeffs[r * n..(r + 1) * n]))
        });
        if !(finite(nominal)
            && finite(jac_x)
            && finite(jac_y)
            && finite(joints)
            && finite(arm_velocity)
            && barriers_ok)
        {
            self.brake_into(arm_velocity, out);
            return true;
        }
        false
    }

    /// Whether `nominal` (whose tip velocity is `target`) meets every row as
    /// it is: the tip-speed bound of this cycle, the barrier rows and the
    /// joint box. If not, counts which of them turned it down.
    fn fast_path_holds(&mut self, nominal: &[f64], target: (f64, f64)) -> bool {
        let (tx, ty) = target;
        let tip_ok = tx.abs() <= self.tip_bound && ty.abs() <= self.tip_bound;
        let barriers = BarrierRows {
            coeffs: &self.barrier_coeffs,
            lower: &self.barrier_lower,
        };
        let barrier_ok = (0..barriers.len()).all(|r| {
            let row = barriers.row(r);
            row.iter().zip(nominal).map(|(c, u)| c * u).sum::<f64>() >= barriers.lower[r]
        });
        let box_ok = self.joint_box.contains(nominal);
        if tip_ok && barrier_ok && box_ok {
            return true;
        }
        self.misses.joint_box += u64::from(!box_ok);
        self.misses.tip_speed += u64::from(!tip_ok);
        self.misses.barrier += u64::from(!barrier_ok);
        false
    }

    /// A row asking more than this cycle's box can give (a link inside its
    /// margin asked out at once) is lowered to the most the box gives, so
    /// that it alone never makes the QP infeasible.
    fn clip_barriers_to_box(&mut self) {
        let n = self.links;
        let (lo, hi) = (&self.joint_box.lo, &self.joint_box.hi);
        for r in 0..self.barrier_lower.len() {
            if self.barrier_lower[r] == f64::NEG_INFINITY {
                continue;
            }
            let row = &self.barrier_coeffs[r * n..(r + 1) * n];
            let most: f64 = (0..n).map(|j| (row[j] * lo[j]).max(row[j] * hi[j])).sum();
            if self.barrier_lower[r] > most {
                self.barrier_lower[r] = most;
            }
        }
    }

    /// Barrier row `row`'s slack c·u − lower at `u` (the bound as this
    /// cycle's box clipped it), and the scale to judge it by,
    /// 1 + |lower| + Σ|c_j·u_j|; `None` for a row not in use.
    pub fn barrier_slack(&self, row: usize, u: &[f64]) -> Option<(f64, f64)> {
        let n = self.links;
        let lower = *self.barrier_lower.get(row)?;
        if !lower.is_finite() || u.len() != n {
            return None;
        }
        let c = &self.barrier_coeffs[row * n..(row + 1) * n];
        let (mut dot, mut size) = (0.0, 0.0);
        for (cj, uj) in c.iter().zip(u) {
            dot += cj * uj;
            size += (cj * uj).abs();
        }
        Some((dot - lower, 1.0 + lower.abs() + size))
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
        &self.joint_box.lo
    }

    /// The joint box hi of the last cycle.
    pub fn bounds_hi(&self) -> &[f64] {
        &self.joint_box.hi
    }

    /// Status and iteration count of the last QP solve.
    pub fn last_status(&self) -> (SolverStatus, u32) {
        self.clarabel.last_status()
    }
}

/// What the tip term of one cycle needs from the nominal command and the
/// Jacobian: the tip velocity t = J·u the nominal asks for, σ_min(J), and the
/// largest tip speed per axis the joint box allows (S in the module doc).
struct TipTerms {
    target: (f64, f64),
    sigma_min: f64,
    reachable: f64,
}

impl TipTerms {
    fn of(nominal: &[f64], jac_x: &[f64], jac_y: &[f64], joint_box: &JointBox) -> Self {
        let n = nominal.len();
        let (lo, hi) = (&joint_box.lo, &joint_box.hi);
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
            .map(|j| (jac_x[j].abs() + jac_y[j].abs()) * lo[j].abs().max(hi[j].abs()))
            .sum();
        Self {
            target: (tx, ty),
            sigma_min,
            reachable,
        }
    }
}
