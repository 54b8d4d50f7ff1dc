//! The two IK solvers, with no transport: the exact polygon inverse and the
//! pseudo-inverse baseline. Both write caller-owned buffers sized once in `new`.

use config::IkSolver;
use kinematics::{Arm, Damping, PositionSettings, PseudoInverse, ShapeParams, Structure};
use nalgebra::Vector2;
use serde::Serialize;

use crate::calculator::{calculator, fits, Setpoint};
use crate::error::IkError;

/// One solved target.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Solution {
    /// Structure of the polygon solution; `None` for the pseudo-inverse, which has none.
    pub structure: Option<String>,
    pub solver: &'static str,
    /// α, null for pinv.
    pub alpha: Option<f64>,
    /// θ_rm in rad, null for pinv.
    pub theta_rm: Option<f64>,
    /// θ_rk in rad, null for pinv or k = 0.
    pub theta_rk: Option<f64>,
    /// The n relative joint angles, rad.
    pub joints: Vec<f64>,
    /// Tip [x, y] from forward kinematics of `joints`, m.
    pub tip: [f64; 2],
    /// |tip − target|, m.
    pub error: f64,
    /// Pseudo-inverse iterations (0 for polygon).
    pub iterations: u32,
    /// False when the pseudo-inverse stopped at its iteration cap.
    pub converged: bool,
}

/// Solves one target from rest. The pseudo-inverse starts from the half-2n-gon
/// P_n with α = 0 (well away from the straight singularity); the network is
/// the built-in one for the arm's n.
///
/// # Errors
/// [`IkError`] on unreachable or non-finite targets or a structure that does not fit.
pub fn solve_once(
    arm: &Arm,
    kind: IkSolver,
    structure: &Structure,
    target: Vector2<f64>,
    line_angle: f64,
) -> Result<Solution, IkError> {
    let n = arm.links();
    let mut joints = vec![0.0; n];
    let fit = |s: &Structure| {
        s.check_fits(n).map_err(|_| IkError::StructureMismatch {
            structure: s.to_string(),
            links: s.links(),
            arm_links: n,
        })
    };
    let (solution_shape, iterations, converged) = match kind {
        IkSolver::Polygon => {
            fit(structure)?;
            let p = structure.inverse(arm.link_length(), target, line_angle)?;
            structure.joint_angles_into(&p, &mut joints)?;
            (Some(p), 0, true)
        }
        IkSolver::Nn => {
            fit(structure)?;
            let nn = crate::nn::NnIk::new(arm, crate::nn::Network::built_in(n)?)?;
            let p = nn.shape(structure, target, line_angle, 0.0)?;
            structure.joint_angles_into(&p, &mut joints)?;
            (Some(p), 0, true)
        }
        IkSolver::Pinv => {
            let start = Structure::arc(n, false).map_err(|_| IkError::StructureMismatch {
                structure: format!("P{n}"),
                links: n,
                arm_links: n,
            })?;
            start.joint_angles_into(&ShapeParams::default(), &mut joints)?;
            let mut pinv = PseudoInverse::new(*arm, Damping::for_link_length(arm.link_length()));
            let mut scratch = vec![0.0; n];
            let out = pinv.solve_position_into(
                target,
                &PositionSettings::default(),
                &mut joints,
                &mut scratch,
            )?;
            (None, out.iterations, out.converged)
        }
    };
    let tip = arm.tip(&joints);
    Ok(Solution {
        structure: solution_shape.map(|_| structure.to_string()),
        solver: kind.name(),
        alpha: solution_shape.map(|p| p.extension),
        theta_rm: solution_shape.map(|p| p.rotation),
        theta_rk: solution_shape
            .filter(|_| structure.line_links() > 0)
            .map(|p| p.line_angle),
        joints,
        tip: [tip.x, tip.y],
        error: (tip - target).norm(),
        iterations,
        converged,
    })
}

/// The polygon IK at one cycle: tip setpoint (+ shape hint) → q, q̇, q̈.
#[derive(Debug, Clone)]
pub struct PolygonIk {
    link_length: f64,
    previous: Vec<f64>,
}

impl PolygonIk {
    pub fn new(arm: &Arm) -> Self {
        Self {
            link_length: arm.link_length(),
            previous: vec![0.0; arm.links()],
        }
    }

    /// Continue from the arm's measured joints (at launch or after a swap).
    pub fn reset_to(&mut self, joints: &[f64]) {
        self.previous.copy_from_slice(joints);
    }

    /// Writes q_ref, q̇_ref, q̈_ref. At a velocity singularity (straight arc or
    /// zero chord) rates are zero: the position is still exact.
    ///
    /// # Errors
    /// [`IkError`] for unreachable or non-finite setpoints, or wrong buffer lengths.
    pub fn solve_into(
        &mut self,
        sp: &Setpoint,
        q: &mut [f64],
        qd: &mut [f64],
        qdd: &mut [f64],
    ) -> Result<(), IkError> {
        let s = &sp.structure;
        fits(s, q.len())?;
        let p = s.inverse_bent(
            self.link_length,
            sp.position,
            sp.line.line_angle,
            sp.line.bend,
        )?;
        calculator(sp, self.link_length, &p, &mut self.previous, q, qd, qdd)
    }
}

/// The pseudo-inverse IK at one cycle. It keeps its own reference q_ref and moves
/// it by up to two Newton steps `Δq = J⁺·(x − f(q_ref))` onto the setpoint, then
/// sets `q̇_ref = J⁺·ẋ` (eq 4, damped near singularities) and q̈_ref by difference.
#[derive(Debug, Clone)]
pub struct PinvIk {
    arm: Arm,
    pinv: PseudoInverse,
    reference: Vec<f64>,
    velocity: Vec<f64>,
    step: Vec<f64>,
    fresh: bool,
}

/// Position residual below which a further Newton step is skipped, in metres.
const PINV_TOLERANCE: f64 = 1e-13;

impl PinvIk {
    pub fn new(arm: &Arm) -> Self {
        Self {
            arm: *arm,
            pinv: PseudoInverse::new(*arm, Damping::for_link_length(arm.link_length())),
            reference: vec![0.0; arm.links()],
            velocity: vec![0.0; arm.links()],
            step: vec![0.0; arm.links()],
            fresh: true,
        }
    }

    /// Start from the arm's measured joints (at launch or after a swap).
    pub fn reset_to(&mut self, joints: &[f64]) {
        self.reference.copy_from_slice(joints);
        self.velocity.fill(0.0);
        self.fresh = true;
    }

    /// One cycle of length `dt` toward `sp` (the shape hint is ignored).
    ///
    /// # Errors
    /// [`IkError::Pinv`] on non-finite input, wrong lengths or a singular, undamped J.
    pub fn solve_into(
        &mut self,
        sp: &Setpoint,
        dt: f64,
        q: &mut [f64],
        qd: &mut [f64],
        qdd: &mut [f64],
    ) -> Result<(), IkError> {
        for _ in 0..2 {
            let error = sp.position - self.arm.tip(&self.reference);
            if error.norm() <= PINV_TOLERANCE {
                break;
            }
            self.pinv
                .velocity_into(&self.reference, error, &mut self.step)?;
            for (r, d) in self.reference.iter_mut().zip(&self.step) {
                *r += d;
            }
        }
        self.pinv.velocity_into(&self.reference, sp.velocity, qd)?;
        for i in 0..qd.len() {
            qdd[i] = if self.fresh {
                0.0
            } else {
                (qd[i] - self.velocity[i]) / dt
            };
        }
        self.velocity.copy_from_slice(qd);
        self.fresh = false;
        q.copy_from_slice(&self.reference);
        Ok(())
    }
}
