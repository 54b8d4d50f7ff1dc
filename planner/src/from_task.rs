//! A task's plan: with the task's own stages, or, for a task that gives
//! inspection points and no stages, with the stages the search finds.

use kinematics::Arm;
use scene::{ProfileName, Scene, TaskSpec};

use crate::plan::{Plan, PlanError};

impl Plan {
    /// Builds the plan for `arm`, with per-joint `speed_limits` (rad/s) sizing the
    /// stages that give no duration, and `profile` (if any) overriding the task's.
    /// A task with inspection points and no stages has its stages searched for.
    ///
    /// # Errors
    /// [`PlanError`] naming the stage and the reason.
    pub fn new(
        task: &TaskSpec,
        arm: Arm,
        speed_limits: &[f64],
        profile: Option<ProfileName>,
    ) -> Result<Self, PlanError> {
        let scene = Scene::new(task, arm)?;
        if task.stages.is_empty() && !task.inspect.is_empty() {
            let found = crate::search::find(task, &scene, speed_limits, profile)?;
            let mut plan = Self::with_stages(task, scene, speed_limits, profile, &found.stages)?;
            plan.search = Some(found.report);
            return Ok(plan);
        }
        Self::with_stages(task, scene, speed_limits, profile, &task.stages)
    }
}
