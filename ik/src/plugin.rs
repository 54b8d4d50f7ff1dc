//! The IK plugin API: implement [`IkPlugin`] and [`crate::node::run_plugin`]
//! makes it a complete IK process. The runtime does the rest: the ports, the
//! config handshake, task order, re-sends of a repeated window, the restart
//! from the measured joints after a gap, DONE, and the report.
//!
//! The built-in IKs ([`crate::PolygonIk`], [`crate::PinvIk`], [`crate::NnIk`]) are plugins;
//! `examples/custom_ik.rs` is a minimal one.

use crate::calculator::Setpoint;
use crate::error::IkError;
use crate::nn::NnIk;
use crate::solver::{PinvIk, PolygonIk};

/// An inverse kinematics the stack can run.
///
/// Both methods are called on the hot path and must not allocate; size any
/// workspace when the plugin is made.
pub trait IkPlugin {
    /// Name in logs and in the IK's report.
    const NAME: &'static str;
    /// `ReferenceHeader::solver` of every reference it sends (0 and 1 are
    /// the built-ins; see `docs/protocol.md`).
    const CODE: u32;

    /// Start again from the arm's measured joint angles, rad: before the
    /// first setpoint, and after a gap of more than `deadline_cycles`.
    fn reset(&mut self, measured_joints: &[f64]);

    /// Solves `setpoint`, `elapsed` seconds of task time after the last one
    /// solved (one period, or more after a gap), into q_ref (rad), q̇_ref
    /// (rad/s) and q̈_ref (rad/s²), each n long. Write every value. An error
    /// sends nothing for this cycle: safety brakes if errors go on.
    ///
    /// # Errors
    /// Any [`IkError`]; the runtime counts it and logs the first of a run.
    fn solve(
        &mut self,
        setpoint: &Setpoint,
        elapsed: f64,
        q: &mut [f64],
        qd: &mut [f64],
        qdd: &mut [f64],
    ) -> Result<(), IkError>;
}

impl IkPlugin for PolygonIk {
    const NAME: &'static str = "polygon";
    const CODE: u32 = 0;

    fn reset(&mut self, measured_joints: &[f64]) {
        self.reset_to(measured_joints);
    }

    /// Exact at each setpoint: the elapsed time does not enter.
    fn solve(
        &mut self,
        setpoint: &Setpoint,
        _elapsed: f64,
        q: &mut [f64],
        qd: &mut [f64],
        qdd: &mut [f64],
    ) -> Result<(), IkError> {
        self.solve_into(setpoint, q, qd, qdd)
    }
}

impl IkPlugin for PinvIk {
    const NAME: &'static str = "pinv";
    const CODE: u32 = 1;

    fn reset(&mut self, measured_joints: &[f64]) {
        self.reset_to(measured_joints);
    }

    fn solve(
        &mut self,
        setpoint: &Setpoint,
        elapsed: f64,
        q: &mut [f64],
        qd: &mut [f64],
        qdd: &mut [f64],
    ) -> Result<(), IkError> {
        self.solve_into(setpoint, elapsed, q, qd, qdd)
    }
}

impl IkPlugin for NnIk {
    const NAME: &'static str = "nn";
    const CODE: u32 = 2;

    fn reset(&mut self, measured_joints: &[f64]) {
        self.reset_to(measured_joints);
    }

    /// Open loop at each setpoint, like the polygon IK: the elapsed time does not enter.
    fn solve(
        &mut self,
        setpoint: &Setpoint,
        _elapsed: f64,
        q: &mut [f64],
        qd: &mut [f64],
        qdd: &mut [f64],
    ) -> Result<(), IkError> {
        self.solve_into(setpoint, q, qd, qdd)
    }
}
