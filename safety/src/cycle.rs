//! One filter cycle apart from transport: the tracking law that turns a
//! joint reference into the nominal velocity, and the filter with its
//! barrier rows built from the stack's configuration. The `safety` process
//! and `polyarm replay` run the same code.

use bus::StackConfig;
use kinematics::Arm;
use nalgebra::Vector2;

use crate::barrier::Barriers;
use crate::filter::{FilterSettings, Outcome, SafetyFilter};

/// The filter, its barrier rows and its work arrays.
pub struct FilterCycle {
    pub filter: SafetyFilter,
    barriers: Barriers,
    obstacles: Vec<Vec<Vector2<f64>>>,
    arm: Arm,
    dt: f64,
    /// Feedback gain g of the tracking law.
    gain: f64,
    jx: Vec<f64>,
    jy: Vec<f64>,
    /// u, the nominal joint velocity.
    nominal: Vec<f64>,
}

impl FilterCycle {
    /// The filter `config` asks for, with barrier rows for `obstacles` (none: no rows).
    ///
    /// # Errors
    /// Position limits the config cannot give, or a [`crate::FilterError`]
    /// for limits or settings the filter refuses.
    pub fn new(
        config: &StackConfig,
        arm: Arm,
        obstacles: Vec<Vec<Vector2<f64>>>,
    ) -> anyhow::Result<Self> {
        let n = arm.links();
        let dt = config.period_s();
        let (qmin, qmax) = config.position_limits()?;
        let filter = SafetyFilter::new(
            &config.velocity_limits(),
            &config.acceleration_limits(),
            FilterSettings {
                singular_sigma: config.safety.singular_sigma,
                max_tip_speed: config.safety.max_tip_speed.unwrap_or(f64::INFINITY),
                // Without obstacles the QP carries no barrier rows at all.
                barrier_rows: if obstacles.is_empty() {
                    0
                } else {
                    config.safety.barrier_rows
                },
                active_set: config.safety.active_set,
                hold_cycles: config.deadline_cycles,
                ..FilterSettings::new(dt, config.safety.tip_weight)
            },
        )?
        .with_position_limits(&qmin, &qmax, config.limits.position_margin)?;
        Ok(FilterCycle {
            filter,
            barriers: Barriers::new(&arm, &config.safety),
            obstacles,
            arm,
            dt,
            gain: config.safety.feedback_gain,
            jx: vec![0.0; n],
            jy: vec![0.0; n],
            nominal: vec![0.0; n],
        })
    }

    /// Filters the reference `[q_ref | q̇_ref | q̈_ref]` into `out`: tracking
    /// against `q_own` (the state of the reference's task cycle),
    /// u = (1 − g)·q̄̇ + g·(q_ref − q)/dt, and every limit row against the
    /// newest state (`q_arm`, `qd_arm`), the one the command acts on.
    pub fn command(
        &mut self,
        reference: &[f64],
        q_own: &[f64],
        q_arm: &[f64],
        qd_arm: &[f64],
        out: &mut [f64],
    ) -> Outcome {
        let n = self.nominal.len();
        let (q_ref, qd_ref, qdd_ref) = (
            &reference[..n],
            &reference[n..2 * n],
            &reference[2 * n..3 * n],
        );
        for i in 0..n {
            let mean = qd_ref[i] - 0.5 * qdd_ref[i] * self.dt;
            self.nominal[i] =
                (1.0 - self.gain) * mean + self.gain * (q_ref[i] - q_own[i]) / self.dt;
        }
        self.arm.jacobian_into(q_arm, &mut self.jx, &mut self.jy);
        self.barriers.fill(q_arm, &self.obstacles, &mut self.filter);
        self.filter
            .filter_into(&self.nominal, &self.jx, &self.jy, q_arm, qd_arm, out)
    }

    pub fn has_obstacles(&self) -> bool {
        !self.obstacles.is_empty()
    }
}
