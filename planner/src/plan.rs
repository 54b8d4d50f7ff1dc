//! A task turned into timed stages in its scene, sampled into tip setpoints
//! with shape hints, and checked before anything moves.

use kinematics::{Arm, ShapeParams, Structure};
use nalgebra::Vector2;
use scene::{ProfileName, Scene, StageSpec, TaskSpec};
use serde::Serialize;

pub use crate::build::SPEED_MARGIN;
use crate::build::{Builder, Cursor};
use crate::error::stage_err;
pub use crate::error::PlanError;
pub use crate::motion_stage::MotionStage;
pub use crate::sample::PlanSample;

/// How close the planned tip must pass each inspection point, m.
pub const INSPECT_TOLERANCE_M: f64 = 1e-4;

/// The whole plan.
#[derive(Debug, Clone)]
pub struct Plan {
    pub task: String,
    /// The world it was planned in: arm, obstacles, start pose, inspection points.
    pub scene: Scene,
    pub stages: Vec<MotionStage>,
    /// End of the last stage, seconds.
    pub motion_s: f64,
    pub settle_s: f64,
    pub repeat: bool,
    /// Structure and shape at the end of the last stage.
    pub end_structure: Structure,
    pub end_params: ShapeParams,
    /// The stages as scripted (found by the search, or the task's own).
    pub stage_specs: Vec<StageSpec>,
    /// What the search did, when the stages were found by it.
    pub search: Option<SearchReport>,
}

/// What the search did, for the planner's report.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SearchReport {
    /// Configurations put in the queue (end pose clear).
    pub queued: usize,
    /// Stage motions sampled in full.
    pub checked: usize,
    /// Smallest clearance of the found stages (obstacles and self), m.
    pub min_clearance_m: f64,
    pub stages: usize,
}

impl Plan {
    /// [`Plan::new`] in a resolved `scene`, with `stages` in place of the task's
    /// own (no search).
    ///
    /// # Errors
    /// As [`Plan::new`].
    pub fn with_stages(
        task: &TaskSpec,
        scene: Scene,
        speed_limits: &[f64],
        profile: Option<ProfileName>,
        stage_specs: &[StageSpec],
    ) -> Result<Self, PlanError> {
        let n = scene.arm.links();
        let mut at = Cursor {
            structure: scene.start_structure,
            params: scene.start_params,
            t: 0.0,
        };
        let mut builder = Builder {
            scene: &scene,
            speed_limits,
            profile,
            task_profile: task.profile,
            scratch: vec![0.0; n],
        };
        let stages = stage_specs
            .iter()
            .enumerate()
            .map(|(i, spec)| builder.stage(i, spec, &mut at))
            .collect::<Result<Vec<_>, _>>()?;
        if task.repeat {
            let mut end_joints = vec![0.0; n];
            at.structure
                .joint_angles_into(&at.params, &mut end_joints)
                .map_err(|e| stage_err(stages.len().saturating_sub(1), "repeat", e))?;
            let gap = end_joints
                .iter()
                .zip(&scene.start_joints)
                .map(|(a, b)| (kinematics::unwrap_angle(*a, *b) - b).abs())
                .fold(0.0, f64::max);
            if gap > 1e-9 {
                return Err(PlanError::NotPeriodic { gap });
            }
        }
        Ok(Self {
            task: task.name.clone(),
            scene,
            stages,
            motion_s: at.t,
            settle_s: task.settle_s.max(0.0),
            repeat: task.repeat,
            end_structure: at.structure,
            end_params: at.params,
            stage_specs: stage_specs.to_vec(),
            search: None,
        })
    }

    pub fn arm(&self) -> &Arm {
        &self.scene.arm
    }

    /// Joint angles at t = 0.
    pub fn start_joints(&self) -> &[f64] {
        &self.scene.start_joints
    }

    /// Total planned time including the settle hold, seconds (∞ when repeating).
    pub fn duration_s(&self) -> f64 {
        if self.repeat {
            f64::INFINITY
        } else {
            self.motion_s + self.settle_s
        }
    }

    /// The plan at time t (clamped at the end; wrapped when repeating).
    ///
    /// # Errors
    /// [`PlanError::Stage`] at a velocity singularity of a structure change.
    pub fn sample(&self, t: f64) -> Result<PlanSample, PlanError> {
        let t = if self.repeat && self.motion_s > 0.0 {
            t.rem_euclid(self.motion_s)
        } else {
            t
        };
        let index = self
            .stages
            .iter()
            .rposition(|s| t >= s.start_s)
            .unwrap_or(0);
        match self.stages.get(index) {
            Some(stage) => stage.sample(&self.scene.arm, t - stage.start_s, index),
            None => {
                let (x, _, _) = self.scene.start_structure.tip_motion(
                    self.scene.arm.link_length(),
                    &self.scene.start_params,
                    &ShapeParams::default(),
                    &ShapeParams::default(),
                );
                Ok(PlanSample {
                    position: x,
                    velocity: Vector2::zeros(),
                    acceleration: Vector2::zeros(),
                    structure: self.scene.start_structure,
                    params: self.scene.start_params,
                    rates: ShapeParams::default(),
                    accelerations: ShapeParams::default(),
                    stage: 0,
                })
            }
        }
    }

    /// Joint angles of a sample, from its exact shape parameters.
    pub fn joints_into(
        sample: &PlanSample,
        joints: &mut [f64],
    ) -> Result<(), kinematics::ShapeError> {
        sample.structure.joint_angles_into(&sample.params, joints)
    }

    /// Samples the whole plan every `step_s` and returns the largest planned
    /// |q̇_i| / v_max,i, checking that every sample is solvable, clear of every
    /// obstacle and of the arm itself, and that the tip passes every inspection point.
    ///
    /// # Errors
    /// The first [`PlanError`] met.
    pub fn verify(&self, speed_limits: &[f64], step_s: f64) -> Result<f64, PlanError> {
        let n = self.scene.arm.links();
        let mut worst: f64 = 0.0;
        let mut qd = vec![0.0; n];
        let mut q = vec![0.0; n];
        let mut points = Vec::with_capacity(n + 1);
        let mut nearest = vec![f64::INFINITY; self.scene.inspect.len()];
        let mut last_tip: Option<Vector2<f64>> = None;
        // All-pairs self-collision is O(n²): every sample up to 64 links, then sparser.
        let self_every = (n / 64).max(1);
        let steps = (self.motion_s / step_s).ceil() as usize;
        for i in 0..=steps {
            let t = (i as f64 * step_s).min(self.motion_s);
            let s = self.sample(t)?;
            Self::joints_into(&s, &mut q).map_err(|e| stage_err(s.stage, "verify", e))?;
            self.scene.arm.joint_positions_into(&q, &mut points);
            if !self.scene.obstacles.is_empty() {
                let clearance = kinematics::collision::clearance(&points, &self.scene.obstacles);
                if clearance <= 0.0 {
                    return Err(PlanError::Collision {
                        t,
                        stage: s.stage,
                        clearance,
                    });
                }
            }
            if i % self_every == 0 || i == steps {
                if let Some((clearance, first, second)) =
                    kinematics::collision::closest_link_pair(&points)
                {
                    if clearance <= 0.0 {
                        return Err(PlanError::SelfCollision {
                            t,
                            stage: s.stage,
                            first: first + 1,
                            second: second + 1,
                            clearance,
                        });
                    }
                }
            }
            let tip = points.last().copied().unwrap_or_default();
            for (d, p) in nearest.iter_mut().zip(&self.scene.inspect) {
                let from = last_tip.unwrap_or(tip);
                let c = kinematics::collision::closest_on_segment(*p, from, tip);
                *d = d.min((c - p).norm());
            }
            last_tip = Some(tip);
            s.structure
                .joint_rates_into(&s.rates, &mut qd)
                .map_err(|e| stage_err(s.stage, "verify", e))?;
            for (v, lim) in qd.iter().zip(speed_limits) {
                worst = worst.max(v.abs() / lim);
            }
        }
        for (i, (d, p)) in nearest.iter().zip(&self.scene.inspect).enumerate() {
            if *d > INSPECT_TOLERANCE_M {
                return Err(PlanError::MissesInspection {
                    index: i + 1,
                    x: p.x,
                    y: p.y,
                    nearest: *d,
                    tolerance: INSPECT_TOLERANCE_M,
                });
            }
        }
        Ok(worst)
    }

    /// The task with the plan's stages written out, so a found sequence can be
    /// rerun (or edited) as a script and every process loads the same stages.
    pub fn scripted(&self, task: &TaskSpec) -> TaskSpec {
        let mut t = task.clone();
        t.stages = self.stage_specs.clone();
        t
    }
}
