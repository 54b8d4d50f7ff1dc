//! One filter cycle apart from transport: the tracking law that turns a
//! joint reference into the nominal velocity, the filter with its barrier
//! rows built from the stack's configuration, and the certificate its answer
//! must pass. The `safety` process and `polyarm replay` run the same code.

use config::StackConfig;
use kinematics::Arm;
use nalgebra::Vector2;

use crate::barrier::Barriers;
use crate::binding::Binding;
use crate::certify::{Breach, Certifier};
use crate::filter::{FilterSettings, Outcome, SafetyFilter};

/// Shares of the QP's answer, beside the brake, tried when the answer itself
/// is refused.
const BLEND_SHARES: [f64; 3] = [0.5, 0.25, 0.125];

/// The filter, its barrier rows and its work arrays.
pub struct FilterCycle {
    pub filter: SafetyFilter,
    barriers: Barriers,
    /// Every command passes it, or the drive's brake goes out instead.
    pub certifier: Certifier,
    /// Why the last refused command was refused.
    pub last_breach: Option<Breach>,
    /// Cycles filtered with at least one barrier row (a link within the
    /// activation distance of an obstacle).
    pub barrier_row_cycles: u64,
    /// The barrier rows that bound the last QP answer, and their links.
    pub binding: Binding,
    arm: Arm,
    dt: f64,
    /// Feedback gain g of the tracking law.
    gain: f64,
    jx: Vec<f64>,
    jy: Vec<f64>,
    /// u, the nominal joint velocity.
    nominal: Vec<f64>,
    brake: Vec<f64>,
    candidate: Vec<f64>,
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
                // Without obstacles and too few links to fold: no rows at all.
                barrier_rows: if Barriers::needs_rows(&arm, &obstacles) {
                    config.safety.barrier_rows
                } else {
                    0
                },
                active_set: config.safety.active_set,
                // The certificate judges every answer: a bounded elastic
                // answer beats a millisecond of Clarabel.
                elastic: true,
                hold_cycles: config.deadline_cycles(),
                ..FilterSettings::new(dt, config.safety.tip_weight)
            },
        )?
        .with_position_limits(&qmin, &qmax, config.limits.position_margin)?;
        let drive = kinematics::Drive::new(
            &config.acceleration_limits(),
            dt,
            config.arm.actuator_lag_s,
            config.deadline_cycles(),
        );
        let certifier = Certifier::new(
            arm,
            drive,
            &obstacles,
            config.safety.clearance_m,
            config.safety.self_clearance_m,
            &qmin,
            &qmax,
        )
        .with_budget(config.safety.certificate_budget);
        Ok(FilterCycle {
            filter,
            barriers: Barriers::new(&arm, &config.safety, &obstacles),
            certifier,
            last_breach: None,
            barrier_row_cycles: 0,
            binding: Binding::default(),
            arm,
            dt,
            gain: config.safety.feedback_gain,
            jx: vec![0.0; n],
            jy: vec![0.0; n],
            nominal: vec![0.0; n],
            brake: vec![0.0; n],
            candidate: vec![0.0; n],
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
        self.filter_own_nominal(q_arm, qd_arm, out)
    }

    /// Filters a given nominal velocity (no tracking law) and certifies it:
    /// what [`Self::command`] does after the tracking law.
    pub fn filter_nominal(
        &mut self,
        nominal: &[f64],
        q_arm: &[f64],
        qd_arm: &[f64],
        out: &mut [f64],
    ) -> Outcome {
        if !self.hold_nominal(nominal, qd_arm, out) {
            return Outcome::BadInput;
        }
        self.filter_own_nominal(q_arm, qd_arm, out)
    }

    /// Copies `nominal` in; of the wrong length, the brake goes to `out` instead.
    fn hold_nominal(&mut self, nominal: &[f64], qd_arm: &[f64], out: &mut [f64]) -> bool {
        if nominal.len() != self.nominal.len() {
            self.binding = Binding::default();
            self.filter.brake_into(qd_arm, out);
            return false;
        }
        self.nominal.copy_from_slice(nominal);
        true
    }

    fn filter_own_nominal(&mut self, q_arm: &[f64], qd_arm: &[f64], out: &mut [f64]) -> Outcome {
        let outcome = self.uncertified(q_arm, qd_arm, out);
        self.certified(outcome, q_arm, qd_arm, out)
    }

    /// The QP's answer to the held nominal *before* the certificate: never
    /// for an arm. The certification harness removes the certificate with it,
    /// to show that its checks then fail.
    #[doc(hidden)]
    pub fn uncertified_nominal(
        &mut self,
        nominal: &[f64],
        q_arm: &[f64],
        qd_arm: &[f64],
        out: &mut [f64],
    ) -> Outcome {
        if !self.hold_nominal(nominal, qd_arm, out) {
            return Outcome::BadInput;
        }
        self.uncertified(q_arm, qd_arm, out)
    }

    fn uncertified(&mut self, q_arm: &[f64], qd_arm: &[f64], out: &mut [f64]) -> Outcome {
        self.arm.jacobian_into(q_arm, &mut self.jx, &mut self.jy);
        self.barriers.fill(q_arm, &mut self.filter);
        self.barrier_row_cycles += u64::from(self.filter.barrier_rows_in_use() > 0);
        let outcome =
            self.filter
                .filter_into(&self.nominal, &self.jx, &self.jy, q_arm, qd_arm, out);
        self.binding
            .mark(outcome, &self.filter, &self.barriers, out);
        outcome
    }

    /// `out` if the certificate passes it at (`q_arm`, `qd_arm`), else the
    /// drive's brake, [`Outcome::Refused`]. A brake already is the brake.
    pub fn certified(
        &mut self,
        outcome: Outcome,
        q_arm: &[f64],
        qd_arm: &[f64],
        out: &mut [f64],
    ) -> Outcome {
        if outcome == Outcome::BadInput {
            return outcome;
        }
        self.certifier.begin_cycle();
        let Err(breach) = self.certifier.certify(q_arm, qd_arm, out) else {
            return outcome;
        };
        self.last_breach = Some(breach);
        // Between the answer and the brake (certified by induction): the
        // largest of a few steps back toward the brake that passes. Each is
        // inside the box, which is convex and holds both ends.
        self.filter.brake_into(qd_arm, &mut self.brake);
        self.candidate.copy_from_slice(out);
        for share in BLEND_SHARES {
            for i in 0..out.len() {
                out[i] = self.brake[i] + share * (self.candidate[i] - self.brake[i]);
            }
            if self.certifier.certify(q_arm, qd_arm, out).is_ok() {
                return Outcome::Blended;
            }
        }
        out.copy_from_slice(&self.brake);
        // The brake goes out: no row shaped it.
        self.binding = Binding::default();
        Outcome::Refused
    }
}

/// Whether an outcome sent the drive's brake (the command carries `flags::BRAKE`).
pub fn is_brake(outcome: Outcome) -> bool {
    matches!(outcome, Outcome::BadInput | Outcome::Refused)
}
