//! A task turned into timed stages, each sampled into tip setpoints with shape hints.

use kinematics::{shortest_duration, Arm, Profile, ShapeParams, Structure, StructureChange};
use nalgebra::Vector2;
use thiserror::Error;

use crate::task::{ProfileName, StageSpec, TaskSpec, Units};

/// Fraction of the joint velocity limit a stage without a given duration may use.
pub const SPEED_MARGIN: f64 = 0.9;
/// Shortest stage a derived duration may have, seconds.
const MIN_STAGE_S: f64 = 0.2;

/// Why a plan could not be made or would not be safe to run.
#[derive(Debug, Clone, PartialEq, Error)]
#[non_exhaustive]
pub enum PlanError {
    #[error("task {task} is written for {want} links, the stack has {have}")]
    LinkCount {
        task: String,
        want: usize,
        have: usize,
    },
    #[error("stage {stage} ({kind}): {reason}")]
    Stage {
        stage: usize,
        kind: &'static str,
        reason: String,
    },
    #[error("start: {reason}")]
    Start { reason: String },
    #[error("task repeats, but its last stage ends {gap:.3e} rad away from its start")]
    NotPeriodic { gap: f64 },
    #[error("obstacle {index}: {reason}")]
    Obstacle { index: usize, reason: String },
    #[error(
        "the plan hits an obstacle at t = {t:.3} s (stage {stage}): clearance {clearance:.4} m"
    )]
    Collision {
        t: f64,
        stage: usize,
        clearance: f64,
    },
    #[error("the plan folds the arm onto itself at t = {t:.3} s (stage {stage}): links {first} and {second} are {clearance:.4} m apart")]
    SelfCollision {
        t: f64,
        stage: usize,
        first: usize,
        second: usize,
        clearance: f64,
    },
    #[error("the stages never bring the tip within {tolerance:.0e} m of inspection point {index} ({x:.3}, {y:.3}): nearest {nearest:.4} m")]
    MissesInspection {
        index: usize,
        x: f64,
        y: f64,
        nearest: f64,
        tolerance: f64,
    },
    #[error("inspection point {index} is not a finite [x, y]")]
    BadInspection { index: usize },
    #[error(transparent)]
    Search(#[from] crate::search::SearchError),
}

/// How close the planned tip must pass each inspection point, m.
pub const INSPECT_TOLERANCE_M: f64 = 1e-4;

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

#[derive(Debug, Clone)]
enum Motion {
    Shape {
        structure: Structure,
        from: ShapeParams,
        delta: ShapeParams,
    },
    Change {
        change: StructureChange,
    },
    Line {
        structure: Structure,
        line_angle: f64,
        from: Vector2<f64>,
        delta: Vector2<f64>,
    },
    Circle {
        structure: Structure,
        line_angle: f64,
        centre: Vector2<f64>,
        radius: f64,
        start_angle: f64,
        turn: f64,
    },
    Hold {
        structure: Structure,
        params: ShapeParams,
    },
}

impl Motion {
    fn kind(&self) -> &'static str {
        match self {
            Motion::Shape { .. } => "shape",
            Motion::Change { .. } => "change",
            Motion::Line { .. } => "line",
            Motion::Circle { .. } => "circle",
            Motion::Hold { .. } => "hold",
        }
    }
}

/// A stage with its timing.
#[derive(Debug, Clone)]
pub struct Stage {
    pub start_s: f64,
    pub duration_s: f64,
    pub profile: Profile,
    /// Structure at the stage's end.
    pub end_structure: Structure,
    motion: Motion,
}

impl Stage {
    pub fn kind(&self) -> &'static str {
        self.motion.kind()
    }

    /// What the stage does, in the paper's words: rotate, extend, shape, grow,
    /// shrink, line, circle or hold.
    pub fn label(&self) -> &'static str {
        match &self.motion {
            Motion::Shape { delta, .. } => {
                let moves = |x: f64| x.abs() > 1e-12;
                match (
                    moves(delta.extension),
                    moves(delta.rotation),
                    moves(delta.line_angle),
                ) {
                    (false, true, false) => "rotate",
                    (true, false, false) => "extend",
                    _ => "shape",
                }
            }
            Motion::Change { change } => {
                if change.to_structure().arc_links() > change.from_structure().arc_links() {
                    "grow"
                } else {
                    "shrink"
                }
            }
            other => other.kind(),
        }
    }
}

/// The whole plan.
#[derive(Debug, Clone)]
pub struct Plan {
    pub task: String,
    arm: Arm,
    start_structure: Structure,
    start_params: ShapeParams,
    start_joints: Vec<f64>,
    pub stages: Vec<Stage>,
    /// End of the last stage, seconds.
    pub motion_s: f64,
    pub settle_s: f64,
    pub repeat: bool,
    /// Obstacle polylines in metres.
    pub obstacles: Vec<Vec<Vector2<f64>>>,
    /// Inspection points in metres.
    pub inspect: Vec<Vector2<f64>>,
    /// Structure and shape at the end of the last stage.
    pub end_structure: Structure,
    pub end_params: ShapeParams,
    /// The stages as scripted (found by the search, or the task's own).
    pub stage_specs: Vec<StageSpec>,
    /// What the search did, when the stages were found by it.
    pub search: Option<crate::search::SearchReport>,
}

fn stage_err(stage: usize, kind: &'static str, reason: impl ToString) -> PlanError {
    PlanError::Stage {
        stage,
        kind,
        reason: reason.to_string(),
    }
}

fn parse_structure(text: &str, links: usize) -> Result<Structure, String> {
    let s: Structure = if text.eq_ignore_ascii_case("pn") {
        Structure::arc(links, false).map_err(|e| e.to_string())?
    } else {
        text.parse()
            .map_err(|e: kinematics::StructureError| e.to_string())?
    };
    s.check_fits(links).map_err(|e| e.to_string())?;
    Ok(s)
}

impl Plan {
    /// Builds the plan for `arm`, with per-joint `speed_limits` (rad/s) sizing the
    /// stages that give no duration, and `profile` (if any) overriding the task's.
    ///
    /// # Errors
    /// [`PlanError`] naming the stage and the reason.
    pub fn new(
        task: &TaskSpec,
        arm: Arm,
        speed_limits: &[f64],
        profile: Option<ProfileName>,
    ) -> Result<Self, PlanError> {
        if task.stages.is_empty() && !task.inspect.is_empty() {
            let found = crate::search::find(task, arm, speed_limits, profile)?;
            let mut plan = Self::with_stages(task, arm, speed_limits, profile, &found.stages)?;
            plan.search = Some(found.report);
            return Ok(plan);
        }
        Self::with_stages(task, arm, speed_limits, profile, &task.stages)
    }

    /// [`Plan::new`] with `stages` in place of the task's own (no search).
    ///
    /// # Errors
    /// As [`Plan::new`].
    pub fn with_stages(
        task: &TaskSpec,
        arm: Arm,
        speed_limits: &[f64],
        profile: Option<ProfileName>,
        stage_specs: &[StageSpec],
    ) -> Result<Self, PlanError> {
        let n = arm.links();
        let l = arm.link_length();
        if let Some(want) = task.links {
            if want != n {
                return Err(PlanError::LinkCount {
                    task: task.name.clone(),
                    want,
                    have: n,
                });
            }
        }
        let scale = match task.units {
            Units::M => 1.0,
            Units::Reach => arm.reach(),
        };
        let point = |p: [f64; 2]| Vector2::new(p[0], p[1]) * scale;
        let start_structure = parse_structure(&task.start.structure, n)
            .map_err(|reason| PlanError::Start { reason })?;
        let start_params = match (task.start.tip, task.start.extension, task.start.rotation) {
            (Some(tip), None, None) => start_structure
                .inverse(l, point(tip), task.start.line_angle)
                .map_err(|e| PlanError::Start {
                    reason: e.to_string(),
                })?,
            (None, Some(extension), rotation) => {
                let p = ShapeParams::new(extension, rotation.unwrap_or(0.0), task.start.line_angle);
                start_structure
                    .check_params(&p)
                    .map_err(|e| PlanError::Start {
                        reason: e.to_string(),
                    })?;
                p
            }
            _ => {
                return Err(PlanError::Start {
                    reason: "give either tip = [x, y] or extension (+ rotation)".into(),
                })
            }
        };
        let mut start_joints = vec![0.0; n];
        start_structure
            .joint_angles_into(&start_params, &mut start_joints)
            .map_err(|e| PlanError::Start {
                reason: e.to_string(),
            })?;

        let mut stages = Vec::new();
        let mut structure = start_structure;
        let mut params = start_params;
        let mut t = 0.0;
        let mut scratch = vec![0.0; n];
        for (i, spec) in stage_specs.iter().enumerate() {
            let pick = |p: &Option<ProfileName>| profile.or(*p).unwrap_or(task.profile).profile();
            let line_to = |target: Vector2<f64>| {
                let from = structure.tip(l, &params);
                let end = structure.inverse(l, target, params.line_angle)?;
                let motion = Motion::Line {
                    structure,
                    line_angle: params.line_angle,
                    from,
                    delta: target - from,
                };
                Ok::<_, kinematics::ShapeError>((motion, end))
            };
            let (motion, given, stage_profile, end_structure, end_params) = match spec {
                StageSpec::Shape {
                    extension,
                    rotation,
                    line_angle,
                    duration,
                    profile: p,
                } => {
                    let to = ShapeParams::new(
                        extension.unwrap_or(params.extension),
                        rotation.unwrap_or(params.rotation),
                        line_angle.unwrap_or(params.line_angle),
                    );
                    structure
                        .check_params(&to)
                        .map_err(|e| stage_err(i, "shape", e))?;
                    let delta = ShapeParams::new(
                        to.extension - params.extension,
                        to.rotation - params.rotation,
                        to.line_angle - params.line_angle,
                    );
                    (
                        Motion::Shape {
                            structure,
                            from: params,
                            delta,
                        },
                        *duration,
                        pick(p),
                        structure,
                        to,
                    )
                }
                StageSpec::Grow {
                    duration,
                    profile: p,
                }
                | StageSpec::Shrink {
                    duration,
                    profile: p,
                    ..
                } => {
                    let grow = matches!(spec, StageSpec::Grow { .. });
                    let mut from = params;
                    if let StageSpec::Shrink {
                        line_angle: Some(a),
                        ..
                    } = spec
                    {
                        if structure.line_links() > 0 || !a.is_finite() {
                            return Err(stage_err(
                                i,
                                "shrink",
                                format!("line_angle is only for shrinking a pure arc, and finite; {structure} has its own"),
                            ));
                        }
                        from.line_angle = *a;
                    }
                    let change = if grow {
                        StructureChange::grow(l, structure, from)
                    } else {
                        StructureChange::shrink(l, structure, from)
                    }
                    .map_err(|e| stage_err(i, if grow { "grow" } else { "shrink" }, e))?;
                    let (s, p_end) = (change.to_structure(), change.to_params());
                    (Motion::Change { change }, *duration, pick(p), s, p_end)
                }
                StageSpec::Line {
                    target,
                    duration,
                    profile: p,
                } => {
                    let (motion, end) =
                        line_to(point(*target)).map_err(|e| stage_err(i, "line", e))?;
                    (motion, *duration, pick(p), structure, end)
                }
                StageSpec::Home {
                    duration,
                    profile: p,
                } => {
                    let home = start_structure.tip(l, &start_params);
                    let (motion, end) = line_to(home).map_err(|e| stage_err(i, "home", e))?;
                    (motion, *duration, pick(p), structure, end)
                }
                StageSpec::Circle {
                    centre,
                    radius,
                    start_angle,
                    turn,
                    duration,
                    profile: p,
                } => {
                    let centre = point(*centre);
                    let radius = radius * scale;
                    let begin =
                        centre + radius * Vector2::new(start_angle.cos(), start_angle.sin());
                    let here = structure.tip(l, &params);
                    if (begin - here).norm() > 1e-9 * arm.reach() {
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
                        start_angle: *start_angle,
                        turn: *turn,
                    };
                    (motion, *duration, pick(p), structure, end)
                }
                StageSpec::Hold { duration } => (
                    Motion::Hold { structure, params },
                    Some(*duration),
                    Profile::Sinusoid,
                    structure,
                    params,
                ),
            };
            let kind = motion.kind();
            let mut stage = Stage {
                start_s: t,
                duration_s: 1.0,
                profile: stage_profile,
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
                            stage_profile,
                            speed_limits,
                            &mut scratch,
                        ),
                        _ => stage.peak_speed_ratio(&arm, speed_limits, &mut scratch)?,
                    };
                    ((needed / SPEED_MARGIN / 0.01).ceil() * 0.01).max(MIN_STAGE_S)
                }
            };
            stage.duration_s = duration;
            t += duration;
            structure = end_structure;
            params = end_params;
            stages.push(stage);
        }
        if task.repeat {
            let mut end_joints = vec![0.0; n];
            structure
                .joint_angles_into(&params, &mut end_joints)
                .map_err(|e| PlanError::Start {
                    reason: e.to_string(),
                })?;
            let gap = end_joints
                .iter()
                .zip(&start_joints)
                .map(|(a, b)| (kinematics::unwrap_angle(*a, *b) - b).abs())
                .fold(0.0, f64::max);
            if gap > 1e-9 {
                return Err(PlanError::NotPeriodic { gap });
            }
        }
        let mut obstacles = Vec::new();
        for (i, o) in task.obstacles.iter().enumerate() {
            if o.points.len() < 2 || o.points.iter().flatten().any(|v| !v.is_finite()) {
                return Err(PlanError::Obstacle {
                    index: i,
                    reason: "needs at least 2 finite points".into(),
                });
            }
            obstacles.push(o.points.iter().map(|&q| point(q)).collect());
        }
        let mut inspect = Vec::new();
        for (i, q) in task.inspect.iter().enumerate() {
            if !q[0].is_finite() || !q[1].is_finite() {
                return Err(PlanError::BadInspection { index: i + 1 });
            }
            inspect.push(point(*q));
        }
        Ok(Self {
            obstacles,
            inspect,
            end_structure: structure,
            end_params: params,
            stage_specs: stage_specs.to_vec(),
            search: None,
            task: task.name.clone(),
            arm,
            start_structure,
            start_params,
            start_joints,
            stages,
            motion_s: t,
            settle_s: task.settle_s.max(0.0),
            repeat: task.repeat,
        })
    }

    pub fn arm(&self) -> &Arm {
        &self.arm
    }

    /// Joint angles at t = 0.
    pub fn start_joints(&self) -> &[f64] {
        &self.start_joints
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
            Some(stage) => stage.sample(&self.arm, t - stage.start_s, index),
            None => {
                let (x, _, _) = self.start_structure.tip_motion(
                    self.arm.link_length(),
                    &self.start_params,
                    &ShapeParams::default(),
                    &ShapeParams::default(),
                );
                Ok(PlanSample {
                    position: x,
                    velocity: Vector2::zeros(),
                    acceleration: Vector2::zeros(),
                    structure: self.start_structure,
                    params: self.start_params,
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
        let n = self.arm.links();
        let mut worst: f64 = 0.0;
        let mut qd = vec![0.0; n];
        let mut q = vec![0.0; n];
        let mut points = Vec::with_capacity(n + 1);
        let mut nearest = vec![f64::INFINITY; self.inspect.len()];
        let mut last_tip: Option<Vector2<f64>> = None;
        // All-pairs self-collision is O(n²): every sample up to 64 links, then sparser.
        let self_every = (n / 64).max(1);
        let steps = (self.motion_s / step_s).ceil() as usize;
        for i in 0..=steps {
            let t = (i as f64 * step_s).min(self.motion_s);
            let s = self.sample(t)?;
            Self::joints_into(&s, &mut q).map_err(|e| stage_err(s.stage, "verify", e))?;
            self.arm.joint_positions_into(&q, &mut points);
            if !self.obstacles.is_empty() {
                let clearance = kinematics::collision::clearance(&points, &self.obstacles);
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
            for (d, p) in nearest.iter_mut().zip(&self.inspect) {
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
        for (i, (d, p)) in nearest.iter().zip(&self.inspect).enumerate() {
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

impl Stage {
    fn sample(&self, arm: &Arm, local_t: f64, index: usize) -> Result<PlanSample, PlanError> {
        let l = arm.link_length();
        let (s, ds, dds) = self.profile.eval(local_t / self.duration_s);
        let (ds, dds) = (
            ds / self.duration_s,
            dds / (self.duration_s * self.duration_s),
        );
        let scaled = |d: &ShapeParams, k: f64| {
            ShapeParams::new(d.extension * k, d.rotation * k, d.line_angle * k)
                .with_bend(d.bend * k)
        };
        let zero = ShapeParams::default();
        let shaped =
            |structure: Structure, params: ShapeParams, rates: ShapeParams, accs: ShapeParams| {
                let (x, v, a) = structure.tip_motion(l, &params, &rates, &accs);
                PlanSample {
                    position: x,
                    velocity: v,
                    acceleration: a,
                    structure,
                    params,
                    rates,
                    accelerations: accs,
                    stage: index,
                }
            };
        // Tip-driven stages get their shape from the exact inverse, as the IK will.
        let tip_driven = |structure: Structure,
                          line_angle: f64,
                          x: Vector2<f64>,
                          v: Vector2<f64>,
                          a: Vector2<f64>| {
            let params = structure
                .inverse(l, x, line_angle)
                .map_err(|e| stage_err(index, self.kind(), e))?;
            let (rates, accs) = structure
                .inverse_rates(l, &params, v, a, &zero, &zero)
                .unwrap_or((zero, zero));
            Ok(PlanSample {
                position: x,
                velocity: v,
                acceleration: a,
                structure,
                params,
                rates,
                accelerations: accs,
                stage: index,
            })
        };
        match &self.motion {
            Motion::Shape {
                structure,
                from,
                delta,
            } => {
                let params = ShapeParams::new(
                    from.extension + delta.extension * s,
                    from.rotation + delta.rotation * s,
                    from.line_angle + delta.line_angle * s,
                );
                Ok(shaped(
                    *structure,
                    params,
                    scaled(delta, ds),
                    scaled(delta, dds),
                ))
            }
            Motion::Change { change } => {
                let c = change
                    .sample(s, ds, dds)
                    .map_err(|e| stage_err(index, "change", e))?;
                Ok(shaped(
                    change.sampled_structure(),
                    c.params,
                    c.rates,
                    c.accelerations,
                ))
            }
            Motion::Line {
                structure,
                line_angle,
                from,
                delta,
            } => tip_driven(
                *structure,
                *line_angle,
                from + delta * s,
                delta * ds,
                delta * dds,
            ),
            Motion::Circle {
                structure,
                line_angle,
                centre,
                radius,
                start_angle,
                turn,
            } => {
                let phi = start_angle + turn * s;
                let (dphi, ddphi) = (turn * ds, turn * dds);
                let (sn, cs) = phi.sin_cos();
                let radial = Vector2::new(cs, sn);
                let tangent = Vector2::new(-sn, cs);
                let radius = *radius;
                tip_driven(
                    *structure,
                    *line_angle,
                    centre + radius * radial,
                    radius * dphi * tangent,
                    radius * ddphi * tangent - radius * dphi * dphi * radial,
                )
            }
            Motion::Hold { structure, params } => Ok(shaped(*structure, *params, zero, zero)),
        }
    }

    /// Largest |q̇_i| / v_i over the stage run with duration 1 s (velocity scales as 1/T).
    fn peak_speed_ratio(
        &self,
        arm: &Arm,
        limits: &[f64],
        qd: &mut [f64],
    ) -> Result<f64, PlanError> {
        let mut probe = self.clone();
        probe.duration_s = 1.0;
        let mut worst: f64 = 0.0;
        for i in 0..=400 {
            let s = probe.sample(arm, i as f64 / 400.0, 0)?;
            s.structure
                .joint_rates_into(&s.rates, qd)
                .map_err(|e| stage_err(0, self.kind(), e))?;
            for (v, lim) in qd.iter().zip(limits) {
                worst = worst.max(v.abs() / lim);
            }
        }
        Ok(worst)
    }
}
