//! [`Scene`]: a task file resolved against an arm.

use kinematics::{Arm, ShapeParams, Structure};
use nalgebra::Vector2;
use thiserror::Error;

use crate::task::{TaskSpec, Units};

/// Why a task does not describe a world this arm can start in.
#[derive(Debug, Clone, PartialEq, Error)]
#[non_exhaustive]
pub enum SceneError {
    #[error("task {task} is written for {want} links, the stack has {have}")]
    LinkCount {
        task: String,
        want: usize,
        have: usize,
    },
    #[error("start: {reason}")]
    Start { reason: String },
    #[error("obstacle {index}: {reason}")]
    Obstacle { index: usize, reason: String },
    #[error("inspection point {index} is not a finite [x, y]")]
    BadInspection { index: usize },
}

/// The task's world in metres, shared by every process that needs it.
#[derive(Debug, Clone, PartialEq)]
pub struct Scene {
    pub arm: Arm,
    /// Metres per task unit (1, or the reach n·l for `units = "reach"`).
    pub metres_per_unit: f64,
    /// Structure and shape parameters at t = 0.
    pub start_structure: Structure,
    pub start_params: ShapeParams,
    /// Joint angles at t = 0, rad.
    pub start_joints: Vec<f64>,
    /// Obstacle polylines, m.
    pub obstacles: Vec<Vec<Vector2<f64>>>,
    /// Points the tip must visit, in order, m.
    pub inspect: Vec<Vector2<f64>>,
}

impl Scene {
    /// Resolves `task` for `arm`: checks the link count, solves the start pose
    /// and converts obstacles and inspection points to metres.
    ///
    /// # Errors
    /// [`SceneError`] naming the part of the task that is wrong.
    pub fn new(task: &TaskSpec, arm: Arm) -> Result<Self, SceneError> {
        let n = arm.links();
        if let Some(want) = task.links {
            if want != n {
                return Err(SceneError::LinkCount {
                    task: task.name.clone(),
                    want,
                    have: n,
                });
            }
        }
        let metres_per_unit = match task.units {
            Units::M => 1.0,
            Units::Reach => arm.reach(),
        };
        let point = |p: [f64; 2]| Vector2::new(p[0], p[1]) * metres_per_unit;
        let start = |reason: String| SceneError::Start { reason };
        let start_structure = parse_structure(&task.start.structure, n).map_err(start)?;
        let l = arm.link_length();
        let start_params = match (task.start.tip, task.start.extension, task.start.rotation) {
            (Some(tip), None, None) => start_structure
                .inverse(l, point(tip), task.start.line_angle)
                .map_err(|e| start(e.to_string()))?,
            (None, Some(extension), rotation) => {
                let p = ShapeParams::new(extension, rotation.unwrap_or(0.0), task.start.line_angle);
                start_structure
                    .check_params(&p)
                    .map_err(|e| start(e.to_string()))?;
                p
            }
            _ => {
                return Err(start(
                    "give either tip = [x, y] or extension (+ rotation)".into(),
                ))
            }
        };
        let mut start_joints = vec![0.0; n];
        start_structure
            .joint_angles_into(&start_params, &mut start_joints)
            .map_err(|e| start(e.to_string()))?;
        let mut obstacles = Vec::with_capacity(task.obstacles.len());
        for (index, o) in task.obstacles.iter().enumerate() {
            if o.points.len() < 2 || o.points.iter().flatten().any(|v| !v.is_finite()) {
                return Err(SceneError::Obstacle {
                    index,
                    reason: "needs at least 2 finite points".into(),
                });
            }
            let scale = match o.units {
                None => metres_per_unit,
                Some(Units::M) => 1.0,
                Some(Units::Reach) => arm.reach(),
            };
            obstacles.push(
                o.points
                    .iter()
                    .map(|&q| Vector2::new(q[0], q[1]) * scale)
                    .collect(),
            );
        }
        let mut inspect = Vec::with_capacity(task.inspect.len());
        for (i, q) in task.inspect.iter().enumerate() {
            if !q[0].is_finite() || !q[1].is_finite() {
                return Err(SceneError::BadInspection { index: i + 1 });
            }
            inspect.push(point(*q));
        }
        Ok(Self {
            arm,
            metres_per_unit,
            start_structure,
            start_params,
            start_joints,
            obstacles,
            inspect,
        })
    }

    /// A point given in the task's units, in metres.
    pub fn point(&self, p: [f64; 2]) -> Vector2<f64> {
        Vector2::new(p[0], p[1]) * self.metres_per_unit
    }

    /// Tip position at t = 0, m.
    pub fn start_tip(&self) -> Vector2<f64> {
        self.start_structure
            .tip(self.arm.link_length(), &self.start_params)
    }
}

/// `Pn` is the pure arc of the arm; anything else is parsed and checked to fit.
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::task::TaskSpec;

    #[test]
    fn every_builtin_task_resolves_for_its_arm() {
        for (name, _) in crate::task::BUILTIN {
            let task = TaskSpec::load(name).unwrap();
            let arm = Arm::new(task.links.unwrap_or(6), task.link_length.unwrap_or(1.0)).unwrap();
            let scene = Scene::new(&task, arm).unwrap();
            assert_eq!(scene.start_joints.len(), arm.links(), "{name}");
            let tip = arm.tip(&scene.start_joints);
            assert!((tip - scene.start_tip()).norm() < 1e-9, "{name}");
        }
    }

    #[test]
    fn an_obstacle_in_metres_stays_put_whatever_the_reach() {
        // point-floor is written in reach; its floor is in metres.
        let task = TaskSpec::load("point-floor").unwrap();
        for n in [6, 24, 1024] {
            let arm = Arm::new(n, 1.0).unwrap();
            let scene = Scene::new(&task, arm).unwrap();
            assert_eq!(
                scene.obstacles[0],
                vec![Vector2::new(-4.0, -0.2), Vector2::new(4.0, -0.2)],
                "n = {n}"
            );
        }
        // The same floor without its own units is in the task's: reach.
        let mut task = task;
        task.obstacles[0].units = None;
        let arm = Arm::new(24, 1.0).unwrap();
        let scene = Scene::new(&task, arm).unwrap();
        assert!((scene.obstacles[0][0].y - (-0.2 * 24.0)).abs() < 1e-12);
    }

    #[test]
    fn bad_worlds_are_typed_errors() {
        let mut task = TaskSpec::load("bottle").unwrap();
        let arm = Arm::new(task.links.unwrap_or(6), 1.0).unwrap();
        task.obstacles[0].points.truncate(1);
        assert!(matches!(
            Scene::new(&task, arm),
            Err(SceneError::Obstacle { index: 0, .. })
        ));
        let mut task = TaskSpec::load("point").unwrap();
        task.links = Some(7);
        let arm = Arm::new(6, 1.0).unwrap();
        assert!(matches!(
            Scene::new(&task, arm),
            Err(SceneError::LinkCount {
                want: 7,
                have: 6,
                ..
            })
        ));
        let mut task = TaskSpec::load("point").unwrap();
        task.links = None;
        task.start.structure = "Q2".into();
        assert!(matches!(
            Scene::new(&task, arm),
            Err(SceneError::Start { .. })
        ));
    }
}
