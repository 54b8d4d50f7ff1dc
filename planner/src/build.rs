//! Stage specs turned into timed [`MotionStage`]s, one spec at a time, from the
//! scene's start pose: each stage starts where the one before ended.

use kinematics::{shortest_duration, Order, Profile, ShapeParams, Structure, StructureChange};
use nalgebra::Vector2;
use scene::{ProfileName, Scene, StageSpec};

use crate::error::{stage_err, PlanError};
use crate::motion_stage::{Motion, MotionStage};

/// Fraction of the joint velocity limit a stage without a given duration may use.
pub const SPEED_MARGIN: f64 = 0.9;
/// Shortest stage a derived duration may have, seconds.
const MIN_STAGE_S: f64 = 0.2;

/// Where the stages so far have left the arm.
pub(crate) struct Cursor {
    pub structure: Structure,
    pub params: ShapeParams,
    pub t: f64,
}

/// What every stage is built with.
pub(crate) struct Builder<'a> {
    pub scene: &'a Scene,
    pub speed_limits: &'a [f64],
    /// The run's profile override, then the task's default.
    pub profile: Option<ProfileName>,
    pub task_profile: ProfileName,
    pub scratch: Vec<f64>,
}

impl Builder<'_> {
    fn pick(&self, stage: &Option<ProfileName>) -> Profile {
        self.profile
            .or(*stage)
            .unwrap_or(self.task_profile)
            .profile()
    }

    fn line_to(
        &self,
        at: &Cursor,
        target: Vector2<f64>,
    ) -> Result<(Motion, ShapeParams), kinematics::ShapeError> {
        let l = self.scene.arm.link_length();
        let from = at.structure.tip(l, &at.params);
        let end = at.structure.inverse(l, target, at.params.line_angle)?;
        let motion = Motion::Line {
            structure: at.structure,
            line_angle: at.params.line_angle,
            from,
            delta: target - from,
        };
        Ok((motion, end))
    }

    /// Stage `i` from `spec`, starting at `at`, which it advances to its end.
    pub fn stage(
        &mut self,
        i: usize,
        spec: &StageSpec,
        at: &mut Cursor,
    ) -> Result<MotionStage, PlanError> {
        let (motion, given, profile, end_structure, end_params) = self.motion(i, spec, at)?;
        let kind = motion.kind();
        let mut stage = MotionStage {
            start_s: at.t,
            duration_s: 1.0,
            profile,
            end_structure,
            motion,
        };
        let duration = match given {
            Some(d) if d.is_finite() && d > 0.0 => d,
            Some(d) => return Err(stage_err(i, kind, format!("duration {d} s must be > 0"))),
            None => {
                let needed = match &stage.motion {
                    // Eq 32 made exact: joints are affine in the shape parameters.
                    Motion::Shape {
                        structure, delta, ..
                    } => shortest_duration(
                        structure,
                        delta,
                        profile,
                        self.speed_limits,
                        &mut self.scratch,
                    ),
                    _ => stage.peak_speed_ratio(
                        &self.scene.arm,
                        self.speed_limits,
                        &mut self.scratch,
                    )?,
                };
                ((needed / SPEED_MARGIN / 0.01).ceil() * 0.01).max(MIN_STAGE_S)
            }
        };
        stage.duration_s = duration;
        at.t += duration;
        at.structure = end_structure;
        at.params = end_params;
        Ok(stage)
    }

    /// The motion of `spec` from `at`: with its given duration, profile, and end.
    fn motion(&self, i: usize, spec: &StageSpec, at: &Cursor) -> Result<PlannedMotion, PlanError> {
        let (structure, params) = (at.structure, at.params);
        Ok(match spec {
            StageSpec::Shape {
                extension,
                rotation,
                line_angle,
                duration,
                profile,
            } => {
                let to = ShapeParams::new(
                    extension.unwrap_or(params.extension),
                    rotation.unwrap_or(params.rotation),
                    line_angle.unwrap_or(params.line_angle),
                );
                let motion = shape_to(i, at, to)?;
                (motion, *duration, self.pick(profile), structure, to)
            }
            StageSpec::Grow { duration, profile }
            | StageSpec::Shrink {
                duration, profile, ..
            } => {
                let change = self.structure_change(i, spec, at)?;
                let (s, p_end) = (change.to_structure(), change.to_params());
                (
                    Motion::Change { change },
                    *duration,
                    self.pick(profile),
                    s,
                    p_end,
                )
            }
            StageSpec::Line {
                target,
                duration,
                profile,
            } => {
                let (motion, end) = self
                    .line_to(at, self.scene.point(*target))
                    .map_err(|e| stage_err(i, "line", e))?;
                (motion, *duration, self.pick(profile), structure, end)
            }
            StageSpec::Home { duration, profile } => {
                let (motion, end) = self
                    .line_to(at, self.scene.start_tip())
                    .map_err(|e| stage_err(i, "home", e))?;
                (motion, *duration, self.pick(profile), structure, end)
            }
            StageSpec::Circle {
                centre,
                radius,
                start_angle,
                turn,
                duration,
                profile,
            } => {
                let (motion, end) = self.circle(i, at, *centre, *radius, *start_angle, *turn)?;
                (motion, *duration, self.pick(profile), structure, end)
            }
            StageSpec::Hold { duration } => (
                Motion::Hold { structure, params },
                Some(*duration),
                Profile::Sinusoid,
                structure,
                params,
            ),
        })
    }

    /// The structure change of a grow or shrink `spec` from `at`; a shrink's
    /// `line_angle` and `line_first` are only for a pure arc.
    fn structure_change(
        &self,
        i: usize,
        spec: &StageSpec,
        at: &Cursor,
    ) -> Result<StructureChange, PlanError> {
        let (structure, params) = (at.structure, at.params);
        let l = self.scene.arm.link_length();
        let grow = matches!(spec, StageSpec::Grow { .. });
        let kind = if grow { "grow" } else { "shrink" };
        let mut from = params;
        let mut order = Order::ArcFirst;
        if let StageSpec::Shrink {
            line_angle,
            line_first,
            ..
        } = spec
        {
            if structure.line_links() > 0 && (line_angle.is_some() || *line_first) {
                return Err(stage_err(
                    i,
                    kind,
                    format!("line_angle and line_first are only for shrinking a pure arc; {structure} has its own"),
                ));
            }
            if let Some(a) = line_angle {
                if !a.is_finite() {
                    return Err(stage_err(i, kind, format!("line_angle {a} is not finite")));
                }
                from.line_angle = *a;
            }
            if *line_first {
                order = Order::LineFirst;
            }
        }
        if grow {
            StructureChange::grow(l, structure, from)
        } else {
            StructureChange::shrink_to(l, structure, from, order)
        }
        .map_err(|e| stage_err(i, kind, e))
    }

    /// The tip's circle about `centre` (task units) from `start_angle`
    /// through `turn`, which must start where the tip is; and its end shape.
    fn circle(
        &self,
        i: usize,
        at: &Cursor,
        centre: [f64; 2],
        radius: f64,
        start_angle: f64,
        turn: f64,
    ) -> Result<(Motion, ShapeParams), PlanError> {
        let (structure, params) = (at.structure, at.params);
        let l = self.scene.arm.link_length();
        let centre = self.scene.point(centre);
        let radius = radius * self.scene.metres_per_unit;
        let begin = centre + radius * Vector2::new(start_angle.cos(), start_angle.sin());
        let here = structure.tip(l, &params);
        if (begin - here).norm() > 1e-9 * self.scene.arm.reach() {
            return Err(stage_err(
                i,
                "circle",
                format!(
                    "starts at ({:.6}, {:.6}) but the tip is at ({:.6}, {:.6})",
                    begin.x, begin.y, here.x, here.y
                ),
            ));
        }
        let a = start_angle + turn;
        let end_tip = centre + radius * Vector2::new(a.cos(), a.sin());
        let end = structure
            .inverse(l, end_tip, params.line_angle)
            .map_err(|e| stage_err(i, "circle", e))?;
        let motion = Motion::Circle {
            structure,
            line_angle: params.line_angle,
            centre,
            radius,
            start_angle,
            turn,
        };
        Ok((motion, end))
    }
}

/// A spec's motion from a cursor: the motion, the duration the spec gives
/// (if any), its profile, and the structure and shape it ends in.
type PlannedMotion = (Motion, Option<f64>, Profile, Structure, ShapeParams);

/// The shape stage from `at` to the shape parameters `to`, if `at`'s structure allows them.
fn shape_to(i: usize, at: &Cursor, to: ShapeParams) -> Result<Motion, PlanError> {
    let (structure, params) = (at.structure, at.params);
    structure
        .check_params(&to)
        .map_err(|e| stage_err(i, "shape", e))?;
    let delta = ShapeParams::new(
        to.extension - params.extension,
        to.rotation - params.rotation,
        to.line_angle - params.line_angle,
    );
    Ok(Motion::Shape {
        structure,
        from: params,
        delta,
    })
}
