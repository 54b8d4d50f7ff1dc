//! What every shape inverse shares: the tip setpoint it solves, the check
//! that a structure fits the arm, and the "calculator" after an inverse
//! (joints of the shape, and their rates and accelerations).

use kinematics::{unwrap_angle, ShapeError, ShapeParams, Structure};
use nalgebra::Vector2;

use crate::error::IkError;

/// A tip setpoint with its shape hint, as the planner sends it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Setpoint {
    pub position: Vector2<f64>,
    pub velocity: Vector2<f64>,
    pub acceleration: Vector2<f64>,
    pub structure: Structure,
    /// θ_rk and bend (`line_angle`, `bend`), with their rates and accelerations.
    pub line: ShapeParams,
    pub line_rates: ShapeParams,
    pub line_accelerations: ShapeParams,
}

/// Keeps each joint within π of its previous value: the inverse returns θ_rm in
/// (−π, π], and a 2π jump would be a full turn of a real joint.
fn unwrap_against(q: &mut [f64], previous: &[f64]) {
    for (a, &b) in q.iter_mut().zip(previous) {
        *a = unwrap_angle(*a, b);
    }
}

/// [`IkError::StructureMismatch`] unless `structure` has `links` links.
pub(crate) fn fits(structure: &Structure, links: usize) -> Result<(), IkError> {
    if structure.links() != links {
        return Err(IkError::StructureMismatch {
            structure: structure.to_string(),
            links: structure.links(),
            arm_links: links,
        });
    }
    Ok(())
}

/// The calculator after an inverse (eqs 6–7, 34–35): joints of shape `p`
/// kept within π of `previous`, and rates and accelerations from the tip's
/// velocity and acceleration at that shape (zero at a velocity singularity);
/// `previous` becomes q.
pub(crate) fn calculator(
    sp: &Setpoint,
    link_length: f64,
    p: &ShapeParams,
    previous: &mut [f64],
    q: &mut [f64],
    qd: &mut [f64],
    qdd: &mut [f64],
) -> Result<(), IkError> {
    let s = &sp.structure;
    s.joint_angles_into(p, q)?;
    unwrap_against(q, previous);
    match s.inverse_rates(
        link_length,
        p,
        sp.velocity,
        sp.acceleration,
        &sp.line_rates,
        &sp.line_accelerations,
    ) {
        Ok((rates, accs)) => {
            s.joint_rates_into(&rates, qd)?;
            s.joint_rates_into(&accs, qdd)?;
        }
        Err(ShapeError::Singular { .. }) => {
            qd.fill(0.0);
            qdd.fill(0.0);
        }
        Err(e) => return Err(e.into()),
    }
    previous.copy_from_slice(q);
    Ok(())
}
