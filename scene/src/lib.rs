//! The task's world, below the planner: the task file ([`task`]) and what it
//! fixes before anything moves ([`Scene`]): the arm's links, the obstacles, the
//! start pose and the inspection points, in metres.
//!
//! `arm_sim` starts the arm in the scene's pose and checks clearance against its
//! obstacles; `safety` turns the obstacles into barrier rows; the planner plans
//! in it. This crate never plans, never searches, never touches the bus, and
//! never panics on a bad task: every problem is a typed error.

pub mod task;
mod world;

pub use task::{
    ObstacleSpec, ProfileName, SearchSpec, StageSpec, StartSpec, TaskError, TaskSpec, Units,
};
pub use world::{Scene, SceneError};
