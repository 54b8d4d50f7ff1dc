//! The `planner` process: turns a task into stages (rotate, extend, structure
//! change, tip paths) in its [`scene::Scene`] and publishes the tip setpoint for
//! the next cycle, with the shape hint the polygon IK needs.
//!
//! [`plan`], [`build`], [`motion_stage`] and [`search`] are the algorithm and never
//! touch transport; [`node`] is the only module that talks to the bus. The
//! planner checks its plan before anything moves and never publishes a
//! setpoint it has not sampled from it. Only the planner knows what a plan is.

mod build;
mod error;
mod from_task;
pub mod motion_stage;
pub mod node;
pub mod plan;
mod sample;
pub mod search;

pub use plan::{MotionStage, Plan, PlanError, PlanSample};
pub use scene::{task, ProfileName, Scene, SceneError, SearchSpec, StageSpec, TaskError, TaskSpec};
pub use search::{SearchError, SearchReport};
