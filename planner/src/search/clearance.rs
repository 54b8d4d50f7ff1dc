//! Clearance of one pose and of the motion of the stages that lead to a
//! configuration.

use kinematics::{collision, ShapeParams, Structure};
use nalgebra::Vector2;
use scene::{Scene, StageSpec, StartSpec, TaskSpec, Units};

use super::Searcher;
use crate::plan::Plan;

/// Samples per stage when a motion is checked.
const SAMPLES_PER_STAGE: usize = 40;

impl Searcher<'_> {
    /// min(obstacle clearance, self clearance) of one pose; −∞ if it has no joints.
    pub(super) fn pose_clearance(&mut self, structure: Structure, params: &ShapeParams) -> f64 {
        if structure
            .joint_angles_into(params, &mut self.joints)
            .is_err()
        {
            return f64::NEG_INFINITY;
        }
        self.arm
            .joint_positions_into(&self.joints, &mut self.points);
        let obstacles = collision::clearance(&self.points, &self.obstacles);
        obstacles.min(collision::self_clearance(&self.points))
    }

    /// The pose of `structure` with its tip at `tip` (θ_rk = `line_angle`) and its clearance.
    pub(super) fn pose_at(
        &mut self,
        structure: Structure,
        tip: Vector2<f64>,
        line_angle: f64,
    ) -> Option<(ShapeParams, f64)> {
        let params = structure.inverse(self.l(), tip, line_angle).ok()?;
        let c = self.pose_clearance(structure, &params);
        Some((params, c))
    }

    /// Samples the stages `path[path.len() − pending ..]` from `from`; the end state
    /// and the smallest clearance if every sample keeps `clearance`.
    pub(super) fn check(
        &mut self,
        (structure, params): (Structure, ShapeParams),
        stages: &[StageSpec],
    ) -> Option<(Structure, ShapeParams, f64)> {
        self.checked += 1;
        let sub = TaskSpec {
            name: "search".into(),
            description: String::new(),
            links: None,
            link_length: None,
            units: Units::M,
            profile: self.task.profile,
            repeat: false,
            settle_s: 0.0,
            start: StartSpec {
                structure: structure.to_string(),
                extension: Some(params.extension),
                rotation: Some(params.rotation),
                line_angle: params.line_angle,
                tip: None,
            },
            stages: stages.to_vec(),
            obstacles: Vec::new(),
            inspect: Vec::new(),
            search: Default::default(),
        };
        let from = Scene::new(&sub, self.arm).ok()?;
        let plan = Plan::with_stages(&sub, from, self.limits, self.profile, stages).ok()?;
        let mut worst = f64::INFINITY;
        for stage in &plan.stages {
            for i in 0..=SAMPLES_PER_STAGE {
                let t = stage.start_s + stage.duration_s * i as f64 / SAMPLES_PER_STAGE as f64;
                let sample = plan.sample(t).ok()?;
                let c = self.pose_clearance(sample.structure, &sample.params);
                if c < self.clearance {
                    return None;
                }
                worst = worst.min(c);
            }
        }
        Some((plan.end_structure, plan.end_params, worst))
    }
}
