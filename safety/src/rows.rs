//! The rows of a cycle's QP, apart from any solver.
//!
//! - [`JointBox`]: lo_i ≤ q̇_i ≤ hi_i, the velocity rows (eqs 30–32), the
//!   acceleration window around the arm's measured velocity and the
//!   joint-position rows merged into one interval per joint; and the filter's
//!   brake, the point of that box nearest rest.
//! - [`BoxQp`]: the box with the nominal command and the tip term.
//! - [`BarrierRows`]: the obstacle rows c_r·q̇ ≥ lower_r.
//! - [`TIP_ROWS`]: |ẋ_x|, |ẋ_y| ≤ s, the tip-speed (singularity) rows.

use crate::settings::{FilterError, FilterSettings};

/// Rows of the tip-speed (singularity) block: ±ẋ_x ≤ s, ±ẋ_y ≤ s.
pub const TIP_ROWS: usize = 4;

/// The box and the tip term of one cycle.
pub struct BoxQp<'a> {
    /// u, the nominal command.
    pub u: &'a [f64],
    /// The Jacobian's rows J_x, J_y.
    pub jx: &'a [f64],
    pub jy: &'a [f64],
    /// t = J·u, the tip velocity the nominal command asks for.
    pub target: (f64, f64),
    pub lo: &'a [f64],
    pub hi: &'a [f64],
    /// w ≥ 0; 0 drops the tip term (λ = 0).
    pub weight: f64,
}

/// The barrier rows c_r·q̇ ≥ lower_r (K×n coefficients, row-major; a lower
/// bound of −∞ marks an unused row).
pub struct BarrierRows<'a> {
    pub coeffs: &'a [f64],
    pub lower: &'a [f64],
}

impl BarrierRows<'_> {
    /// K, used or not.
    pub fn len(&self) -> usize {
        self.lower.len()
    }
    pub fn is_empty(&self) -> bool {
        self.lower.is_empty()
    }
    /// Row r's coefficients, n of them.
    pub fn row(&self, r: usize) -> &[f64] {
        let n = self.coeffs.len() / self.lower.len().max(1);
        &self.coeffs[r * n..(r + 1) * n]
    }
}

/// Per-joint limits and this cycle's box.
#[derive(Debug, Clone)]
pub struct JointBox {
    /// v_i, rad/s.
    pub velocity_limits: Vec<f64>,
    /// a_i, rad/s².
    pub acceleration_limits: Vec<f64>,
    /// q_min,i and q_max,i, rad (±∞: no bound), and the margin m kept inside them.
    position_min: Vec<f64>,
    position_max: Vec<f64>,
    position_margin: f64,
    /// This cycle's box.
    pub lo: Vec<f64>,
    pub hi: Vec<f64>,
}

impl JointBox {
    /// Velocity and acceleration rows only; checked by the filter's `new`.
    pub fn new(velocity_limits: &[f64], acceleration_limits: &[f64]) -> Self {
        let n = velocity_limits.len();
        Self {
            velocity_limits: velocity_limits.to_vec(),
            acceleration_limits: acceleration_limits.to_vec(),
            position_min: vec![f64::NEG_INFINITY; n],
            position_max: vec![f64::INFINITY; n],
            position_margin: 0.0,
            lo: vec![0.0; n],
            hi: vec![0.0; n],
        }
    }

    pub fn links(&self) -> usize {
        self.lo.len()
    }

    /// Adds joint-position rows `q_min + margin ≤ q + q̇·dt ≤ q_max − margin`.
    ///
    /// # Errors
    /// [`FilterError`] for wrong lengths, NaN, or a range without room for the margin.
    pub fn set_position_limits(
        &mut self,
        min: &[f64],
        max: &[f64],
        margin: f64,
    ) -> Result<(), FilterError> {
        let n = self.links();
        if min.len() != n || max.len() != n {
            return Err(FilterError::WrongLength {
                got: min.len().min(max.len()),
                links: n,
            });
        }
        if !(margin.is_finite() && margin >= 0.0) {
            return Err(FilterError::BadLimit {
                what: "position margin",
                joint: 0,
                value: margin,
            });
        }
        for j in 0..n {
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
        Ok(())
    }

    /// This cycle's box: velocity ∩ acceleration window around the measured
    /// `arm_velocity` ∩ position rows at `joints`. Where velocity and
    /// acceleration do not meet (a limit lowered under a moving joint), the
    /// window's edge nearest zero wins: braking as hard as allowed. Where the
    /// position rows cannot be met inside that, the nearest point of it wins.
    pub fn update(&mut self, settings: &FilterSettings, arm_velocity: &[f64], joints: &[f64]) {
        let dt = settings.period;
        let m = self.position_margin;
        for i in 0..self.links() {
            let v = self.velocity_limits[i];
            let a = self.acceleration_limits[i];
            let da = a * dt;
            let (mut lo, mut hi) = ((-v).max(arm_velocity[i] - da), v.min(arm_velocity[i] + da));
            if lo > hi {
                let brake = kinematics::braked(arm_velocity[i], da);
                (lo, hi) = (brake, brake);
            }
            let (low_room, high_room) = (
                joints[i] - (self.position_min[i] + m),
                self.position_max[i] - m - joints[i],
            );
            let plo = (-low_room / dt).max(-settings.stopping_speed(low_room, a));
            let phi = (high_room / dt).min(settings.stopping_speed(high_room, a));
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

    /// Whether every `command` value lies in this cycle's box.
    pub fn contains(&self, command: &[f64]) -> bool {
        command
            .iter()
            .zip(self.lo.iter().zip(&self.hi))
            .all(|(u, (lo, hi))| *u >= *lo && *u <= *hi)
    }

    /// Brake toward rest: the point nearest zero inside every box row at
    /// `joints` and `arm_velocity`. With either non-finite (or of the wrong
    /// length), inside the acceleration window alone (a NaN velocity counts as 0).
    pub fn brake_into(
        &mut self,
        settings: &FilterSettings,
        joints: &[f64],
        arm_velocity: &[f64],
        out: &mut [f64],
    ) {
        let n = self.links();
        let finite = |v: &[f64]| v.len() == n && v.iter().all(|x| x.is_finite());
        if finite(joints) && finite(arm_velocity) && out.len() == n {
            self.update(settings, arm_velocity, joints);
            for i in 0..n {
                out[i] = 0.0f64.clamp(self.lo[i], self.hi[i]);
            }
            return;
        }
        self.brake_in_window(settings, arm_velocity, out);
    }

    /// Toward rest by at most a_i·dt per joint ([`kinematics::braked`]).
    pub fn brake_in_window(
        &self,
        settings: &FilterSettings,
        arm_velocity: &[f64],
        out: &mut [f64],
    ) {
        let dt = settings.period;
        for i in 0..self.links().min(out.len()).min(arm_velocity.len()) {
            out[i] = kinematics::braked(arm_velocity[i], self.acceleration_limits[i] * dt);
        }
    }
}
