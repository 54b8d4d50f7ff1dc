//! What the observers know of the task before they join the bus: the arm, the
//! obstacles and inspection points in metres (the task's frame), d_safe,
//! and the limits the derived channels measure against.

use anyhow::Context;
use config::StackConfig;
use kinematics::Arm;
use nalgebra::Vector2;

use crate::derive::Limits;

/// The task's world as the scene draws it.
#[derive(Debug, Clone)]
pub struct World {
    pub arm: Arm,
    /// Obstacle polylines, m (a single point is a point obstacle).
    pub obstacles: Vec<Vec<Vector2<f64>>>,
    /// Points the tip must visit, m.
    pub inspect: Vec<Vector2<f64>>,
    /// d_safe (`safety.clearance_m`), m.
    pub d_safe_m: f64,
    pub limits: Limits,
    /// The task's name, or empty without one.
    pub task: String,
}

impl World {
    /// The world of `task` (a built-in name or a file; none: the arm alone) on `config`.
    ///
    /// # Errors
    /// A task that does not load or does not fit the configuration's arm.
    pub fn new(config: &StackConfig, task: Option<&str>) -> anyhow::Result<Self> {
        let arm = Arm::new(config.links, config.link_length)?;
        let limits = Limits::of(config)?;
        let mut world = World {
            arm,
            obstacles: Vec::new(),
            inspect: Vec::new(),
            d_safe_m: config.safety.clearance_m,
            limits,
            task: String::new(),
        };
        if let Some(name) = task {
            let spec = scene::TaskSpec::load(name).with_context(|| format!("task {name}"))?;
            // A task written for its own arm (as `polyarm run` gives the
            // stack) is drawn with that arm, whatever the configuration says.
            let arm = Arm::new(
                spec.links.unwrap_or(config.links),
                spec.link_length.unwrap_or(config.link_length),
            )?;
            let scene = scene::Scene::new(&spec, arm).with_context(|| format!("task {name}"))?;
            world.arm = arm;
            world.obstacles = scene.obstacles;
            world.inspect = scene.inspect;
            world.task = spec.name;
        }
        Ok(world)
    }

    /// The arm for a state of `links` links: the configured one, or one of
    /// that many links of the same length when the state says otherwise.
    pub fn arm_for(&self, links: usize) -> Option<Arm> {
        if links == self.arm.links() {
            Some(self.arm)
        } else {
            Arm::new(links, self.arm.link_length()).ok()
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_task_gives_the_arm() {
        let config = StackConfig::default();
        // The circle is written for 3 links, the default configuration has 6.
        let w = World::new(&config, Some("circle")).expect("circle");
        assert_eq!((w.arm.links(), w.task.as_str()), (3, "circle"));
        assert!(w.obstacles.is_empty());
        assert!(World::new(&config, Some("no-such-task")).is_err());
    }
}
