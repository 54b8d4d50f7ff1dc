//! Where the planner's setpoints come from: the task's plan, or the bench's
//! copy-forward floor.

use crate::plan::{Plan, PlanError, PlanSample};

/// A source of tip setpoints by task time.
pub trait Setpoints {
    /// The setpoint at task time `t_s`, s; `joints` are the arm's, as the
    /// newest state measured them.
    ///
    /// # Errors
    /// A plan that cannot be sampled there.
    fn at(&self, t_s: f64, joints: &[f64]) -> Result<PlanSample, PlanError>;

    /// The plan the arm's tip is tracked against, if any.
    fn tracked(&self) -> Option<&Plan>;
}

impl Setpoints for Plan {
    fn at(&self, t_s: f64, _: &[f64]) -> Result<PlanSample, PlanError> {
        self.sample(t_s)
    }

    fn tracked(&self) -> Option<&Plan> {
        Some(self)
    }
}

/// The bench's copy-forward floor: the plan's first sample, with the
/// state's first two joints as the tip position. It tracks nothing; the
/// input guard keeps it beside the floor's arm_sim.
#[derive(Debug, Clone, Copy)]
pub struct CopyForward {
    first: PlanSample,
}

impl CopyForward {
    /// The floor of `plan`.
    ///
    /// # Errors
    /// A plan that cannot be sampled at t = 0.
    pub fn new(plan: &Plan) -> Result<Self, PlanError> {
        Ok(CopyForward {
            first: plan.sample(0.0)?,
        })
    }
}

impl Setpoints for CopyForward {
    fn at(&self, _: f64, joints: &[f64]) -> Result<PlanSample, PlanError> {
        Ok(PlanSample {
            position: nalgebra::Vector2::new(joints[0], joints[1]),
            ..self.first
        })
    }

    fn tracked(&self) -> Option<&Plan> {
        None
    }
}
