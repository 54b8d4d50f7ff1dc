//! One timed stage of a plan: its motion (shape, structure change, tip line or
//! circle, hold) and how it is sampled into tip setpoints with shape hints.

use kinematics::{Arm, Profile, ShapeParams, Structure, StructureChange};
use nalgebra::Vector2;

use crate::error::{stage_err, PlanError};
use crate::sample::PlanSample;

#[derive(Debug, Clone)]
pub(crate) enum Motion {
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
    pub(crate) fn kind(&self) -> &'static str {
        match self {
            Motion::Shape { .. } => "shape",
            Motion::Change { .. } => "change",
            Motion::Line { .. } => "line",
            Motion::Circle { .. } => "circle",
            Motion::Hold { .. } => "hold",
        }
    }
}

/// One stage of the motion, with its timing.
#[derive(Debug, Clone)]
pub struct MotionStage {
    pub start_s: f64,
    pub duration_s: f64,
    pub profile: Profile,
    /// Structure at the stage's end.
    pub end_structure: Structure,
    pub(crate) motion: Motion,
}

impl MotionStage {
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

impl MotionStage {
    pub(crate) fn sample(
        &self,
        arm: &Arm,
        local_t: f64,
        index: usize,
    ) -> Result<PlanSample, PlanError> {
        let l = arm.link_length();
        let (s, ds, dds) = self.profile.eval(local_t / self.duration_s);
        let (ds, dds) = (
            ds / self.duration_s,
            dds / (self.duration_s * self.duration_s),
        );
        let zero = ShapeParams::default();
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
                    l,
                    index,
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
                    l,
                    index,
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
            } => self.tip_driven(
                l,
                index,
                *structure,
                *line_angle,
                (from + delta * s, delta * ds, delta * dds),
            ),
            Motion::Circle {
                structure,
                line_angle,
                centre,
                radius,
                start_angle,
                turn,
            } => self.tip_driven(
                l,
                index,
                *structure,
                *line_angle,
                circle_tip(*centre, *radius, *start_angle, *turn, (s, ds, dds)),
            ),
            Motion::Hold { structure, params } => {
                Ok(shaped(l, index, *structure, *params, zero, zero))
            }
        }
    }

    /// A tip-driven sample: its shape comes from the exact inverse, as the IK's will.
    fn tip_driven(
        &self,
        l: f64,
        index: usize,
        structure: Structure,
        line_angle: f64,
        tip: TipMotion,
    ) -> Result<PlanSample, PlanError> {
        let zero = ShapeParams::default();
        let (x, v, a) = tip;
        let params = structure
            .inverse(l, x, line_angle)
            .map_err(|e| stage_err(index, self.kind(), e))?;
        let motion = structure
            .inverse_rates(l, &params, v, a, &zero, &zero)
            .unwrap_or((zero, zero));
        Ok(assembled(index, structure, tip, params, motion))
    }

    /// Largest |q̇_i| / v_i over the stage run with duration 1 s (velocity scales as 1/T).
    pub(crate) fn peak_speed_ratio(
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

/// The tip's position, velocity and acceleration.
type TipMotion = (Vector2<f64>, Vector2<f64>, Vector2<f64>);

/// `d` with every component (bend too) times `k`.
fn scaled(d: &ShapeParams, k: f64) -> ShapeParams {
    ShapeParams::new(d.extension * k, d.rotation * k, d.line_angle * k).with_bend(d.bend * k)
}

/// The sample of stage `index`: the tip's motion and the shape that makes it.
fn assembled(
    index: usize,
    structure: Structure,
    (x, v, a): TipMotion,
    params: ShapeParams,
    (rates, accs): (ShapeParams, ShapeParams),
) -> PlanSample {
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
}

/// A shape-driven sample: the tip's motion follows from the shape.
fn shaped(
    l: f64,
    index: usize,
    structure: Structure,
    params: ShapeParams,
    rates: ShapeParams,
    accs: ShapeParams,
) -> PlanSample {
    let tip = structure.tip_motion(l, &params, &rates, &accs);
    assembled(index, structure, tip, params, (rates, accs))
}

/// The tip on a circle at progress (s, ṡ, s̈): φ = `start_angle` + `turn`·s.
fn circle_tip(
    centre: Vector2<f64>,
    radius: f64,
    start_angle: f64,
    turn: f64,
    (s, ds, dds): (f64, f64, f64),
) -> TipMotion {
    let phi = start_angle + turn * s;
    let (dphi, ddphi) = (turn * ds, turn * dds);
    let (sn, cs) = phi.sin_cos();
    let radial = Vector2::new(cs, sn);
    let tangent = Vector2::new(-sn, cs);
    (
        centre + radius * radial,
        radius * dphi * tangent,
        radius * ddphi * tangent - radius * dphi * dphi * radial,
    )
}
