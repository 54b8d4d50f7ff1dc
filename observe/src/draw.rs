//! The 3D scene: the task's world (obstacles, their d_safe band, the
//! inspection points) and the arm (its links as lines, its joints, the
//! actual and the planned tip), as `foxglove.SceneUpdate` entities in the
//! task's frame, and the `foxglove.FrameTransform` tree they hang in:
//! `world` → `task` → `tip`, `task` → `target`.

use foxglove::messages::line_primitive::Type as LineType;
use foxglove::messages::{
    Color, FrameTransform, LinePrimitive, Point3, Pose, Quaternion, SceneEntity, SceneUpdate,
    SpherePrimitive, Timestamp, Vector3,
};
use nalgebra::Vector2;

use crate::world::World;

/// The frame every entity is drawn in: the task's (metres, arm base at 0).
pub const TASK_FRAME: &str = "task";
/// The root of the tree.
pub const ROOT_FRAME: &str = "world";

const OBSTACLE: Color = rgba(0.25, 0.25, 0.25, 1.0);
/// The band within d_safe of an obstacle.
const MARGIN: Color = rgba(0.9, 0.2, 0.2, 0.25);
const INSPECT: Color = rgba(0.1, 0.6, 0.2, 0.9);
const LINK: Color = rgba(0.15, 0.4, 0.85, 1.0);
/// A link whose barrier row bound the QP's answer.
pub(crate) const BINDING: Color = rgba(1.0, 0.5, 0.0, 1.0);
const JOINT: Color = rgba(0.2, 0.2, 0.3, 1.0);
const TIP: Color = rgba(0.15, 0.4, 0.85, 1.0);
const TARGET: Color = rgba(0.1, 0.75, 0.3, 0.7);
/// The planned shape, beside the actual arm.
const PLANNED: Color = rgba(0.1, 0.75, 0.3, 0.45);

const fn rgba(r: f64, g: f64, b: f64, a: f64) -> Color {
    Color { r, g, b, a }
}

/// A wall-clock stamp, ns since the epoch, as a protobuf timestamp.
pub fn stamp(wall_ns: u64) -> Timestamp {
    let sec = u32::try_from(wall_ns / 1_000_000_000).unwrap_or(u32::MAX);
    Timestamp::new_checked(sec, (wall_ns % 1_000_000_000) as u32).unwrap_or_default()
}

fn point(p: Vector2<f64>) -> Point3 {
    Point3 {
        x: p.x,
        y: p.y,
        z: 0.0,
    }
}

fn identity_pose() -> Pose {
    Pose {
        position: Some(Vector3::default()),
        orientation: Some(Quaternion {
            w: 1.0,
            ..Quaternion::default()
        }),
    }
}

fn sphere(at: Vector2<f64>, diameter: f64, color: Color) -> SpherePrimitive {
    SpherePrimitive {
        pose: Some(Pose {
            position: Some(Vector3 {
                x: at.x,
                y: at.y,
                z: 0.0,
            }),
            ..identity_pose()
        }),
        size: Some(Vector3 {
            x: diameter,
            y: diameter,
            z: diameter,
        }),
        color: Some(color),
    }
}

fn line(kind: LineType, points: Vec<Point3>, thickness: f64, pixels: bool) -> LinePrimitive {
    LinePrimitive {
        r#type: kind as i32,
        pose: Some(identity_pose()),
        thickness,
        scale_invariant: pixels,
        points,
        ..LinePrimitive::default()
    }
}

fn entity(id: &str, at: Timestamp) -> SceneEntity {
    SceneEntity {
        timestamp: Some(at),
        frame_id: TASK_FRAME.to_string(),
        id: id.to_string(),
        // No lifetime: an entity stays until the next one of its id.
        ..SceneEntity::default()
    }
}

/// The task's world: each obstacle as a line with its d_safe band around
/// it (a line 2·d_safe wide, round at the corners), the inspection points.
pub fn world_scene(world: &World, at: Timestamp) -> SceneUpdate {
    let mut obstacles = entity("obstacles", at);
    let band = 2.0 * world.d_safe_m;
    for poly in &world.obstacles {
        let points: Vec<Point3> = poly.iter().copied().map(point).collect();
        if points.len() > 1 {
            let mut margin = line(LineType::LineStrip, points.clone(), band, false);
            margin.color = Some(MARGIN);
            obstacles.lines.push(margin);
            let mut edge = line(LineType::LineStrip, points, 3.0, true);
            edge.color = Some(OBSTACLE);
            obstacles.lines.push(edge);
        }
        for &p in poly {
            obstacles.spheres.push(sphere(p, band, MARGIN));
        }
        if poly.len() == 1 {
            obstacles
                .spheres
                .push(sphere(poly[0], 0.2 * band.max(1e-3), OBSTACLE));
        }
    }
    let mut inspect = entity("inspection_points", at);
    let size = 0.06 * world.arm.link_length();
    for &p in &world.inspect {
        inspect.spheres.push(sphere(p, size, INSPECT));
    }
    SceneUpdate {
        deletions: Vec::new(),
        entities: vec![obstacles, inspect],
    }
}

/// One drawing of the arm.
pub struct ArmPose<'a> {
    /// Base and joints, n + 1 points, m.
    pub points: &'a [Vector2<f64>],
    /// Per link: a barrier row of it bound a command since the last drawing.
    pub binding: &'a [bool],
    /// The planner's target for this state's task cycle, if known.
    pub target: Option<Vector2<f64>>,
    /// The planned shape: the IK's reference arm for this state's task
    /// cycle (base and joints), if it came.
    pub planned: Option<&'a [Vector2<f64>]>,
}

/// The arm: links as one line list (coloured per link), joints, tip and
/// target, and the planned shape as a thinner translucent line.
pub fn arm_scene(world: &World, pose: &ArmPose<'_>, at: Timestamp) -> SceneUpdate {
    let mut arm = entity("arm", at);
    let mut links = line(LineType::LineList, Vec::new(), 5.0, true);
    for (i, seg) in pose.points.windows(2).enumerate() {
        let color = if pose.binding.get(i).copied().unwrap_or(false) {
            BINDING
        } else {
            LINK
        };
        links.points.extend([point(seg[0]), point(seg[1])]);
        links.colors.extend([color, color]);
    }
    arm.lines.push(links);
    let l = world.arm.link_length();
    for &p in pose.points {
        arm.spheres.push(sphere(p, 0.04 * l, JOINT));
    }
    let mut tips = entity("tips", at);
    if let Some(&tip) = pose.points.last() {
        tips.spheres.push(sphere(tip, 0.08 * l, TIP));
    }
    if let Some(target) = pose.target {
        tips.spheres.push(sphere(target, 0.08 * l, TARGET));
    }
    let mut planned = entity("planned", at);
    if let Some(points) = pose.planned {
        let mut shape = line(
            LineType::LineStrip,
            points.iter().copied().map(point).collect(),
            2.5,
            true,
        );
        shape.color = Some(PLANNED);
        planned.lines.push(shape);
    }
    SceneUpdate {
        deletions: Vec::new(),
        entities: vec![arm, tips, planned],
    }
}

/// `parent` → `child`, translated by `by` in the plane, not rotated.
pub fn transform(parent: &str, child: &str, by: Vector2<f64>, at: Timestamp) -> FrameTransform {
    FrameTransform {
        timestamp: Some(at),
        parent_frame_id: parent.to_string(),
        child_frame_id: child.to_string(),
        translation: Some(Vector3 {
            x: by.x,
            y: by.y,
            z: 0.0,
        }),
        rotation: identity_pose().orientation,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::derive::Limits;
    use kinematics::Arm;

    fn world() -> World {
        World {
            arm: Arm::new(2, 1.0).expect("arm"),
            obstacles: vec![vec![Vector2::new(1.0, 1.0), Vector2::new(2.0, 1.0)]],
            inspect: vec![Vector2::new(1.5, 0.5)],
            d_safe_m: 0.05,
            limits: Limits::default(),
            task: "t".into(),
        }
    }

    #[test]
    fn world_and_arm_as_primitives() {
        let w = world();
        let s = world_scene(&w, stamp(1_500_000_000));
        let obstacles = &s.entities[0];
        assert_eq!(obstacles.lines.len(), 2);
        assert!((obstacles.lines[0].thickness - 0.1).abs() < 1e-12);
        assert_eq!(obstacles.spheres.len(), 2);
        assert_eq!(s.entities[1].spheres.len(), 1);
        let points = [
            Vector2::zeros(),
            Vector2::new(1.0, 0.0),
            Vector2::new(2.0, 0.0),
        ];
        let a = arm_scene(
            &w,
            &ArmPose {
                points: &points,
                binding: &[false, true],
                target: Some(Vector2::new(2.0, 0.1)),
                planned: Some(&points[..]),
            },
            stamp(0),
        );
        let links = &a.entities[0].lines[0];
        assert_eq!(links.points.len(), 4);
        assert_eq!(links.colors[3], BINDING);
        assert_eq!(links.colors[0], LINK);
        assert_eq!(a.entities[1].spheres.len(), 2);
        let planned = &a.entities[2];
        assert_eq!(
            (planned.id.as_str(), planned.lines[0].points.len()),
            ("planned", 3)
        );
        assert_eq!(stamp(1_500_000_000), Timestamp::new(1, 500_000_000));
    }
}
