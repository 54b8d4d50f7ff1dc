//! The plan at one instant: the tip setpoint and the shape that makes it,
//! as a stage samples it and the planner publishes it.

use kinematics::{ShapeParams, Structure};
use nalgebra::Vector2;

/// One planned instant: what the planner publishes.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlanSample {
    pub position: Vector2<f64>,
    pub velocity: Vector2<f64>,
    pub acceleration: Vector2<f64>,
    pub structure: Structure,
    /// Exact shape parameters, rates and accelerations (incl. θ_rk and bend).
    pub params: ShapeParams,
    pub rates: ShapeParams,
    pub accelerations: ShapeParams,
    pub stage: usize,
}
